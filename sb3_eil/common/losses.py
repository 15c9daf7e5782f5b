"""The relaxed losses of the paper's section 4.2, and the training loss of eq. (14).

Each constraint of section 4.1 becomes a hinge with margin ``m``:

- GOOD, ``Q(s, a) <= B``:  ``max(0, Q(s, a) - B + m)``  (eq. 11)
- BAD,  ``Q(s, a) > B``:   ``max(0, B - Q(s, a) + m)``  (eq. 12)
- INTERVENTION, ``Q(s, a_E) < Q(s, a')``: ``sum_{a' != a_E} max(0, Q(s, a_E) - Q(s, a') + m)``
  over the available actions (eq. 13)

The paper's hinges have no margin. With ``m = 0``, a zero-initialised ``Q`` gets no gradient
from the strict inequalities. ``classification_loss="cross_entropy"`` replaces eq. (13) by a
cross-entropy over ``-Q``.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import torch as th
import torch.nn.functional as F

from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION

ClassificationLoss = Literal["hinge", "cross_entropy"]
#: ``l_C`` summed over the other actions (eq. 13) or averaged over them
RankingReduction = Literal["sum", "mean"]
#: eq. (14): one mean per set (``mean l_B + lam mean l_C``), or one mean over the rows of both
#: (``(sum l_B + lam sum l_C) / (n_B + n_C)``: each set weighted by its count)
LossMean = Literal["per_set", "pooled"]


def bounds_loss(q_sa: th.Tensor, labels: th.Tensor, bound: float = 0.0, margin: float = 1.0) -> th.Tensor:
    """Per-sample bounds hinge ``l_B``: eq. (11) on GOOD rows, eq. (12) on BAD rows, 0 elsewhere.

    :param q_sa: ``Q(s, a)`` of the executed action, shape ``(batch,)``
    :param labels: ``uint8`` label bits, shape ``(batch,)``
    :param bound: the level set ``B``
    :param margin: the hinge margin ``m``
    """
    # GOOD: +1, BAD: -1 (never both on one row), else 0: one hinge serves eqs. (11) and (12)
    sign = (labels & int(GOOD)).float() - (labels & int(BAD)).float() / int(BAD)
    return F.relu(sign * (q_sa - bound) + margin) * sign.abs()


def ranking_loss(
    q_values: th.Tensor,
    expert_actions: th.Tensor,
    margin: float = 1.0,
    action_masks: th.Tensor | None = None,
    reduction: RankingReduction = "sum",
) -> th.Tensor:
    """Per-sample ranking hinge ``l_C`` (eq. 13): ``sum_{a' != a_E} max(0, Q(s, a_E) - Q(s, a') + m)``.

    Masked (unavailable) actions are left out, so equivalent actions are not forced apart.

    :param q_values: ``Q(s, .)``, shape ``(batch, n_actions)``
    :param expert_actions: ``a_E``, shape ``(batch,)``
    :param margin: the hinge margin ``m``
    :param action_masks: ``True`` where an action is available, shape ``(batch, n_actions)``
    :param reduction: ``"sum"`` over the other actions (eq. 13), or their ``"mean"``
    """
    q_expert = q_values.gather(1, expert_actions.long().view(-1, 1))
    hinge = F.relu(q_expert - q_values + margin)
    # the a' = a_E term is max(0, m): subtracted rather than masked out (fewer operations)
    if action_masks is None:
        total = hinge.sum(dim=1) - max(margin, 0.0)
        others = q_values.new_full(total.shape, q_values.shape[1] - 1)
    else:
        expert_available = action_masks.gather(1, expert_actions.long().view(-1, 1)).squeeze(1)
        total = (hinge * action_masks).sum(dim=1) - max(margin, 0.0) * expert_available
        others = action_masks.sum(dim=1) - expert_available.long()
    return total if reduction == "sum" else total / others.clamp(min=1)


def cross_entropy_loss(
    q_values: th.Tensor, expert_actions: th.Tensor, action_masks: th.Tensor | None = None
) -> th.Tensor:
    """Per-sample cross-entropy of ``a_E`` under ``softmax(-Q)`` over the available actions.

    :param q_values: ``Q(s, .)``, shape ``(batch, n_actions)``
    :param expert_actions: ``a_E``, shape ``(batch,)``
    :param action_masks: ``True`` where an action is available, shape ``(batch, n_actions)``
    """
    logits = -q_values
    if action_masks is not None:
        logits = logits.masked_fill(~action_masks, float("-inf"))
    return F.cross_entropy(logits, expert_actions.long(), reduction="none")


class EILLoss(NamedTuple):
    """The training loss of eq. (14) on a batch, and its two terms.

    It is not the evaluation objective that the zoo maximises (``--objective``).

    :param loss: ``l_B + lam * l_C``
    :param bounds: the bounds term ``l_B``
    :param classification: the classification term ``l_C``, before ``lam``
    """

    loss: th.Tensor
    bounds: th.Tensor
    classification: th.Tensor


def eil_loss(
    q_values: th.Tensor,
    actions: th.Tensor,
    expert_actions: th.Tensor,
    labels: th.Tensor,
    n_bounds: int,
    n_intervention: int,
    lam: float = 1.0,
    bound: float = 0.0,
    margin: float = 1.0,
    classification_loss: ClassificationLoss = "hinge",
    action_masks: th.Tensor | None = None,
    scale: float = 1.0,
    ranking_reduction: RankingReduction = "sum",
    loss_mean: LossMean = "per_set",
) -> EILLoss:
    """Eq. (14), ``mean l_B + lam * mean l_C``: ``l_B`` over GOOD and BAD rows, ``l_C`` over INTERVENTION rows.

    Each row is weighted by 1 / (the size of its set in the whole training data). A uniform
    minibatch of the ``N`` rows, with ``scale = N / batch_size``, is then an unbiased estimate of
    the full loss. With all rows in one batch and ``scale = 1``, it is exact. An empty set
    contributes 0.

    :param q_values: ``Q(s, .)``, shape ``(batch, n_actions)``
    :param actions: executed actions (the ``a`` of GOOD and BAD rows)
    :param expert_actions: the expert's actions (the ``a_E`` of INTERVENTION rows)
    :param labels: ``uint8`` label bits
    :param n_bounds: number of GOOD or BAD rows in the training data
    :param n_intervention: number of INTERVENTION rows in the training data
    :param lam: weight of the classification term
    :param bound: the level set ``B``
    :param margin: the hinge margin ``m``
    :param classification_loss: ``"hinge"`` (eq. 13) or ``"cross_entropy"``
    :param action_masks: available actions, ``True`` = available
    :param scale: ``N / batch_size`` for a minibatch estimate
    :param ranking_reduction: ``l_C`` summed over the other actions (eq. 13) or averaged
    :param loss_mean: ``"per_set"`` (eq. 14) or ``"pooled"``: both sums over ``n_bounds + n_intervention``
    """
    pooled = n_bounds + n_intervention if loss_mean == "pooled" else None
    q_sa = q_values.gather(1, actions.long().view(-1, 1)).squeeze(1)
    zero = q_values.new_zeros(())
    l_b = bounds_loss(q_sa, labels, bound, margin).sum() * (scale / (pooled or n_bounds)) if n_bounds else zero
    if n_intervention:
        expert_rows = (labels & int(INTERVENTION)) > 0
        if classification_loss == "hinge":
            per_sample = ranking_loss(q_values, expert_actions, margin, action_masks, ranking_reduction)
        else:
            per_sample = cross_entropy_loss(q_values, expert_actions, action_masks)
        l_c = th.where(expert_rows, per_sample, 0.0).sum() * (scale / (pooled or n_intervention))
    else:
        l_c = zero
    return EILLoss(l_b + lam * l_c, l_b, l_c)
