"""CarRacing as in the paper: steering actions, zoom-in skipped, the 8x8 LAB grass mask."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sb3_eil  # noqa: F401  (registers the envs)
from sb3_eil import EIL
from sb3_eil.common.labeling import BAD, GOOD
from sb3_eil.envs.car_racing import DASHBOARD_ROWS, LapSuccess, SteeringActions, grass_mask
from sb3_eil.experts import CallableExpert
from sb3_eil.wrappers import InterventionWrapper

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


class LapStub(gym.Env):
    """Reports like CarRacing: the lap ends at step ``lap`` (``lap_finished`` true), leaving the
    playfield at step ``off`` (``lap_finished`` false); no key on other steps."""

    observation_space = gym.spaces.Box(0.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, lap: int = 4, off: int = 99):
        self.lap, self.off = lap, off

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        self.t += 1
        info = {"lap_finished": self.t == self.lap} if self.t in (self.lap, self.off) else {}
        return np.zeros(2, np.float32), 0.0, self.t in (self.lap, self.off), False, info


def test_a_finished_lap_is_a_success_and_leaving_the_playfield_is_not():
    env = LapStub(lap=3, off=99)
    wrapped = LapSuccess(env)
    wrapped.reset(seed=0)
    steps = [wrapped.step(0) for _ in range(3)]
    assert [info["is_success"] for *_, info in steps] == [False, False, True] and steps[-1][2]
    off = LapSuccess(LapStub(lap=99, off=2))
    off.reset(seed=0)
    assert [off.step(0)[-1]["is_success"] for _ in range(2)] == [False, False]


@pytest.mark.parametrize(
    ("lap", "off", "failed", "labels"), [(4, 99, False, [GOOD] * 4), (99, 4, True, [GOOD, GOOD, BAD, BAD])]
)
def test_a_learner_that_finishes_the_lap_is_not_labelled_a_failure(lap, off, failed, labels):
    # the expert never takes over (cost 0 < threshold 1): a 4-step learner episode that ends the lap or leaves
    expert = CallableExpert(lambda obs: 0, lambda obs, a: 0.0, default_threshold=1.0, n_actions=2)
    env = InterventionWrapper(LapSuccess(LapStub(lap, off)), expert)
    model = EIL(env, alpha_l=2, n_demo_episodes=0, gradient_steps=1, validation_set=None, seed=0)
    model.learn(n_iterations=1)
    (episode,) = model.closed_episodes
    assert episode.failed is failed and episode.labels.tolist() == labels


def test_registered_env_finishing_its_lap_ends_in_success():
    env = gym.make("sb3_eil/CarRacingSteer-v0")
    env.reset(seed=0)
    env.unwrapped.new_lap = True  # what the contact listener sets when the car crosses the start again
    _, _, terminated, truncated, info = env.step(1)
    assert terminated and not truncated and info["lap_finished"] and info["is_success"]
    env.close()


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
