"""``CostLearner``: the cost ``Q(s, a)`` fitted to the labelled rows, eq. (14) minimised by the refit.

The policy is greedy over ``Q``. :meth:`CostLearner.train` is the refit of Algorithm 1
(Follow-the-Leader). It minimises eq. (14) on all aggregated rows, as ``refit`` says.
:class:`~sb3_eil.common.intervention_algorithm.InterventionAlgorithm` collects those rows.
"""

from __future__ import annotations

import time
from typing import Any, cast

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import configure_logger

from sb3_eil.common.buffers import InterventionSamples
from sb3_eil.common.checks import Refit, check_refit_head
from sb3_eil.common.exact import ExactSolution, solve
from sb3_eil.common.hinges import HingeCache, Hinges, Objective
from sb3_eil.common.losses import ClassificationLoss, EILLoss, LossMean, RankingReduction, eil_loss
from sb3_eil.common.refit import (
    EPOCH_TOLERANCE,
    LBFGS_TOLERANCE,
    epoch_refit,
    lbfgs_refit,
    minibatch_refit,
)
from sb3_eil.common.sb3_adapter import SB3Adapter


class CostLearner(SB3Adapter):
    """A greedy policy over a learned cost, refitted on the labelled rows by minimising eq. (14).

    :param policy: the policy class or alias
    :param env: the env to learn on (``None`` only when loading)
    :param learning_rate: the refit's learning rate (constant or schedule)
    :param refit: how a refit minimises eq. (14): ``"auto"``, ``"lbfgs"``, ``"epochs"``,
        ``"exact"`` or ``"minibatch"``
    :param refit_tolerance: the relative decrease of the loss below which a refit has converged
    :param n_epochs: with ``refit="minibatch"``, passes over the data instead of ``gradient_steps``
    :param reinit: refit from the first weights each time instead of warm-starting
    :param aggregate: fit on all aggregated rows; ``False``: on the newest iteration's only
    :param margin: the hinge margin ``m``
    :param classification_loss: ``"hinge"`` (the paper's ranking hinge) or ``"cross_entropy"``
    :param ranking_reduction: the hinge ``l_C`` summed over the other actions (eq. 13) or ``"mean"``
    :param loss_mean: ``"per_set"`` (eq. 14: a mean per set) or ``"pooled"`` (sets weighed by counts)
    :param l2: weight of an L2 penalty on the parameters
    :param kwargs: the options of :class:`~sb3_eil.common.sb3_adapter.SB3Adapter`
    """

    # the objective's weights; EIL exposes them as hyperparameters
    lam: float = 1.0
    bound: float = 0.0

    def __init__(
        self,
        policy: str | type[BasePolicy],
        env: GymEnv | None,
        learning_rate: float | Schedule,
        refit: Refit = "auto",
        refit_tolerance: float | None = None,
        n_epochs: int | None = None,
        reinit: bool = False,
        aggregate: bool = True,
        margin: float = 1.0,
        classification_loss: ClassificationLoss = "hinge",
        ranking_reduction: RankingReduction = "sum",
        loss_mean: LossMean = "per_set",
        l2: float = 0.0,
        **kwargs: Any,
    ) -> None:
        super().__init__(policy, env, learning_rate, **kwargs)
        self.refit = refit
        self.refit_tolerance = refit_tolerance
        self.n_epochs = n_epochs
        self.reinit = reinit
        self.aggregate = aggregate
        self.margin = margin
        self.classification_loss = classification_loss
        self.ranking_reduction = ranking_reduction
        self.loss_mean = loss_mean
        self.l2 = l2
        # progress, saved with the model
        self.n_refits = 0
        #: rows are numbered by iteration from here (past the iterations of resumed rows)
        self.iteration_offset = 0
        # run-time state, not saved
        #: the refits since the last logged iteration: seconds, L-BFGS evaluations, epochs
        self._refit_totals: dict[str, float] = {}
        #: a linear head's hinges, built once per row
        self._hinge_cache = HingeCache()

    def _setup_model(self) -> None:
        super()._setup_model()
        # the first refit of a fresh model fits the newest rows read back (aggregate=False)
        self.iteration_offset = max(self.iteration_offset, self.replay_buffer.max_iteration() - self.n_refits)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_refit_totals", "_hinge_cache"]

    @property
    def _row_iteration(self) -> int:
        """The iteration number stored with the rows collected now (the refit they first feed)."""
        return self.n_refits + self.iteration_offset

    @property
    def refit_method(self) -> str:
        """The refit ``refit`` resolves to: ``"auto"`` is ``"lbfgs"`` on a linear head, else ``"epochs"``."""
        if self.refit != "auto":
            return self.refit
        return "lbfgs" if self.policy.linear_head and self.classification_loss == "hinge" else "epochs"

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        """Refit (Follow-the-Leader): minimise eq. (14) on all aggregated data, as ``refit`` says.

        With ``aggregate=False`` it fits the newest iteration's rows only.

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
        """Undo a refit that made a weight NaN or inf, and raise naming the refit, the step and the cause.

        Otherwise ``keep_best`` would quietly return an older iterate, and every later refit stay NaN.
        """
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
        """Eq. (14) on all rows, or one iteration's, as hinges (a linear head's refit)."""
        objective = Objective(self.lam, self.bound, self.margin, self.ranking_reduction, self.loss_mean)
        return self._hinge_cache.rows(self.policy, self.replay_buffer, iteration).weighted(counts, objective)

    def exact_optimum(self, iteration: int | None = None) -> ExactSolution:
        """The minimum of eq. (14) on all aggregated rows (or one iteration's), as one linear program.

        The weights are left alone: it is the reference the other refits are measured against
        (:mod:`~sb3_eil.common.exact`).

        :param iteration: ``None`` for all rows, or the iteration whose rows to use
        :return: the optimal value, the weights (least L1 norm among the minimisers, in
            ``trainable_parameters`` order), the hinges and the solver's time
        """
        check_refit_head("exact", self.policy, self.l2, self.classification_loss)
        n_params = sum(p.numel() for p in self.trainable_parameters())
        return solve(self._hinges(iteration, self.replay_buffer.label_counts(iteration)), n_params)

    def _objective(self, batch: InterventionSamples, counts: dict[str, int], scale: float) -> EILLoss:
        """Eq. (14)'s terms on a batch; a set's mean is over all its rows (``counts``)."""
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

    def _record_refits(self) -> None:
        """Log the last refit's loss and label counts, and what the refits since the last log took."""
        fitted = None if self.aggregate else self._row_iteration - 1  # the rows of the last refit
        final, counts = self.evaluate_loss(fitted), self.replay_buffer.label_counts(fitted)
        scalars = {
            "train/loss": final.loss.item(),
            "train/loss_bounds": final.bounds.item(),
            "train/loss_classification": final.classification.item(),
            **{f"train/n_{label}": n for label, n in counts.items()},
            # their time, and the L-BFGS evaluations or epochs they took
            **{f"train/refit_{name}": value for name, value in self._refit_totals.items()},
        }
        self._refit_totals = {}
        for key, value in scalars.items():
            self.logger.record(key, value)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
