"""HumanLikeExpert (full lock toward the path, the base expert's cost) and human_like_gate (late, held)."""

import gymnasium as gym
import numpy as np
import pytest

import sb3_eil  # noqa: F401  (registers the envs)
from sb3_eil.common.evaluation import run_episodes
from sb3_eil.envs.driving import BAD_THETA, EXPERT_THRESHOLD
from sb3_eil.experts import CallableExpert, HumanLikeExpert, human_like_gate, make_expert
from sb3_eil.wrappers import DelayedGate, InterventionWrapper, MinTakeoverGate, ThresholdGate

RIGHT_TURN = "sb3_eil/RightTurn-v0"
HARDEST_RIGHT, HARDEST_LEFT = 0, 63


def features(right=(0.0, 0.5), left=(0.0, 0.5), n=64):
    """A feature matrix whose extremes have the given (boundary, path_distance); the middle rows are
    the best by both, so a choice among the extremes is the expert's rule, not an argmin."""
    matrix = np.zeros((n, 5), dtype=np.float32)
    matrix[:, 4] = 1.0
    matrix[HARDEST_RIGHT, [0, 3]] = right
    matrix[n - 1, [0, 3]] = left
    return matrix


@pytest.mark.parametrize(
    ("right", "left", "expected"),
    [
        ((0.0, 0.3), (0.0, 0.6), HARDEST_RIGHT),  # both clear: toward the path
        ((0.0, 0.6), (0.0, 0.3), HARDEST_LEFT),
        ((0.4, 0.1), (0.2, 0.9), HARDEST_LEFT),  # fewer states in a wall beats nearer the path
        ((0.2, 0.9), (0.4, 0.1), HARDEST_RIGHT),
        ((0.2, 0.7), (0.2, 0.4), HARDEST_LEFT),  # equal violation: toward the path
        ((0.2, 0.5), (0.2, 0.5), HARDEST_RIGHT),  # a full tie: the hardest right
    ],
)
def test_the_action_is_the_extreme_primitive_toward_the_path(right, left, expected):
    expert = HumanLikeExpert(make_expert(RIGHT_TURN))
    obs = features(right, left)
    assert expert.act(obs) == expected
    assert expert.act_masked(obs, None) == expected


def test_with_a_mask_the_extremes_are_the_first_and_last_available():
    expert = HumanLikeExpert(make_expert(RIGHT_TURN))
    obs = features()
    obs[5, 3], obs[60, 3] = 0.8, 0.2
    mask = np.zeros(64, dtype=bool)
    mask[5:61] = True
    assert expert.act_masked(obs, mask) == 60
    with pytest.raises(ValueError, match="no action as available"):
        expert.act_masked(obs, np.zeros(64, dtype=bool))


def test_it_needs_the_feature_matrix():
    with pytest.raises(ValueError, match=r"feature matrix \(n_primitives, 5\), got shape \(6,\)"):
        HumanLikeExpert(make_expert(RIGHT_TURN)).act(np.zeros(6))


def test_the_cost_is_the_base_experts():
    base = make_expert(RIGHT_TURN)
    expert = HumanLikeExpert(base)
    obs, _ = gym.make(RIGHT_TURN).reset(seed=0)
    np.testing.assert_array_equal(expert.costs(obs), base.costs(obs))
    assert [expert.cost(obs, a) for a in (0, 31, 63)] == [base.cost(obs, a) for a in (0, 31, 63)]
    assert expert.has_cost and expert.default_threshold == base.default_threshold == EXPERT_THRESHOLD
    # the base's action is its argmin; the human-like one is an extreme
    assert base.act(obs) not in (HARDEST_RIGHT, HARDEST_LEFT) and expert.act(obs) in (HARDEST_RIGHT, HARDEST_LEFT)
    assert not HumanLikeExpert(CallableExpert(lambda obs: 0)).has_cost


def test_human_like_gate_is_a_late_held_threshold_gate():
    gate = human_like_gate(0.0, delay=2, min_steps=5)
    assert isinstance(gate, MinTakeoverGate) and gate.min_steps == 5
    assert isinstance(gate.gate, DelayedGate) and gate.gate.delay == 2
    assert isinstance(gate.gate.gate, ThresholdGate) and gate.gate.gate.threshold == 0.0
    gate.reset()
    control, decisions = False, []
    for cost in [1.0, 1.0, 1.0, -1.0, -1.0, -1.0, -1.0, -1.0, -1.0]:  # bad from the first step, fine from the 4th
        control = gate(control, cost)
        decisions.append(control)
    # fired at step 0, takes over at step 2, holds 5 steps (2-6) although fine from step 3, hands back at 7
    assert decisions == [False, False, True, True, True, True, True, False, False]


def jerkiness(episode):
    """Sum over an episode of |steering_t - steering_(t-1)| (rad)."""
    return float(np.abs(np.diff([info["steering"] for info in episode.infos])).sum())


def test_it_rescues_a_bad_learner_on_right_turn_late_and_jerkily():
    expert = HumanLikeExpert(make_expert(RIGHT_TURN))
    env = InterventionWrapper(gym.make(RIGHT_TURN), expert, human_like_gate(EXPERT_THRESHOLD, 2, 5), mode="gated")
    runs = run_episodes(env, lambda obs, mask: int(np.argmin(obs @ np.asarray(BAD_THETA))), range(5))
    for run in runs:
        assert not any(info["collision"] for info in run.infos) and run.infos[-1]["is_success"]
        # it reacts late: the bad learner drives the first two steps, the expert the rest at full lock
        assert [info["intervened"] for info in run.infos[:3]] == [False, False, True]
        assert {info["executed_action"] for info in run.infos if info["intervened"]} == {HARDEST_RIGHT, HARDEST_LEFT}
    smooth = run_episodes(
        InterventionWrapper(gym.make(RIGHT_TURN), make_expert(RIGHT_TURN), mode="expert"), lambda o, m: 0, range(5)
    )
    assert min(map(jerkiness, runs)) > 10 * max(map(jerkiness, smooth))
