"""sb3_eil/HallwayHard-v0 (a long hallway whose path runs through an obstacle) and BAD_THETA (the paper's bad start)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from matplotlib.colors import to_rgb
from matplotlib.patches import Rectangle

import sb3_eil  # noqa: F401  (registers the envs)
from sb3_eil import EIL
from sb3_eil.common.evaluation import run_episodes
from sb3_eil.envs import DRIVING_ENVS
from sb3_eil.envs.driving import BAD_THETA, EXPERT_THETA, FEATURE_NAMES, HallwayHardEnv
from sb3_eil.envs.figures import WALL, scene_axes
from sb3_eil.envs.scenarios import HALLWAY_HARD
from sb3_eil.experts import LinearExpert, make_expert
from sb3_eil.wrappers import InterventionWrapper

HARD = "sb3_eil/HallwayHard-v0"
SEEDS = range(10)


def episodes(env_id, policy, seeds=SEEDS, **config):
    """Seeded episodes of ``policy(obs)`` on a fresh env (the shared episode runner)."""
    return run_episodes(gym.make(env_id, config=config), lambda obs, mask: policy(obs), seeds)


def collided(episode):
    return episode.infos[-1]["collision"]


def test_registered_with_the_driving_default_expert():
    assert DRIVING_ENVS[HARD] == "sb3_eil.envs.driving:HallwayHardEnv"
    env = gym.make(HARD)
    assert isinstance(env.unwrapped, HallwayHardEnv)
    config = env.unwrapped.config
    assert {key: config[key] for key in HALLWAY_HARD} == HALLWAY_HARD
    # the paper's short iterations from roughly the same start: the defaults, unchanged
    assert (config["max_steps"], config["start_lateral_noise"], config["start_heading_noise"]) == (70, 0.2, 0.1)
    expert = make_expert(HARD)
    assert isinstance(expert, LinearExpert) and expert.default_threshold == 0.0
    np.testing.assert_array_equal(expert.theta, EXPERT_THETA)


@pytest.mark.parametrize("observation", ["features", "pose"])
def test_check_env(observation):
    check_env(gym.make(HARD, config={"observation": observation}).unwrapped)


def test_the_reference_path_runs_through_the_obstacle():
    (x0, y0, x1, y1), path = HALLWAY_HARD["obstacles"][0], np.asarray(HALLWAY_HARD["path"])
    assert len(HALLWAY_HARD["obstacles"]) == 1 and path[0, 1] == path[-1, 1] == 0.0
    assert y0 < 0.0 < y1 and path[0, 0] < x0 < x1 < path[-1, 0]
    assert 10.0 <= path[-1, 0] - path[0, 0] <= 15.0  # an episode covers 10-15 m


def test_default_expert_drives_it_collision_free_to_the_end():
    expert = make_expert(HARD)
    runs = episodes(HARD, expert.act)
    assert not any(info["collision"] for run in runs for info in run.infos)
    assert all(run.infos[-1]["is_success"] and run.infos[-1]["progress"] == 1.0 for run in runs)
    assert [len(run.infos) for run in runs] == [63] * 10  # 12.6 m of the 14 m that 70 steps allow
    # it passes the box: more than a car radius from it, at 0.275 m from its centre
    assert min(info["obstacle_distance"] for run in runs for info in run.infos) == pytest.approx(0.275)


def test_a_pure_path_follower_hits_the_obstacle_and_the_gate_saves_it():
    def path_follower(obs):
        return int(np.argmin(obs[:, FEATURE_NAMES.index("path_distance")]))

    alone = episodes(HARD, path_follower)
    assert all(collided(run) for run in alone)
    assert {round(float(run.infos[-1]["pose"][0]), 1) for run in alone} == {6.8}  # at the box (x from 7.0)
    gated = InterventionWrapper(gym.make(HARD), make_expert(HARD), mode="gated")
    runs = run_episodes(gated, lambda obs, mask: path_follower(obs), SEEDS)
    assert not any(collided(run) for run in runs) and all(run.infos[-1]["is_success"] for run in runs)
    # the key states are rare: the expert is in control for a quarter of the steps
    share = np.mean([info["intervened"] for run in runs for info in run.infos])
    assert share == pytest.approx(0.24, abs=0.01)


def test_the_scene_drawing_draws_its_obstacle():
    config = gym.make(HARD).unwrapped.config
    _, ax = scene_axes("HallwayHard", config)
    walls = [p for p in ax.patches if isinstance(p, Rectangle) and p.get_facecolor()[:3] == to_rgb(WALL)]
    assert len(walls) == 1  # the box, in the walls' colour over the white corridor
    x0, y0, x1, y1 = HALLWAY_HARD["obstacles"][0]
    assert walls[0].get_xy() == (x0, y0)
    assert (walls[0].get_width(), walls[0].get_height()) == pytest.approx((x1 - x0, y1 - y0))


def test_bad_theta_is_minus_the_experts_weights_at_unit_norm():
    assert len(BAD_THETA) == len(FEATURE_NAMES) and all(isinstance(w, float) for w in BAD_THETA)
    np.testing.assert_allclose(BAD_THETA, -np.asarray(EXPERT_THETA) / np.linalg.norm(EXPERT_THETA))
    assert np.linalg.norm(BAD_THETA) == pytest.approx(1.0)


@pytest.mark.parametrize("env_id", ["sb3_eil/RightTurn-v0", "sb3_eil/Hallway-v0", HARD])
def test_bad_theta_drives_into_a_wall_on_every_seed(env_id):
    runs = episodes(env_id, lambda obs: int(np.argmin(obs @ np.asarray(BAD_THETA))))
    assert all(collided(run) for run in runs)
    assert max(len(run.infos) for run in runs) <= 8  # within 1.6 m


def test_eil_starts_from_bad_theta_and_learns_an_iteration():
    model = EIL("sb3_eil/RightTurn-v0", initial_parameters=BAD_THETA, keep_best=False, validation_set=None, seed=0)
    weights = np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])
    np.testing.assert_allclose(weights, BAD_THETA, rtol=1e-6)
    model.learn(n_iterations=1)
    assert [record["demonstration"] for record in model.history] == [True, False]
    assert model.expert_samples > 0 and model.n_refits == 2
