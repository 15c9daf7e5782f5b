"""The algorithm's label-then-aggregate steps without an env: for tests of the episodes, the buffer
and the data folder. It does what ``InterventionAlgorithm`` does with them, step by step."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_eil.common.buffers import InterventionBuffer
from sb3_eil.common.data_dir import DataDir
from sb3_eil.common.data_writer import DataWriter
from sb3_eil.common.datasets import Demonstration
from sb3_eil.common.episodes import (
    EpisodePart,
    IterationStats,
    Labeler,
    OpenEpisodes,
    check_masked,
    demonstration_part,
)


class Recorder:
    """Open episodes, the buffer they are aggregated to, and a data folder's writer."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Discrete) -> None:
        self.buffer = InterventionBuffer(0, observation_space, action_space, device="cpu")
        self.writer = DataWriter(self.buffer.add_chunks)
        self.episodes = OpenEpisodes(observation_space, int(action_space.n), self.writer.new_episode_id)
        self.stats = IterationStats()

    @property
    def data(self) -> DataDir | None:
        return self.writer.data

    @property
    def next_episode(self) -> int:
        return self.writer.next_episode

    def array(self, name: str) -> np.ndarray:
        return self.buffer.array(name)

    def attach(self, data: DataDir) -> int:
        return self.writer.attach(data)

    def aggregate(self, part: EpisodePart | None) -> None:
        if part is not None:
            rows = part.rows(self.buffer.obs_fields)
            self.buffer.add_rows(rows)
            self.writer.write(part, rows)

    def start_episodes(self, n_envs: int, labeler: Labeler, iteration: int, last_obs: Any = None) -> None:
        """Close the open episodes as truncated, then open new ones (as ``learn`` does)."""
        for i in self.episodes.cut(last_obs):
            self.aggregate(self.episodes.label(i, iteration, closing=True))
            self.episodes.close(i, failed=False)
        self.episodes.start(n_envs, labeler)

    def add_step(self, env_index: int, obs: Any, info: dict[str, Any], action_mask: Any, *args: Any) -> None:
        self.stats.count(info)
        self.episodes.add_step(env_index, obs, info, action_mask, *args)

    def settle(self, env_index: int, iteration: int) -> None:
        self.aggregate(self.episodes.label(env_index, iteration))

    def close_episode(self, env_index: int, failed: bool, iteration: int) -> None:
        self.aggregate(self.episodes.label(env_index, iteration, failed, closing=True))
        self.episodes.close(env_index, failed)

    def add_demonstrations(self, demonstrations: list[Demonstration], iteration: int) -> int:
        for demo in demonstrations:
            check_masked(demo, self.buffer.masked)
            self.aggregate(demonstration_part(demo, iteration, self.writer.new_episode_id()))
            self.stats.expert_samples += len(demo.actions)
        return sum(len(demo.actions) for demo in demonstrations)
