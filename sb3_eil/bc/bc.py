"""Behavioural cloning: the expert always drives; its actions are fitted with ``l_C``."""

from __future__ import annotations

from sb3_eil.common.intervention_algorithm import InterventionAlgorithm


class BC(InterventionAlgorithm):
    """BC: every iteration is one more expert episode; every step is INTERVENTION.

    Options: see :class:`~sb3_eil.common.intervention_algorithm.InterventionAlgorithm`.
    """

    wrapper_mode = "expert"
