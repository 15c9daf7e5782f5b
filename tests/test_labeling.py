"""label_episode: exact arrays for hand-made patterns, and properties over random ones."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION, label_episode, segments

G, B, I = int(GOOD), int(BAD), int(INTERVENTION)
BI = B | I


def lab(pattern: str, **kw) -> list[int]:
    """'L' = learner step, 'E' = expert step."""
    return label_episode([c == "E" for c in pattern], **kw).tolist()


def test_no_takeover_all_good():
    assert lab("LLLLL", alpha_l=2) == [G] * 5


def test_no_takeover_failed_ending_marks_last_alpha_bad():
    assert lab("LLLLL", alpha_l=2, failed=True) == [G, G, G, B, B]


def test_takeover_at_step_zero():
    assert lab("EELLL", alpha_l=2) == [I, I, G, G, G]


def test_single_takeover():
    assert lab("LLLLEELL", alpha_l=2) == [G, G, B, B, I, I, G, G]


def test_back_to_back_takeovers():
    # a one-step learner segment between two takeovers is all BAD
    assert lab("LLLEELEE", alpha_l=2) == [G, B, B, I, I, B, I, I]


def test_alpha_longer_than_segment_is_all_bad():
    assert lab("LLEL", alpha_l=15) == [B, B, I, G]


def test_fraction_rounds_up():
    # 0.5 of 5 learner steps = 2.5 -> 3 BAD; 0.5 of 2 expert steps = 1 BAD
    assert lab("LLLLLEE", alpha_l=0.5, alpha_e=0.5) == [G, G, B, B, B, BI, I]
    # 0.1 of 30 is exactly 3 (no floating-point round-up to 4)
    labels = lab("L" * 30 + "E", alpha_l=0.1)
    assert labels.count(B) == 3


def test_alpha_e_marks_first_expert_steps_bad():
    assert lab("LLEEELL", alpha_l=1, alpha_e=2) == [G, B, BI, BI, I, G, G]


def test_expert_segment_ending_episode_keeps_labels():
    assert lab("LLEE", alpha_l=1, failed=True) == [G, B, I, I]


def test_failed_with_fraction():
    assert lab("LLLL", alpha_l=0.5, failed=True) == [G, G, B, B]


def test_zero_alpha_and_empty_episode():
    assert lab("LLE", alpha_l=0) == [G, G, I]
    assert label_episode([]).tolist() == []
    assert label_episode([]).dtype == np.uint8


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"alpha_l": -1}, r"alpha_l must be an integer >= 0 \(steps\).*got -1: pass a number of steps >= 0"),
        ({"alpha_e": -2}, r"alpha_e must be .*got -2: pass a number of steps >= 0"),
        (
            {"alpha_l": 1.5},
            r"alpha_l must be .*a float in \[0, 1\].*got 1.5: .*pass an int to count steps \(e.g. alpha_l=2\)",
        ),
        ({"alpha_e": -0.1}, r"alpha_e must be .*got -0.1: a float is a fraction"),
    ],
)
def test_bad_alpha_is_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        label_episode([False, True], **kwargs)


def test_non_number_alpha_is_rejected():
    with pytest.raises(TypeError, match="alpha_l must be an int"):
        label_episode([False], alpha_l="15")
    with pytest.raises(TypeError, match="alpha_l must be an int"):
        label_episode([False], alpha_l=True)


episodes = st.lists(st.booleans(), min_size=0, max_size=60)
alphas = st.one_of(st.integers(0, 20), st.floats(0.0, 1.0, allow_nan=False))


@given(episodes, alphas, alphas, st.booleans())
def test_every_expert_step_is_intervention(intervened, alpha_l, alpha_e, failed):
    labels = label_episode(intervened, alpha_l, alpha_e, failed)
    flags = np.asarray(intervened, dtype=bool)
    assert np.all(labels[flags] & INTERVENTION)
    assert not np.any(labels[~flags] & INTERVENTION)


@given(episodes, alphas, st.booleans())
def test_learner_steps_are_good_xor_bad(intervened, alpha_l, failed):
    labels = label_episode(intervened, alpha_l, 0, failed)
    learner = labels[~np.asarray(intervened, dtype=bool)]
    good, bad = (learner & GOOD) > 0, (learner & BAD) > 0
    assert np.all(good ^ bad)


@given(episodes, st.integers(0, 20))
def test_bad_count_before_each_takeover(intervened, alpha_l):
    labels = label_episode(intervened, alpha_l)
    flags = np.asarray(intervened, dtype=bool)
    runs = segments(flags)
    for i, (start, stop, expert) in enumerate(runs):
        if expert or i == len(runs) - 1:
            continue
        n_bad = int(np.count_nonzero(labels[start:stop] & BAD))
        assert n_bad == min(alpha_l, stop - start)
        # the BAD steps are the last ones of the segment
        assert np.all(labels[stop - n_bad : stop] & BAD)


@given(episodes, st.integers(0, 20))
def test_final_learner_segment_is_good_unless_failed(intervened, alpha_l):
    labels = label_episode(intervened, alpha_l)
    runs = segments(np.asarray(intervened, dtype=bool))
    if runs and not runs[-1][2]:
        start, stop, _ = runs[-1]
        assert np.all(labels[start:stop] == GOOD)
