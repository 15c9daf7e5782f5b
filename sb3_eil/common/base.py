"""``InterventionAlgorithm``: the one collect -> label -> aggregate -> fit loop of Algorithm 1.

EIL, HG-DAgger, DAgger and BC differ only in who controls the car (the wrapper mode) and in
which labels they keep from an episode; they share this loop, the buffer, the policy class and
the objective, so that comparisons between them are fair::

    demonstrate n_demo_episodes expert episodes; fit            (section 5.1: one example each)
    for each iteration:
        execute the learner; the expert takes over when the gate fires
        label each closed episode (GOOD / BAD / INTERVENTION) and aggregate its rows
        fit on all aggregated data (Follow-the-Leader)
        validate the new iterate
    return the best iterate on validation                        (Algorithm 1, last line)
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import os
import pickle
import warnings
from dataclasses import dataclass, field
from difflib import get_close_matches
from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import (
    GymEnv,
    MaybeCallback,
    RolloutReturn,
    Schedule,
    TrainFreq,
    TrainFrequencyUnit,
)
from stable_baselines3.common.utils import configure_logger, should_collect_more_steps
from stable_baselines3.common.vec_env import VecEnv

from sb3_eil.common.buffers import InterventionBuffer, InterventionSamples, atomic_pickle, stack_obs
from sb3_eil.common.env_util import check_action_space, default_policy, intervention_env, split_policy_and_env
from sb3_eil.common.evaluation import ValidationSet, collect_validation_set
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION, label_all
from sb3_eil.common.losses import ClassificationLoss, Objective, objective
from sb3_eil.common.policies import ActionFeaturePolicy, CnnPolicy, LinearPolicy, MlpPolicy, MultiInputPolicy, QPolicy
from sb3_eil.wrappers.intervention import InterventionWrapper

SelfInterventionAlgorithm = TypeVar("SelfInterventionAlgorithm", bound="InterventionAlgorithm")


@dataclass
class OpenEpisode:
    """One env's episode in progress: its steps wait here until their labels are settled."""

    observations: list[Any] = field(default_factory=list)
    actions: list[int] = field(default_factory=list)
    learner_actions: list[int] = field(default_factory=list)
    expert_actions: list[int] = field(default_factory=list)
    intervened: list[bool] = field(default_factory=list)
    demonstration: list[bool] = field(default_factory=list)
    action_masks: list[np.ndarray] = field(default_factory=list)
    infos: list[dict[str, Any]] = field(default_factory=list)
    written: int = 0


@dataclass
class ClosedEpisode:
    """An episode closed in the current iteration, for callbacks and figures (e.g. Fig. 3)."""

    env_index: int
    labels: np.ndarray
    infos: list[dict[str, Any]]
    failed: bool


@dataclass
class IterationStats:
    """What one iteration collected (logged under ``rollout/``)."""

    steps: int = 0
    expert_samples: int = 0
    interventions: int = 0
    intervened_steps: int = 0
    episodes: int = 0


