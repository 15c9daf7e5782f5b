"""An SB3 DQN as expert: its greedy policy acts, its Q-values score (the paper's section 5.3)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN

from sb3_eil.experts.base import Expert, masked_argmin
from sb3_eil.experts.shipped import is_shipped
from sb3_eil.safe_load import unpickling

CostKind = Literal["value", "advantage"]


def load_dqn(path: str | Path, trust: bool = False, **kwargs: Any) -> DQN:
    """``DQN.load`` on the CPU with no replay buffer, its pickles read through :mod:`sb3_eil.safe_load`.

    A shipped expert loads as SB3 loads it. Any other zip holding objects beyond what SB3 saves is
    refused unless ``trust``.

    :param path: an SB3 DQN zip (``.zip`` may be left out, as SB3 allows)
    :param trust: unpickle with plain pickle (only for files you made or trust)
    :param kwargs: ``DQN.load``'s other arguments (``device`` defaults to ``"cpu"``)
    """
    kwargs.setdefault("device", "cpu")
    file = Path(path) if Path(path).is_file() else Path(f"{path}.zip")  # as SB3 adds the suffix
    with unpickling(file, trust or is_shipped(file)):
        return DQN.load(path, buffer_size=1, **kwargs)


class DQNExpert(Expert):
    """A DQN expert: ``act = argmax_a Q(s, a)``, over the available actions where the env has masks.

    ``cost="value"`` (default) scores ``-Q(s, a)``, an absolute score like the paper's
    ``Q_E(s, a) > B_E``. ``cost="advantage"`` scores the gap ``max_a' Q(s, a') - Q(s, a)``. The
    gap is zero whenever the learner picks the expert's action. So it stops firing once the
    learner copies the expert, even in a bad state.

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
        cls,
        path: str | Path,
        cost: CostKind = "value",
        default_threshold: float | None = None,
        trust: bool = False,
        **kwargs: Any,
    ) -> DQNExpert:
        """Load an SB3 DQN zip (:func:`load_dqn`: no replay buffer, objects through the allow-list).

        :param path: the zip
        :param cost: ``"value"`` or ``"advantage"``
        :param default_threshold: default takeover threshold on the cost
        :param trust: unpickle with plain pickle (only for zips you made or trust; a shipped
            expert needs no flag)
        :param kwargs: ``DQN.load``'s other arguments (``device`` defaults to ``"cpu"``)
        """
        return cls(load_dqn(path, trust, **kwargs), cost=cost, default_threshold=default_threshold)

    def q_values(self, obs: Any) -> np.ndarray:
        """``Q(s, .)`` for one observation, shape ``(n_actions,)``.

        :param obs: one (unbatched) observation
        """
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
