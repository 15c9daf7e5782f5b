"""Expert Intervention Learning (Spencer et al. 2021, Algorithm 1)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from stable_baselines3.common.type_aliases import GymEnv

from sb3_eil.common.checks import check_hyperparameters
from sb3_eil.common.intervention_algorithm import InterventionAlgorithm
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION, Alpha, label_episode, settled_steps
from sb3_eil.common.policies import QPolicy


class EIL(InterventionAlgorithm):
    """EIL: learn a cost ``Q`` from when the expert takes over *and* from when it does not.

    The learner drives; the expert takes over when the gate fires. Learner steps the expert let
    pass are GOOD (``Q <= B``). The last ``alpha_l`` before a takeover, and the first ``alpha_e``
    of it, are BAD (``Q > B``). Expert steps are INTERVENTION (``Q(s, a_E) < Q(s, a')``). The
    objective is ``mean l_B + lam * mean l_C`` over all aggregated data (eq. 14). ``lam=0``
    learns from implicit feedback only (Corollary 1: e-stop style disengagements).

    :param policy: policy class or alias, or the env as the first argument (see the base class)
    :param env: an intervention env, a VecEnv of them, or an env id with a default expert
    :param alpha_l: learner steps before a takeover labelled BAD (int), or a fraction of the
        segment (float in [0, 1]); the paper uses the MPC horizon, 15
    :param alpha_e: first expert steps of a takeover also labelled BAD (the paper: 0)
    :param lam: weight of the classification (explicit feedback) term
    :param bound: the level set ``B`` (the paper: 0)
    :param label_rejected: also label the learner's rejected proposal ``(s_t, a^L_t)`` at each
        takeover BAD (beyond the paper: the gate judged it bad, but it was never executed)
    :param kwargs: the shared options of :class:`~sb3_eil.common.intervention_algorithm.InterventionAlgorithm`
    """

    kept_labels: ClassVar[int] = int(GOOD | BAD | INTERVENTION)

    def __init__(
        self,
        policy: str | type[QPolicy] | GymEnv | None = None,
        env: GymEnv | str | None = None,
        alpha_l: Alpha = 15,
        alpha_e: Alpha = 0,
        lam: float = 1.0,
        bound: float = 0.0,
        label_rejected: bool = False,
        **kwargs: Any,
    ) -> None:
        # the rules the YAML reader applies too (sb3_eil.common.checks.RULES)
        checked = check_hyperparameters(
            alpha_l=alpha_l, alpha_e=alpha_e, lam=lam, bound=bound, label_rejected=label_rejected
        )
        self.alpha_l, self.alpha_e = checked["alpha_l"], checked["alpha_e"]
        self.lam, self.bound, self.label_rejected = checked["lam"], checked["bound"], checked["label_rejected"]
        super().__init__(policy, env, **kwargs)

    def label_steps(self, intervened: np.ndarray, failed: bool) -> np.ndarray:
        return label_episode(intervened, self.alpha_l, self.alpha_e, failed)

    def settled_steps(self, intervened: np.ndarray) -> int:
        return settled_steps(intervened, self.alpha_l, self.alpha_e)
