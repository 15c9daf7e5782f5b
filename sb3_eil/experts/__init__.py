"""Experts: who takes over, and how bad they find the learner's action."""

from sb3_eil.experts.base import CallableExpert, Expert, LinearExpert, PolicyExpert, masked_argmin
from sb3_eil.experts.dqn import DQNExpert
from sb3_eil.experts.features import ExpertFeaturesExtractor
from sb3_eil.experts.registry import known_experts, make_expert, register_expert

__all__ = [
    "CallableExpert",
    "DQNExpert",
    "Expert",
    "ExpertFeaturesExtractor",
    "LinearExpert",
    "PolicyExpert",
    "known_experts",
    "make_expert",
    "masked_argmin",
    "register_expert",
]
