"""The benchmark's conditions: presets that compose (neural, estop, no_demo, unseen), the
wrapper's e-stop (``on_takeover="stop"``) and the driving tasks' obstacles moved per episode."""

import gymnasium as gym
import numpy as np
import pytest
from scripted import LANE_THETA_E, LANE_THRESHOLD, LaneEnv

from sb3_eil import EIL, HGDAgger
from sb3_eil.benchmark import presets
from sb3_eil.benchmark.runs import RunSpec, build_env, build_model
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION
from sb3_eil.envs.driving import BAD_THETA
from sb3_eil.experts import ContinuousExpert, LinearExpert
from sb3_eil.wrappers import InterventionWrapper

RIGHT_TURN, HALLWAY_HARD = "sb3_eil/RightTurn-v0", "sb3_eil/HallwayHard-v0"


def test_presets_compose_from_the_paper_preset():
    assert presets.parts("neural+no_demo") == ["paper", "neural", "no_demo"]
    assert presets.parts("default+estop") == ["default", "estop"]
    settings = presets.resolve(RIGHT_TURN, "eil", "neural+no_demo")
    assert settings["policy"] == "ActionFeaturePolicy"
    assert settings["algorithm"] == {"n_demo_episodes": 0, "policy_kwargs": {"net_arch": [32, 32]}}
    paper = presets.resolve(RIGHT_TURN, "eil", "paper")
    assert paper["algorithm"]["initial_parameters"] == list(BAD_THETA) and paper["wrapper"] == paper["eval_env"] == {}
    assert presets.resolve(RIGHT_TURN, "hg_dagger", "estop")["wrapper"] == {"on_takeover": "stop"}
    dqn = presets.resolve("sb3_eil/HighwayKinematics-v0", "eil", "neural")
    assert dqn["policy"] == "MlpPolicy" and dqn["algorithm"]["policy_kwargs"]["net_arch"] == [32]
    # the human-like expert of Table 2 is a condition too: with a neural cost
    human = presets.resolve(RIGHT_TURN, "eil", "human_like+neural")
    assert (human["expert"], human["gate"]["delay"], human["policy"]) == ("human_like", 2, "ActionFeaturePolicy")


@pytest.mark.parametrize(
    ("preset", "algorithm", "message"),
    [
        ("neural+paper", "eil", r"unknown preset 'neural\+paper'.*a base \(default, paper\) or a condition"),
        ("neural+neural", "eil", "each once"),
        ("fast", "eil", "unknown preset 'fast'"),
        ("estop", "dagger", "'dagger' needs one"),
        ("unseen", "sb3_eil/Hallway-v0", None),
    ],
)
def test_unknown_or_inapplicable_presets_are_refused(preset, algorithm, message):
    if message is None:  # a task without a wider start
        with pytest.raises(ValueError, match="the unseen condition has a wider start for"):
            presets.resolve(algorithm, "eil", preset)
        return
    with pytest.raises(ValueError, match=message):
        RunSpec(algorithm, RIGHT_TURN, preset).settings()


def test_unseen_changes_the_evaluation_env_only():
    spec = RunSpec("eil", HALLWAY_HARD, "unseen", 0, 1)
    settings = spec.settings()
    train, evaluate = build_env(spec, settings), build_env(spec, settings, evaluation=True)
    for env, lateral, shift in ((train, 0.2, [0.0, 0.0]), (evaluate, 0.8, [2.0, 0.3])):
        config = env.unwrapped.config
        assert (config["start_lateral_noise"], config["obstacle_shift"]) == (lateral, shift)
    assert RunSpec("eil", HALLWAY_HARD, "unseen").key != RunSpec("eil", HALLWAY_HARD, "paper").key


