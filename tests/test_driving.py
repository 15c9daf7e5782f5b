"""The motion-primitive driving tasks: Hallway, RightTurn, Track and their default expert."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sb3_eil  # noqa: F401  (registers the envs)
from sb3_eil.common.evaluation import run_episodes
from sb3_eil.envs.driving import EXPERT_THETA, EXPERT_THRESHOLD, FEATURE_NAMES, action_features
from sb3_eil.envs.primitives import build_library
from sb3_eil.experts import LinearExpert, make_expert
from sb3_eil.wrappers import InterventionWrapper


def episode_infos(env, act, seed):
    """The step infos of one seeded episode of ``act(obs)`` (the shared episode runner)."""
    return run_episodes(env, lambda obs, mask: act(obs), [seed])[0].infos


DRIVING_IDS = ["sb3_eil/Hallway-v0", "sb3_eil/RightTurn-v0", "sb3_eil/Track-v0"]
HARDEST_LEFT = 63


@pytest.mark.parametrize("env_id", DRIVING_IDS)
@pytest.mark.parametrize("observation", ["features", "pose"])
def test_check_env(env_id, observation):
    env = gym.make(env_id, config={"observation": observation})
    check_env(env.unwrapped)
    assert env.unwrapped.metadata["action_features"] == (observation == "features")


def test_render_rgb_array():
    env = gym.make("sb3_eil/RightTurn-v0", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(32)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3
    env.close()


def test_library_matches_the_paper():
    library = build_library()
    assert library.controls.shape == (64, 15) and library.states.shape == (64, 15, 3)
    assert np.abs(library.controls).max() == pytest.approx(0.34)
    straight = np.flatnonzero(np.all(library.controls == 0.0, axis=1))
    assert len(straight) == 1
    assert library.states[straight[0], -1, 0] == pytest.approx(3.0)  # 15 steps of 0.2 m
    # index 0 turns hardest right (y < 0), the last hardest left
    assert library.states[0, -1, 1] < -1.5 and library.states[-1, -1, 1] > 1.5


def test_features_shape_and_range():
    env = gym.make("sb3_eil/Hallway-v0", config={"start_lateral_noise": 0.0, "start_heading_noise": 0.0})
    obs, _ = env.reset(seed=0)
    assert obs.shape == (64, len(FEATURE_NAMES)) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    boundary, curvature, proximity, path, bias = obs.T
    np.testing.assert_array_equal(bias, 1.0)
    straight = int(np.flatnonzero(np.all(env.unwrapped.library.controls == 0.0, axis=1))[0])
    # centred in a 1.6 m corridor, a straight run touches nothing and stays on the path (to a cell)
    assert boundary[straight] == 0.0 and curvature[straight] == 0.0 and path[straight] < 0.05
    assert proximity[straight] == pytest.approx(1 - (0.8 - 0.25) / 1.0, abs=0.05)
    # full left lock reaches the wall within the horizon and leaves the path
    assert boundary[HARDEST_LEFT] > 0 and curvature[HARDEST_LEFT] == pytest.approx(1.0) and path[HARDEST_LEFT] > 0.5
    # the curvature column depends on the primitive only
    next_obs, *_ = env.step(straight)
    np.testing.assert_array_equal(next_obs[:, 1], curvature)


def test_first_control_moves_to_the_first_predicted_state():
    env = gym.make("sb3_eil/Track-v0")
    env.reset(seed=3)
    library = env.unwrapped.library
    x, y, heading = env.unwrapped.pose
    _, _, _, _, info = env.step(10)
    dx, dy, turn = library.states[10, 0]
    expected = [x + np.cos(heading) * dx - np.sin(heading) * dy, y + np.sin(heading) * dx + np.cos(heading) * dy]
    np.testing.assert_allclose(info["pose"][:2], expected)
    assert info["pose"][2] == pytest.approx(heading + turn)
    assert info["steering"] == library.controls[10, 0]


def test_wall_collision_ends_the_episode():
    env = gym.make("sb3_eil/Hallway-v0")
    env.reset(seed=0)
    for _ in range(30):
        _, reward, terminated, truncated, info = env.step(HARDEST_LEFT)
        if terminated:
            break
    assert terminated and not truncated
    assert info["collision"] and not info["is_success"]
    assert info["obstacle_distance"] < env.unwrapped.config["car_radius"]
    assert reward < 0


@pytest.mark.parametrize("env_id", DRIVING_IDS)
def test_default_expert_completes_the_scenario(env_id):
    env = gym.make(env_id)
    expert = make_expert(env_id)
    assert isinstance(expert, LinearExpert) and expert.default_threshold == EXPERT_THRESHOLD
    np.testing.assert_array_equal(expert.theta, EXPERT_THETA)
    limit = env.unwrapped.config["max_steps"]
    own_costs = []

    def policy(obs):
        action = expert.act(obs)
        own_costs.append(expert.cost(obs, action))
        return action

    for seed in range(10):
        infos = episode_infos(env, policy, seed)
        assert not any(info["collision"] for info in infos)
        assert infos[-1]["is_success"] and infos[-1]["progress"] == 1.0
        assert 50 <= len(infos) < limit
    # the expert would hand control back in every state it drives through
    assert max(own_costs) <= expert.default_threshold


def test_expert_mode_through_the_wrapper():
    env = InterventionWrapper(gym.make("sb3_eil/RightTurn-v0"), make_expert("sb3_eil/RightTurn-v0"), mode="expert")
    infos = episode_infos(env, lambda obs: 0, seed=0)
    assert all(info["intervened"] for info in infos)
    assert infos[-1]["is_success"] and not any(info["collision"] for info in infos)


def test_same_seed_same_trajectory():
    env = gym.make("sb3_eil/RightTurn-v0")
    expert = make_expert("sb3_eil/RightTurn-v0")
    poses = [np.array([info["pose"] for info in episode_infos(env, expert.act, seed)]) for seed in (7, 7, 8)]
    np.testing.assert_array_equal(poses[0], poses[1])
    assert poses[0].shape != poses[2].shape or not np.array_equal(poses[0], poses[2])


BAD_LEARNERS = {
    "hardest-left": lambda obs: HARDEST_LEFT,
    "zero-weights": lambda obs: int(np.argmin(obs @ np.zeros(5))),  # primitive 0: hardest right
    "path-only": lambda obs: int(np.argmin(obs[:, 3])),  # cuts the corners' wall tips
}
BAD_CASES = [(env_id, name) for env_id in DRIVING_IDS for name in ("hardest-left", "zero-weights")] + [
    ("sb3_eil/RightTurn-v0", "path-only"),
    ("sb3_eil/Track-v0", "path-only"),
]


@pytest.mark.parametrize(("env_id", "learner"), BAD_CASES)
def test_bad_learner_crashes_alone_and_is_taken_over(env_id, learner):
    policy = BAD_LEARNERS[learner]
    assert episode_infos(gym.make(env_id), policy, seed=0)[-1]["collision"]
    gated = InterventionWrapper(gym.make(env_id), make_expert(env_id), mode="gated")  # the default ThresholdGate
    infos = episode_infos(gated, policy, seed=0)
    assert any(info["takeover"] for info in infos)
    assert not any(info["collision"] for info in infos) and infos[-1]["is_success"]


def test_near_expert_learner_is_left_alone():
    rng = np.random.default_rng(0)
    theta = np.asarray(EXPERT_THETA) * np.exp(0.5 * rng.standard_normal(5))
    theta[4] = EXPERT_THETA[4]
    for env_id in DRIVING_IDS:
        env = InterventionWrapper(gym.make(env_id), make_expert(env_id), mode="gated")
        infos = episode_infos(env, lambda obs: int(np.argmin(obs @ theta)), seed=0)
        assert np.mean([info["intervened"] for info in infos]) < 0.1
        assert infos[-1]["is_success"]


def test_pose_observation_with_the_experts_view():
    env = gym.make("sb3_eil/Track-v0", config={"observation": "pose"})
    obs, _ = env.reset(seed=0)
    assert obs.shape == (6,) and env.observation_space.contains(obs)
    wrapped = InterventionWrapper(env, make_expert("sb3_eil/Track-v0"), mode="expert", expert_obs=action_features)
    infos = episode_infos(wrapped, lambda obs: 0, seed=0)
    assert infos[-1]["is_success"]


def test_config_overrides_and_checks():
    env = gym.make("sb3_eil/Hallway-v0", config={"max_steps": 5})
    infos = episode_infos(env, lambda obs: 32, seed=0)
    assert len(infos) == 5
    with pytest.raises(KeyError, match="unknown config keys"):
        gym.make("sb3_eil/Hallway-v0", config={"max_step": 5})
    with pytest.raises(ValueError, match="observation"):
        gym.make("sb3_eil/Hallway-v0", config={"observation": "pixels"})


def test_make_expert_lists_known_envs():
    with pytest.raises(KeyError, match="sb3_eil/RightTurn-v0"):
        make_expert("highway-v0")
