"""Wrappers: the expert gates, the ``InterventionWrapper`` and the YAML env factory.

The gates need only numpy, so an expert can import them without loading the wrapper, which
imports the experts. The wrapper and the factory are imported on first access (PEP 562).
"""

from typing import TYPE_CHECKING

from sb3_eil.lazy import lazy_attributes
from sb3_eil.wrappers.gates import DelayedGate, Gate, GateWrapper, HumanGate, MinTakeoverGate, NoisyGate, ThresholdGate

if TYPE_CHECKING:
    from sb3_eil.config.factory import intervention_wrapper
    from sb3_eil.wrappers.intervention import MODES, InterventionWrapper, ReportedExpert, ReportedInterventionWrapper

__all__ = [
    "MODES",
    "DelayedGate",
    "Gate",
    "GateWrapper",
    "HumanGate",
    "InterventionWrapper",
    "MinTakeoverGate",
    "NoisyGate",
    "ReportedExpert",
    "ReportedInterventionWrapper",
    "ThresholdGate",
    "intervention_wrapper",
]

__getattr__, __dir__ = lazy_attributes(
    __name__,
    {
        **dict.fromkeys(
            ("MODES", "InterventionWrapper", "ReportedExpert", "ReportedInterventionWrapper"),
            "sb3_eil.wrappers.intervention",
        ),
        "intervention_wrapper": "sb3_eil.config.factory",
    },
)
