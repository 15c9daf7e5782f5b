"""The MDP of the paper's Appendix B, on which HG-DAgger never stops being intervened on.

The appendix's Fig. 9 is missing from the text, so the MDP is rebuilt from its words. The learner
chooses Left (0) or Right (1) at ``s0`` and ``s1``. ``s2`` and ``s3`` lead to the end whatever
the action::

    s0 --L--> s1 --L (cost 10)--> s3 --> end        the expert's recovery
     |         \\--R (cost 20)--> end (crash)
     \\--R--> s2 --> end

The expert's value is 0 everywhere but ``V(s1) = -10``. Its cost is ``-V(s)`` whatever the
action, with threshold 9. So it takes over on entering ``s1``, demonstrates ``(s1, L)`` and hands
back in ``s3``. Observations are one-hot features ``f(s, a) = e_{2s + a}`` of shape ``(2, 8)``,
so ``ActionFeaturePolicy`` is tabular.

Count a penalty of 1 per BAD step (``alpha_l = alpha_e = 1``) and per misclassified expert
step. Then the four tabular policies score the appendix's losses::

    policy              l_B  l_C
    (s0, L), (s1, L)     2    0
    (s0, L), (s1, R)     2    1
    (s0, R), (s1, L)     0    0
    (s0, R), (s1, R)     0    0

HG-DAgger fits ``l_C`` alone, which is 0 for the first policy. So it can settle there and be
intervened on forever. EIL's ``l_B`` of 2 pushes it to go right at ``s0``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_eil.lazy import lazy_attributes

if TYPE_CHECKING:
    from sb3_eil.experts.registry import counter_example_expert  # noqa: F401  (made lazily below)

S0, S1, S2, S3 = range(4)
LEFT, RIGHT = 0, 1
#: (state, action) -> (next state or None for the end, edge cost)
TRANSITIONS = {
    (S0, LEFT): (S1, 0.0),
    (S0, RIGHT): (S2, 0.0),
    (S1, LEFT): (S3, 10.0),
    (S1, RIGHT): (None, 20.0),  # crash
    (S2, LEFT): (None, 0.0),
    (S2, RIGHT): (None, 0.0),
    (S3, LEFT): (None, 0.0),
    (S3, RIGHT): (None, 0.0),
}
#: the expert's value of each state; good enough means >= -9
EXPERT_VALUE = np.array([0.0, -10.0, 0.0, 0.0])
EXPERT_THRESHOLD = 9.0
EXPERT_POLICY = np.array([RIGHT, LEFT, LEFT, LEFT])


class CounterExampleEnv(gym.Env):
    """Appendix B's MDP (see the module docstring). Reward: minus the edge cost."""

    metadata = {"render_modes": [], "action_features": True}

    def __init__(self) -> None:
        self.observation_space = spaces.Box(0.0, 1.0, shape=(2, 8), dtype=np.float32)
        self.action_space = spaces.Discrete(2)
        self.state = S0

    def observation(self) -> np.ndarray:
        obs = np.zeros((2, 8), dtype=np.float32)
        obs[[LEFT, RIGHT], [2 * self.state + LEFT, 2 * self.state + RIGHT]] = 1.0
        return obs

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.state = S0
        return self.observation(), {"state": self.state}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        next_state, cost = TRANSITIONS[(self.state, int(action))]
        info = {"state": self.state}
        if next_state is None:
            info["is_success"] = self.state != S1  # leaving s1 to the right is the crash
            return self.observation(), -cost, True, False, info
        self.state = next_state
        return self.observation(), -cost, False, False, info


def state_of(obs: np.ndarray) -> int:
    """The state encoded in an observation."""
    return int(np.argmax(obs[LEFT]) // 2)


# the expert is built on the experts' side, so importing the task loads no expert
__getattr__, __dir__ = lazy_attributes(__name__, {"counter_example_expert": "sb3_eil.experts.registry"})
