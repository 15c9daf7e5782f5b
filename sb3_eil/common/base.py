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
import sys
import time
import warnings
from typing import Any, ClassVar, TypeVar, cast

import numpy as np
import torch as th
from sb3_contrib.common.maskable.utils import is_masking_supported
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import (
    GymEnv,
    MaybeCallback,
    Schedule,
    TrainFrequencyUnit,
)
from stable_baselines3.common.utils import configure_logger

from sb3_eil.common.buffers import (
    ClosedEpisode,
    InterventionBuffer,
    InterventionSamples,
    IterationStats,
    Labeler,
    obs_at,
)
from sb3_eil.common.checks import (
    check_budget,
    check_choice,
    check_finite,
    check_hyperparameters,
    check_policy_kwargs,
    check_refit,
    check_refit_head,
)
from sb3_eil.common.datasets import check_demonstration_masks, demonstrations_of
from sb3_eil.common.env_util import policy_and_env
from sb3_eil.common.evaluation import ValidationSet, validation_set_of
from sb3_eil.common.exact import ExactSolution, solve
from sb3_eil.common.hinges import HingeCache, Hinges, Objective
from sb3_eil.common.labeling import INTERVENTION, label_all
from sb3_eil.common.losses import ClassificationLoss, EILLoss, LossMean, RankingReduction, eil_loss
from sb3_eil.common.policies import QPolicy
from sb3_eil.common.refit import (
    EPOCH_TOLERANCE,
    LBFGS_TOLERANCE,
    Refit,
    epoch_refit,
    lbfgs_refit,
    minibatch_refit,
)
from sb3_eil.common.sb3_base import SB3Base
from sb3_eil.common.seeds import VALIDATION_SEED
from sb3_eil.common.threads import NumThreads, check_num_threads, threads_for, use_threads
from sb3_eil.experts.base import Expert

SelfInterventionAlgorithm = TypeVar("SelfInterventionAlgorithm", bound="InterventionAlgorithm")


