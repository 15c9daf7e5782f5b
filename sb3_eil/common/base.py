"""The short name of :mod:`sb3_eil.common.intervention_algorithm`, which the design notes and user code use."""

from sb3_eil.common.episodes import ClosedEpisode, IterationStats, Labeler
from sb3_eil.common.intervention_algorithm import InterventionAlgorithm, SelfInterventionAlgorithm

__all__ = ["ClosedEpisode", "InterventionAlgorithm", "IterationStats", "Labeler", "SelfInterventionAlgorithm"]
