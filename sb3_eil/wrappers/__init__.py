"""Wrappers: the expert gate, the observation/action wrappers of the tasks, and the YAML env factory."""

from sb3_eil.wrappers.factory import intervention_wrapper
from sb3_eil.wrappers.gates import DelayedGate, Gate, GateWrapper, HumanGate, MinTakeoverGate, NoisyGate, ThresholdGate
from sb3_eil.wrappers.intervention import MODES, InterventionWrapper

__all__ = [
    "MODES",
    "DelayedGate",
    "Gate",
    "GateWrapper",
    "HumanGate",
    "InterventionWrapper",
    "MinTakeoverGate",
    "NoisyGate",
    "ThresholdGate",
    "intervention_wrapper",
]
