"""Wrappers: the expert gate and the observation/action wrappers of the tasks."""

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
]
