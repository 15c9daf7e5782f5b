"""highway-env presets: Kinematics and pixel observations, meta-action masks, the expert's view."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # "dummy" would render black frames

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from sb3_eil.envs.highway import highway_kinematics_env, highway_pixels_env, kinematics_observation
from sb3_eil.experts import CallableExpert
from sb3_eil.wrappers import InterventionWrapper

LANE_LEFT, IDLE, LANE_RIGHT = 0, 1, 2


@pytest.mark.parametrize("env_id", ["sb3_eil/HighwayKinematics-v0", "sb3_eil/HighwayPixels-v0"])
def test_presets_pass_the_env_checker(env_id):
    check_env(gym.make(env_id), skip_render_check=True)


def test_kinematics_preset_observes_what_its_expert_view_does():
    env = gym.make("sb3_eil/HighwayKinematics-v0")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (5, 5) and env.action_space == gym.spaces.Discrete(5)
    np.testing.assert_allclose(kinematics_observation(env), obs)


@pytest.mark.parametrize(("lane", "unavailable"), [(0, LANE_LEFT), (2, LANE_RIGHT)])
def test_masks_mark_unavailable_meta_actions(lane, unavailable):
    env = highway_kinematics_env(config={"initial_lane_id": lane})
    env.reset(seed=0)
    for _ in range(3):
        mask = env.action_masks()
        assert mask.dtype == bool and mask.shape == (5,)
        assert mask[IDLE] and not mask[unavailable]
        available = env.unwrapped.action_type.get_available_actions()
        np.testing.assert_array_equal(np.flatnonzero(mask), sorted(available))
        env.step(IDLE)


def test_pixel_preset_gives_the_expert_kinematics():
    env = highway_pixels_env(config={"observation": {"stack_size": 2}})  # nested keys merge into the preset
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2, 128, 64) and obs.dtype == np.uint8 and obs.max() > 0
    seen = []

    def expert_act(view):
        seen.append(np.shape(view))
        return IDLE

    wrapped = InterventionWrapper(env, CallableExpert(expert_act), mode="expert", expert_obs=kinematics_observation)
    wrapped.reset(seed=0)
    for _ in range(5):
        obs, _, _, _, info = wrapped.step(LANE_LEFT)
        assert info["executed_action"] == IDLE and info["action_mask"].shape == (5,)
    assert seen == [(5, 5)] * 5 and obs.shape == (2, 128, 64)
