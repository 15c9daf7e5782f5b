"""An SB3 DQN as expert: its greedy policy acts, its Q-values score (the paper's section 5.3)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN

from sb3_eil.experts.base import Expert, masked_argmin

CostKind = Literal["value", "advantage"]


class DQNExpert(Expert):
    """A DQN expert: ``act = argmax_a Q(s, a)``, over the available actions where the env has masks.

    ``cost="value"`` (default) scores ``-Q(s, a)``, an absolute score like the paper's
    ``Q_E(s, a) > B_E``. ``cost="advantage"`` scores the gap ``max_a' Q(s, a') - Q(s, a)``; it is
    zero whenever the learner picks the expert's action, so it stops firing once the learner
    copies the expert even in a bad state, which is why it is not the default.

    :param model: a trained SB3 ``DQN``
    :param cost: ``"value"`` or ``"advantage"``
    :param default_threshold: default takeover threshold on the cost
    """

    def __init__(self, model: DQN, cost: CostKind = "value", default_threshold: float | None = None) -> None:
        super().__init__(default_threshold)
        if cost not in ("value", "advantage"):
            raise ValueError(f"cost={cost!r} is unknown: use 'value' (-Q) or 'advantage' (max Q - Q)")
        self.model = model
        self.cost_kind = cost
        self.n_actions = int(cast(spaces.Discrete, model.action_space).n)  # SB3's DQN acts in Discrete spaces only

    @classmethod
    def load(
        cls, path: str | Path, cost: CostKind = "value", default_threshold: float | None = None, **kwargs: Any
    ) -> DQNExpert:
        """Load any SB3 DQN zip; ``buffer_size=1`` so no replay buffer is allocated."""
        model = DQN.load(path, buffer_size=1, device=kwargs.pop("device", "cpu"), **kwargs)
        return cls(model, cost=cost, default_threshold=default_threshold)

    def q_values(self, obs: Any) -> np.ndarray:
        """``Q(s, .)`` for one observation, shape ``(n_actions,)``."""
        obs_tensor, _ = self.model.policy.obs_to_tensor(obs)
        with th.no_grad():
            return self.model.q_net(obs_tensor)[0].cpu().numpy().astype(np.float64)

    def costs(self, obs: Any, n_actions: int | None = None) -> np.ndarray:
        q = self.q_values(obs)
        return q.max() - q if self.cost_kind == "advantage" else -q

    def act(self, obs: Any) -> int:
        return self.act_masked(obs, None)

    def act_masked(self, obs: Any, action_mask: np.ndarray | None) -> int:
        """``argmax Q(s, a)`` over the available actions (all when ``action_mask`` is None)."""
        return masked_argmin(-self.q_values(obs), action_mask)

    def cost(self, obs: Any, action: Any) -> float:
        return float(self.costs(obs)[int(action)])

    def __repr__(self) -> str:
        return f"DQNExpert(cost={self.cost_kind!r}, default_threshold={self.default_threshold})"
