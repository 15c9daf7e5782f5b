"""A human-like simulated expert for the paper's Table 2 regime: late, and jerky once in control.

The paper explains HG-DAgger's jerky weaving on the robot (section 5.2, Table 2, Fig. 7) by its
data: mostly the human's "jerky explicit recovery" samples. The simulated expert of the other
experiments is an ``argmin`` over the same smooth cost as the learner, so its recoveries are as
smooth as its driving. :class:`HumanLikeExpert` keeps a base expert's judgement (its cost, so the
gate fires where the base expert's would) and replaces its recovery by a human's: full lock
toward the reference path. :func:`human_like_gate` adds the human's late reaction
(:class:`~sb3_eil.wrappers.DelayedGate`) and a minimum takeover
(:class:`~sb3_eil.wrappers.MinTakeoverGate`) around the paper's threshold gate.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_eil.experts.base import Expert
from sb3_eil.wrappers.gates import DelayedGate, MinTakeoverGate, ThresholdGate

#: Feature columns read (``sb3_eil.envs.driving.FEATURE_NAMES``): boundary violation, path distance.
BOUNDARY, PATH_DISTANCE = 0, 3


class HumanLikeExpert(Expert):
    """A base expert's cost with a human's recovery: the extreme-steering primitive toward the path.

    ``act`` / ``act_masked`` choose between the two extreme primitives of the motion-primitive
    library (index 0 the hardest right, the last the hardest left:
    :func:`sb3_eil.envs.primitives.build_library`), from the feature matrix ``f(s, a)`` alone
    (the base expert's view): the one with the smaller ``boundary`` feature (column 0: a human
    does not steer into a wall it sees), then, on a tie, the smaller ``path_distance`` (column 3:
    toward the path), then, if both are equal too, the hardest right (index 0). With an action
    mask, the two extremes are the first and the last available primitives.

    ``cost``, ``costs``, ``has_cost`` and ``default_threshold`` are the base expert's, so a gate
    takes over and hands back where it would for the base expert.

    :param base: the expert whose cost judges the learner (e.g. the driving tasks' default
        ``LinearExpert``); it must score the feature matrix of shape ``(n_primitives, 5)``
    """

    def __init__(self, base: Expert) -> None:
        super().__init__(base.default_threshold)
        self.base = base

    @property
    def has_cost(self) -> bool:
        return self.base.has_cost

    def act(self, obs: Any) -> int:
        return self.act_masked(obs, None)

    def act_masked(self, obs: Any, action_mask: np.ndarray | None) -> int:
        features = np.asarray(obs, dtype=np.float64)
        if features.ndim != 2 or features.shape[1] <= PATH_DISTANCE:
            raise ValueError(
                f"HumanLikeExpert reads the driving feature matrix (n_primitives, 5), got shape {features.shape}: "
                "use it on the motion-primitive tasks' features (or their expert_obs=action_features view)"
            )
        available = np.flatnonzero(action_mask) if action_mask is not None else np.arange(len(features))
        if available.size == 0:
            raise ValueError("the action mask marks no action as available: action_masks() must allow at least one")
        extremes = (int(available[0]), int(available[-1]))  # hardest right, hardest left
        # the wall first (toward the path first cuts RightTurn's wall tip on every seed, as the
        # pure path follower does), then toward the path; min() keeps the hardest right on a tie
        return min(extremes, key=lambda a: (features[a, BOUNDARY], features[a, PATH_DISTANCE]))

    def cost(self, obs: Any, action: Any) -> float:
        return self.base.cost(obs, action)

    def costs(self, obs: Any, n_actions: int | None = None) -> np.ndarray:
        return self.base.costs(obs, n_actions)

    def reset(self) -> None:
        self.base.reset()

    def __repr__(self) -> str:
        return f"HumanLikeExpert({self.base!r})"


def human_like_gate(threshold: float, delay: int, min_steps: int) -> MinTakeoverGate:
    """The paper's threshold gate with a human's reaction delay and minimum takeover length:
    ``MinTakeoverGate(DelayedGate(ThresholdGate(threshold), delay), min_steps)``.

    The takeover comes ``delay`` steps after the cost first exceeds ``threshold``; once in control
    the expert keeps it at least ``min_steps`` steps, then hands back when the learner's action
    costs at most ``threshold`` again.

    :param threshold: the expert's ``B_E`` (the driving tasks': ``EXPERT_THRESHOLD``, 0.0)
    :param delay: reaction delay, in steps (>= 0)
    :param min_steps: minimum expert steps per takeover (>= 1)
    """
    return MinTakeoverGate(DelayedGate(ThresholdGate(threshold), delay), min_steps)
