"""``InterventionBuffer``: the aggregated, labelled data of Algorithm 1.

Rows are flat (one per labelled step, across envs), appended episode by episode and never
overwritten. Storage grows on demand: closed episodes are appended as chunks and consolidated
into one contiguous array per field when the data is read, so the memory held per sample is the
size of its arrays (no preallocated capacity, no ``next_observations``, no per-env padding).
"""

from __future__ import annotations

import os
import pickle
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
from stable_baselines3.common.preprocessing import get_obs_shape

FIELDS = ("actions", "learner_actions", "expert_actions", "labels", "iterations")


def stack_obs(observations: list[Any]) -> np.ndarray | dict[str, np.ndarray]:
    """Stack single observations (arrays, or dicts of arrays for ``Dict`` spaces) along a new axis 0."""
    if observations and isinstance(observations[0], dict):
        return {key: np.stack([o[key] for o in observations]) for key in observations[0]}
    return np.stack(observations)


class InterventionSamples(NamedTuple):
    observations: th.Tensor | dict[str, th.Tensor]
    actions: th.Tensor
    expert_actions: th.Tensor
    labels: th.Tensor
    action_masks: th.Tensor | None


class InterventionBuffer(ReplayBuffer):
    """Labelled steps: observation, executed / learner / expert action, action mask, label bits.

    A ``ReplayBuffer`` subclass, so SB3's ``save_replay_buffer`` / ``load_replay_buffer`` work;
    ``buffer_size`` and ``n_envs`` are accepted for SB3's constructor call and ignored (the
    buffer grows on demand and rows are flat across envs).

    :param buffer_size: ignored (kept for SB3's signature)
    :param observation_space: observation space
    :param action_space: a ``Discrete`` action space
    :param device: torch device of sampled batches
    :param n_envs: ignored (rows are flat across envs)
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        **_sb3_options: Any,
    ) -> None:
        BaseBuffer.__init__(self, 0, observation_space, action_space, device, n_envs=1)
        self.handle_timeout_termination = False  # read by SB3's load_replay_buffer
        self.optimize_memory_usage = False
        self.n_actions = int(action_space.n)  # type: ignore[attr-defined]
        if isinstance(observation_space, spaces.Dict):
            self.obs_fields = {f"obs:{key}": space for key, space in observation_space.spaces.items()}
        else:
            self.obs_fields = {"observations": observation_space}
        #: whether rows carry action masks: decided by the first episode (envs with action_masks())
        self.masked: bool | None = None
        self._chunks: dict[str, list[np.ndarray]] = {name: [] for name in (*self.obs_fields, *FIELDS, "action_masks")}
        self._arrays: dict[str, np.ndarray] = {}
        self.n_chunks = 0
        self.directory: Path | None = None
        self.pos = 0

    # -- writing -----------------------------------------------------------------------------------
    def add(self, *args: Any, **kwargs: Any) -> None:
        raise TypeError("InterventionBuffer stores labelled episodes: use add_episode(...), not add(...)")

    def add_episode(
        self,
        observations: np.ndarray | dict[str, np.ndarray],
        actions: np.ndarray,
        learner_actions: np.ndarray,
        expert_actions: np.ndarray,
        labels: np.ndarray,
        iteration: int,
        action_masks: np.ndarray | None = None,
    ) -> None:
        """Append the labelled steps of one episode (or of its settled part).

        Rows whose label is 0 (steps the algorithm does not use) are dropped.
        """
        keep = np.asarray(labels) != 0
        n = int(keep.sum())
        if n == 0:
            return
        obs = observations if isinstance(observations, dict) else {"": observations}
        rows = {
            name: np.asarray(obs[name[4:] if name.startswith("obs:") else ""], dtype=space.dtype)[keep]
            for name, space in self.obs_fields.items()
        }
        rows |= {
            "actions": np.asarray(actions, dtype=np.int64)[keep],
            "learner_actions": np.asarray(learner_actions, dtype=np.int64)[keep],
            "expert_actions": np.asarray(expert_actions, dtype=np.int64)[keep],
            "labels": np.asarray(labels, dtype=np.uint8)[keep],
            "iterations": np.full(n, iteration, dtype=np.int32),
        }
        if action_masks is not None:
            rows["action_masks"] = np.asarray(action_masks, dtype=bool)[keep]
        self._append(rows)
        if self.directory is not None:
            atomic_write(self.directory / f"chunk_{self.n_chunks:08d}.npz", lambda f: np.savez(f, **rows))
        self.n_chunks += 1

    def _append(self, rows: dict[str, np.ndarray]) -> None:
        masked = "action_masks" in rows
        if self.masked is None:
            self.masked = masked
        if self.masked != masked:
            raise ValueError("every episode of one buffer must come with action masks, or none")
        for name, value in rows.items():
            self._chunks[name].append(value)
        self.pos += len(rows["labels"])

    def attach(self, directory: str | os.PathLike) -> int:
        """Persist every chunk added from now on to ``directory`` (one ``.npz`` per closed episode,
        written atomically), after loading the chunks already there: a killed run resumes with
        everything it had closed. Returns the number of rows loaded.

        :param directory: the data folder (created if missing)
        """
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        before = self.pos
        for path in sorted(self.directory.glob("chunk_*.npz")):
            with np.load(path) as data:
                self._append({name: data[name] for name in data.files})
            self.n_chunks += 1
        return self.pos - before

    @property
    def fields(self) -> tuple[str, ...]:
        """The stored arrays' names."""
        return (*self.obs_fields, *FIELDS, *(("action_masks",) if self.masked else ()))

    def size(self) -> int:
        return self.pos

    def reset(self) -> None:
        self.__init__(0, self.observation_space, self.action_space, self.device)  # type: ignore[misc]

    # -- reading -----------------------------------------------------------------------------------
    def array(self, name: str) -> np.ndarray:
        """One field as a contiguous array over all rows (consolidating new chunks once)."""
        if self._chunks[name]:
            parts = ([self._arrays[name]] if name in self._arrays else []) + self._chunks[name]
            self._arrays[name] = np.concatenate(parts)
            self._chunks[name] = []
        if name not in self._arrays:
            if name in self.obs_fields:
                space = self.obs_fields[name]
                return np.zeros((0, *get_obs_shape(space)), dtype=space.dtype)  # type: ignore[misc]
            shape = (self.n_actions,) if name == "action_masks" else ()
            dtype = {"labels": np.uint8, "action_masks": bool, "iterations": np.int32}.get(name, np.int64)
            return np.zeros((0, *shape), dtype=dtype)
        return self._arrays[name]

    def rows(self, iteration: int | None = None) -> np.ndarray:
        """Indices of the rows to train on: all of them, or those of one iteration."""
        if iteration is None:
            return np.arange(self.pos)
        return np.flatnonzero(self.array("iterations") == iteration)

    def samples(self, indices: np.ndarray | slice) -> InterventionSamples:
        """The rows at ``indices`` (an index array, or a slice: no copy on CPU) as torch tensors."""
        idx = indices if isinstance(indices, slice) else np.asarray(indices, dtype=np.int64)

        def get(name: str) -> th.Tensor:
            return th.from_numpy(self.array(name)[idx]).to(self.device)

        if "observations" in self.obs_fields:
            observations: th.Tensor | dict[str, th.Tensor] = get("observations")
        else:
            observations = {name[4:]: get(name) for name in self.obs_fields}
        masks = get("action_masks") if self.masked else None
        return InterventionSamples(observations, get("actions"), get("expert_actions"), get("labels"), masks)

    def sample(self, batch_size: int, env: Any = None) -> InterventionSamples:  # type: ignore[override]
        """A uniform minibatch of rows (with replacement, as SB3's buffers)."""
        return self.samples(np.random.randint(0, self.pos, size=batch_size))

    def nbytes(self) -> int:
        """Bytes held by the stored rows."""
        return sum(self.array(name).nbytes for name in self.fields)

    # -- persistence ---------------------------------------------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        for name in self.fields:
            self.array(name)
        return self.__dict__.copy()

    def save(self, path: str | os.PathLike) -> Path:
        """Pickle to ``path`` atomically (temporary file, then rename): a crash never leaves half a file."""
        return atomic_pickle(self, path)


def atomic_write(path: Path, write: Callable[[BinaryIO], Any]) -> Path:
    """Write a file through a temporary file renamed over ``path``: a crash never leaves half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_pickle(obj: Any, path: str | os.PathLike) -> Path:
    """Pickle ``obj`` to ``path`` atomically (``.pkl`` added when it has no suffix, as SB3 does)."""
    target = Path(path)
    if not target.suffix:
        target = target.with_suffix(".pkl")
    return atomic_write(target, lambda f: pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL))
