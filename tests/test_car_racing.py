"""CarRacing as in the paper: steering actions, zoom-in skipped, the 8x8 LAB grass mask."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sb3_eil  # noqa: F401  (registers the envs)
from sb3_eil.envs.car_racing import DASHBOARD_ROWS, SteeringActions, grass_mask

ROAD = (102, 102, 102)
GRASS, GRASS_PATCH = (102, 204, 102), (102, 230, 102)


def synthetic_frame() -> np.ndarray:
    """A 96x96 frame: green grass (two shades), a grey road over pixel columns 36-59 (blocks 3
    and 4 of 8) with a red car and a white kerb on it, and a dashboard with green bars."""
    frame = np.empty((96, 96, 3), dtype=np.uint8)
    frame[:] = GRASS
    frame[::8, :] = GRASS_PATCH
    frame[:, 36:60] = ROAD
    frame[:, 48:52] = (107, 107, 107)  # the road's tiles vary slightly
    frame[60:72, 44:52] = (204, 0, 0)  # the car
    frame[:, 36:38] = (255, 255, 255)  # a kerb
    frame[-DASHBOARD_ROWS:] = (0, 0, 0)
    frame[-8:-4, 70:90] = (0, 255, 0)  # a steering indicator: green, but not grass
    return frame


def test_synthetic_frame_gives_the_expected_mask():
    mask = grass_mask(synthetic_frame())
    assert mask.shape == (64,) and mask.dtype == np.float32
    expected = np.tile([1, 1, 1, 0, 0, 1, 1, 1], (8, 1)).astype(np.float32)
    np.testing.assert_allclose(mask.reshape(8, 8), expected, atol=1e-6)


def test_the_dashboard_is_cropped():
    uncropped = grass_mask(synthetic_frame(), crop_bottom=0).reshape(8, 8)
    assert uncropped[-1, 0] < 1.0  # the black strip would read as road


def test_block_values_are_grass_fractions():
    frame = np.empty((96, 96, 3), dtype=np.uint8)
    frame[:] = GRASS
    frame[:, :6] = ROAD  # half of the first 12-pixel column of blocks
    np.testing.assert_allclose(grass_mask(frame).reshape(8, 8)[:, 0], 0.5, atol=1e-6)


def test_steering_actions_map_to_constant_gas_and_no_brake():
    env = SteeringActions(gym.make("CarRacing-v3"), gas=0.1)
    assert env.action_space == gym.spaces.Discrete(3)
    np.testing.assert_allclose([env.action(a) for a in range(3)], [[-1, 0.1, 0], [0, 0.1, 0], [1, 0.1, 0]])


@pytest.mark.slow
def test_registered_env_runs_a_few_dozen_steps():
    env = gym.make("sb3_eil/CarRacingSteer-v0")
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert env.unwrapped.t >= 1.0  # the zoom-in (the first second) is over
    assert obs.shape == (64,) and env.observation_space.contains(obs)
    assert obs.reshape(8, 8)[5:, 3:5].mean() < 0.5  # the car starts on the road, at the bottom centre
    for _ in range(30):
        obs, reward, terminated, truncated, _ = env.step(1)
        assert env.observation_space.contains(obs) and np.isfinite(reward)
        assert not (terminated or truncated)
    env.close()