def test_obstacles_move_per_episode_from_the_reset_seed():
    env = gym.make(HALLWAY_HARD, config={"obstacle_shift": [2.0, 0.3]})
    fixed = gym.make(HALLWAY_HARD)

    def blocked(e, seed):
        e.reset(seed=seed)
        return ~e.unwrapped.map.free

    assert not np.array_equal(blocked(env, 0), blocked(env, 1))  # another layout each episode
    assert np.array_equal(blocked(env, 3), blocked(env, 3))  # the same from the same seed
    assert np.array_equal(blocked(fixed, 0), blocked(fixed, 1))  # the default keeps the scenario's
    # the box moved by at most the shift: its cells stay within 2 m along and 0.3 m across
    moved = blocked(env, 1) & ~blocked(fixed, 1)
    xs = np.nonzero(moved)[1] * env.unwrapped.map.resolution + env.unwrapped.map.origin[0]
    assert moved.any() and xs.min() >= 5.0 - 0.05 and xs.max() <= 9.4 + 0.05
    with pytest.raises(ValueError, match=r"obstacle_shift'\]=\[-1, 0\]: give \[dx, dy\] >= 0"):
        gym.make(HALLWAY_HARD, config={"obstacle_shift": [-1, 0]})


def stop_env(**kwargs) -> InterventionWrapper:
    expert = LinearExpert(LANE_THETA_E, default_threshold=LANE_THRESHOLD)
    return InterventionWrapper(LaneEnv(), expert, on_takeover="stop", **kwargs)


def test_an_estop_ends_the_episode_without_executing_anything():
    env = stop_env(mode="gated")
    env.reset(seed=0)
    info: dict = {}
    steps = 0
    while not info.get("stopped"):  # always steer right: the car leaves the lane's good states
        _, reward, terminated, truncated, info = env.step(2)
        steps += 1
    assert (terminated, truncated, reward, info["is_success"]) == (True, False, 0.0, False)
    assert not info["intervened"] and info["takeover"] and info["expert_sample"]
    assert info["executed_action"] == info["learner_action"] == 2  # the rejected proposal, not run
    assert env.unwrapped.t == steps - 1  # the env was not stepped at the stop
    assert (env.takeovers, env.expert_samples, env.total_steps) == (1, 1, steps)


def test_eil_labels_the_steps_before_a_stop_bad_and_hg_dagger_keeps_nothing():
    # zero weights steer left (action 0) every step; the gate rejects the fourth proposal: it and the
    # learner step before it (alpha_l = 2 in all) are BAD, the two before GOOD; no expert action
    model = EIL(stop_env(), alpha_l=2, n_demo_episodes=0, validation_set=None, initial_parameters=[0.0] * 3, seed=0)
    model.learn(n_iterations=1)
    assert model.replay_buffer.array("labels").tolist() == [GOOD, GOOD, BAD, BAD]
    assert model.replay_buffer.array("actions").tolist() == [0, 0, 0, 0]
    assert INTERVENTION not in model.replay_buffer.array("labels").tolist()
    assert model.history[-1]["takeovers"] == 1 and model.expert_samples == 1
    # failures are labelled by the stop whatever label_failures says
    off = EIL(stop_env(), alpha_l=2, n_demo_episodes=0, validation_set=None, label_failures=False, seed=0)
    off.learn(n_iterations=1)
    assert off.replay_buffer.array("labels").tolist()[-1] == BAD
    hg = HGDAgger(stop_env(), n_demo_episodes=0, validation_set=None, initial_parameters=[-1.0, 0.0, 0.0])
    hg.learn(n_iterations=1)
    assert hg.replay_buffer.size() == 0 and hg.expert_samples == 1


def test_the_estop_option_is_checked_and_leaves_other_modes_alone():
    with pytest.raises(ValueError, match="on_takeover='brake' is unknown: use one of 'correct', 'stop'"):
        stop_env().__class__(LaneEnv(), LinearExpert(LANE_THETA_E, default_threshold=0.5), on_takeover="brake")
    env = gym.make("sb3_eil/Hallway-v0")
    with pytest.raises(ValueError, match="a continuous expert has nothing to do"):
        InterventionWrapper(env, ContinuousExpert(), on_takeover="stop")
    expert_mode = stop_env(mode="expert")  # a demonstration: the expert drives, nothing stops
    expert_mode.reset(seed=0)
    *_, info = expert_mode.step(2)
    assert info["intervened"] and "stopped" not in info


def test_a_preset_run_builds_its_wrapper_and_policy():
    spec = RunSpec("eil", RIGHT_TURN, "estop+neural", 0, 1)
    settings = spec.settings()
    env = build_env(spec, settings)
    model = build_model(spec, settings, env)
    assert env.on_takeover == "stop" and model.policy.net_arch == [32, 32] and model.refit_method == "epochs"
