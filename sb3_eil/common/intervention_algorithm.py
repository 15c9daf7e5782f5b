"""``InterventionAlgorithm``: the one loop of Algorithm 1, shared by EIL, HG-DAgger, DAgger and BC.

The four differ only in who drives (the wrapper mode) and in which labels they keep. They share
this loop, the buffer, the policy class and the objective, so comparisons between them are fair::

    demonstrate n_demo_episodes expert episodes; refit         (section 5.1: one example each)
    for each iteration:
        execute the learner; the expert takes over when the gate fires
        label each episode as it closes, then aggregate its rows
        refit on all aggregated data (Follow-the-Leader)
        validate the new iterate
    return the best iterate on validation                        (Algorithm 1, last line)
"""

from __future__ import annotations

import copy
import sys
import warnings
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from sb3_contrib.common.maskable.utils import is_masking_supported
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule, TrainFreq, TrainFrequencyUnit

from sb3_eil.common.buffers import InterventionBuffer
from sb3_eil.common.checks import (
    Refit,
    check_budget,
    check_choice,
    check_finite,
    check_hyperparameters,
    check_policy_kwargs,
    check_refit,
    check_refit_head,
)
from sb3_eil.common.cost_learner import CostLearner
from sb3_eil.common.datasets import Demonstration, check_demonstration_masks, demonstrations_of
from sb3_eil.common.env_util import policy_and_env
from sb3_eil.common.episodes import (
    ClosedEpisode,
    EpisodePart,
    IterationStats,
    Labeler,
    check_masked,
    demonstration_part,
    obs_at,
)
from sb3_eil.common.evaluation import ValidationSet, validation_set_of
from sb3_eil.common.labeling import label_all
from sb3_eil.common.losses import ClassificationLoss, LossMean, RankingReduction
from sb3_eil.common.policies import QPolicy
from sb3_eil.common.sb3_adapter import Weights
from sb3_eil.common.seeds import VALIDATION_SEED
from sb3_eil.common.threads import NumThreads, check_num_threads, threads_for, use_threads
from sb3_eil.experts.base import Expert

SelfInterventionAlgorithm = TypeVar("SelfInterventionAlgorithm", bound="InterventionAlgorithm")


