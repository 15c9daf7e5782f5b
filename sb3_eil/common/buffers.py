"""``InterventionBuffer``: the aggregated, labelled data of Algorithm 1, and the episodes in progress.

Rows are flat (one per labelled step, across envs), appended episode by episode and never
overwritten. They are stored in blocks of :data:`BLOCK_ROWS` rows per field: every block but
the last is full, the last grows in place (``realloc``) by an eighth as rows arrive, so an append
costs the rows added (never a copy of what is stored) and the memory held stays within an eighth
of the rows' own bytes. Reads gather across blocks. There is no preallocated capacity to outgrow,
no ``next_observations`` and no per-env padding.

The buffer also owns each env's open episode (as SB3's ``HerReplayBuffer`` owns its per-env
episodes): steps wait there until their labels are settled, then are labelled by the
algorithm's ``label_steps`` and aggregated. A step's expert label may also wait on the wrapper
(``label_pending`` and ``relabel`` in its info, e.g. a continuous control projected to a
primitive once the takeover ends): the settled part of an open episode never reaches a pending step.

With a ``data_dir``, every step written goes to its chunk (format 2 of
:mod:`~sb3_eil.common.data_dir`), the rows the algorithm does not train on too, with what a
dataset needs (episode id, step index, reward, end flags, final observation); the buffer itself
keeps only the rows to train on. The buffer writes as the folder's only writer
(:meth:`InterventionBuffer.begin_writing`): it takes the lock, reads the chunks another writer
added since, and gives episode ids under the lock. A chunk that cannot be written (a full
disk, a lost lock) stays queued, and is written before anything else by the next write or
``begin_writing``; :meth:`InterventionBuffer.check_written` raises while one waits.

Rows read back (a data folder's chunks, a saved buffer) keep only the label bits of
:attr:`InterventionBuffer.kept_labels`, the algorithm's: HG-DAgger, DAgger and BC train on
INTERVENTION rows only, so they leave out the GOOD and BAD labels of an EIL run's rows.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.preprocessing import get_obs_shape

from sb3_eil.common.data_dir import (
    EPISODE_DTYPES,
    FINAL,
    ROW_DTYPES,
    STEP_DTYPES,
    Chunk,
    DataDir,
    DataDirError,
    field_shape,
    join_observations,
    observation_fields,
    split_observations,
)
from sb3_eil.common.datasets import Demonstration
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


def stack_obs(observations: list[Any]) -> np.ndarray | dict[str, np.ndarray]:
    """Stack single observations (arrays, or dicts of arrays for ``Dict`` spaces) along a new axis 0."""
    if observations and isinstance(observations[0], dict):
        return {key: np.stack([o[key] for o in observations]) for key in observations[0]}
    return np.stack(observations)


def obs_at(observations: np.ndarray | dict[str, np.ndarray], i: int) -> Any:
    """Env ``i``'s observation in a VecEnv's batch (arrays, or dicts of arrays)."""
    if isinstance(observations, dict):
        return {key: value[i] for key, value in observations.items()}
    return observations[i]


class InterventionSamples(NamedTuple):
    observations: th.Tensor | dict[str, th.Tensor]
    actions: th.Tensor
    expert_actions: th.Tensor
    labels: th.Tensor
    action_masks: th.Tensor | None


@dataclass
class OpenEpisode:
    """One env's episode in progress: its steps wait here until their labels are settled."""

    observations: list[Any] = field(default_factory=list)
    actions: list[int] = field(default_factory=list)
    learner_actions: list[int] = field(default_factory=list)
    expert_actions: list[int] = field(default_factory=list)
    intervened: list[bool] = field(default_factory=list)
    #: an expert demonstration: its steps are expert data only (labelled INTERVENTION)
    demonstration: bool = False
    action_masks: list[np.ndarray] = field(default_factory=list)
    infos: list[dict[str, Any]] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    terminated: list[bool] = field(default_factory=list)
    truncated: list[bool] = field(default_factory=list)
    takeovers: list[bool] = field(default_factory=list)
    #: steps whose expert label the wrapper may still change (``label_pending``)
    pending: list[bool] = field(default_factory=list)
    #: the observation after the last step, once known (the episode closed)
    final_observation: Any = None
    #: the episode's id in the data (given when its first rows are written)
    id: int | None = None
    written: int = 0

    def trim(self) -> None:
        """Cut the per-step lists to the steps recorded whole (a step cut short by Ctrl-C)."""
        lists = [
            self.observations, self.actions, self.learner_actions, self.expert_actions, self.intervened,
            self.infos, self.rewards, self.terminated, self.truncated, self.takeovers, self.pending,
        ]  # fmt: skip
        if self.action_masks:
            lists.append(self.action_masks)
        n = max(min(len(values) for values in lists), self.written)
        for values in lists:
            del values[n:]


