"""Experts: who takes over, and how bad they find the learner's action.

The experts that need torch, SB3, pygame or shapely are imported on first access (PEP 562). So
the wrapper and the gates need only numpy.
"""

from typing import TYPE_CHECKING

from sb3_eil.experts.base import CallableExpert, Expert, LinearExpert, PolicyExpert, masked_argmin
from sb3_eil.experts.human_like import HumanLikeExpert, human_like_gate
from sb3_eil.experts.registry import known_experts, make_expert, register_expert
from sb3_eil.lazy import lazy_attributes

if TYPE_CHECKING:
    from sb3_eil.experts.continuous import ContinuousExpert, PurePursuitExpert
    from sb3_eil.experts.dqn import DQNExpert
    from sb3_eil.experts.features import ExpertFeaturesExtractor
    from sb3_eil.experts.keyboard import KeyboardExpert

__all__ = [
    "CallableExpert",
    "ContinuousExpert",
    "DQNExpert",
    "Expert",
    "ExpertFeaturesExtractor",
    "HumanLikeExpert",
    "KeyboardExpert",
    "LinearExpert",
    "PolicyExpert",
    "PurePursuitExpert",
    "human_like_gate",
    "known_experts",
    "make_expert",
    "masked_argmin",
    "register_expert",
]

__getattr__, __dir__ = lazy_attributes(
    __name__,
    {
        "ContinuousExpert": "sb3_eil.experts.continuous",
        "PurePursuitExpert": "sb3_eil.experts.continuous",
        "DQNExpert": "sb3_eil.experts.dqn",
        "ExpertFeaturesExtractor": "sb3_eil.experts.features",
        "KeyboardExpert": "sb3_eil.experts.keyboard",
    },
)