class InterventionAlgorithm(SB3Base):
    """The shared loop of EIL, HG-DAgger, DAgger and BC (see the module docstring).

    :param policy: policy class or alias (``MlpPolicy``, ``CnnPolicy``, ``MultiInputPolicy``,
        ``LinearPolicy``, ``ActionFeaturePolicy``); or the env, when given as the first argument
    :param env: an env wrapped in ``InterventionWrapper`` (or a VecEnv of them), a bare env or an
        env id with a default expert (``make_expert``); ``None`` only when loading
    :param learning_rate: the refit's learning rate (constant or schedule)
    :param batch_size: minibatch size of the refit (the whole data when it is smaller)
    :param gradient_steps: the most parameter updates of a refit: L-BFGS loss evaluations, or
        minibatch steps; with ``refit="minibatch"`` exactly this many (``-1``: as many as env steps
        collected in the iteration, as SB3's off-policy algorithms). ``0``: no refit
    :param n_epochs: with ``refit="minibatch"``, passes over the data per refit instead of
        ``gradient_steps``
    :param refit: how a refit minimises eq. (14) (docs/algorithms.md, "The refit"): ``"auto"``
        (``"lbfgs"`` for a head linear in its trainable parameters with hinge losses, else
        ``"epochs"``); ``"lbfgs"``, L-BFGS on the smoothed hinges until the loss stalls;
        ``"epochs"``, passes of minibatches until the full-data loss stops improving;
        ``"exact"``, the linear program's optimum (linear heads, hinge losses, ``l2=0``);
        ``"minibatch"``, ``gradient_steps`` optimizer steps
    :param refit_tolerance: the relative decrease of the loss below which a refit has converged:
        of an L-BFGS step (scipy's ``ftol``), or of the best epoch; ``None``: 1e-9 and 1e-3
    :param train_freq: one iteration = this many closed episodes, counted across all envs; or
        ``(n, "step")`` for ``n`` vectorised steps
    :param n_demo_episodes: expert episodes demonstrated before the first iteration (the paper
        gives every algorithm one)
    :param demonstrations: the initial demonstration from data instead of ``n_demo_episodes``
        live expert episodes (which is then 0): a Minari dataset or its id, a ``Demonstration``,
        a tuple ``(observations, expert_actions)`` of arrays, or a list of those
        (:func:`~sb3_eil.common.datasets.demonstrations_of`), checked against the env's spaces
        here; written as an expert demonstration is (labelled INTERVENTION) and fitted first
    :param demonstrator: the expert who demonstrates and whose rollouts and cost make ``D_T``,
        when it is not the env's (acting) expert: every algorithm gets the same example
    :param initial_parameters: the policy's starting weights, a ``state_dict`` or a flat vector of
        its trainable parameters (the paper starts every algorithm from the same bad weights)
    :param reinit: refit from ``initial_parameters`` (or the first weights) each time instead of
        warm-starting from the current ones
    :param online: refit after every env step on the rows whose labels are settled (the paper's
        fully online setting); iterations (validation, logs, history) stay as ``train_freq`` says
    :param aggregate: fit on all aggregated data (Follow-the-Leader); ``False``: on the newest
        iteration only (online gradient descent). All data is kept either way
    :param margin: the hinge margin ``m``
    :param classification_loss: ``"hinge"`` (the paper's ranking hinge) or ``"cross_entropy"``
    :param ranking_reduction: the hinge ``l_C`` summed over the other actions (eq. 13) or ``"mean"``
    :param loss_mean: ``"per_set"`` (eq. 14: a mean per set) or ``"pooled"`` (sets weighed by counts)
    :param l2: weight of an L2 penalty on the parameters (keeps the refit strongly convex)
    :param keep_best: restore the iterate with the lowest validation suboptimality at the end
        of ``learn()`` (Algorithm 1, last line)
    :param validation_set: ``D_T``: a ``ValidationSet``, or a number of seeded expert episodes to
        collect it from (when the expert has a cost), or ``None``
    :param validation_seed: seed of the first validation episode
    :param label_failures: a termination that is not a success labels the last ``alpha_l``
        learner steps BAD, as if the expert had taken over
    :param data_dir: a folder where each closed episode's rows are written as it closes; the rows
        there are loaded, so a killed run resumes with all it had closed (:mod:`~sb3_eil.common.data_dir`)
    :param skip_corrupt_data: skip corrupt chunks of ``data_dir`` (warned, ``data/skipped_chunks``)
    :param policy_kwargs: keyword arguments of the policy
    :param tensorboard_log: TensorBoard log folder
    :param verbose: 0 silent, 1 iteration summaries, 2 debug
    :param seed: random seed
    :param device: torch device
    :param num_threads: torch threads while ``learn()`` runs, the caller's count restored after:
        ``"auto"``, one for a policy of at most 100,000 parameters on the CPU (several times
        faster than torch's thread per core) and torch's setting otherwise; an integer; or
        ``None``, torch's setting (:mod:`~sb3_eil.common.threads`)
    :param _init_setup_model: build the networks now (SB3's ``load`` passes ``False``)
    """

    #: iterations run by ``learn()`` with no budget (the paper's Table 2)
    default_iterations: ClassVar[int] = 24
    #: with ``progress_bar=None``, ``learn(total_timesteps)`` shows SB3's progress bar on a terminal from this many
    progress_steps: ClassVar[int] = 2000
    #: the label bits ``label_steps`` gives and the refit trains on (EIL: all three); rows read
    #: back (a data_dir, a loaded buffer) keep only these
    kept_labels: ClassVar[int] = int(INTERVENTION)
    # the objective's weights; EIL exposes them as hyperparameters
    lam: float = 1.0
    bound: float = 0.0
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
        initial_parameters: dict[str, th.Tensor] | np.ndarray | list[float] | None = None,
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
        # the rules the YAML reader applies too (sb3_eil.common.checks.RULES); 64.0 becomes 64
        checked = check_hyperparameters(
            learning_rate=learning_rate,
            batch_size=batch_size,
            gradient_steps=gradient_steps,
            n_epochs=n_epochs,
            train_freq=train_freq,
            n_demo_episodes=n_demo_episodes,
            reinit=reinit,
            online=online,
            aggregate=aggregate,
            margin=margin,
            l2=l2,
            keep_best=keep_best,
            validation_seed=validation_seed,
            label_failures=label_failures,
            data_dir=data_dir,
            skip_corrupt_data=skip_corrupt_data,
            seed=seed,
            **({} if isinstance(validation_set, ValidationSet) else {"validation_set": validation_set}),
        )
        batch_size, gradient_steps, n_epochs = checked["batch_size"], checked["gradient_steps"], checked["n_epochs"]
        train_freq, n_demo_episodes, seed = checked["train_freq"], checked["n_demo_episodes"], checked["seed"]
        validation_seed = checked["validation_seed"]
        validation_set = checked.get("validation_set", validation_set)
        check_policy_kwargs(policy_kwargs)
        if initial_parameters is not None:
            check_finite(
                list(initial_parameters.values()) if isinstance(initial_parameters, dict) else initial_parameters,
                "initial_parameters",
                "the policy's weights would be NaN from the start; give finite weights",
            )
        chosen_policy, wrapped_env = policy_and_env(policy, env, self.policy_aliases, type(self).__name__)
        check_choice(classification_loss, "classification_loss", ("hinge", "cross_entropy"))
        check_choice(ranking_reduction, "ranking_reduction", ("sum", "mean"))
        check_choice(loss_mean, "loss_mean", ("per_set", "pooled"))
        check_refit(refit, gradient_steps, n_epochs, refit_tolerance)
        check_num_threads(num_threads)
        if isinstance(train_freq, int):
            train_freq = (train_freq, "episode")
        super().__init__(
            chosen_policy,
            wrapped_env,  # type: ignore[arg-type]  # None when loading: SB3's load passes env=None too
            learning_rate,
            batch_size=batch_size,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            policy_kwargs=policy_kwargs,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            **self.sb3_settings,
        )
        if self.env is not None:
            self._check_mode(self.env)
        self.n_epochs = n_epochs
        self.refit = refit
        self.refit_tolerance = refit_tolerance
        self.n_demo_episodes = 0 if demonstrations is not None else n_demo_episodes
        #: the demonstration from data, until it is written (data: kept out of the zip)
        self._demonstrations = None
        if demonstrations is not None:
            if self.env is None:
                raise ValueError("demonstrations= needs the env (its spaces are checked): pass env= too")
            self._demonstrations = demonstrations_of(demonstrations, self.observation_space, self.action_space)
            check_demonstration_masks(self._demonstrations, is_masking_supported(self.env))
        if self.env is not None and self.n_demo_episodes > 0:  # an env whose expert cannot demonstrate (from_info)
            self.env.env_method("check_mode", "expert")
        self.initial_parameters = initial_parameters
        self.reinit = reinit
        self.online = online
        self.aggregate = aggregate
        self.margin = margin
        self.classification_loss = classification_loss
        self.ranking_reduction = ranking_reduction
        self.loss_mean = loss_mean
        self.demonstrator = demonstrator
        self.l2 = l2
        self.keep_best = keep_best
        # an int is a setting (saved); a ValidationSet is data (kept out of the zip)
        self.validation_set = None if isinstance(validation_set, ValidationSet) else validation_set
        self.validation_seed = validation_seed
        self.label_failures = label_failures
        self.data_dir = data_dir
        self.skip_corrupt_data = skip_corrupt_data
        self.num_threads = num_threads
        #: the class that saved a zip (``load`` checks it)
        self.algorithm_name = type(self).__name__
        # progress, saved with the model
        self.expert_samples = 0
        self.n_refits = 0
        #: rows are numbered by iteration from here (past the iterations of resumed rows)
        self.iteration_offset = 0
        self.history: list[dict[str, Any]] = []
        # run-time state, not saved
        self._validation: ValidationSet | None = validation_set if isinstance(validation_set, ValidationSet) else None
        self._best: tuple[float, dict[str, th.Tensor]] | None = None
        self._step_budget: int | None = None  # a step budget stops collection exactly there
        self._demonstration_target = 0  # the demonstration in progress: its episodes
        #: the episodes closed in the current iteration (labels and step infos), for callbacks
        self.closed_episodes: list[ClosedEpisode] = []
        #: the refits since the last logged iteration: seconds, L-BFGS evaluations, epochs
        self._refit_totals: dict[str, float] = {}
        #: a linear head's hinges, built once per row (run-time state, not saved)
        self._hinge_cache = HingeCache()
        if _init_setup_model:
            self._setup_model()
            check_refit_head(refit, self.policy, l2, classification_loss)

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

        The training env runs in this algorithm's mode while ``learn`` runs and is put back in
        monitor mode when it returns or raises, so evaluating it scores the learner alone. torch
        runs on ``num_threads`` threads meanwhile (one for a small policy), restored after.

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
        budget = total_timesteps if total_timesteps is not None else self._estimated_steps(n_iterations or 0)
        if progress_bar is None:  # an iteration budget's steps are only estimated: no bar unless asked
            progress_bar = total_timesteps is not None and budget >= self.progress_steps and sys.stderr.isatty()
        threads_before = use_threads(threads_for(self.num_threads, self.policy, self.device))
        try:
            # one writer per data_dir, from before the first step to the end of learn(); the chunks
            # another writer added since are read first, and those a failure left are written
            self.replay_buffer.begin_writing()
            if reset_num_timesteps or self._last_obs is None or not self.replay_buffer.episodes:
                # the env is about to be reset: episodes still open are kept, as truncated
                labeler = Labeler(self.label_steps, self.settled_steps, self.label_rejected)
                self.replay_buffer.start_episodes(env.num_envs, labeler, self._row_iteration, self._last_obs)
                self.replay_buffer.check_written()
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

    def end_episodes(self) -> None:
        """Close every open episode as truncated and write all its rows (the data_dir's chunks
        too): for a run that stops here, so that nothing the expert gave waits in memory. The
        next ``learn`` resets the env. ``learn`` does it itself on Ctrl-C (``KeyboardInterrupt``).

        :raises DataDirError: when chunks could not be written (they stay queued)
        """
        data = self.replay_buffer.data
        held = data is not None and data.locked
        try:
            self.replay_buffer.close_open_episodes(self._row_iteration, self._last_obs)
            self._last_obs = None  # the episodes are closed: the next learn() resets the env
            self.replay_buffer.check_written()
        finally:
            if not held:
                self.close()

    def _keep_open_episodes(self) -> None:
        """:meth:`end_episodes` while a ``KeyboardInterrupt`` propagates: a failure is warned, not raised."""
        try:
            self.end_episodes()
        except Exception as error:  # the interrupt matters more; say what could not be kept
            warnings.warn(f"the episodes open at the interrupt could not all be written: {error}", stacklevel=3)

    def _algorithm_1(
        self, callback: BaseCallback, log_interval: int, total_timesteps: int, n_iterations: int | None
    ) -> None:
        """Demonstrate, then iterate (collect, label, aggregate, refit, validate) until the budget ends."""
        data = self.replay_buffer.data
        if data is not None and data.skipped:
            self.logger.record("data/skipped_chunks", len(data.skipped))
        self._validation = self._validation or validation_set_of(
            self._training_env, self.validation_set, self.validation_seed, self.demonstrator
        )
        self._validate()  # theta_1 is a candidate too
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
        """One iteration: collect, label and aggregate, refit, validate, log. False to stop.

        The demonstration runs the first ``n_demo_episodes`` envs in expert mode (the others
        collect ordinary data in the algorithm's mode) until that many expert episodes closed.
        """
        self._set_mode(self.wrapper_mode)
        self._on_iteration_start()
        if demonstration and self._demonstrations is not None:  # from data: no env step
            self.replay_buffer.stats = IterationStats()
            collected = self.replay_buffer.add_demonstrations(self._demonstrations, self._row_iteration)
            self.replay_buffer.check_written()
            self.expert_samples += collected
            self._demonstrations = None  # written (to the data_dir too: a resumed run has it)
        else:
            self._start_demonstrations(self.n_demo_episodes if demonstration else 0)
            rollout = self.collect_rollouts(self._training_env, callback, self._train_frequency, self.replay_buffer)
            if not rollout.continue_training:
                return False
            collected = rollout.episode_timesteps
            if self._step_budget is not None and self.num_timesteps >= self._step_budget:
                # the budget cut the open episodes: their settled rows are written and fitted now (the
                # episodes stay open: learn(reset_num_timesteps=False) continues them)
                for i in range(len(self.replay_buffer.episodes)):
                    self.replay_buffer.settle(i, self._row_iteration)
                self.replay_buffer.check_written()
        if demonstration or not self.online:  # online: refitted after every step already
            self.train(self._gradient_steps(collected), self.batch_size)
        suboptimality = self._validate()
        self._log_iteration(suboptimality, demonstration, log_interval)
        return True

    def _gradient_steps(self, collected: int) -> int:
        """``gradient_steps``, or (``-1``) as many as env steps collected, as SB3's off-policy algorithms."""
        return self.gradient_steps if self.gradient_steps >= 0 else max(collected, 1)

    def _start_demonstrations(self, n_episodes: int) -> None:
        """Put the first ``n_episodes`` envs in expert mode; the others keep the algorithm's."""
        self._demonstration_target = n_episodes
        experts = self.replay_buffer.start_demonstrations(n_episodes)
        if experts:
            self._set_mode("expert", experts)
            if self.demonstrator is not None:
                self._training_env.env_method("set_demonstrator", self.demonstrator, indices=experts)

    def _store_transition(  # type: ignore[override]
        self,
        replay_buffer: InterventionBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Add each env's step to its open episode; label and aggregate the episodes that closed
        (a termination without ``is_success`` is a failure), and settled rows in step mode."""
        settle_each_step = self.online or self._train_frequency.unit == TrainFrequencyUnit.STEP
        for i, info in enumerate(infos):
            self.expert_samples += int(info["expert_sample"])
            replay_buffer.add_step(
                i, obs_at(self._current_obs, i), info, info.get("action_mask"), float(reward[i]), bool(dones[i])
            )
            if not dones[i]:
                if settle_each_step:
                    replay_buffer.settle(i, self._row_iteration)
                continue
            truncated = info.get("TimeLimit.truncated", False)
            # an env that cannot tell a failure from a time limit (from_info) says False
            env_says = self._training_env.get_attr("label_failures", [i])[0]
            # an e-stop (on_takeover="stop") is a takeover: the steps before it are BAD, whatever label_failures says
            failed = info.get("stopped", False) or (
                self.label_failures and env_says is not False and not truncated and not info.get("is_success", False)
            )
            closed = replay_buffer.close_episode(i, failed, self._row_iteration)
            self.closed_episodes.append(closed)
            self._episode_num += 1
            if closed.demonstration and not replay_buffer.demonstrating(i):  # its last: join the algorithm
                self._set_mode(self.wrapper_mode, [i])
                if self.demonstrator is not None:
                    self._training_env.env_method("set_demonstrator", None, indices=[i])
        self._last_obs = new_obs
        replay_buffer.check_written()  # a chunk that could not be written stops learning here, kept

    def _on_step(self) -> None:
        """Online: refit after every env step, on the rows whose labels are settled."""
        if self.online and not self._demonstration_target:
            self.train(self._gradient_steps(1), self.batch_size)

    @property
    def refit_method(self) -> str:
        """The refit ``refit`` resolves to: ``"auto"`` is ``"lbfgs"`` on a linear head, else ``"epochs"``."""
        if self.refit != "auto":
            return self.refit
        return "lbfgs" if self.policy.linear_head and self.classification_loss == "hinge" else "epochs"

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        """Refit (Follow-the-Leader): minimise eq. (14) on all aggregated data, or on the newest
        iteration's when ``aggregate=False``, as ``refit`` says.

        :param gradient_steps: the most parameter updates (``refit="minibatch"``: exactly this many
            minibatch steps, unless ``n_epochs`` is set); 0: no refit
        :param batch_size: minibatch size; the whole data when it is smaller (unused by L-BFGS and the LP)
        """
        if not hasattr(self, "_logger"):  # a refit outside learn(), e.g. on loaded data
            self.set_logger(configure_logger(self.verbose, None, "", reset_num_timesteps=False))
        started = time.perf_counter()
        iteration = None if self.aggregate else self._row_iteration
        if self.reinit:
            # a copy: the parameters become views of the vector, which the refit then changes
            th.nn.utils.vector_to_parameters(self._first_weights.clone(), self.policy.parameters())
            self.policy.optimizer = self.policy.make_optimizer(self.lr_schedule(1))
        self._update_learning_rate(self.policy.optimizer)
        counts = self.replay_buffer.label_counts(iteration)
        method = self.refit_method
        self.policy.set_training_mode(True)
        n_updates = 0
        has_rows = any(counts.values())  # without rows every refit would be arbitrary: none changes a weight
        if has_rows and (gradient_steps > 0 or (method == "minibatch" and self.n_epochs is not None)):
            before = th.nn.utils.parameters_to_vector(self.trainable_parameters()).detach().clone()
            n_updates = self._refit(method, iteration, counts, gradient_steps, batch_size)
            self._check_weights(before, method)
        self.policy.set_training_mode(False)
        self.n_refits += 1
        self._n_updates += n_updates
        self._refit_totals["time"] = self._refit_totals.get("time", 0.0) + time.perf_counter() - started

    def _check_weights(self, before: th.Tensor, method: str) -> None:
        """A refit that made a weight NaN or inf puts the weights of ``before`` back and raises, naming
        the refit, the step and the likely cause (``keep_best`` would otherwise quietly return an
        older iterate, and every later refit stay NaN)."""
        after = th.nn.utils.parameters_to_vector(self.trainable_parameters())
        if bool(th.isfinite(after).all()):
            return
        th.nn.utils.vector_to_parameters(before, self.trainable_parameters())
        bad = "NaN" if bool(th.isnan(after).any()) else "inf"
        learning_rate = self.lr_schedule(self._current_progress_remaining)
        raise FloatingPointError(
            f"refit {self.n_refits + 1} (after env step {self.num_timesteps}, refit={method!r}) made the policy's "
            f"weights {bad}; the weights before it are kept. Likely cause: learning_rate={learning_rate:g} is too "
            f"high for these observations (or lam={self.lam:g}, margin={self.margin:g}, bound={self.bound:g} too "
            "large): lower learning_rate (e.g. 1e-3) or scale the observations; on a linear head, refit='lbfgs' "
            "takes no learning rate"
        )

    def _refit(
        self, method: str, iteration: int | None, counts: dict[str, int], gradient_steps: int, batch_size: int
    ) -> int:
        """Run one refit of ``method``; returns its parameter updates."""

        def loss_of(batch: InterventionSamples, scale: float) -> th.Tensor:
            return self._objective(batch, counts, scale).loss

        def batch_loss(batch: InterventionSamples, scale: float) -> th.Tensor:
            return loss_of(batch, scale) + self._l2_penalty() if self.l2 else loss_of(batch, scale)

        buffer, totals = self.replay_buffer, self._refit_totals
        if method in ("lbfgs", "exact"):
            hinges = self._hinges(iteration, counts)
            start = th.nn.utils.parameters_to_vector(self.trainable_parameters()).detach().double().cpu().numpy()
            if method == "exact":
                theta = solve(hinges, len(start), start, self.margin or 1.0).theta
            else:
                tolerance = self.refit_tolerance or LBFGS_TOLERANCE
                theta, evaluations = lbfgs_refit(hinges, start, gradient_steps, self.margin, self.l2, tolerance)
                totals["evaluations"] = totals.get("evaluations", 0) + evaluations
            vector = th.tensor(theta, dtype=th.float32, device=self.device)
            th.nn.utils.vector_to_parameters(vector, self.trainable_parameters())
            return 1 if method == "exact" else evaluations
        if method == "epochs":
            steps, passes = epoch_refit(
                self.policy,
                self.policy.optimizer,
                lambda: buffer.minibatches(iteration, 0, batch_size, n_epochs=1),
                batch_loss,
                lambda: self.evaluate_loss(iteration).loss.item() + (self._l2_penalty().item() if self.l2 else 0.0),
                gradient_steps,
                self.refit_tolerance or EPOCH_TOLERANCE,
            )
            totals["epochs"] = totals.get("epochs", 0) + passes
            return steps
        return minibatch_refit(
            self.policy.optimizer, buffer.minibatches(iteration, gradient_steps, batch_size, self.n_epochs), batch_loss
        )

    def _l2_penalty(self) -> th.Tensor:
        """``l2`` times the squared norm of the trainable parameters (every refit adds it)."""
        # a sum of tensors (typed Tensor | int: sum() starts from 0)
        return cast(th.Tensor, self.l2 * sum((p**2).sum() for p in self.trainable_parameters()))

    def _hinges(self, iteration: int | None, counts: dict[str, int]) -> Hinges:
        """Eq. (14) on all rows (or one iteration's) as hinges: a linear head's refit works on them."""
        objective = Objective(self.lam, self.bound, self.margin, self.ranking_reduction, self.loss_mean)
        return self._hinge_cache.rows(self.policy, self.replay_buffer, iteration).weighted(counts, objective)

    def exact_optimum(self, iteration: int | None = None) -> ExactSolution:
        """The minimum of eq. (14) on all aggregated rows (or one iteration's), solved exactly as
        one linear program (:mod:`~sb3_eil.common.exact`); the weights are left alone. The
        reference the other refits are measured against.

        :param iteration: ``None`` for all rows, or the iteration whose rows to use
        :return: the optimal value, the weights (least L1 norm among the minimisers, in
            ``trainable_parameters`` order), the hinges and the solver's time
        """
        check_refit_head("exact", self.policy, self.l2, self.classification_loss)
        n_params = sum(p.numel() for p in self.trainable_parameters())
        return solve(self._hinges(iteration, self.replay_buffer.label_counts(iteration)), n_params)

    def _objective(self, batch: InterventionSamples, counts: dict[str, int], scale: float) -> EILLoss:
        return eil_loss(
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
            ranking_reduction=self.ranking_reduction,
            loss_mean=self.loss_mean,
        )

    def evaluate_loss(self, iteration: int | None = None) -> EILLoss:
        """The exact value of eq. (14) on all aggregated data, or on one iteration's rows.

        :param iteration: ``None`` for all rows, or the iteration whose rows to score
        """
        counts = self.replay_buffer.label_counts(iteration)
        total = EILLoss(th.zeros(()), th.zeros(()), th.zeros(()))
        with th.no_grad():
            for part in self.replay_buffer.chunks(iteration):
                value = self._objective(part, counts, 1.0)
                total = EILLoss(*(a + b.cpu() for a, b in zip(total, value, strict=True)))
                del part  # one chunk in memory at a time
        return total

    # -- logging (SB3's logger; history saved with the model) -------------------------------------------
    def _log_iteration(self, suboptimality: float | None, demonstration: bool, log_interval: int) -> None:
        stats = self.replay_buffer.stats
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
        fitted = None if self.aggregate else self._row_iteration - 1  # the data of the last refit
        final, counts = self.evaluate_loss(fitted), self.replay_buffer.label_counts(fitted)
        scalars = {
            "train/loss": final.loss.item(),
            "train/loss_bounds": final.bounds.item(),
            "train/loss_classification": final.classification.item(),
            **{f"train/n_{label}": n for label, n in counts.items()},
            "rollout/expert_samples": self.expert_samples,
            "rollout/total_samples": self.num_timesteps,
            "rollout/interventions": stats.takeovers,  # the contract's name: takeovers, events
            "rollout/intervention_rate": record["intervention_rate"],
            **({"eval/suboptimality": suboptimality} if suboptimality is not None else {}),
        }
        # the refits of this iteration: their time, and the L-BFGS evaluations or epochs they took
        scalars.update({f"train/refit_{name}": value for name, value in self._refit_totals.items()})
        self._refit_totals = {}
        for key, value in scalars.items():
            self.logger.record(key, value)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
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
