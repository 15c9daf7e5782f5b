"""DAgger (Ross et al. 2011): the expert labels every state the learner visits."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from stable_baselines3.common.type_aliases import GymEnv

from sb3_eil.common.checks import check_hyperparameters
from sb3_eil.common.intervention_algorithm import InterventionAlgorithm
from sb3_eil.common.policies import QPolicy
from sb3_eil.wrappers.intervention import check_probability


class DAgger(InterventionAlgorithm):
    """DAgger: the learner drives, and the expert labels every state it visits.

    The expert's action is executed instead with probability ``beta_i``. ``l_C`` is fitted on
    every state.

    :param policy: policy class or alias, or the env as the first argument
    :param env: an intervention env (its wrapper runs in label mode)
    :param p: ``beta_i = p ** (i - 1)`` at iteration ``i`` (``i`` = refits done + 1), so the
        first iteration is the expert's
    :param beta_schedule: a callable ``i -> beta_i`` instead of ``p``
    :param kwargs: the shared options of :class:`~sb3_eil.common.intervention_algorithm.InterventionAlgorithm`
    """

    wrapper_mode = "label"

    def __init__(
        self,
        policy: str | type[QPolicy] | GymEnv | None = None,
        env: GymEnv | str | None = None,
        p: float = 0.5,
        beta_schedule: Callable[[int], float] | None = None,
        **kwargs: Any,
    ) -> None:
        self.p = check_hyperparameters(p=p)["p"]  # the rule the YAML reader applies too
        self.beta_schedule = beta_schedule
        super().__init__(policy, env, **kwargs)

    def beta(self, iteration: int) -> float:
        """The probability of executing the expert's action at iteration ``iteration`` (from 1)."""
        value = self.beta_schedule(iteration) if self.beta_schedule is not None else self.p ** (iteration - 1)
        return check_probability(value, "beta")

    def _on_iteration_start(self) -> None:
        beta = self.beta(self.n_refits + 1)
        self._training_env.env_method("set_beta", beta)
        self.logger.record("rollout/beta", beta)
