"""The episodes in progress, one per env, and their labels.

A step waits in its env's :class:`OpenEpisode` until its label is settled. Then
:meth:`OpenEpisodes.label` labels it with the algorithm's :class:`Labeler` and returns the
rows not aggregated yet as an :class:`EpisodePart`. The algorithm aggregates that part: the
buffer keeps the rows to train on, the data folder all of them.

A step's expert label may also wait on the wrapper. ``label_pending`` in its info holds the
step open, and ``relabel`` gives its final label. An example is a continuous control projected
to a primitive once the takeover ends.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces

from sb3_eil.common.data_dir import ROW_DTYPES, empty_field, join_observations, observation_fields, split_observations
from sb3_eil.common.datasets import Demonstration
from sb3_eil.common.labeling import BAD, INTERVENTION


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


def labelled_rows(
    obs_fields: dict[str, spaces.Space],
    observations: np.ndarray | dict[str, np.ndarray],
    actions: np.ndarray,
    learner_actions: np.ndarray,
    expert_actions: np.ndarray,
    labels: np.ndarray,
    iteration: int,
    action_masks: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Labelled rows as the stored fields and dtypes (:data:`~sb3_eil.common.data_dir.ROW_DTYPES`).

    :param obs_fields: the stored observation fields and their spaces
    :param observations: the rows' observations (arrays, or dicts of arrays)
    :param actions: the executed actions
    :param learner_actions: the learner's proposals
    :param expert_actions: the expert's actions (its labels)
    :param labels: label bits per row (0: not trained on)
    :param iteration: the iteration number stored with the rows
    :param action_masks: the available actions per row, or ``None``
    """
    labels = np.asarray(labels, dtype=np.uint8)
    obs = split_observations(observations)
    rows = {name: np.asarray(obs[name], dtype=space.dtype) for name, space in obs_fields.items()}
    given = {"actions": actions, "learner_actions": learner_actions, "expert_actions": expert_actions}
    rows |= {name: np.asarray(value, dtype=ROW_DTYPES[name]) for name, value in given.items()}
    rows["labels"] = labels
    rows["iterations"] = np.full(len(labels), iteration, dtype=np.int32)
    if action_masks is not None:
        rows["action_masks"] = np.asarray(action_masks, dtype=bool)
    return rows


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
    #: the episode's id in the data (given when its first rows are labelled)
    id: int | None = None
    #: the steps labelled and aggregated so far
    written: int = 0
    #: the labels of its steps, as last labelled
    labels: np.ndarray | None = None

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
    """The labelled rows of one episode, or of its settled part, and what a dataset needs besides.

    The rows are the steps, then the rejected proposals. Each row has the labelled fields, the
    step index, reward, end flags, who drove, and whether it is a rejected proposal. The part has
    the episode id, whether it closes the episode (and its final observation), and whether it is
    a demonstration.
    """

    observations: np.ndarray | dict[str, np.ndarray]
    actions: np.ndarray
    learner_actions: np.ndarray
    expert_actions: np.ndarray
    labels: np.ndarray
    iteration: int
    action_masks: np.ndarray | None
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

    def rows(self, obs_fields: dict[str, spaces.Space]) -> dict[str, np.ndarray]:
        """The labelled rows as stored fields (:func:`labelled_rows`).

        :param obs_fields: the stored observation fields and their spaces
        """
        return labelled_rows(
            obs_fields, self.observations, self.actions, self.learner_actions, self.expert_actions,
            self.labels, self.iteration, self.action_masks,
        )  # fmt: skip


def check_masked(demo: Demonstration, masked: bool | None) -> None:
    """Refuse a demonstration without action masks for rows that have them.

    :param demo: the expert episode
    :param masked: whether the rows it joins carry action masks (``None``: no rows yet)
    """
    if masked and demo.action_masks is None:
        raise ValueError(
            "this env has action masks, the demonstration has none: give each episode's masks "
            "(Demonstration(action_masks=...), or infos['action_mask'] in a Minari dataset)"
        )


def demonstration_part(demo: Demonstration, iteration: int, episode: int) -> EpisodePart:
    """A demonstration from data as a closed episode, every step labelled INTERVENTION.

    A dataset has no learner proposal: the executed, learner and expert actions are all the expert's.

    :param demo: the expert episode
    :param iteration: the iteration number stored with the rows
    :param episode: the episode's id
    """
    actions = np.asarray(demo.actions, dtype=np.int64)
    n = len(actions)
    nothing = np.zeros(n, dtype=bool)
    return EpisodePart(
        demo.observations, actions, actions, actions, np.full(n, INTERVENTION, dtype=np.uint8), iteration,
        demo.action_masks, steps=np.arange(n), rewards=np.asarray(demo.rewards, dtype=np.float64),
        terminated=np.asarray(demo.terminated, dtype=bool), truncated=np.asarray(demo.truncated, dtype=bool),
        intervened=~nothing, takeover=nothing, rejected=nothing, episode=episode, closed=True, demonstration=True,
        final_observation=demo.final_observation,
    )  # fmt: skip


