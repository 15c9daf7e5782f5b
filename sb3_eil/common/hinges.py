"""Eq. (14) on a head linear in its parameters, as a weighted sum of hinges.

With ``Q(s, a) = g(s, a) . theta``, the loss is ``L(theta) = sum_j w_j max(0, c_j . theta + d_j)``:

- GOOD: ``c = g(s, a)``, ``d = m - B``; BAD: ``c = -g(s, a)``, ``d = m + B``;
- INTERVENTION, one hinge per other available action ``a'``: ``c = g(s, a_E) - g(s, a')``, ``d = m``;
- ``w``: eq. (14)'s means, ``1 / n_B`` or ``lam / n_C`` (:meth:`RowHinges.weighted`).

The refits of linear heads work on this form, in float64: the L-BFGS refit
(:func:`~sb3_eil.common.refit.lbfgs_refit`) and the linear program (:mod:`~sb3_eil.common.exact`).
"""

from __future__ import annotations

from typing import NamedTuple, TypeAlias

import numpy as np
import torch as th
from scipy import sparse
from stable_baselines3.common.type_aliases import PyTorchObs
from torch.func import functional_call

from sb3_eil.common.buffers import InterventionBuffer, InterventionSamples
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION
from sb3_eil.common.losses import LossMean, RankingReduction
from sb3_eil.common.policies import QPolicy

#: the entries of one part's ``G`` (rows x actions x weights): parts are sized to stay below it
DENSE_ENTRIES = 4_000_000
#: hinges over more weights than this are stored sparse (a linear head per action touches few)
SPARSE_ABOVE = 64
#: the kinds of hinge, which set their offset and weight
KIND_GOOD, KIND_BAD, KIND_RANKING = 0, 1, 2

Matrix: TypeAlias = "np.ndarray | sparse.csr_matrix"


class Objective(NamedTuple):
    """The settings of eq. (14) that shape the hinges.

    :param lam: weight of the classification term
    :param bound: the level set ``B``
    :param margin: the hinge margin ``m``
    :param ranking_reduction: ``l_C`` summed over the other actions (eq. 13) or averaged
    :param loss_mean: one mean per set (eq. 14), or one mean over both sets
    """

    lam: float
    bound: float
    margin: float
    ranking_reduction: RankingReduction
    loss_mean: LossMean


class Hinges(NamedTuple):
    """``L(theta) = sum_j w_j max(0, c_j . theta + d_j)``.

    :param c: one row ``c_j`` per hinge
    :param d: the offsets ``d_j``
    :param w: the weights ``w_j``
    """

    c: Matrix
    d: np.ndarray
    w: np.ndarray

    def value(self, theta: np.ndarray) -> float:
        """``L(theta)``, in float64.

        :param theta: the weights
        """
        return float(self.w @ np.maximum(0.0, self.c @ np.asarray(theta, dtype=np.float64) + self.d))

    def select(self, kept: np.ndarray) -> Hinges:
        """The hinges where ``kept`` is true.

        :param kept: one bool per hinge
        """
        return Hinges(self.c[kept], self.d[kept], self.w[kept])

    def merged(self) -> Hinges:
        """Equal hinges merged (their weights add) and sorted, those of weight 0 dropped.

        Sparse hinges (over many weights) are only filtered.
        """
        kept = self.select(self.w > 0)
        if sparse.issparse(kept.c):
            return kept
        key = np.ascontiguousarray(np.concatenate([kept.c, kept.d[:, None]], axis=1))
        unique, inverse = np.unique(key, axis=0, return_inverse=True)
        weights = np.bincount(inverse.ravel(), weights=kept.w, minlength=len(unique))
        return Hinges(unique[:, :-1], unique[:, -1].copy(), weights)


class RowHinges(NamedTuple):
    """The hinges of some rows, before the settings give them offsets and weights.

    :param c: one row ``c`` per hinge
    :param q0: the linear map's own offset (0 for the package's heads)
    :param kind: the kind of each hinge (``KIND_*``)
    :param others: for a ranking hinge, the number of other actions of its row (else 1)
    """

    c: Matrix
    q0: np.ndarray
    kind: np.ndarray
    others: np.ndarray

    def weighted(self, counts: dict[str, int], objective: Objective) -> Hinges:
        """The loss of these rows, with eq. (14)'s weights.

        The weight of a GOOD or BAD hinge is ``1 / n_B``, that of a ranking hinge ``lam / n_C``.
        ``ranking_reduction="mean"`` divides a ranking hinge's weight by its row's other actions.
        ``loss_mean="pooled"`` uses ``n_B + n_C`` for both.

        :param counts: the label counts (``"good"``, ``"bad"``, ``"intervention"``) of all the
            rows of the loss
        :param objective: the settings of eq. (14)
        """
        n_bounds = counts["good"] + counts["bad"]
        n_intervention = counts["intervention"]
        pooled = n_bounds + n_intervention if objective.loss_mean == "pooled" else None
        per_kind = np.array(
            [1.0 / (pooled or max(n_bounds, 1))] * 2 + [objective.lam / (pooled or max(n_intervention, 1))]
        )
        w = per_kind[self.kind]
        if objective.ranking_reduction == "mean":
            w = w / self.others
        m, b = objective.margin, objective.bound
        return Hinges(self.c, self.q0 + np.array([m - b, m + b, m])[self.kind], w)

    @classmethod
    def concatenate(cls, parts: list[RowHinges], n_params: int) -> RowHinges:
        """The hinges of ``parts``, in order, as one.

        :param parts: the hinges of some rows each
        :param n_params: the number of weights (the width of an empty result)
        """
        if not parts:
            empty: Matrix = sparse.csr_matrix((0, n_params)) if n_params > SPARSE_ABOVE else np.zeros((0, n_params))
            return cls(empty, np.zeros(0), np.zeros(0, dtype=np.int64), np.ones(0))
        c = (
            sparse.vstack([p.c for p in parts], format="csr")
            if n_params > SPARSE_ABOVE
            else np.concatenate([p.c for p in parts])
        )
        return cls(c, *(np.concatenate([getattr(p, f) for p in parts]) for f in ("q0", "kind", "others")))