@dataclass
class EpisodePart:
    """What a dataset needs of the rows :meth:`InterventionBuffer.add_episode` writes, besides the
    labelled rows: per row (steps first, then rejected proposals) the step index, reward, end
    flags, who drove and whether the row is a rejected proposal; per part the episode id,
    whether it closes the episode (and its final observation) and whether it is a demonstration.
    """

    steps: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    intervened: np.ndarray
    takeover: np.ndarray
    rejected: np.ndarray
    episode: int
    closed: bool
    demonstration: bool = False
    final_observation: Any = None


@dataclass
class IterationStats:
    """What one iteration collected (logged under ``rollout/``): steps, expert samples, takeovers
    (events) and intervened steps (steps the expert drove)."""

    steps: int = 0
    expert_samples: int = 0
    takeovers: int = 0
    intervened_steps: int = 0


@dataclass
class ClosedEpisode:
    """An episode closed in the current iteration, for callbacks and figures (e.g. Fig. 3)."""

    labels: np.ndarray
    infos: list[dict[str, Any]]
    failed: bool
    demonstration: bool = False


class Labeler(NamedTuple):
    """How an algorithm labels its episodes.

    :param label_steps: ``(intervened, failed) -> label bits`` of an episode's steps
    :param settled_steps: ``intervened -> n``, the leading steps of an open episode whose labels are final
    :param rejected_bad: also keep, at each takeover, the learner's rejected proposal ``(s, a_L)``
        as a BAD row (the gate judged it outside G; it was never executed)
    """

    label_steps: Callable[[np.ndarray, bool], np.ndarray]
    settled_steps: Callable[[np.ndarray], int]
    rejected_bad: bool = False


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
        #: where each aggregated chunk of rows is also written (``data_dir``), or ``None``
        self.data: DataDir | None = None
        #: chunks not written yet (their write failed), in order; their trained rows are in memory
        self.unwritten: list[dict[str, np.ndarray]] = []
        self._write_error: BaseException | None = None
        #: the label bits kept from rows read back (the algorithm's): the others are dropped
        self.kept_labels = ALL_LABELS
        #: rows read back whose labels lost bits to ``kept_labels``
        self.relabelled = 0
        #: the episodes read back closed from the data folder (chunks that close one)
        self.episodes_read = 0
        self.pos = 0
        #: the id of the next episode written (ids are unique in the buffer and its data_dir)
        self.next_episode = 0
        # run-time state (not pickled): the open episodes, the algorithm's labelling, and the
        # demonstrations still to start and closed so far
        self.episodes: list[OpenEpisode] = []
        self._labeler: Labeler | None = None
        self.demonstrations_to_start = self.demonstrations_closed = 0
        #: what the current iteration collected (reset by each ``collect_rollouts``)
        self.stats = IterationStats()

    # -- the episodes in progress ------------------------------------------------------------------
    def start_episodes(
        self, n_envs: int, labeler: Labeler, iteration: int, last_obs: np.ndarray | dict[str, np.ndarray] | None = None
    ) -> None:
        """Open one episode per env, labelled with ``labeler = (label_steps, settled_steps)``.

        Episodes still open (from an earlier ``learn``) are closed as truncated first: the env is
        about to be reset, and what they hold is kept.

        :param n_envs: number of envs
        :param labeler: the algorithm's ``label_steps`` and ``settled_steps``
        :param iteration: the iteration number stored with the rows of the episodes closed here
        :param last_obs: the VecEnv's current observations (SB3's ``_last_obs``): the final
            observations of the episodes closed here
        """
        self._labeler = labeler
        self.close_open_episodes(iteration, last_obs)
        self.episodes = [OpenEpisode() for _ in range(n_envs)]

    def close_open_episodes(
        self, iteration: int, last_obs: np.ndarray | dict[str, np.ndarray] | None = None
    ) -> list[ClosedEpisode]:
        """Close every open episode that has steps as truncated (the env is reset before its next
        step), writing all its rows. Returns the episodes closed.

        :param iteration: the iteration number stored with their rows
        :param last_obs: the VecEnv's current observations: their final observations
        """
        closed = []
        for i, episode in enumerate(self.episodes):
            episode.trim()
            if not episode.actions:
                continue
            if last_obs is not None:
                episode.final_observation = obs_at(last_obs, i)
            if not (episode.terminated[-1] or episode.truncated[-1]):
                episode.truncated[-1] = True  # cut here: the env is reset before its next step
            closed.append(self.close_episode(i, failed=False, iteration=iteration))
        return closed

    def add_step(
        self,
        env_index: int,
        obs: Any,
        info: dict[str, Any],
        action_mask: np.ndarray | None,
        reward: float = math.nan,
        done: bool = False,
    ) -> None:
        """Record one step of env ``env_index`` from the ``InterventionWrapper``'s ``info``.

        The wrapper may leave a step's expert label open: ``info["label_pending"]`` (the label
        may still change; the step is not settled while it is) and ``info["relabel"] = (n,
        actions)`` (the last ``n`` steps, this one included, get ``expert_action = actions[i]``,
        and the executed action too where the expert drove, and are no longer pending). A step
        still pending when its episode closes keeps the label it was given.

        :param env_index: the env
        :param obs: the observation the action was taken in
        :param info: the step's info (``executed_action``, ``learner_action``, ``expert_action``,
            ``intervened``, ``takeover``, ``expert_sample``; on the last step SB3's
            ``terminal_observation`` and ``TimeLimit.truncated``)
        :param action_mask: the available actions in that state, or ``None``
        :param reward: the env's reward for the step (kept for datasets; NaN when not given)
        :param done: the episode ended with this step (terminated, or truncated as
            ``info["TimeLimit.truncated"]`` says)
        """
        episode = self.episodes[env_index]
        self.stats.steps += 1
        self.stats.expert_samples += int(info["expert_sample"])
        self.stats.takeovers += int(info["takeover"])
        self.stats.intervened_steps += int(info["intervened"])
        episode.observations.append(obs)
        episode.actions.append(int(info["executed_action"]))
        episode.learner_actions.append(int(info["learner_action"]))
        episode.expert_actions.append(int(info["expert_action"]))
        episode.intervened.append(bool(info["intervened"]))
        episode.takeovers.append(bool(info["takeover"]))
        episode.pending.append(bool(info.get("label_pending", False)))
        episode.infos.append(info)
        truncated = bool(done and info.get("TimeLimit.truncated", False))
        episode.rewards.append(float(reward))
        episode.terminated.append(bool(done) and not truncated)
        episode.truncated.append(truncated)
        if done:
            episode.final_observation = info.get("terminal_observation")
        if action_mask is not None:
            episode.action_masks.append(action_mask)
        if info.get("relabel") is not None:
            self._relabel(episode, *info["relabel"])

    def _relabel(self, episode: OpenEpisode, n: int, actions: Any) -> None:
        """The wrapper's final expert labels of the episode's last ``n`` steps."""
        labels = np.asarray(actions)
        length = len(episode.actions)
        if not 0 <= int(n) <= length or labels.shape != (int(n),) or not np.issubdtype(labels.dtype, np.integer):
            raise ValueError(
                f"info['relabel'] = ({n!r}, {actions!r}) at step {length - 1}: it must be (n, actions), n steps of "
                f"this episode (0 <= n <= {length}) and an int array of n actions"
            )
        if np.any((labels < 0) | (labels >= self.n_actions)):
            raise ValueError(f"info['relabel'] holds actions outside [0, {self.n_actions}): {labels.tolist()}")
        start = length - int(n)
        if start < episode.written:
            raise ValueError(
                f"info['relabel'] relabels steps {start}..{length - 1}, but steps before {episode.written} were "
                "written already (their labels were settled): mark a step label_pending while its label may change"
            )
        episode.expert_actions[start:] = labels.tolist()
        # where the expert drove, the executed action is its label (a continuous control's projection)
        episode.actions[start:] = [
            label if drove else executed
            for label, drove, executed in zip(
                labels.tolist(), episode.intervened[start:], episode.actions[start:], strict=True
            )
        ]
        episode.pending[start:] = [False] * int(n)

    def settle(self, env_index: int, iteration: int) -> None:
        """Aggregate the rows of env ``env_index``'s open episode whose labels are settled: up to the
        algorithm's ``settled_steps``, or to the first pending step."""
        episode = self.episodes[env_index]
        intervened = np.asarray(episode.intervened, dtype=bool)
        end = self._labeling().settled_steps(intervened)
        # no step before `written` is pending: writing stops at the first one
        pending = np.flatnonzero(episode.pending[episode.written :])
        if len(pending):
            end = min(end, episode.written + int(pending[0]))
        if end > episode.written:  # labelling costs the episode's length: only when rows are written
            self._write(episode, intervened, end, final=False, failed=False, iteration=iteration)

    def close_episode(self, env_index: int, failed: bool, iteration: int) -> ClosedEpisode:
        """Label env ``env_index``'s episode as closed, aggregate its remaining rows, open a new one
        (a demonstration again while demonstrations remain to be started).

        :param env_index: the env
        :param failed: it ended in a failure (the last learner steps are BAD)
        :param iteration: the iteration number stored with the rows
        """
        episode = self.episodes[env_index]
        intervened = np.asarray(episode.intervened, dtype=bool)
        labels = self._write(episode, intervened, len(intervened), final=True, failed=failed, iteration=iteration)
        demonstrate = episode.demonstration and self.demonstrations_to_start > 0
        self.demonstrations_to_start -= int(demonstrate)
        self.demonstrations_closed += int(episode.demonstration)
        self.episodes[env_index] = OpenEpisode(demonstration=demonstrate)
        return ClosedEpisode(labels, episode.infos, failed, episode.demonstration)

    def start_demonstrations(self, n_episodes: int) -> list[int]:
        """Make the next episodes of the first ``n_episodes`` envs expert demonstrations (when
        there are fewer envs, the first to close one starts the next). Returns those envs.

        :param n_episodes: demonstration episodes, in all
        """
        demonstrating = np.arange(len(self.episodes)) < n_episodes
        for episode, flag in zip(self.episodes, demonstrating, strict=True):
            episode.demonstration = bool(flag)
        self.demonstrations_to_start = n_episodes - int(demonstrating.sum())
        self.demonstrations_closed = 0
        return np.flatnonzero(demonstrating).tolist()

    def demonstrating(self, env_index: int) -> bool:
        """Whether env ``env_index``'s open episode is a demonstration."""
        return self.episodes[env_index].demonstration

    def _labeling(self) -> Labeler:
        if self._labeler is None:
            raise RuntimeError("InterventionBuffer.start_episodes(...) must be called before steps are added")
        return self._labeler

    def _write(
        self, episode: OpenEpisode, intervened: np.ndarray, end: int, final: bool, failed: bool, iteration: int
    ) -> np.ndarray:
        """Label an episode and aggregate its rows not yet written, up to ``end`` (all of them when
        it closed). Returns the episode's labels.

        :param intervened: the episode's ``intervened`` flags, as an array
        """
        labeler = self._labeling()
        labels = labeler.label_steps(intervened, failed)
        if episode.demonstration:  # expert data only: no state in it was judged bad
            labels[:] = INTERVENTION
        # a closing chunk is written even with no step left: it holds the episode's end
        if not (end > episode.written or (final and episode.actions)):
            return labels
        first = episode.written
        steps = np.arange(first, end)

        def window(values: list[Any], dtype: Any) -> np.ndarray:
            """Rows ``[first, end)`` of one of the episode's lists: converting the whole list at
            every settled step would cost the episode's length per env step."""
            return np.asarray(values[first:end], dtype=dtype)

        row_labels = labels[steps]
        executed = window(episode.actions, np.int64)
        learner = window(episode.learner_actions, np.int64)
        n_steps = len(steps)
        if labeler.rejected_bad and not episode.demonstration:
            takeover = intervened[steps] & ~(intervened[steps - 1] & (steps > 0))
            rejected = steps[takeover & (learner != executed)]
            steps = np.concatenate([steps, rejected])  # one more row per rejected proposal
            row_labels = np.concatenate([row_labels, np.full(len(rejected), BAD, dtype=np.uint8)])
            executed = np.concatenate([executed, learner[rejected - first]])
        rows = steps - first  # the rows' indices in the windows
        if episode.id is None:
            episode.id = self._new_episode_id()
        part = EpisodePart(
            steps=steps,
            rewards=window(episode.rewards, np.float64)[rows],
            terminated=window(episode.terminated, bool)[rows],
            truncated=window(episode.truncated, bool)[rows],
            intervened=intervened[steps],
            takeover=window(episode.takeovers, bool)[rows],
            rejected=np.arange(len(steps)) >= n_steps,
            episode=episode.id,
            closed=final,
            demonstration=episode.demonstration,
            final_observation=episode.final_observation if final else None,
        )
        self._add_rows(
            stack_obs([episode.observations[t] for t in steps]) if len(steps) else self._no_observations(),
            executed,
            learner[rows],
            window(episode.expert_actions, np.int64)[rows],
            row_labels,
            iteration=iteration,
            action_masks=self._masks_of(episode, steps),
            part=part,
        )
        episode.written = end
        return labels

    def _masks_of(self, episode: OpenEpisode, steps: np.ndarray) -> np.ndarray | None:
        if not episode.action_masks:
            return None
        if not len(steps):
            return np.zeros((0, self.n_actions), dtype=bool)
        return np.stack([episode.action_masks[t] for t in steps])

    def _no_observations(self) -> np.ndarray | dict[str, np.ndarray]:
        """Zero rows of observations (a closing chunk whose steps were all written before)."""
        return join_observations({name: self._empty(name) for name in self.obs_fields})

    def _new_episode_id(self) -> int:
        """The next episode id, unique in the buffer and, given under its lock, in the data folder."""
        if self.data is not None:
            try:
                self._hold()
            except (OSError, DataDirError) as error:  # the chunk's write will fail too, and be kept
                self._write_error = error
        self.next_episode += 1
        return self.next_episode - 1

    def add_demonstrations(self, demonstrations: list[Demonstration], iteration: int) -> int:
        """Write expert demonstrations (from a dataset: :func:`~sb3_eil.common.datasets.demonstrations_of`)
        as an expert demonstration of a live episode is written: every step labelled INTERVENTION,
        executed, learner and expert action all the expert's (a dataset has no learner proposal),
        the steps counted as expert samples of the current iteration. Returns the rows written.

        :param demonstrations: the episodes, checked against the buffer's spaces
        :param iteration: the iteration number stored with the rows
        """
        rows = 0
        for demo in demonstrations:
            n = len(demo.actions)
            if self.masked and demo.action_masks is None:
                raise ValueError(
                    "this env has action masks, the demonstration has none: give each episode's masks "
                    "(Demonstration(action_masks=...), or infos['action_mask'] in a Minari dataset)"
                )
            actions = np.asarray(demo.actions, dtype=np.int64)
            labels = np.full(n, INTERVENTION, dtype=np.uint8)
            # a new closed episode of expert rows, with the data's rewards, end flags and final observation
            part = replace(
                self._plain_part(labels),
                rewards=np.asarray(demo.rewards, dtype=np.float64),
                terminated=np.asarray(demo.terminated, dtype=bool),
                truncated=np.asarray(demo.truncated, dtype=bool),
                demonstration=True,
                final_observation=demo.final_observation,
            )
            self._add_rows(
                demo.observations, actions, actions, actions, labels, iteration, demo.action_masks, part=part
            )
            self.stats.expert_samples += n
            rows += n
        return rows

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
        part: EpisodePart | None = None,
    ) -> None:
        """Append the labelled steps of one episode (or of its settled part).

        Rows whose label is 0 (steps the algorithm does not use) are not kept here; with a
        ``data_dir`` they are written to the chunk with the others, and ``part``'s fields.

        :param observations: the rows' observations (arrays, or dicts of arrays)
        :param actions: the executed actions
        :param learner_actions: the learner's proposals
        :param expert_actions: the expert's actions (its labels)
        :param labels: label bits per row (0: not trained on)
        :param iteration: the iteration number stored with the rows
        :param action_masks: the available actions per row, or ``None``
        :param part: what a dataset needs besides (default: a new closed episode of these rows,
            its steps in order, rewards unknown (NaN), no end flag, the expert driving the
            INTERVENTION rows)
        :raises DataDirError: when the chunk could not be written (:meth:`check_written`)
        """
        self._add_rows(observations, actions, learner_actions, expert_actions, labels, iteration, action_masks, part)
        self.check_written()

    def _add_rows(
        self,
        observations: np.ndarray | dict[str, np.ndarray],
        actions: np.ndarray,
        learner_actions: np.ndarray,
        expert_actions: np.ndarray,
        labels: np.ndarray,
        iteration: int,
        action_masks: np.ndarray | None = None,
        part: EpisodePart | None = None,
    ) -> None:
        """:meth:`add_episode`, a failed write kept for :meth:`check_written` (never raised here)."""
        labels = np.asarray(labels, dtype=np.uint8)
        obs = split_observations(observations)
        rows = {name: np.asarray(obs[name], dtype=space.dtype) for name, space in self.obs_fields.items()}
        given = {"actions": actions, "learner_actions": learner_actions, "expert_actions": expert_actions}
        rows |= {name: np.asarray(value, dtype=ROW_DTYPES[name]) for name, value in given.items()}
        rows["labels"] = labels
        rows["iterations"] = np.full(len(labels), iteration, dtype=np.int32)
        if action_masks is not None:
            rows["action_masks"] = np.asarray(action_masks, dtype=bool)
        self._append(self._trained(rows))
        if self.data is not None:
            self.unwritten.append(rows | self._dataset_fields(part or self._plain_part(labels), observations))
            self._flush()

    # -- the data folder -----------------------------------------------------------------------------
    def _hold(self) -> int:
        """Hold the data folder's lock; on taking it, read the chunks other writers added since."""
        data = self.data
        if data is None or data.locked:
            return 0
        data.lock()
        return self._load(data.read_new())

    def _flush(self) -> None:
        """Write the chunks not written yet, in order; a failure is kept for :meth:`check_written`."""
        while self.data is not None and self.unwritten:
            try:
                self._hold()
                self.data.write(self.unwritten[0])
            except (OSError, DataDirError) as error:  # a full disk, a lost lock, another writer
                self._write_error = error
                return
            self.unwritten.pop(0)

    def begin_writing(self) -> int:
        """Become the data folder's writer (``learn`` calls it first): take its lock, read the
        chunks another writer added since it was read, and write the chunks a failure left
        unwritten. Returns the rows read.

        :raises DataDirError: another process writes the folder, or chunks still cannot be written
        """
        read = self._hold()
        self._flush()
        self.check_written()
        return read

    def check_written(self) -> None:
        """Raise when chunks could not be written: they stay queued (their trained rows in memory),
        written first by the next write or :meth:`begin_writing`.

        :raises DataDirError: naming the folder, the rows waiting and the error
        """
        error, self._write_error = self._write_error, None
        if error is None or not self.unwritten or self.data is None:
            return
        rows = sum(len(chunk["labels"]) for chunk in self.unwritten)
        raise DataDirError(
            f"{self.data.path}: {len(self.unwritten)} chunk(s), {rows} rows, could not be written ({error}). They are "
            "kept in memory and written first by the next learn(): fix the cause (free disk space), then call "
            "learn() again; model.save_replay_buffer(path) keeps the trained rows elsewhere. If this process "
            "ends first, they are lost"
        ) from error

    def _plain_part(self, labels: np.ndarray) -> EpisodePart:
        n = len(labels)
        nothing = np.zeros(n, dtype=bool)
        return EpisodePart(
            np.arange(n), np.full(n, np.nan), nothing, nothing, (labels & INTERVENTION) != 0, nothing, nothing,
            episode=self._new_episode_id(), closed=True,
        )  # fmt: skip

    def _dataset_fields(self, part: EpisodePart, observations: Any) -> dict[str, np.ndarray]:
        """A chunk's format-2 fields (:data:`~sb3_eil.common.data_dir.STEP_DTYPES`, ``EPISODE_DTYPES``, final observation)."""
        fields = {name: np.asarray(getattr(part, name), dtype=dtype) for name, dtype in STEP_DTYPES.items()}
        fields |= {name: np.asarray(getattr(part, name), dtype=dtype) for name, dtype in EPISODE_DTYPES.items()}
        finals = None if part.final_observation is None else split_observations(part.final_observation)
        for name, space in self.obs_fields.items():
            shape = (0, *field_shape(space))
            value = None if finals is None else finals[name]
            fields[FINAL + name] = (
                np.zeros(shape, dtype=space.dtype) if value is None else np.asarray(value, dtype=space.dtype)[None]
            )
        return fields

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

    def attach(self, data: DataDir) -> int:
        """Persist every chunk added from now on to a data folder (one ``.npz`` per closed episode),
        after loading the chunks already there: a killed run resumes with everything it had
        closed. Returns the number of rows loaded.

        :param data: the data folder
        """
        self.data = data
        return self._load(data.read())

    def _load(self, chunks: list[Chunk]) -> int:
        """Append the trained rows of chunks read back (their labels cut to ``kept_labels``); returns them."""
        before = self.pos
        for chunk in chunks:
            self._append(self._trained(self.restrict(chunk.rows)))
            if chunk.version >= 2:
                self.next_episode = max(self.next_episode, int(chunk.rows["episode"]) + 1)
            self.episodes_read += chunk.version == 1 or bool(chunk.rows["closed"])
        return self.pos - before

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
        """Cut the labels of the stored rows to ``bits`` from now on (rows left with none are
        dropped), as the algorithm that trains on them keeps them. Returns the rows relabelled.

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
            space = self.obs_fields[name]
            return np.zeros((0, *field_shape(space)), dtype=space.dtype)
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
        """One field's rows at ``indices`` (an index array, or a slice of rows), as a new array;
        a slice inside one full block is a view (full blocks never move; do not write to it)."""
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
        """Yield ``(samples, N / len(batch))`` from all rows (or one iteration's), as SB3's
        ``RolloutBuffer.get(batch_size)``: ``n_epochs`` passes of shuffled batches, else
        ``gradient_steps`` uniform batches; when all rows fit in one batch, full-batch descent
        (the exact objective at every step).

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
        """All rows (or one iteration's) in order, a bounded part at a time: at most ``max_rows``
        rows and an eighth of the data (at least 256 rows), so scoring them holds little memory.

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
        # a buffer pickled by an sb3-eil without these attributes gets their defaults
        defaults: dict[str, Any] = {
            "unwritten": [],
            "_write_error": None,
            "kept_labels": ALL_LABELS,
            "relabelled": 0,
            "episodes_read": 0,
        }
        self.__dict__.update(defaults | state)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        # only the filled rows are written (views: pickling copies nothing more)
        state["_blocks"] = {name: self._filled_blocks(name) for name in self._blocks}
        # a saved buffer is detached: a model that loads it never writes into this data_dir
        state["data"] = None
        state["unwritten"], state["_write_error"] = [], None
        state["episodes"] = []
        state["_labeler"] = None
        state["stats"] = IterationStats()
        return state

    def save(self, path: str | os.PathLike) -> Path:
        """Pickle to ``path`` atomically (temporary file, then rename): a crash never leaves half a file."""
        return atomic_pickle(self, path)


def _row_bytes(blocks: list[np.ndarray]) -> int:
    return blocks[0].itemsize * int(np.prod(blocks[0].shape[1:], dtype=np.int64)) if blocks else 0
