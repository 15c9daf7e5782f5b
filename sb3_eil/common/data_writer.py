"""``DataWriter``: every aggregated episode part, written to the data folder as it comes.

Each part becomes one chunk of the folder (format 2 of :mod:`~sb3_eil.common.data_dir`). A
chunk holds every step, those the algorithm does not train on too. It also holds what a dataset
needs: episode id, step index, reward, end flags and final observation.

The writer is the folder's only writer. :meth:`DataWriter.begin` takes the lock and reads the
chunks another writer added since; episode ids are given under the lock. A chunk that cannot be
written (a full disk, a lost lock) stays queued. The next write, or ``begin``, writes it before
anything else. :meth:`DataWriter.check_written` raises while one waits.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from sb3_eil.common.data_dir import (
    EPISODE_DTYPES,
    FINAL,
    STEP_DTYPES,
    Chunk,
    DataDir,
    DataDirError,
    empty_field,
    observation_fields,
    split_observations,
)
from sb3_eil.common.episodes import EpisodePart


def chunk_of(
    part: EpisodePart, rows: dict[str, np.ndarray], obs_fields: dict[str, spaces.Space]
) -> dict[str, np.ndarray]:
    """An episode part as a chunk: its labelled rows and the fields of format 2.

    Those fields are :data:`~sb3_eil.common.data_dir.STEP_DTYPES`, ``EPISODE_DTYPES`` and the
    final observation.

    :param part: the episode part
    :param rows: its labelled rows (:meth:`~sb3_eil.common.episodes.EpisodePart.rows`)
    :param obs_fields: the stored observation fields and their spaces
    """
    fields = dict(rows)
    fields |= {name: np.asarray(getattr(part, name), dtype=dtype) for name, dtype in STEP_DTYPES.items()}
    fields |= {name: np.asarray(getattr(part, name), dtype=dtype) for name, dtype in EPISODE_DTYPES.items()}
    finals = None if part.final_observation is None else split_observations(part.final_observation)
    for name, space in obs_fields.items():
        value = None if finals is None else finals[name]
        fields[FINAL + name] = empty_field(space) if value is None else np.asarray(value, dtype=space.dtype)[None]
    return fields


class DataWriter:
    """Writes every aggregated episode part to a data folder; gives episode ids.

    Without a folder it writes nothing, and the ids it gives only count.

    :param read: called with the chunks read back (the folder's, then other writers'); returns
        the rows it kept
    """

    def __init__(self, read: Callable[[list[Chunk]], int]) -> None:
        self.read = read
        #: the data folder, or ``None``
        self.data: DataDir | None = None
        #: the folder's observation fields and their spaces
        self.obs_fields: dict[str, spaces.Space] = {}
        #: chunks not written yet (their write failed), in order
        self.unwritten: list[dict[str, np.ndarray]] = []
        self._error: BaseException | None = None
        #: the id of the next episode (ids are unique in the folder)
        self.next_episode = 0

    def open(
        self,
        path: str | os.PathLike,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        algorithm: str,
        skip_corrupt: bool = False,
        env_spec: EnvSpec | None = None,
    ) -> int:
        """Open a data folder (created if missing) and read its chunks; returns the rows kept.

        :param path: the folder
        :param observation_space: the rows' observation space
        :param action_space: the rows' action space
        :param algorithm: the algorithm writing (recorded in a new manifest)
        :param skip_corrupt: skip corrupt chunks (warned and counted) instead of raising
        :param env_spec: the env's spec, recorded in a new manifest
        """
        return self.attach(DataDir(path, observation_space, action_space, algorithm, skip_corrupt, env_spec))

    def attach(self, data: DataDir) -> int:
        """Write to a data folder from now on, after reading its chunks; returns the rows kept.

        :param data: the data folder
        """
        self.data = data
        self.obs_fields = observation_fields(data.observation_space)
        return self._read(data.read())

    def _read(self, chunks: list[Chunk]) -> int:
        for chunk in chunks:
            if chunk.version >= 2:
                self.next_episode = max(self.next_episode, int(chunk.rows["episode"]) + 1)
        return self.read(chunks)

    @property
    def locked(self) -> bool:
        """Whether this writer holds the folder's lock."""
        return self.data is not None and self.data.locked

    def begin(self) -> int:
        """Become the folder's writer (``learn`` does first); returns the rows read.

        It takes the lock, reads the chunks another writer added since, and writes the chunks a
        failure left.

        :raises DataDirError: another process writes the folder, or chunks still cannot be written
        """
        read = self._hold()
        self._flush()
        self.check_written()
        return read

    def release(self) -> None:
        """Let go of the folder's lock (``learn`` does when it returns or raises)."""
        if self.data is not None:
            self.data.unlock()

    def _hold(self) -> int:
        """Hold the folder's lock; on taking it, read the chunks other writers added since."""
        data = self.data
        if data is None or data.locked:
            return 0
        data.lock()
        return self._read(data.read_new())

    def new_episode_id(self) -> int:
        """The next episode id; with a folder it is given under the folder's lock."""
        if self.data is not None:
            try:
                self._hold()
            except (OSError, DataDirError) as error:  # the chunk's write will fail too, and be kept
                self._error = error
        self.next_episode += 1
        return self.next_episode - 1

    def write(self, part: EpisodePart, rows: dict[str, np.ndarray]) -> None:
        """Queue an episode part's chunk and write the queue; a failure waits for :meth:`check_written`.

        :param part: the episode part
        :param rows: its labelled rows, those not trained on (labelled 0) too
        """
        if self.data is None:
            return
        self.unwritten.append(chunk_of(part, rows, self.obs_fields))
        self._flush()

    def _flush(self) -> None:
        """Write the chunks not written yet, in order; a failure is kept for :meth:`check_written`."""
        while self.data is not None and self.unwritten:
            try:
                self._hold()
                self.data.write(self.unwritten[0])
            except (OSError, DataDirError) as error:  # a full disk, a lost lock, another writer
                self._error = error
                return
            self.unwritten.pop(0)

    def check_written(self) -> None:
        """Raise when chunks could not be written.

        They stay queued, their trained rows in memory. The next write, or :meth:`begin`, writes
        them first.

        :raises DataDirError: naming the folder, the rows waiting and the error
        """
        error, self._error = self._error, None
        if error is None or not self.unwritten or self.data is None:
            return
        rows = sum(len(chunk["labels"]) for chunk in self.unwritten)
        raise DataDirError(
            f"{self.data.path}: {len(self.unwritten)} chunk(s), {rows} rows, could not be written ({error}). They are "
            "kept in memory and written first by the next learn(): fix the cause (free disk space), then call "
            "learn() again; model.save_replay_buffer(path) keeps the trained rows elsewhere. If this process "
            "ends first, they are lost"
        ) from error