@dataclass
class IterationStats:
    """What one iteration collected (logged under ``rollout/``).

    It counts steps, expert samples, takeovers (events) and intervened steps (the expert drove).
    """

    steps: int = 0
    expert_samples: int = 0
    takeovers: int = 0
    intervened_steps: int = 0

    def count(self, info: dict[str, Any]) -> None:
        """Count one step from the ``InterventionWrapper``'s ``info``."""
        self.steps += 1
        self.expert_samples += int(info["expert_sample"])
        self.takeovers += int(info["takeover"])
        self.intervened_steps += int(info["intervened"])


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


class OpenEpisodes:
    """Each env's episode in progress, labelled by the algorithm's :class:`Labeler`.

    :param observation_space: the observation space
    :param n_actions: the number of discrete actions
    :param new_id: gives the id of a new episode (unique in the data folder)
    """

    def __init__(self, observation_space: spaces.Space, n_actions: int, new_id: Callable[[], int]) -> None:
        self.obs_fields = observation_fields(observation_space)
        self.n_actions = n_actions
        self.new_id = new_id
        self.episodes: list[OpenEpisode] = []
        self._labeler: Labeler | None = None
        #: the demonstration episodes still to start, and those closed so far
        self.demonstrations_to_start = self.demonstrations_closed = 0

    def __len__(self) -> int:
        return len(self.episodes)

    def __getitem__(self, env_index: int) -> OpenEpisode:
        return self.episodes[env_index]

    def start(self, n_envs: int, labeler: Labeler) -> None:
        """Open one new episode per env.

        :param n_envs: the number of envs
        :param labeler: the algorithm's labelling
        """
        self._labeler = labeler
        self.episodes = [OpenEpisode() for _ in range(n_envs)]

    def clear(self) -> None:
        """Forget the open episodes (the next ``learn`` opens new ones)."""
        self.episodes = []

    def cut(self, last_obs: np.ndarray | dict[str, np.ndarray] | None = None) -> list[int]:
        """Mark every open episode that has steps as truncated: the env is reset before its next step.

        Returns the envs whose episodes were cut: they are ready to label and close.

        :param last_obs: the VecEnv's current observations: the final observations
        """
        cut = []
        for i, episode in enumerate(self.episodes):
            episode.trim()
            if not episode.actions:
                continue
            if last_obs is not None:
                episode.final_observation = obs_at(last_obs, i)
            if not (episode.terminated[-1] or episode.truncated[-1]):
                episode.truncated[-1] = True
            cut.append(i)
        return cut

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

        The wrapper may leave a step's expert label open. ``info["label_pending"]`` means the
        label may still change; the step is not settled while it is. ``info["relabel"] = (n,
        actions)`` gives the last ``n`` steps, this one included, ``expert_action =
        actions[i]``. Where the expert drove, the executed action changes too. A step still
        pending when its episode closes keeps the label it was given.

        :param env_index: the env
        :param obs: the observation the action was taken in
        :param info: the step's info (``executed_action``, ``learner_action``, ``expert_action``,
            ``intervened``, ``takeover``; on the last step SB3's ``terminal_observation`` and
            ``TimeLimit.truncated``)
        :param action_mask: the available actions in that state, or ``None``
        :param reward: the env's reward for the step (kept for datasets; NaN when not given)
        :param done: the episode ended with this step (terminated, or truncated as
            ``info["TimeLimit.truncated"]`` says)
        """
        episode = self.episodes[env_index]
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

    def label(self, env_index: int, iteration: int, failed: bool = False, closing: bool = False) -> EpisodePart | None:
        """Label env ``env_index``'s episode; return its rows not aggregated yet, or ``None``.

        An open episode gives its settled rows: up to the algorithm's ``settled_steps``, and
        never past a pending step. A closing one gives all its rows.

        :param env_index: the env
        :param iteration: the iteration number stored with the rows
        :param failed: the episode ended in a failure (its last learner steps are BAD)
        :param closing: the episode has ended
        """
        episode = self.episodes[env_index]
        intervened = np.asarray(episode.intervened, dtype=bool)
        labeler = self._labeling()
        if closing:
            end = len(intervened)
        else:
            end = labeler.settled_steps(intervened)
            # no step before `written` is pending: labelling stops at the first one
            pending = np.flatnonzero(episode.pending[episode.written :])
            if len(pending):
                end = min(end, episode.written + int(pending[0]))
            if end <= episode.written:  # labelling costs the episode's length: only when rows are due
                return None
        labels = labeler.label_steps(intervened, failed)
        if episode.demonstration:  # expert data only: no state in it was judged bad
            labels[:] = INTERVENTION
        episode.labels = labels
        # a closing part is written even with no step left: it holds the episode's end
        if not (end > episode.written or (closing and episode.actions)):
            return None
        part = self._part(episode, intervened, labels, end, closing, iteration)
        episode.written = end
        return part

    def _part(
        self, episode: OpenEpisode, intervened: np.ndarray, labels: np.ndarray, end: int, closing: bool, iteration: int
    ) -> EpisodePart:
        """The rows ``[written, end)`` of an episode, and its rejected proposals when kept."""
        first = episode.written
        steps = np.arange(first, end)

        def window(values: list[Any], dtype: Any) -> np.ndarray:
            """Rows ``[first, end)`` of one of the episode's lists (the whole list would cost its length)."""
            return np.asarray(values[first:end], dtype=dtype)

        row_labels = labels[steps]
        executed = window(episode.actions, np.int64)
        learner = window(episode.learner_actions, np.int64)
        n_steps = len(steps)
        if self._labeling().rejected_bad and not episode.demonstration:
            takeover = intervened[steps] & ~(intervened[steps - 1] & (steps > 0))
            rejected = steps[takeover & (learner != executed)]
            steps = np.concatenate([steps, rejected])  # one more row per rejected proposal
            row_labels = np.concatenate([row_labels, np.full(len(rejected), BAD, dtype=np.uint8)])
            executed = np.concatenate([executed, learner[rejected - first]])
        rows = steps - first  # the rows' indices in the windows
        if episode.id is None:
            episode.id = self.new_id()
        return EpisodePart(
            observations=stack_obs([episode.observations[t] for t in steps]) if len(steps) else self._no_observations(),
            actions=executed,
            learner_actions=learner[rows],
            expert_actions=window(episode.expert_actions, np.int64)[rows],
            labels=row_labels,
            iteration=iteration,
            action_masks=self._masks_of(episode, steps),
            steps=steps,
            rewards=window(episode.rewards, np.float64)[rows],
            terminated=window(episode.terminated, bool)[rows],
            truncated=window(episode.truncated, bool)[rows],
            intervened=intervened[steps],
            takeover=window(episode.takeovers, bool)[rows],
            rejected=np.arange(len(steps)) >= n_steps,
            episode=episode.id,
            closed=closing,
            demonstration=episode.demonstration,
            final_observation=episode.final_observation if closing else None,
        )

    def close(self, env_index: int, failed: bool) -> ClosedEpisode:
        """Close env ``env_index``'s labelled episode and open its next one.

        The next one is a demonstration again while demonstrations remain to be started.

        :param env_index: the env
        :param failed: it ended in a failure
        """
        episode = self.episodes[env_index]
        demonstrate = episode.demonstration and self.demonstrations_to_start > 0
        self.demonstrations_to_start -= int(demonstrate)
        self.demonstrations_closed += int(episode.demonstration)
        self.episodes[env_index] = OpenEpisode(demonstration=demonstrate)
        labels = episode.labels if episode.labels is not None else np.zeros(0, dtype=np.uint8)
        return ClosedEpisode(labels, episode.infos, failed, episode.demonstration)

    def start_demonstrations(self, n_episodes: int) -> list[int]:
        """Make the next episodes of the first ``n_episodes`` envs expert demonstrations; returns those envs.

        With fewer envs than episodes, the first env to close one starts the next.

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
            raise RuntimeError("OpenEpisodes.start(...) must be called before steps are labelled")
        return self._labeler

    def _masks_of(self, episode: OpenEpisode, steps: np.ndarray) -> np.ndarray | None:
        if not episode.action_masks:
            return None
        if not len(steps):
            return np.zeros((0, self.n_actions), dtype=bool)
        return np.stack([episode.action_masks[t] for t in steps])

    def _no_observations(self) -> np.ndarray | dict[str, np.ndarray]:
        """Zero rows of observations (a closing part whose steps were all aggregated before)."""
        return join_observations({name: empty_field(space) for name, space in self.obs_fields.items()})
