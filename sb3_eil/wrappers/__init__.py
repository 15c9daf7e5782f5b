"""Wrappers: the expert gate, the observation/action wrappers of the tasks, and the YAML env factory."""

from typing import TYPE_CHECKING

from sb3_eil.lazy import lazy_attributes
from sb3_eil.wrappers.gates import DelayedGate, Gate, GateWrapper, HumanGate, MinTakeoverGate, NoisyGate, ThresholdGate
from sb3_eil.wrappers.intervention import MODES, InterventionWrapper, ReportedExpert, ReportedInterventionWrapper

if TYPE_CHECKING:
    from sb3_eil.config.factory import intervention_wrapper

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

# The YAML env factory resolves names and may load a DQN zip (torch, SB3), so it is imported on
# first access of intervention_wrapper (PEP 562): the wrapper and the gates need numpy and
# gymnasium only (tests/test_imports.py).
__getattr__, __dir__ = lazy_attributes(__name__, {"intervention_wrapper": "sb3_eil.config.factory"})