class InterventionAlgorithm(CostLearner):
    """The shared loop of EIL, HG-DAgger, DAgger and BC (see the module docstring).

    docs/algorithms.md tells each option at length.

    :param policy: policy class or alias, or the env as the first argument
    :param env: an ``InterventionWrapper`` env (or a VecEnv of them), or a bare env or env id with
        a default expert; ``None`` only when loading
    :param learning_rate: the refit's learning rate (constant or schedule)
    :param batch_size: minibatch size of the refit (the whole data when it is smaller)
    :param gradient_steps: the most parameter updates of a refit (``-1``: one per env step
        collected, with ``refit="minibatch"``); ``0``: no refit
    :param n_epochs: with ``refit="minibatch"``, passes over the data instead of ``gradient_steps``
    :param refit: how a refit minimises eq. (14): ``"auto"``, ``"lbfgs"``, ``"epochs"``,
        ``"exact"`` or ``"minibatch"``
    :param refit_tolerance: the relative decrease of the loss at which a refit has converged
    :param train_freq: one iteration = this many closed episodes (across envs), or ``(n, "step")``
    :param n_demo_episodes: expert episodes demonstrated before the first iteration
    :param demonstrations: the first demonstration from data instead of live episodes (a Minari
        dataset or its id, a ``Demonstration``, arrays, or a list of those)
    :param demonstrator: the expert who demonstrates and makes ``D_T``, when not the env's own
    :param initial_parameters: the policy's starting weights, a ``state_dict`` or a flat vector
    :param reinit: refit from the first weights each time instead of warm-starting
    :param online: refit after every env step on the rows whose labels are settled
    :param aggregate: fit on all aggregated data; ``False``: on the newest iteration only
    :param margin: the hinge margin ``m``
    :param classification_loss: ``"hinge"`` (the paper's ranking hinge) or ``"cross_entropy"``
    :param ranking_reduction: the hinge ``l_C`` summed over the other actions (eq. 13) or ``"mean"``
    :param loss_mean: ``"per_set"`` (eq. 14: a mean per set) or ``"pooled"``
    :param l2: weight of an L2 penalty on the parameters (keeps the refit strongly convex)
    :param keep_best: restore the iterate with the lowest validation suboptimality after ``learn()``
    :param validation_set: ``D_T``: a ``ValidationSet``, a number of seeded expert episodes, or ``None``
    :param validation_seed: seed of the first validation episode
    :param label_failures: a termination that is not a success makes the last ``alpha_l`` learner steps BAD
    :param data_dir: a folder where each episode's rows are written; its rows are loaded (resume)
    :param skip_corrupt_data: skip corrupt chunks of ``data_dir`` (warned) instead of refusing them
    :param policy_kwargs: keyword arguments of the policy
    :param tensorboard_log: TensorBoard log folder
    :param verbose: 0 silent, 1 iteration summaries, 2 debug
    :param seed: random seed
    :param device: torch device
    :param num_threads: torch threads while ``learn()`` runs: ``"auto"``, an integer, or ``None``
    :param _init_setup_model: build the networks now (SB3's ``load`` passes ``False``)
    """

    #: iterations run by ``learn()`` with no budget (the paper's Table 2)
    default_iterations: ClassVar[int] = 24
    #: with ``progress_bar=None``, ``learn(total_timesteps)`` shows SB3's progress bar on a terminal from this many
    progress_steps: ClassVar[int] = 2000
    #: also keep each takeover's rejected proposal as a BAD row; EIL exposes it as a hyperparameter
    label_rejected: bool = False

    def __init__(
        self,
        policy: str | type[QPolicy] | GymEnv | None = None,
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = 1e-2,
        batch_size: int = 256,
        gradient_steps: int = 1000,
        n_epochs: int | None = None,
        refit: Refit = "auto",
        refit_tolerance: float | None = None,
        train_freq: int | tuple[int, str] = 1,
        n_demo_episodes: int = 1,
        demonstrations: Any = None,
        demonstrator: Expert | None = None,
        initial_parameters: Weights | None = None,
        reinit: bool = False,
        online: bool = False,
        aggregate: bool = True,
        margin: float = 1.0,
        classification_loss: ClassificationLoss = "hinge",
        ranking_reduction: RankingReduction = "sum",
        loss_mean: LossMean = "per_set",
        l2: float = 0.0,
        keep_best: bool = True,
        validation_set: ValidationSet | int | None = 3,
        validation_seed: int = VALIDATION_SEED,
        label_failures: bool = True,
        data_dir: str | None = None,
        skip_corrupt_data: bool = False,
        policy_kwargs: dict[str, Any] | None = None,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        num_threads: NumThreads = "auto",
        _init_setup_model: bool = True,
        **unknown: Any,
    ) -> None:
        if unknown:
            self.reject_unknown(unknown)
        options = self._check_options(
            learning_rate=learning_rate, batch_size=batch_size, gradient_steps=gradient_steps, n_epochs=n_epochs,
            refit=refit, refit_tolerance=refit_tolerance, train_freq=train_freq, n_demo_episodes=n_demo_episodes,
            initial_parameters=initial_parameters, reinit=reinit, online=online, aggregate=aggregate,
            margin=margin, classification_loss=classification_loss, ranking_reduction=ranking_reduction,
            loss_mean=loss_mean, l2=l2, keep_best=keep_best, validation_set=validation_set,
            validation_seed=validation_seed, label_failures=label_failures, data_dir=data_dir,
            skip_corrupt_data=skip_corrupt_data, policy_kwargs=policy_kwargs, seed=seed, num_threads=num_threads,
        )  # fmt: skip
        chosen_policy, wrapped_env = policy_and_env(policy, env, self.policy_aliases, type(self).__name__)
        super().__init__(
            chosen_policy, wrapped_env, options["learning_rate"], refit=options["refit"],
            refit_tolerance=options["refit_tolerance"], n_epochs=options["n_epochs"], reinit=options["reinit"],
            aggregate=options["aggregate"], margin=options["margin"],
            classification_loss=options["classification_loss"], ranking_reduction=options["ranking_reduction"],
            loss_mean=options["loss_mean"], l2=options["l2"], batch_size=options["batch_size"],
            train_freq=options["train_freq"], gradient_steps=options["gradient_steps"],
            initial_parameters=options["initial_parameters"], data_dir=options["data_dir"],
            skip_corrupt_data=options["skip_corrupt_data"], policy_kwargs=options["policy_kwargs"],
            tensorboard_log=tensorboard_log, verbose=verbose, device=device, seed=options["seed"],
        )  # fmt: skip
        validation_set = options["validation_set"]
        self.n_demo_episodes = 0 if demonstrations is not None else options["n_demo_episodes"]
        self.online = options["online"]
        self.demonstrator = demonstrator
        self.keep_best = options["keep_best"]
        # an int is a setting (saved); a ValidationSet is data (kept out of the zip)
        self.validation_set = None if isinstance(validation_set, ValidationSet) else validation_set
        self.validation_seed = options["validation_seed"]
        self.label_failures = options["label_failures"]
        self.num_threads = options["num_threads"]
        #: the class that saved a zip (``load`` checks it)
        self.algorithm_name = type(self).__name__
        # progress, saved with the model
        self.expert_samples = 0
        self.history: list[dict[str, Any]] = []
        # run-time state, not saved
        #: the demonstration from data, until it is aggregated
        self._demonstrations = self._check_env(demonstrations)
        self._validation: ValidationSet | None = validation_set if isinstance(validation_set, ValidationSet) else None
        self._best: tuple[float, dict[str, th.Tensor]] | None = None
        self._step_budget: int | None = None  # a step budget stops collection exactly there
        self._demonstration_target = 0  # the demonstration in progress: its episodes
        #: what the current iteration collected
        self._stats = IterationStats()
        #: the episodes closed in the current iteration (labels and step infos), for callbacks
        self.closed_episodes: list[ClosedEpisode] = []
        if _init_setup_model:
            self._setup_model()
            check_refit_head(options["refit"], self.policy, options["l2"], options["classification_loss"])

    def _check_options(self, **options: Any) -> dict[str, Any]:
        """Check the constructor's options by the shared rules of :mod:`~sb3_eil.common.checks`.

        Returns them as the algorithm takes them: ``64.0`` becomes ``64``, and an int
        ``train_freq`` counts episodes. The checks that need the env follow once it is built.
        """
        validation_set = options["validation_set"]
        # the rules the YAML reader applies too (sb3_eil.common.checks.RULES); a ValidationSet is data
        checked = check_hyperparameters(
            **{name: value for name, value in options.items() if name != "validation_set"},
            **({} if isinstance(validation_set, ValidationSet) else {"validation_set": validation_set}),
        )
        check_policy_kwargs(options["policy_kwargs"])
        weights = options["initial_parameters"]
        if weights is not None:
            check_finite(
                list(weights.values()) if isinstance(weights, dict) else weights,
                "initial_parameters",
                "the policy's weights would be NaN from the start; give finite weights",
            )
        check_choice(options["classification_loss"], "classification_loss", ("hinge", "cross_entropy"))
        check_choice(options["ranking_reduction"], "ranking_reduction", ("sum", "mean"))
        check_choice(options["loss_mean"], "loss_mean", ("per_set", "pooled"))
        check_refit(options["refit"], checked["gradient_steps"], checked["n_epochs"], options["refit_tolerance"])
        check_num_threads(options["num_threads"])
        if isinstance(checked["train_freq"], int):
            checked["train_freq"] = (checked["train_freq"], "episode")
        return checked | {"validation_set": checked.get("validation_set", validation_set)}

    def _check_env(self, demonstrations: Any) -> Any:
        """Check the env against this algorithm's mode, and the demonstration against the env.

        Returns the demonstration's episodes, or ``None``.
        """
        if self.env is None:
            if demonstrations is not None:
                raise ValueError("demonstrations= needs the env (its spaces are checked): pass env= too")
            return None
        self._check_mode(self.env)
        episodes = None
        if demonstrations is not None:
            episodes = demonstrations_of(demonstrations, self.observation_space, self.action_space)
            check_demonstration_masks(episodes, is_masking_supported(self.env))
        if self.n_demo_episodes > 0:  # an env whose expert cannot demonstrate (from_info)
            self.env.env_method("check_mode", "expert")
        return episodes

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
        """Before each iteration's collection (DAgger sets its mixing probability)."""

    # -- the data: label, aggregate ----------------------------------------------------------------
    def _aggregate(self, part: EpisodePart | None) -> None:
        """Aggregate labelled rows: the buffer keeps those to train on, the data folder all of them."""
        if part is None:  # nothing new: the labels of the rows left are not settled yet
            return
        rows = part.rows(self.replay_buffer.obs_fields)
        self.replay_buffer.add_rows(rows)
        self.data_writer.write(part, rows)

    def _close_open_episodes(self) -> None:
        """Label and aggregate every open episode as truncated: the env is reset before its next step."""
        for i in self.episodes.cut(self._last_obs):
            self._aggregate(self.episodes.label(i, self._row_iteration, closing=True))
            self.episodes.close(i, failed=False)

    def end_episodes(self) -> None:
        """Close every open episode as truncated, and write all its rows to the data folder too.

        It is for a run that stops here, so nothing the expert gave waits in memory. The next
        ``learn`` resets the env. ``learn`` does it itself on Ctrl-C (``KeyboardInterrupt``).

        :raises DataDirError: when chunks could not be written (they stay queued)
        """
        held = self.data_writer.locked
        try:
            self._close_open_episodes()
            self._last_obs = None  # the episodes are closed: the next learn() resets the env
            self.data_writer.check_written()
        finally:
            if not held:
                self.close()

    def _excluded_save_params(self) -> list[str]:
        # experts, validation data, the open episodes and env handles stay out of the zip; the
        # threads are the process's, as SB3 leaves out the device (a loaded model has the default)
        run_time = ["demonstrator", "_validation", "_demonstrations", "_best", "_stats", "closed_episodes"]
        return [*super()._excluded_save_params(), *run_time, "num_threads"]

    # -- Algorithm 1 ---------------------------------------------------------------------------------
    def learn(
        self: SelfInterventionAlgorithm,
        total_timesteps: int | None = None,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool | None = None,
        n_iterations: int | None = None,
    ) -> SelfInterventionAlgorithm:
        """Run Algorithm 1.

        The training env runs in this algorithm's mode while ``learn`` runs. It is put back in
        monitor mode when ``learn`` returns or raises, so evaluating it scores the learner alone.
        torch runs on ``num_threads`` threads meanwhile, restored after.

        :param total_timesteps: env steps to learn for (all envs together, the demonstration
            included); with neither budget given, ``default_iterations`` (24) iterations are run
        :param callback: SB3 callback(s), called at every env step
        :param log_interval: dump the logs every this many iterations
        :param tb_log_name: TensorBoard run name (default: the algorithm's name)
        :param reset_num_timesteps: start the step count (and TensorBoard run) anew
        :param progress_bar: show SB3's progress bar (tqdm / rich) over env steps; ``None``: on a
            terminal (stderr), for a ``total_timesteps`` of at least ``progress_steps`` (2000)
        :param n_iterations: iterations to run (after the demonstration)
        :return: the trained model
        """
        env = self._training_env  # a model loaded without one says how to give it one
        total_timesteps, n_iterations = check_budget(total_timesteps, n_iterations)
        to_demonstrate = self.n_demo_episodes if self.n_refits == 0 and self._demonstrations is None else 0
        if total_timesteps is not None and to_demonstrate > total_timesteps:
            raise ValueError(
                f"n_demo_episodes={to_demonstrate} expert episodes take at least as many env steps, more than "
                f"total_timesteps={total_timesteps}: the demonstration alone would overrun the budget; demonstrate "
                "fewer episodes or give a larger budget"
            )
        if total_timesteps is None and n_iterations is None:
            n_iterations = self.default_iterations
        if total_timesteps is not None:
            budget = total_timesteps
        else:  # for SB3's progress bar and schedules
            demo_episodes = 0 if self.n_refits else self.n_demo_episodes
            budget = self._estimated_steps(env, n_iterations or 0, demo_episodes)
        if progress_bar is None:  # an iteration budget's steps are only estimated: no bar unless asked
            progress_bar = total_timesteps is not None and budget >= self.progress_steps and sys.stderr.isatty()
        threads_before = use_threads(threads_for(self.num_threads, self.policy, self.device))
        try:
            # one writer per data_dir, from before the first step to the end of learn(); the chunks
            # another writer added since are read first, and those a failure left are written
            self.data_writer.begin()
            if reset_num_timesteps or self._last_obs is None or not self.episodes:
                # the env is about to be reset: episodes still open are kept, as truncated
                self._close_open_episodes()
                self.episodes.start(env.num_envs, Labeler(self.label_steps, self.settled_steps, self.label_rejected))
                self.data_writer.check_written()
            total_timesteps, callback = self._setup_learn(
                budget, callback, reset_num_timesteps, tb_log_name or type(self).__name__, progress_bar
            )
            with warnings.catch_warnings():  # SB3's progress bar is tqdm's rich one, which warns it is new
                warnings.filterwarnings("ignore", message="rich is experimental/alpha")
                callback.on_training_start(locals(), globals())
            self._algorithm_1(callback, log_interval, total_timesteps, n_iterations)
        except KeyboardInterrupt:  # Ctrl-C (or a signal the CLI turns into one): keep the episodes cut here
            self._keep_open_episodes()
            raise
        finally:
            self._set_mode("monitor")
            self.close()
            use_threads(threads_before)
        if self.keep_best and self._best is not None:
            self.policy.load_state_dict(self._best[1])
        callback.on_training_end()
        return self

    def _keep_open_episodes(self) -> None:
        """:meth:`end_episodes` while a ``KeyboardInterrupt`` propagates: a failure is warned, not raised."""
        try:
            self.end_episodes()
        except Exception as error:  # the interrupt matters more; say what could not be kept
            warnings.warn(f"the episodes open at the interrupt could not all be written: {error}", stacklevel=3)

    def _algorithm_1(
        self, callback: BaseCallback, log_interval: int, total_timesteps: int, n_iterations: int | None
    ) -> None:
        """Demonstrate, then iterate until the budget ends; ``theta_1`` is a candidate too."""
        data = self.data_writer.data
        if data is not None and data.skipped:
            self.logger.record("data/skipped_chunks", len(data.skipped))
        self._validation = self._validation or validation_set_of(
            self._training_env, self.validation_set, self.validation_seed, self.demonstrator
        )
        self._validate()
        if self.n_refits == 0 and self.replay_buffer.size() > 0:  # resumed data: fit it first
            self.train(self._gradient_steps(self.replay_buffer.size()), self.batch_size)
            self._validate()
        # a step budget stops collection exactly there (the demonstration's episodes excepted)
        self._step_budget = total_timesteps if n_iterations is None else None
        demonstrate = self.n_refits == 0 and (self.n_demo_episodes > 0 or self._demonstrations is not None)
        if demonstrate and not self._iterate(callback, log_interval, demonstration=True):
            return
        iterations = 0
        while (self.num_timesteps < total_timesteps) if n_iterations is None else (iterations < n_iterations):
            if not self._iterate(callback, log_interval):
                return
            iterations += 1

    def _iterate(self, callback: BaseCallback, log_interval: int, demonstration: bool = False) -> bool:
        """One iteration: execute the learner, label and aggregate, refit, validate, log. False to stop.

        The demonstration runs the first ``n_demo_episodes`` envs in expert mode until that many
        expert episodes closed. The other envs collect ordinary data in the algorithm's mode.
        """
        self._set_mode(self.wrapper_mode)
        self._on_iteration_start()
        self._stats = IterationStats()
        if demonstration and self._demonstrations is not None:  # from data: no env step
            collected = self._aggregate_demonstrations(self._demonstrations)
        else:
            self.closed_episodes = []
            self._start_demonstrations(self.n_demo_episodes if demonstration else 0)
            # execute the learner; each episode is labelled and aggregated as it closes (_store_transition)
            rollout = self.collect_rollouts(self._training_env, callback, self._train_frequency, self.replay_buffer)
            if not rollout.continue_training:
                return False
            collected = rollout.episode_timesteps
            if self._step_budget is not None and self.num_timesteps >= self._step_budget:
                # the budget cut the open episodes: their settled rows are aggregated and fitted now (the
                # episodes stay open: learn(reset_num_timesteps=False) continues them)
                for i in range(len(self.episodes)):
                    self._aggregate(self.episodes.label(i, self._row_iteration))
                self.data_writer.check_written()
        # minimise eq. (14) on all aggregated data (online: refitted after every step already)
        if demonstration or not self.online:
            self.train(self._gradient_steps(collected), self.batch_size)
        suboptimality = self._validate()  # the best iterate on validation is returned
        self._log_iteration(suboptimality, demonstration, log_interval)
        return True

    def _aggregate_demonstrations(self, demonstrations: list[Demonstration]) -> int:
        """Aggregate the demonstration from data, every step labelled INTERVENTION; returns its steps."""
        steps = 0
        for demo in demonstrations:
            check_masked(demo, self.replay_buffer.masked)
            self._aggregate(demonstration_part(demo, self._row_iteration, self.data_writer.new_episode_id()))
            steps += len(demo.actions)
        self.data_writer.check_written()
        self._stats.expert_samples += steps
        self.expert_samples += steps
        self._demonstrations = None  # aggregated (to the data_dir too: a resumed run has it)
        return steps

    def _gradient_steps(self, collected: int) -> int:
        """``gradient_steps``, or (``-1``) as many as env steps collected, as SB3's off-policy algorithms."""
        return self.gradient_steps if self.gradient_steps >= 0 else max(collected, 1)

    def _start_demonstrations(self, n_episodes: int) -> None:
        """Put the first ``n_episodes`` envs in expert mode; the others keep the algorithm's."""
        self._demonstration_target = n_episodes
        experts = self.episodes.start_demonstrations(n_episodes)
        if experts:
            self._set_mode("expert", experts)
            if self.demonstrator is not None:
                self._training_env.env_method("set_demonstrator", self.demonstrator, indices=experts)

    def _collect_more(self, train_freq: TrainFreq, steps: int, episodes: int) -> bool:
        if self._demonstration_target:  # a demonstration lasts until its expert episodes closed
            return self.episodes.demonstrations_closed < self._demonstration_target
        within_budget = self._step_budget is None or self.num_timesteps < self._step_budget
        return within_budget and super()._collect_more(train_freq, steps, episodes)

    def _store_transition(  # type: ignore[override]
        self,
        replay_buffer: InterventionBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Add each env's step to its open episode; label and aggregate the episodes that closed.

        In step mode (or online) the settled rows of the open episodes are aggregated too. A
        termination without ``is_success`` is a failure.
        """
        settle_each_step = self.online or self._train_frequency.unit == TrainFrequencyUnit.STEP
        for i, info in enumerate(infos):
            self._stats.count(info)
            self.expert_samples += int(info["expert_sample"])
            self.episodes.add_step(
                i, obs_at(self._current_obs, i), info, info.get("action_mask"), float(reward[i]), bool(dones[i])
            )
            if not dones[i]:
                if settle_each_step:
                    self._aggregate(self.episodes.label(i, self._row_iteration))
                continue
            failed = self._failed(i, info)
            part = self.episodes.label(i, self._row_iteration, failed, closing=True)
            self._aggregate(part)
            closed = self.episodes.close(i, failed)
            self.closed_episodes.append(closed)
            self._episode_num += 1
            if closed.demonstration and not self.episodes.demonstrating(i):  # its last: join the algorithm
                self._set_mode(self.wrapper_mode, [i])
                if self.demonstrator is not None:
                    self._training_env.env_method("set_demonstrator", None, indices=[i])
        self._last_obs = new_obs
        self.data_writer.check_written()  # a chunk that could not be written stops learning here, kept

    def _failed(self, env_index: int, info: dict[str, Any]) -> bool:
        """Whether env ``env_index``'s episode, which ended with ``info``, ended in a failure."""
        # an e-stop (on_takeover="stop") is a takeover: the steps before it are BAD, whatever label_failures says
        if info.get("stopped", False):
            return True
        # an env that cannot tell a failure from a time limit (from_info) says False
        env_says = self._training_env.get_attr("label_failures", [env_index])[0]
        truncated = info.get("TimeLimit.truncated", False)
        return self.label_failures and env_says is not False and not truncated and not info.get("is_success", False)

    def _on_step(self) -> None:
        """Online: refit after every env step, on the rows whose labels are settled."""
        if self.online and not self._demonstration_target:
            self.train(self._gradient_steps(1), self.batch_size)

    # -- logging (SB3's logger; history saved with the model) -------------------------------------------
    def _log_iteration(self, suboptimality: float | None, demonstration: bool, log_interval: int) -> None:
        stats = self._stats
        record = {
            "iteration": sum(not h["demonstration"] for h in self.history) + (not demonstration),
            "demonstration": demonstration,
            "steps": stats.steps,
            "expert_samples": self.expert_samples,
            "total_samples": self.num_timesteps,
            "takeovers": stats.takeovers,
            "intervention_rate": stats.intervened_steps / max(stats.steps, 1),
            "suboptimality": suboptimality,
        }
        self.history.append(record)
        scalars = {
            "rollout/expert_samples": self.expert_samples,
            "rollout/total_samples": self.num_timesteps,
            "rollout/interventions": stats.takeovers,  # the contract's name: takeovers, events
            "rollout/intervention_rate": record["intervention_rate"],
            **({"eval/suboptimality": suboptimality} if suboptimality is not None else {}),
        }
        self._record_refits()
        for key, value in scalars.items():
            self.logger.record(key, value)
        self.logger.record("time/iterations", len(self.history), exclude="tensorboard")
        if log_interval and len(self.history) % log_interval == 0:
            self.dump_logs()

    # -- validation ----------------------------------------------------------------------------------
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
