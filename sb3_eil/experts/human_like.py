"""A human-like simulated expert for the paper's Table 2 regime: late, and jerky once in control.

The paper explains HG-DAgger's jerky weaving on the robot by its data (section 5.2, Fig. 7). Most
samples are the human's "jerky explicit recovery". The simulated expert of the other experiments
recovers as smoothly as it drives. :class:`HumanLikeExpert` keeps a base expert's cost, so the
gate fires where the base expert's would. Its recovery is a human's: full lock toward the path.
:func:`human_like_gate` adds a human's late reaction and a minimum takeover to the threshold gate.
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

    ``act`` chooses between the library's two extremes: the hardest right (index 0) and the
    hardest left (the last). With an action mask, they are the first and the last available
    primitives. It reads the feature matrix ``f(s, a)`` alone and picks, in order:

    - the smaller ``boundary`` feature (a human does not steer into a wall it sees);
    - on a tie, the smaller ``path_distance`` (toward the path);
    - on a tie of both, the hardest right.

    The cost and the default threshold are the base expert's. So a gate takes over and hands
    back where it would for the base expert.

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
    """The paper's threshold gate with a human's reaction delay and minimum takeover length.

    It is ``MinTakeoverGate(DelayedGate(ThresholdGate(threshold), delay), min_steps)``. The
    takeover comes ``delay`` steps after the cost first exceeds ``threshold``. The expert then
    keeps control for at least ``min_steps`` steps. It hands back once the learner's action costs
    at most ``threshold``.

    :param threshold: the expert's ``B_E`` (the driving tasks': ``EXPERT_THRESHOLD``, 0.0)
    :param delay: reaction delay, in steps (>= 0)
    :param min_steps: minimum expert steps per takeover (>= 1)
    """
    return MinTakeoverGate(DelayedGate(ThresholdGate(threshold), delay), min_steps)