class InterventionAlgorithm(OffPolicyAlgorithm):
    """The shared loop of EIL, HG-DAgger, DAgger and BC (see the module docstring).

    :param policy: policy class or alias (``MlpPolicy``, ``CnnPolicy``, ``MultiInputPolicy``,
        ``LinearPolicy``, ``ActionFeaturePolicy``); or the env, when given as the first argument
    :param env: an env wrapped in ``InterventionWrapper`` (or a VecEnv of them), a bare env or an
        env id with a default expert (``make_expert``); ``None`` only when loading
    :param learning_rate: the refit's learning rate (constant or schedule)
    :param batch_size: minibatch size of the refit (the whole data when it is smaller)
    :param gradient_steps: gradient steps per refit (``-1``: as many as env steps collected in the
        iteration, as SB3's off-policy algorithms)
    :param n_epochs: if set, passes over the training data per refit instead of ``gradient_steps``
    :param train_freq: one iteration = this many closed episodes, counted across all envs; or
        ``(n, "step")`` for ``n`` vectorised steps
    :param n_demo_episodes: expert episodes demonstrated before the first iteration (the paper
        gives every algorithm one)
    :param initial_parameters: the policy's starting weights, a ``state_dict`` or a flat vector of
        its trainable parameters (the paper starts every algorithm from the same bad weights)
    :param reinit: refit from ``initial_parameters`` (or the first weights) each time instead of
        warm-starting from the current ones
    :param online: refit after every env step, on the data whose labels are settled (the
        paper's fully online setting); implies ``train_freq=(1, "step")``
    :param aggregate: fit on all aggregated data (Follow-the-Leader); ``False``: on the newest
        iteration only (online gradient descent). All data is kept either way
    :param margin: the hinge margin ``m``
    :param classification_loss: ``"hinge"`` (the paper's ranking hinge) or ``"cross_entropy"``
    :param l2: weight of an L2 penalty on the parameters (keeps the refit strongly convex)
    :param keep_best: restore the iterate with the lowest validation suboptimality at the end
        of ``learn()`` (Algorithm 1, last line)
    :param validation_set: ``D_T``: a ``ValidationSet``, or a number of seeded expert episodes to
        collect it from (when the expert has a cost), or ``None``
    :param validation_seed: seed of the first validation episode
    :param label_failures: a termination that is not a success labels the last ``alpha_l``
        learner steps BAD, as if the expert had taken over
    :param data_dir: a folder where every closed episode's labelled rows are written as they
        close (atomically); the rows already there are loaded, so a killed run resumes with
        everything it had closed
    :param policy_kwargs: keyword arguments of the policy
    :param tensorboard_log: TensorBoard log folder
    :param verbose: 0 silent, 1 iteration summaries, 2 debug
    :param seed: random seed
    :param device: torch device
    :param _init_setup_model: build the networks now (SB3's ``load`` passes ``False``)
    """

    policy_aliases: ClassVar[dict[str, type[QPolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
        "LinearPolicy": LinearPolicy,
        "ActionFeaturePolicy": ActionFeaturePolicy,
    }
    policy: QPolicy
    replay_buffer: InterventionBuffer

    #: the InterventionWrapper mode this algorithm learns in
    wrapper_mode: ClassVar[str] = "gated"
    #: iterations run by ``learn()`` with no budget (the paper's Table 2)
    default_iterations: ClassVar[int] = 24
    # the objective's weights; EIL exposes them as hyperparameters
    lam: float = 1.0
    bound: float = 0.0

    def __init__(
        self,
        policy: str | type[QPolicy] | GymEnv | None = None,
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = 1e-2,
        batch_size: int = 256,
        gradient_steps: int = 100,
        n_epochs: int | None = None,
        train_freq: int | tuple[int, str] = 1,
        n_demo_episodes: int = 1,
        initial_parameters: dict[str, th.Tensor] | np.ndarray | list[float] | None = None,
        reinit: bool = False,
        online: bool = False,
        aggregate: bool = True,
        margin: float = 1.0,
        classification_loss: ClassificationLoss = "hinge",
        l2: float = 0.0,
        keep_best: bool = True,
        validation_set: ValidationSet | int | None = 3,
        validation_seed: int = 10_000,
        label_failures: bool = True,
        data_dir: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
        **unknown: Any,
    ) -> None:
        if unknown:
            self._reject_unknown(unknown)
        policy, env = split_policy_and_env(policy, env, self.policy_aliases)
        if env is not None:
            env = intervention_env(env)
            check_action_space(env.action_space, type(self).__name__)
        if policy is None:
            if env is None:
                raise ValueError(f"{type(self).__name__} needs an env (or a policy and an env)")
            metadata = env.get_attr("metadata")[0] if isinstance(env, VecEnv) else env.metadata
            policy = default_policy(env.observation_space, metadata or {})
        if classification_loss not in ("hinge", "cross_entropy"):
            raise ValueError(f"classification_loss={classification_loss!r} is unknown: use 'hinge' or 'cross_entropy'")
        if online:
            train_freq = (1, "step")
        elif isinstance(train_freq, int):
            train_freq = (train_freq, "episode")
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate,
            buffer_size=0,
            learning_starts=0,
            batch_size=batch_size,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            replay_buffer_class=InterventionBuffer,
            policy_kwargs=policy_kwargs,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=True,
            seed=seed,
            sde_support=False,
            supported_action_spaces=(gym.spaces.Discrete,),
        )
        self.n_epochs = n_epochs
        self.n_demo_episodes = n_demo_episodes
        self.initial_parameters = initial_parameters
        self.reinit = reinit
        self.online = online
        self.aggregate = aggregate
        self.margin = margin
        self.classification_loss = classification_loss
        self.l2 = l2
        self.keep_best = keep_best
        # an int is a setting (saved); a ValidationSet is data (kept out of the zip)
        self.validation_set = None if isinstance(validation_set, ValidationSet) else validation_set
        self.validation_seed = validation_seed
        self.label_failures = label_failures
        self.data_dir = data_dir
        # progress, saved with the model
        self.expert_samples = 0
        self.n_refits = 0
        self.history: list[dict[str, Any]] = []
        # run-time state, not saved
        self._validation: ValidationSet | None = validation_set if isinstance(validation_set, ValidationSet) else None
        self._best: tuple[float, dict[str, th.Tensor]] | None = None
        self._open: list[OpenEpisode] = []
        self._demonstrating = False
        self._stats = IterationStats()
        #: the episodes closed in the current iteration (labels and step infos), for callbacks
        self.closed_episodes: list[ClosedEpisode] = []
        if _init_setup_model:
            self._setup_model()

    # -- setup -------------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        super()._setup_model()
        if self.data_dir is not None:
            resumed = self.replay_buffer.attach(self.data_dir)
            if resumed and self.verbose:
                print(f"resumed {resumed} labelled rows from {self.data_dir}")
        if self.initial_parameters is not None:
            self._set_weights(self.initial_parameters)
        self._first_weights = copy.deepcopy(self.policy.state_dict())

    def _set_weights(self, weights: dict[str, th.Tensor] | np.ndarray | list[float]) -> None:
        if isinstance(weights, dict):
            self.policy.load_state_dict(weights)
            return
        vector = th.as_tensor(np.asarray(weights, dtype=np.float32).ravel(), device=self.device)
        n = sum(p.numel() for p in self.trainable_parameters())
        if vector.numel() != n:
            raise ValueError(f"initial_parameters has {vector.numel()} values, the policy has {n} trainable parameters")
        th.nn.utils.vector_to_parameters(vector, self.trainable_parameters())

    def trainable_parameters(self) -> list[th.nn.Parameter]:
        """The policy's parameters the refit changes (a frozen features extractor's are left out)."""
        return [p for p in self.policy.parameters() if p.requires_grad]

    def _reject_unknown(self, unknown: dict[str, Any]) -> None:
        valid = sorted(name for name in _init_parameters(type(self)) if not name.startswith("_"))
        hints = []
        for name in unknown:
            close = get_close_matches(name, valid, n=2)
            hints.append(f"{name!r}" + (f" (did you mean {' or '.join(map(repr, close))}?)" if close else ""))
        raise TypeError(
            f"unknown hyperparameter(s) for {type(self).__name__}: {', '.join(hints)}; valid: {', '.join(valid)}"
        )

    def _excluded_save_params(self) -> list[str]:
        # experts, validation data and env handles stay out of the zip
        return [
            *super()._excluded_save_params(),
            "initial_parameters",
            "_validation",
            "_best",
            "_open",
            "_first_weights",
            "_stats",
            "closed_episodes",
        ]

    # -- the labels each algorithm keeps (overridden by EIL and HG-DAgger) ---------------------------
    def label_steps(self, intervened: np.ndarray, failed: bool) -> np.ndarray:
        """Label bits of one episode's steps; rows labelled 0 are not kept.

        Default (DAgger, BC): the expert labelled every step.
        """
        return label_all(len(intervened))

    def settled_steps(self, intervened: np.ndarray) -> int:
        """How many leading steps of an open episode have final labels (default: all)."""
        return len(intervened)

    def _on_iteration_start(self) -> None:
        """Hook before each iteration's collection (DAgger sets its mixing probability)."""

    # -- Algorithm 1 ---------------------------------------------------------------------------------
    def learn(
        self: SelfInterventionAlgorithm,
        total_timesteps: int | None = None,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
        n_iterations: int | None = None,
    ) -> SelfInterventionAlgorithm:
        """Run Algorithm 1.

        :param total_timesteps: env steps to learn for (all envs together); with neither budget
            given, ``default_iterations`` (24) iterations are run
        :param callback: SB3 callback(s), called at every env step
        :param log_interval: dump the logs every this many iterations
        :param tb_log_name: TensorBoard run name (default: the algorithm's name)
        :param reset_num_timesteps: start the step count (and TensorBoard run) anew
        :param progress_bar: show SB3's progress bar (tqdm / rich) over env steps
        :param n_iterations: iterations to run (after the demonstration)
        :return: the trained model
        """
        if total_timesteps is None and n_iterations is None:
            n_iterations = self.default_iterations
        budget = total_timesteps if total_timesteps is not None else self._estimated_steps(n_iterations or 0)
        if reset_num_timesteps or not self._open:
            # the env is about to be reset: keep what the unfinished episodes hold, as truncated
            for episode in self._open:
                self._flush(episode, final=True)
            self._open = [OpenEpisode() for _ in range(self.env.num_envs)]
        total_timesteps, callback = self._setup_learn(
            budget, callback, reset_num_timesteps, tb_log_name or type(self).__name__, progress_bar
        )
        callback.on_training_start(locals(), globals())

        self._validation = self._validation or self._collect_validation_set()
        self._validate()  # theta_1 is a candidate too
        if self.n_refits == 0 and self.replay_buffer.size() > 0:  # resumed data: fit it first
            self.train(self.gradient_steps if self.gradient_steps >= 0 else self.replay_buffer.size(), self.batch_size)
            self._validate()
        demonstrate = self.n_refits == 0 and self.n_demo_episodes > 0
        if demonstrate and not self._iterate(callback, self._demo_freq(), log_interval, demonstration=True):
            return self._finish(callback)

        iterations = 0
        while (self.num_timesteps < total_timesteps) if n_iterations is None else (iterations < n_iterations):
            step_budget = total_timesteps if n_iterations is None else None
            if not self._iterate(callback, self.train_freq, log_interval, total_timesteps=step_budget):
                break
            iterations += 1
        return self._finish(callback)

    def _iterate(
        self,
        callback: BaseCallback,
        train_freq: TrainFreq,
        log_interval: int,
        demonstration: bool = False,
        total_timesteps: int | None = None,
    ) -> bool:
        """One iteration: collect, label and aggregate, refit, validate, log. False to stop."""
        self._demonstrating = demonstration
        self.env.env_method("set_mode", "expert" if demonstration else self.wrapper_mode)
        if not demonstration:
            self._on_iteration_start()
        rollout = self.collect_rollouts(
            self.env, callback, train_freq, self.replay_buffer, total_timesteps=total_timesteps
        )
        if not rollout.continue_training:
            return False
        self.train(self.gradient_steps if self.gradient_steps >= 0 else rollout.episode_timesteps, self.batch_size)
        suboptimality = self._validate()
        self._log_iteration(suboptimality, demonstration, log_interval)
        return True

    def collect_rollouts(  # type: ignore[override]
        self,
        env: VecEnv,
        callback: BaseCallback,
        train_freq: TrainFreq,
        replay_buffer: InterventionBuffer,
        action_noise: None = None,
        learning_starts: int = 0,
        log_interval: int | None = None,
        total_timesteps: int | None = None,
    ) -> RolloutReturn:
        """Execute the greedy learner (the expert may take over), label closed episodes, aggregate.

        :param env: the VecEnv of ``InterventionWrapper`` envs
        :param callback: called at every step
        :param train_freq: how many episodes (counted across envs) or steps to collect
        :param replay_buffer: where the labelled rows go
        :param action_noise: unused (the learner is greedy)
        :param learning_starts: unused (no random warm-up)
        :param log_interval: unused (logs are dumped per iteration)
        :param total_timesteps: stop early when the step budget is reached
        """
        self.policy.set_training_mode(False)
        self._stats = stats = IterationStats()
        self.closed_episodes = []
        masked = env.has_attr("action_masks")
        settle_each_step = train_freq.unit == TrainFrequencyUnit.STEP
        callback.on_rollout_start()
        while should_collect_more_steps(train_freq, stats.steps // env.num_envs, stats.episodes):
            masks = np.stack(env.env_method("action_masks")) if masked else None
            actions, _ = self.predict(self._last_obs, deterministic=True, action_masks=masks)
            new_obs, _, dones, infos = env.step(actions)
            self.num_timesteps += env.num_envs
            stats.steps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return RolloutReturn(stats.steps, stats.episodes, continue_training=False)
            self._update_info_buffer(infos, dones)
            self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
            for i, info in enumerate(infos):
                self._record_step(i, self._obs_of(i), info, None if masks is None else masks[i])
                if dones[i]:
                    failed = (
                        self.label_failures
                        and not info.get("TimeLimit.truncated", False)
                        and not info.get("is_success", False)
                    )
                    labels = self._flush(self._open[i], final=True, failed=failed)
                    self.closed_episodes.append(ClosedEpisode(i, labels, self._open[i].infos, failed))
                    self._open[i] = OpenEpisode()
                    stats.episodes += 1
                    self._episode_num += 1
                elif settle_each_step:
                    self._flush(self._open[i], final=False)
            self._last_obs = new_obs  # type: ignore[assignment]
            if self.online and not self._demonstrating:
                self.train(max(self.gradient_steps, 1), self.batch_size)
            if total_timesteps is not None and self.num_timesteps >= total_timesteps:
                break
        callback.on_rollout_end()
        return RolloutReturn(stats.steps, stats.episodes, continue_training=True)

    def _obs_of(self, i: int) -> Any:
        if isinstance(self._last_obs, dict):
            return {key: value[i] for key, value in self._last_obs.items()}
        return self._last_obs[i]  # type: ignore[index]

    def _record_step(self, i: int, obs: Any, info: dict[str, Any], mask: np.ndarray | None) -> None:
        episode = self._open[i]
        episode.observations.append(obs)
        episode.actions.append(int(info["executed_action"]))
        episode.learner_actions.append(int(info["learner_action"]))
        episode.expert_actions.append(int(info["expert_action"]))
        episode.intervened.append(bool(info["intervened"]))
        episode.demonstration.append(self._demonstrating)
        episode.infos.append(info)
        if mask is not None:
            episode.action_masks.append(mask)
        stats = self._stats
        stats.expert_samples += int(info["expert_sample"])
        stats.interventions += int(info["takeover"])
        stats.intervened_steps += int(info["intervened"])
        self.expert_samples += int(info["expert_sample"])

    def _flush(self, episode: OpenEpisode, final: bool, failed: bool = False) -> np.ndarray:
        """Label an episode and aggregate its rows not yet written (all of them when it closed,
        else those whose labels are settled). Returns the episode's labels."""
        intervened = np.asarray(episode.intervened, dtype=bool)
        end = len(intervened) if final else self.settled_steps(intervened)
        labels = self.label_steps(intervened, failed)
        # demonstrations are expert data only: no state in them was judged bad
        labels[np.asarray(episode.demonstration, dtype=bool)] = INTERVENTION
        if end <= episode.written:
            return labels
        rows = slice(episode.written, end)
        self.replay_buffer.add_episode(
            stack_obs(episode.observations[rows]),
            np.asarray(episode.actions[rows]),
            np.asarray(episode.learner_actions[rows]),
            np.asarray(episode.expert_actions[rows]),
            labels[rows],
            iteration=self.n_refits,
            action_masks=np.stack(episode.action_masks[rows]) if episode.action_masks else None,
        )
        episode.written = end
        return labels

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        """Refit (Follow-the-Leader): minimise eq. (14) on all aggregated data, or on the newest
        iteration's when ``aggregate=False``.

        :param gradient_steps: minibatch steps (ignored when ``n_epochs`` is set)
        :param batch_size: minibatch size; the whole data when it is smaller
        """
        if not hasattr(self, "_logger"):  # a refit outside learn(), e.g. on loaded data
            self.set_logger(configure_logger(self.verbose, None, "", reset_num_timesteps=False))
        buffer = self.replay_buffer
        rows = buffer.rows(None if self.aggregate else self.n_refits)
        if self.reinit:
            self.policy.load_state_dict(self._first_weights)
            self.policy.optimizer = self.policy.optimizer_class(
                self.policy.parameters(), lr=self.lr_schedule(1), **self.policy.optimizer_kwargs
            )
        self._update_learning_rate(self.policy.optimizer)
        counts = self._label_counts(rows)
        self.policy.set_training_mode(True)
        n_updates = 0
        for batch, scale in self._minibatches(rows, gradient_steps, batch_size):
            result = self._objective(batch, counts, scale)
            loss = (
                result.loss + self.l2 * sum((p**2).sum() for p in self.trainable_parameters())
                if self.l2
                else result.loss
            )
            self.policy.optimizer.zero_grad()
            loss.backward()
            self.policy.optimizer.step()
            n_updates += 1
        self.policy.set_training_mode(False)
        self.n_refits += 1
        self._n_updates += n_updates

        final = self.evaluate_objective(rows)
        self.logger.record("train/loss", final.loss.item())
        self.logger.record("train/loss_bounds", final.bounds.item())
        self.logger.record("train/loss_classification", final.classification.item())
        self.logger.record("train/n_good", counts["good"])
        self.logger.record("train/n_bad", counts["bad"])
        self.logger.record("train/n_intervention", counts["intervention"])
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")

    def _minibatches(self, rows: np.ndarray, gradient_steps: int, batch_size: int):
        """Yield ``(samples, N / len(batch))``: epochs of shuffled batches, or random batches."""
        n = len(rows)
        if n == 0:
            return
        buffer = self.replay_buffer
        if n <= batch_size:  # full-batch descent: the exact objective at every step
            everything = buffer.samples(rows)
            steps = self.n_epochs if self.n_epochs is not None else gradient_steps
            for _ in range(steps):
                yield everything, 1.0
            return
        if self.n_epochs is not None:
            for _ in range(self.n_epochs):
                order = rows[np.random.permutation(n)]
                for start in range(0, n, batch_size):
                    batch = order[start : start + batch_size]
                    yield buffer.samples(batch), n / len(batch)
            return
        for _ in range(gradient_steps):
            yield buffer.samples(rows[np.random.randint(0, n, size=batch_size)]), n / batch_size

    def _label_counts(self, rows: np.ndarray) -> dict[str, int]:
        labels = self.replay_buffer.array("labels")[rows]
        return {
            "good": int(np.count_nonzero(labels & GOOD)),
            "bad": int(np.count_nonzero(labels & BAD)),
            "intervention": int(np.count_nonzero(labels & INTERVENTION)),
        }

    def _objective(self, batch: InterventionSamples, counts: dict[str, int], scale: float) -> Objective:
        return objective(
            self.policy(batch.observations),
            batch.actions,
            batch.expert_actions,
            batch.labels,
            n_bounds=counts["good"] + counts["bad"],
            n_intervention=counts["intervention"],
            lam=self.lam,
            bound=self.bound,
            margin=self.margin,
            classification_loss=self.classification_loss,
            action_masks=batch.action_masks,
            scale=scale,
        )

    def evaluate_objective(self, rows: np.ndarray | None = None, chunk: int = 8192) -> Objective:
        """The exact value of eq. (14) on the given rows (default: all aggregated data)."""
        rows = self.replay_buffer.rows() if rows is None else rows
        counts = self._label_counts(rows)
        total = Objective(th.zeros(()), th.zeros(()), th.zeros(()))
        contiguous = len(rows) > 0 and rows[-1] - rows[0] + 1 == len(rows)
        with th.no_grad():
            for start in range(0, len(rows), chunk):
                part_rows = rows[start : start + chunk]
                index = slice(part_rows[0], part_rows[-1] + 1) if contiguous else part_rows
                part = self._objective(self.replay_buffer.samples(index), counts, 1.0)
                total = Objective(*(a + b.cpu() for a, b in zip(total, part, strict=True)))
        return total

    # -- validation ----------------------------------------------------------------------------------
    def _collect_validation_set(self) -> ValidationSet | None:
        """``D_T`` from seeded expert rollouts on a fresh copy of the env (not counted as samples)."""
        if not isinstance(self.validation_set, int) or self.validation_set <= 0:
            return None
        try:
            expert, expert_obs, spec = (
                self.env.get_attr(name, indices=[0])[0] for name in ("expert", "expert_obs", "spec")
            )
        except (AttributeError, TypeError, pickle.PicklingError) as error:  # a subprocess env's expert may not pickle
            warnings.warn(f"no validation set: cannot read the env's expert ({error}); pass validation_set=...")
            return None
        if not expert.has_cost:
            return None
        if spec is None:
            warnings.warn("no validation set: the env has no spec to build a fresh copy from; pass validation_set=...")
            return None
        # the env as it was before the InterventionWrapper, less SB3's Monitor (it changes no
        # observation, and cannot be rebuilt from a spec)
        names = [w.name for w in spec.additional_wrappers]
        inner = names.index(InterventionWrapper.__name__) if InterventionWrapper.__name__ in names else len(names)
        wrappers = tuple(w for w in spec.additional_wrappers[:inner] if w.name != Monitor.__name__)
        try:
            fresh = gym.make(dataclasses.replace(spec, additional_wrappers=wrappers))
        except (ValueError, gym.error.Error) as error:
            warnings.warn(f"no validation set: cannot rebuild the env from its spec ({error}); pass validation_set=...")
            return None
        try:
            return collect_validation_set(fresh, expert, self.validation_set, self.validation_seed, expert_obs)
        finally:
            fresh.close()

    def validation_suboptimality(self) -> float | None:
        """``mean over D_T of Q_E(s, pi(s)) - Q_E(s, pi_E(s))`` for the current policy (None without ``D_T``)."""
        if self._validation is None:
            return None
        actions, _ = self.policy.predict(self._validation.observations, action_masks=self._validation.action_masks)
        return self._validation.suboptimality(actions)

    def _validate(self) -> float | None:
        """Score the current iterate; on a tie the later (fitted on more data) is kept."""
        suboptimality = self.validation_suboptimality()
        if suboptimality is not None and self.keep_best and (self._best is None or suboptimality <= self._best[0]):
            self._best = (suboptimality, copy.deepcopy(self.policy.state_dict()))
        return suboptimality

    def _finish(self: SelfInterventionAlgorithm, callback: BaseCallback) -> SelfInterventionAlgorithm:
        if self.keep_best and self._best is not None:
            self.policy.load_state_dict(self._best[1])
        callback.on_training_end()
        return self

    # -- logging -------------------------------------------------------------------------------------
    def _log_iteration(self, suboptimality: float | None, demonstration: bool, log_interval: int) -> None:
        stats = self._stats
        record = {
            "iteration": sum(not h["demonstration"] for h in self.history) + (not demonstration),
            "demonstration": demonstration,
            "steps": stats.steps,
            "expert_samples": self.expert_samples,
            "total_samples": self.num_timesteps,
            "interventions": stats.interventions,
            "intervention_rate": stats.intervened_steps / max(stats.steps, 1),
            "suboptimality": suboptimality,
        }
        self.history.append(record)
        self.logger.record("rollout/expert_samples", self.expert_samples)
        self.logger.record("rollout/total_samples", self.num_timesteps)
        self.logger.record("rollout/interventions", stats.interventions)
        self.logger.record("rollout/intervention_rate", record["intervention_rate"])
        self.logger.record("time/iterations", self.n_refits, exclude="tensorboard")
        if suboptimality is not None:
            self.logger.record("eval/suboptimality", suboptimality)
        if log_interval and self.n_refits % log_interval == 0:
            self.dump_logs()

    def _estimated_steps(self, n_iterations: int) -> int:
        """A step budget for SB3's progress bar and schedules when the budget is in iterations."""
        spec = self.env.get_attr("spec", indices=[0])[0]
        episode = (spec.max_episode_steps if spec is not None else None) or 1000
        per_iteration = self.train_freq.frequency * (
            episode if self.train_freq.unit == TrainFrequencyUnit.EPISODE else self.n_envs
        )
        demo = 0 if self.n_refits else self.n_demo_episodes * episode
        return max(1, demo + n_iterations * per_iteration)

    def _demo_freq(self) -> TrainFreq:
        return TrainFreq(self.n_demo_episodes, TrainFrequencyUnit.EPISODE)

    # -- SB3 API -------------------------------------------------------------------------------------
    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The greedy action ``argmin_a Q(s, a)`` over the available actions.

        :param observation: one observation or a batch
        :param state: unused (no recurrent state)
        :param episode_start: unused
        :param deterministic: unused (the policy is greedy)
        :param action_masks: ``True`` where an action is available (sb3-contrib's convention)
        """
        return self.policy.predict(observation, state, episode_start, deterministic, action_masks=action_masks)

    def save_replay_buffer(self, path: str | os.PathLike) -> None:  # type: ignore[override]
        """Save the aggregated, labelled data (only the filled rows), atomically."""
        atomic_pickle(self.replay_buffer, path)


def _init_parameters(cls: type) -> set[str]:
    """The keyword arguments accepted along a class's ``__init__`` chain, down to this base."""
    names: set[str] = set()
    for klass in cls.__mro__[: cls.__mro__.index(InterventionAlgorithm) + 1]:
        if "__init__" in vars(klass):
            parameters = inspect.signature(klass.__init__).parameters.values()
            names |= {p.name for p in parameters if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
    return names - {"self"}
