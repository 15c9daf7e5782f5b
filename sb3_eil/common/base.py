"""The short name of :mod:`sb3_eil.common.intervention_algorithm`, which code and docs use too."""

from sb3_eil.common.episodes import ClosedEpisode, IterationStats, Labeler
from sb3_eil.common.intervention_algorithm import InterventionAlgorithm, SelfInterventionAlgorithm

__all__ = ["ClosedEpisode", "InterventionAlgorithm", "IterationStats", "Labeler", "SelfInterventionAlgorithm"]
