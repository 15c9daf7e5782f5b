"""The relaxed losses and eq. (14) against numbers computed by hand."""

import pytest
import torch as th

from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION
from sb3_eil.common.losses import bounds_loss, cross_entropy_loss, eil_loss, ranking_loss

G, B, I = int(GOOD), int(BAD), int(INTERVENTION)


def test_bounds_hinge_by_hand():
    q = th.tensor([-2.0, 0.5, 0.5, -0.2, 3.0])
    labels = th.tensor([G, G, B, B, I], dtype=th.uint8)
    # GOOD: max(0, q - B + m) with B = 0, m = 1 -> 0, 1.5;  BAD: max(0, B - q + m) -> 0.5, 1.2; I: 0
    assert bounds_loss(q, labels, bound=0.0, margin=1.0).tolist() == pytest.approx([0.0, 1.5, 0.5, 1.2, 0.0])
    # B = 1, m = 0: GOOD max(0, q - 1); BAD max(0, 1 - q)
    assert bounds_loss(q, labels, bound=1.0, margin=0.0).tolist() == pytest.approx([0.0, 0.0, 0.5, 1.2, 0.0])


def test_ranking_hinge_by_hand():
    q = th.tensor([[1.0, 0.0, 3.0], [2.0, 2.0, 2.0]])
    a_e = th.tensor([0, 2])
    # row 0: a'=1: max(0, 1 - 0 + 1) = 2; a'=2: max(0, 1 - 3 + 1) = 0 -> 2
    # row 1: a'=0, 1: max(0, 0 + 1) each -> 2
    assert ranking_loss(q, a_e, margin=1.0).tolist() == pytest.approx([2.0, 2.0])
    # masking action 1 out of row 0 and action 0 out of row 1
    masks = th.tensor([[True, False, True], [False, True, True]])
    assert ranking_loss(q, a_e, margin=1.0, action_masks=masks).tolist() == pytest.approx([0.0, 1.0])
    # an unavailable expert action (highway's meta-actions act as IDLE then) is still ranked above the others
    masks = th.tensor([[False, True, True], [True, True, False]])
    assert ranking_loss(q, a_e, margin=1.0, action_masks=masks).tolist() == pytest.approx([2.0, 2.0])


def test_cross_entropy_over_negative_costs():
    q = th.tensor([[0.0, th.log(th.tensor(3.0)).item()]])
    # softmax(-q) = [3/4, 1/4]
    assert cross_entropy_loss(q, th.tensor([0])).item() == pytest.approx(-th.log(th.tensor(0.75)).item())
    masks = th.tensor([[True, False]])
    assert cross_entropy_loss(q, th.tensor([0]), masks).item() == pytest.approx(0.0, abs=1e-6)


def test_eil_loss_is_one_mean_per_set():
    q = th.tensor([[0.5, 0.0], [-2.0, 0.0], [1.0, 0.0], [1.0, 3.0]])
    actions = th.tensor([0, 0, 0, 1])
    expert = th.tensor([1, 1, 1, 0])
    labels = th.tensor([G, G, B, B | I], dtype=th.uint8)
    result = eil_loss(q, actions, expert, labels, n_bounds=4, n_intervention=1, lam=2.0, margin=3.0)
    # l_B on the executed action, m = 3: GOOD max(0, 0.5 + 3) = 3.5 and max(0, -2 + 3) = 1;
    # BAD max(0, -1 + 3) = 2 and (row 3, executed a = 1) max(0, -3 + 3) = 0
    # l_C on row 3 (a_E = 0): max(0, 1 - 3 + 3) = 1
    assert result.bounds.item() == pytest.approx((3.5 + 1 + 2 + 0) / 4)
    assert result.classification.item() == pytest.approx(1.0)
    assert result.loss.item() == pytest.approx((3.5 + 1 + 2) / 4 + 2.0 * 1.0)


def test_empty_sets_contribute_zero_not_nan():
    q = th.tensor([[0.0, 1.0]])
    result = eil_loss(q, th.tensor([0]), th.tensor([0]), th.tensor([0], dtype=th.uint8), n_bounds=0, n_intervention=0)
    assert result.loss.item() == 0.0 and not th.isnan(result.loss)


def test_minibatch_weights_are_unbiased():
    q = th.tensor([[0.5, 0.0], [-0.5, 0.0], [1.0, -1.0], [2.0, 0.0]])
    actions = th.tensor([0, 0, 0, 0])
    expert = th.tensor([1, 1, 1, 1])
    labels = th.tensor([G, B, I, G], dtype=th.uint8)
    full = eil_loss(q, actions, expert, labels, n_bounds=3, n_intervention=1).loss
    # the mean over all batches of 2 (drawn with replacement, uniformly) of the scaled estimate equals the full value
    estimates = [
        eil_loss(q[[i, j]], actions[[i, j]], expert[[i, j]], labels[[i, j]], 3, 1, scale=4 / 2).loss
        for i in range(4)
        for j in range(4)
    ]
    assert th.stack(estimates).mean().item() == pytest.approx(full.item())


def test_ranking_hinge_averaged_over_the_other_actions():
    q = th.tensor([[1.0, 0.0, 3.0], [2.0, 2.0, 2.0]])
    a_e = th.tensor([0, 2])
    # the sums of test_ranking_hinge_by_hand (2, 2) over the 2 other actions
    assert ranking_loss(q, a_e, margin=1.0, reduction="mean").tolist() == pytest.approx([1.0, 1.0])
    # masked: row 0 has one other available action (2: hinge 0), row 1 one (1: hinge 1)
    masks = th.tensor([[True, False, True], [False, True, True]])
    assert ranking_loss(q, a_e, 1.0, masks, reduction="mean").tolist() == pytest.approx([0.0, 1.0])


def test_pooled_mean_weighs_each_set_by_its_count():
    q = th.tensor([[0.5, 0.0], [-2.0, 0.0], [1.0, 0.0], [1.0, 3.0]])
    actions = th.tensor([0, 0, 0, 1])
    expert = th.tensor([1, 1, 1, 0])
    labels = th.tensor([G, G, B, B | I], dtype=th.uint8)
    result = eil_loss(q, actions, expert, labels, 4, 1, lam=2.0, margin=3.0, loss_mean="pooled")
    # the sums of test_eil_loss_is_one_mean_per_set (l_B: 6.5, l_C: 1) over the 4 + 1 rows
    assert result.bounds.item() == pytest.approx(6.5 / 5)
    assert result.classification.item() == pytest.approx(1.0 / 5)
    assert result.loss.item() == pytest.approx((6.5 + 2.0 * 1.0) / 5)
