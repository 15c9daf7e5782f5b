"""The seed streams, one place: each use of seeded episodes starts in its own range.

Training envs are seeded by the model's ``seed`` (SB3 gives env ``i`` the seed ``seed + i``;
keep model seeds below :data:`EVALUATION_SEED`), so the episodes a model learns from, the ones
it is scored on, the ones drawn in figures and the validation states never coincide.
"""

#: the learner scored alone after training (``sb3-eil train``'s summary, ``enjoy``, ``demo``)
EVALUATION_SEED = 1_000
#: rollouts drawn in TensorBoard figures (``PolicyRolloutCallback``)
FIGURE_SEED = 2_000
#: the validation set ``D_T``: seeded expert episodes shared by every algorithm
VALIDATION_SEED = 10_000
