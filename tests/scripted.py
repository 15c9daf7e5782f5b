"""Tiny deterministic envs of the tests' own."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces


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
