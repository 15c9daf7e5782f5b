"""The seed streams: each use of seeded episodes starts in its own range.

Training envs use the model's ``seed``: env ``i`` gets ``seed + i`` (SB3's rule). Model seeds
below :data:`EVALUATION_SEED` keep the training episodes apart from every other stream.
"""

#: the learner scored alone after training (``sb3-eil train``'s summary, ``enjoy``, ``demo``)
EVALUATION_SEED = 1_000
#: rollouts drawn in TensorBoard figures (``PolicyRolloutCallback``)
FIGURE_SEED = 2_000
#: the validation set ``D_T``: seeded expert episodes shared by every algorithm
VALIDATION_SEED = 10_000