def linear_map(policy: QPolicy, observations: PyTorchObs) -> tuple[np.ndarray, np.ndarray]:
    """``G, q0`` with ``Q(s, a) = G[s, a] . theta + q0[s, a]``, for a head linear in ``theta``.

    ``theta`` is the trainable parameters, in ``parameters_to_vector`` order. The head is
    evaluated at ``theta = 0`` and at each basis vector, by plain forward passes. Forward-mode
    autodiff would keep global state, shared by two threads that refit at once (Optuna's
    ``n_jobs``).

    :param policy: a policy with a linear head
    :param observations: the rows' observations
    :return: ``G`` of shape ``(n, A, P)`` and ``q0`` of shape ``(n, A)``
    """
    with th.no_grad():
        features = policy.extract_features(observations, policy.features_extractor)
        named = [(name, p) for name, p in policy.q_net.named_parameters() if p.requires_grad]
        zeros = {name: th.zeros_like(p) for name, p in named}
        q0 = functional_call(policy.q_net, zeros, (features,))
        columns = []
        for name, p in named:
            for k in range(p.numel()):
                basis = th.zeros(p.numel(), dtype=p.dtype, device=p.device)
                basis[k] = 1.0
                q = functional_call(policy.q_net, {**zeros, name: basis.view_as(p)}, (features,))
                columns.append(q - q0)
    jacobian = th.stack(columns, dim=-1) if columns else q0.new_zeros((*q0.shape, 0))
    return jacobian.double().cpu().numpy(), q0.double().cpu().numpy()


def row_hinges(policy: QPolicy, part: InterventionSamples) -> RowHinges:
    """The hinges of some rows: GOOD, BAD, then one per other available action of each INTERVENTION row.

    :param policy: a policy with a linear head
    :param part: the rows
    """
    g, q0 = linear_map(policy, part.observations)
    labels = part.labels.cpu().numpy().astype(np.int64)
    actions = part.actions.long().cpu().numpy()
    expert = part.expert_actions.long().cpu().numpy()
    cs, offsets, kinds, others = [], [], [], []
    for flag, sign, kind in ((GOOD, 1.0, KIND_GOOD), (BAD, -1.0, KIND_BAD)):
        kept = np.flatnonzero(labels & int(flag))
        cs.append(sign * g[kept, actions[kept]])
        offsets.append(sign * q0[kept, actions[kept]])
        kinds.append(np.full(len(kept), kind))
        others.append(np.ones(len(kept)))
    kept = np.flatnonzero(labels & int(INTERVENTION))
    available = np.ones((len(kept), g.shape[1]), dtype=bool)
    available[np.arange(len(kept)), expert[kept]] = False
    if part.action_masks is not None:
        available &= part.action_masks.cpu().numpy().astype(bool)[kept]
    row, action = np.nonzero(available)
    source = kept[row]
    cs.append(g[source, expert[source]] - g[source, action])
    offsets.append(q0[source, expert[source]] - q0[source, action])
    kinds.append(np.full(len(row), KIND_RANKING))
    others.append(np.maximum(available.sum(axis=1), 1)[row].astype(np.float64))
    c = np.concatenate(cs)
    return RowHinges(
        sparse.csr_matrix(c) if c.shape[1] > SPARSE_ABOVE else c,
        np.concatenate(offsets),
        np.concatenate(kinds),
        np.concatenate(others),
    )


def rows_per_part(policy: QPolicy) -> int:
    """Rows whose ``G`` stays within :data:`DENSE_ENTRIES`.

    :param policy: a policy with a linear head
    """
    n_params = sum(p.numel() for p in policy.parameters() if p.requires_grad)
    return max(1, DENSE_ENTRIES // (int(policy.action_space.n) * n_params))


class HingeCache:
    """The hinges of a buffer's rows, each built once.

    Rows are only appended and the features are fixed, so only new rows need hinges. It starts
    again when the buffer or the policy is another object, or the buffer has fewer rows.
    """

    def __init__(self) -> None:
        self._key: tuple[int, int] | None = None
        self._parts: list[RowHinges] = []
        self._rows = 0
        self._all: RowHinges | None = None

    def rows(self, policy: QPolicy, buffer: InterventionBuffer, iteration: int | None = None) -> RowHinges:
        """The hinges of all rows of ``buffer``, or of one iteration's.

        :param policy: a policy with a linear head
        :param buffer: the aggregated rows
        :param iteration: only this iteration's rows, built afresh and not cached
        """
        n_params = sum(p.numel() for p in policy.parameters() if p.requires_grad)
        if iteration is not None:
            parts = [row_hinges(policy, part) for part in buffer.chunks(iteration, rows_per_part(policy))]
            return RowHinges.concatenate(parts, n_params)
        key = (id(buffer), id(policy))
        if key != self._key or buffer.pos < self._rows:
            self._key, self._parts, self._rows, self._all = key, [], 0, None
        step = rows_per_part(policy)
        for start in range(self._rows, buffer.pos, step):
            self._parts.append(row_hinges(policy, buffer.samples(slice(start, min(start + step, buffer.pos)))))
            self._all = None
        self._rows = buffer.pos
        if self._all is None:
            self._all = RowHinges.concatenate(self._parts, n_params)
            self._parts = [self._all]  # one part from now on: the next refit appends to it
        return self._all
