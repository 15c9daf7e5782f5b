"""``InterventionBuffer``: the aggregated, labelled rows of Algorithm 1, and their minibatches.

Rows are flat: one per labelled step, across envs. They are appended episode by episode and
never overwritten. Each field is stored in blocks of :data:`BLOCK_ROWS` rows. Every block but
the last is full; the last grows in place (``realloc``) by an eighth as rows arrive. So an
append costs the rows added, never a copy of what is stored. The memory held stays within an
eighth of the rows' own bytes. Reads gather across blocks. There is no capacity to outgrow, no
``next_observations`` and no per-env padding.

The buffer keeps only the rows to train on (labelled non-zero). Rows read back, from a data
folder's chunks or a saved buffer, keep only the label bits of
:attr:`InterventionBuffer.kept_labels`. HG-DAgger, DAgger and BC train on INTERVENTION rows
only, so they drop the GOOD and BAD labels of an EIL run's rows.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.preprocessing import get_obs_shape

from sb3_eil.common.data_dir import ROW_DTYPES, Chunk, empty_field, join_observations, observation_fields

# the episodes' records, importable here too (a saved buffer names sb3_eil.common.buffers.IterationStats)
from sb3_eil.common.episodes import (  # noqa: F401
    ClosedEpisode,
    EpisodePart,
    IterationStats,
    Labeler,
    OpenEpisode,
    labelled_rows,
    obs_at,
    stack_obs,
)
from sb3_eil.common.files import atomic_pickle
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION

FIELDS = tuple(ROW_DTYPES)
_PLACEHOLDER = spaces.Box(0.0, 1.0, (1,), dtype=np.float32)
#: rows per storage block (the last block grows up to this size)
BLOCK_ROWS = 65_536
#: the last block's capacity grows by this factor (bounds the memory held beyond the rows' bytes)
GROWTH = 1.125
_LABEL_BITS = {"good": GOOD, "bad": BAD, "intervention": INTERVENTION}
#: every label bit
ALL_LABELS = int(GOOD | BAD | INTERVENTION)
#: what a saved buffer may hold besides its rows: run-time state (open episodes, the data folder's
#: writer), dropped when it is loaded
_RUN_TIME = frozenset(
    {"data", "unwritten", "_write_error", "next_episode", "episodes", "_labeler", "stats"}
    | {"demonstrations_to_start", "demonstrations_closed"}
)


class InterventionSamples(NamedTuple):
    observations: th.Tensor | dict[str, th.Tensor]
    actions: th.Tensor
    expert_actions: th.Tensor
    labels: th.Tensor
    action_masks: th.Tensor | None


class InterventionBuffer(ReplayBuffer):
    """Labelled steps: observation, executed / learner / expert action, action mask, label bits.

    A ``ReplayBuffer`` subclass, so SB3's ``save_replay_buffer`` / ``load_replay_buffer`` work.
    ``buffer_size`` and ``n_envs`` are accepted for SB3's constructor call and ignored: the
    buffer grows on demand and rows are flat across envs.

    :param buffer_size: ignored (kept for SB3's signature)
    :param observation_space: observation space
    :param action_space: a ``Discrete`` action space
    :param device: torch device of sampled batches
    :param n_envs: ignored (rows are flat across envs)
    """

    action_space: spaces.Discrete

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        device: th.device | str = "auto",
        n_envs: int = 1,
        **_sb3_options: Any,
    ) -> None:
        # SB3's ReplayBuffer allocates buffer_size fixed-shape rows (and cannot for Dict spaces):
        # let it set itself up on one placeholder row, then hold rows in blocks instead
        super().__init__(1, _PLACEHOLDER, action_space, device, n_envs=1, handle_timeout_termination=False)
        del self.observations, self.next_observations, self.actions, self.rewards, self.dones, self.timeouts
        self.observation_space = observation_space
        self.obs_shape = get_obs_shape(observation_space)  # type: ignore[assignment]
        self.buffer_size = 0
        self.n_actions = int(action_space.n)
        self.obs_fields = observation_fields(observation_space)
        #: whether rows carry action masks: decided by the first episode (envs with action_masks())
        self.masked: bool | None = None
        #: per field, the storage blocks (all full but the last)
        self._blocks: dict[str, list[np.ndarray]] = {}
        #: per iteration, its row ranges ``[start, stop)`` and its label counts
        self._iteration_rows: dict[int, list[list[int]]] = {}
        self._iteration_counts: dict[int, np.ndarray] = {}
        self._counts = np.zeros(3, dtype=np.int64)
        #: the label bits kept from rows read back (the algorithm's): the others are dropped
        self.kept_labels = ALL_LABELS
        #: rows read back whose labels lost bits to ``kept_labels``
        self.relabelled = 0
        #: the episodes read back closed from a data folder (chunks that close one)
        self.episodes_read = 0
        self.pos = 0

    # -- adding rows -------------------------------------------------------------------------------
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

        Rows whose label is 0 (steps the algorithm does not use) are not kept.

        :param observations: the rows' observations (arrays, or dicts of arrays)
        :param actions: the executed actions
        :param learner_actions: the learner's proposals
        :param expert_actions: the expert's actions (its labels)
        :param labels: label bits per row (0: not trained on)
        :param iteration: the iteration number stored with the rows
        :param action_masks: the available actions per row, or ``None``
        """
        rows = labelled_rows(
            self.obs_fields, observations, actions, learner_actions, expert_actions, labels, iteration, action_masks
        )
        self._append(self._trained(rows))

    def add_part(self, part: EpisodePart) -> None:
        """Append an episode part's rows to train on (labelled non-zero).

        :param part: the labelled rows (:meth:`~sb3_eil.common.episodes.OpenEpisodes.label`)
        """
        self.add_rows(part.rows(self.obs_fields))

    def add_rows(self, rows: dict[str, np.ndarray]) -> None:
        """Append the rows to train on (labelled non-zero) of an episode part.

        :param rows: the part's labelled rows (:meth:`~sb3_eil.common.episodes.EpisodePart.rows`)
        """
        self._append(self._trained(rows))

    def add_chunks(self, chunks: list[Chunk]) -> int:
        """Append the rows to train on of chunks read back, their labels cut to ``kept_labels``.

        Returns the rows appended.

        :param chunks: chunks of a data folder (:meth:`~sb3_eil.common.data_dir.DataDir.read`)
        """
        before = self.pos
        for chunk in chunks:
            self._append(self._trained(self.restrict(chunk.rows)))
            self.episodes_read += chunk.version == 1 or bool(chunk.rows["closed"])
        return self.pos - before

    def _trained(self, rows: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The rows to train on (labelled non-zero), in the buffer's fields (a chunk has more)."""
        keep = rows["labels"] != 0
        kept = {*self.obs_fields, *ROW_DTYPES, "action_masks"}
        return {name: value[keep] for name, value in rows.items() if name in kept}

    def _append(self, rows: dict[str, np.ndarray]) -> None:
        n = len(rows["labels"])
        if n == 0:
            return
        masked = "action_masks" in rows
        if self.masked is None:
            self.masked = masked
        if self.masked != masked:
            raise ValueError("every episode of one buffer must come with action masks, or none")
        for name, values in rows.items():
            self._append_field(name, values)
        self._count(rows["iterations"], rows["labels"], self.pos)
        self.pos += n

    def _append_field(self, name: str, values: np.ndarray) -> None:
        blocks = self._blocks.setdefault(name, [])
        done = 0
        while done < len(values):
            filled = self.pos + done - (len(blocks) - 1) * BLOCK_ROWS  # rows in the last block
            if not blocks or filled == BLOCK_ROWS:
                blocks.append(np.empty((0, *values.shape[1:]), dtype=values.dtype))
                filled = 0
            last = blocks[-1]
            take = min(len(values) - done, BLOCK_ROWS - filled)
            if filled + take > len(last):
                capacity = min(BLOCK_ROWS, max(filled + take, math.ceil(len(last) * GROWTH), 64))
                if last.flags.owndata and last.size:
                    # in place: realloc never holds the old and the new block at once
                    last.resize((capacity, *last.shape[1:]), refcheck=False)
                else:  # an empty block, or one backed by an unpickled buffer
                    grown = np.empty((capacity, *last.shape[1:]), dtype=last.dtype)
                    grown[:filled] = last[:filled]
                    blocks[-1] = last = grown
            last[filled : filled + take] = values[done : done + take]
            done += take

    def _count(self, iterations: np.ndarray, labels: np.ndarray, start: int) -> None:
        """Keep each iteration's row ranges and label counts as rows arrive (never recounted)."""
        for iteration in np.unique(iterations):
            where = np.flatnonzero(iterations == iteration)
            counts = np.array([np.count_nonzero(labels[where] & bit) for bit in _LABEL_BITS.values()])
            self._iteration_counts[int(iteration)] = self._iteration_counts.get(int(iteration), 0) + counts
            self._counts += counts
            ranges = self._iteration_rows.setdefault(int(iteration), [])
            for run in np.split(where, np.flatnonzero(np.diff(where) != 1) + 1):
                first, stop = start + int(run[0]), start + int(run[-1]) + 1
                if ranges and ranges[-1][1] == first:
                    ranges[-1][1] = stop
                else:
                    ranges.append([first, stop])

    def restrict(self, rows: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Rows read back with their labels cut to :attr:`kept_labels` (counted in ``relabelled``)."""
        labels = rows["labels"]
        kept = labels & np.uint8(self.kept_labels)
        changed = int(np.count_nonzero(kept != labels))
        if not changed:
            return rows
        self.relabelled += changed
        return rows | {"labels": kept}

    def keep_labels(self, bits: int) -> int:
        """Cut the labels of the stored rows to ``bits`` from now on; returns the rows relabelled.

        Rows left with no label are dropped. The algorithm that trains on the rows keeps these bits.

        :param bits: the label bits kept (``GOOD | BAD | INTERVENTION`` keeps all)
        """
        self.kept_labels = int(bits)
        before = self.relabelled
        rows = {name: self.array(name) for name in self.fields if name in self._blocks}
        restricted = self.restrict(rows) if rows else {}
        if self.relabelled == before:
            return 0
        self._blocks, self._iteration_rows, self._iteration_counts = {}, {}, {}
        self._counts = np.zeros(3, dtype=np.int64)
        self.pos = 0
        self._append(self._trained(restricted))
        return self.relabelled - before

    def max_iteration(self) -> int:
        """The highest iteration number stored (-1 when empty)."""
        return max(self._iteration_rows, default=-1)

    @property
    def fields(self) -> tuple[str, ...]:
        """The stored arrays' names."""
        return (*self.obs_fields, *FIELDS, *(("action_masks",) if self.masked else ()))

    def size(self) -> int:
        return self.pos

    def reset(self) -> None:
        type(self).__init__(self, 0, self.observation_space, self.action_space, self.device)

    # -- reading -----------------------------------------------------------------------------------
    def _empty(self, name: str) -> np.ndarray:
        if name in self.obs_fields:
            return empty_field(self.obs_fields[name])
        shape = (self.n_actions,) if name == "action_masks" else ()
        dtype = ROW_DTYPES.get(name, np.bool_)
        return np.zeros((0, *shape), dtype=dtype)

    def _filled_blocks(self, name: str) -> list[np.ndarray]:
        """Views of one field's blocks, the last cut to its filled rows."""
        blocks = self._blocks.get(name, [])
        if not blocks:
            return []
        tail = self.pos - (len(blocks) - 1) * BLOCK_ROWS
        return [*blocks[:-1], blocks[-1][:tail]]

    def array(self, name: str) -> np.ndarray:
        """One field over all rows, as a new contiguous array (a copy: for inspection and tests)."""
        blocks = self._filled_blocks(name)
        return np.concatenate(blocks) if blocks else self._empty(name)

    def gather(self, name: str, indices: np.ndarray | slice) -> np.ndarray:
        """One field's rows at ``indices`` (an index array, or a slice of rows), as a new array.

        A slice inside one full block is a view: full blocks never move. Do not write to it.
        """
        if isinstance(indices, slice):
            start, stop, _ = indices.indices(self.pos)
            stored = self._blocks.get(name, [])
            first = start // BLOCK_ROWS
            if stop > start and first == (stop - 1) // BLOCK_ROWS and first < len(stored) - 1:
                return stored[first][start - first * BLOCK_ROWS : stop - first * BLOCK_ROWS]
            indices = np.arange(start, stop)
        indices = np.asarray(indices, dtype=np.int64)
        blocks = self._blocks.get(name)
        if not blocks:
            return self._empty(name)[indices]
        block, offset = np.divmod(indices, BLOCK_ROWS)
        if len(blocks) == 1:
            return blocks[0][offset]
        out = np.empty((len(indices), *blocks[0].shape[1:]), dtype=blocks[0].dtype)
        for b in np.unique(block):
            where = block == b
            out[where] = blocks[b][offset[where]]
        return out

    def rows(self, iteration: int | None = None) -> np.ndarray:
        """Indices of the rows to train on: all of them, or those of one iteration."""
        if iteration is None:
            return np.arange(self.pos)
        ranges = self._iteration_rows.get(iteration, [])
        return np.concatenate([np.arange(a, b) for a, b in ranges]) if ranges else np.zeros(0, dtype=np.int64)

    def label_counts(self, iteration: int | None = None) -> dict[str, int]:
        """GOOD, BAD and INTERVENTION rows: in all, or in one iteration (kept as rows arrive)."""
        counts = self._counts if iteration is None else self._iteration_counts.get(iteration, np.zeros(3))
        return {name: int(n) for name, n in zip(_LABEL_BITS, counts, strict=True)}

    def samples(self, indices: np.ndarray | slice) -> InterventionSamples:
        """The rows at ``indices`` (an index array or a slice) as torch tensors."""

        def get(name: str) -> th.Tensor:
            return th.from_numpy(self.gather(name, indices)).to(self.device)

        observations = join_observations({name: get(name) for name in self.obs_fields})
        masks = get("action_masks") if self.masked else None
        return InterventionSamples(observations, get("actions"), get("expert_actions"), get("labels"), masks)

    def sample(self, batch_size: int, env: Any = None) -> InterventionSamples:  # type: ignore[override]
        """A uniform minibatch of rows (with replacement, as SB3's buffers)."""
        return self.samples(np.random.randint(0, self.pos, size=batch_size))

    def minibatches(
        self, iteration: int | None, gradient_steps: int, batch_size: int, n_epochs: int | None = None
    ) -> Iterator[tuple[InterventionSamples, float]]:
        """Yield ``(samples, N / len(batch))`` from all rows, or one iteration's, as SB3's ``RolloutBuffer.get``.

        It gives ``n_epochs`` passes of shuffled batches, else ``gradient_steps`` uniform
        batches. When all rows fit in one batch, every step sees them all (the exact objective).

        :param iteration: ``None`` for all rows, or the iteration whose rows to use
        :param gradient_steps: uniform minibatches to draw (without ``n_epochs``)
        :param batch_size: minibatch size
        :param n_epochs: passes over the rows instead of ``gradient_steps``
        """
        rows = None if iteration is None else self.rows(iteration)  # None: all rows
        n = self.pos if rows is None else len(rows)
        if n == 0:
            return
        if n <= batch_size:
            batch = self.samples(slice(0, n) if rows is None else rows)
            for _ in range(n_epochs if n_epochs is not None else gradient_steps):
                yield batch, 1.0
            return
        if n_epochs is not None:
            for _ in range(n_epochs):
                order = np.random.permutation(n)
                for start in range(0, n, batch_size):
                    batch_rows = order[start : start + batch_size]
                    yield self.samples(batch_rows if rows is None else rows[batch_rows]), n / len(batch_rows)
            return
        for _ in range(gradient_steps):
            draw = np.random.randint(0, n, size=batch_size)
            yield self.samples(draw if rows is None else rows[draw]), n / batch_size

    def chunks(self, iteration: int | None, max_rows: int = 8192) -> Iterator[InterventionSamples]:
        """All rows, or one iteration's, in order, a bounded part at a time.

        A part holds at most ``max_rows`` rows and an eighth of the data (at least 256 rows), so
        scoring them holds little memory.

        :param iteration: ``None`` for all rows, or the iteration whose rows to yield
        :param max_rows: the largest part
        """
        rows = None if iteration is None else self.rows(iteration)
        n = self.pos if rows is None else len(rows)
        chunk = min(max_rows, max(256, n // 8))
        for start in range(0, n, chunk):
            yield self.samples(slice(start, min(start + chunk, n)) if rows is None else rows[start : start + chunk])

    def nbytes(self) -> int:
        """Bytes of the stored rows (the rows' own size, without the last block's spare capacity)."""
        return sum(_row_bytes(self._blocks[name]) * self.pos for name in self.fields if name in self._blocks)

    # -- persistence ---------------------------------------------------------------------------------
    def __setstate__(self, state: dict[str, Any]) -> None:
        # a saved buffer without these attributes gets their defaults; run-time state it holds is
        # dropped (a loaded buffer holds rows only)
        defaults: dict[str, Any] = {"kept_labels": ALL_LABELS, "relabelled": 0, "episodes_read": 0}
        self.__dict__.update(defaults | {name: value for name, value in state.items() if name not in _RUN_TIME})

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        # only the filled rows are written (views: pickling copies nothing more)
        state["_blocks"] = {name: self._filled_blocks(name) for name in self._blocks}
        return state

    def save(self, path: str | os.PathLike) -> Path:
        """Pickle to ``path`` atomically (temporary file, then rename): a crash never leaves half a file."""
        return atomic_pickle(self, path)


def _row_bytes(blocks: list[np.ndarray]) -> int:
    return blocks[0].itemsize * int(np.prod(blocks[0].shape[1:], dtype=np.int64)) if blocks else 0
