"""Tiny deterministic envs of the tests' own, and the contract's TensorBoard scalars."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

#: DESIGN.md section 3's TensorBoard scalars (eval/takeover_rate needs a monitor-mode eval env)
CONTRACT_SCALARS = {
    "rollout/expert_samples",
    "rollout/total_samples",
    "rollout/interventions",
    "rollout/intervention_rate",
    "train/loss",
    "train/loss_bounds",
    "train/loss_classification",
    "train/n_good",
    "train/n_bad",
    "train/n_intervention",
    "eval/suboptimality",
    "eval/takeover_rate",
}


class CounterEnv(gym.Env):
    """Observation = step index; Discrete(3); truncated after ``length`` steps.

    ``masked`` adds sb3-contrib's ``action_masks()``: action 2 is unavailable on odd steps.
    """

    metadata = {"render_modes": []}

    def __init__(self, length: int = 10, masked: bool = False) -> None:
        self.length = length
        self.masked = masked
        self.observation_space = spaces.Box(0.0, float(length), shape=(1,), dtype=np.float32)
        self.action_space = spaces.Discrete(3)
        self.t = 0
        self.executed: list[int] = []

    def _obs(self) -> np.ndarray:
        return np.array([self.t], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.executed = []
        return self._obs(), {}

    def step(self, action):
        assert self.action_space.contains(action)
        self.executed.append(int(action))
        self.t += 1
        return self._obs(), 0.0, False, self.t >= self.length, {}


def _action_masks(self) -> np.ndarray:
    return np.array([True, True, self.t % 2 == 0])


class MaskedCounterEnv(CounterEnv):
    action_masks = _action_masks


class LaneEnv(gym.Env):
    """Lane keeping in one dimension, with per-action features (the tests' own small task).

    The car drifts right by ``drift`` per step; steering ``a - 1`` in {-1, 0, 1} moves it by
    ``0.3 (a - 1)``. Row ``a`` of the observation is ``f(s, a) = [|y'|, |a - 1|, 1]`` with ``y'``
    the predicted offset after action ``a``. Leaving the lane (``|y| > 2``) terminates (a failure).
    """

    metadata = {"render_modes": [], "action_features": True}
    drift = 0.15

    def __init__(self, length: int = 40) -> None:
        self.length = length
        self.observation_space = spaces.Box(-10.0, 10.0, shape=(3, 3), dtype=np.float32)
        self.action_space = spaces.Discrete(3)
        self.y = 0.0
        self.t = 0

    def _obs(self) -> np.ndarray:
        steer = np.array([-1.0, 0.0, 1.0])
        return np.stack([np.abs(self.y + 0.3 * steer + self.drift), np.abs(steer), np.ones(3)], axis=1).astype(
            np.float32
        )

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.y = float(self.np_random.uniform(-0.5, 0.5))
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.y += 0.3 * (int(action) - 1) + self.drift + float(self.np_random.normal(0.0, 0.02))
        self.t += 1
        off_road = abs(self.y) > 2.0
        return self._obs(), -abs(self.y), off_road, self.t >= self.length and not off_road, {}


LANE_THETA_E = np.array([1.0, 0.05, 0.0])
LANE_THRESHOLD = 0.5


class TinyImageEnv(gym.Env):
    """36 x 36 grey images (NatureCNN's smallest input) or a dict of an image and a vector."""

    metadata = {"render_modes": []}

    def __init__(self, as_dict: bool = False) -> None:
        image = spaces.Box(0, 255, shape=(36, 36, 1), dtype=np.uint8)
        self.as_dict = as_dict
        self.observation_space = spaces.Dict({"image": image, "speed": spaces.Box(-1, 1, (2,))}) if as_dict else image
        self.action_space = spaces.Discrete(2)
        self.t = 0

    def _obs(self):
        image = np.full((36, 36, 1), 10 * self.t, dtype=np.uint8)
        return {"image": image, "speed": np.zeros(2, np.float32)} if self.as_dict else image

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        return self._obs(), 0.0, False, self.t >= 5, {}
