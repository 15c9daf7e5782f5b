"""The expert protocol and the experts that wrap plain functions, weights and SB3 models."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np


def masked_argmin(costs: np.ndarray, action_mask: np.ndarray | None) -> int:
    """The first action of least cost among the available ones (all of them when ``action_mask`` is None).

    :param costs: one cost per discrete action, shape ``(n_actions,)``
    :param action_mask: which actions are available (sb3-contrib's ``action_masks()``), or None
    """
    if action_mask is None:
        return int(np.argmin(costs))
    mask = np.asarray(action_mask, dtype=bool)
    if mask.shape != np.shape(costs):
        raise ValueError(f"the action mask has shape {mask.shape}, the expert scores {np.shape(costs)} actions")
    if not mask.any():
        raise ValueError("the action mask marks no action as available: action_masks() must allow at least one")
    return int(np.flatnonzero(mask)[np.argmin(np.asarray(costs)[mask])])


class Expert:
    """An expert: a policy ``act(obs)`` and, optionally, a score ``cost(obs, action)``.

    Higher cost is worse. An expert without a score (a human, a bare policy) raises
    ``NotImplementedError`` from :meth:`cost`, and ``has_cost`` is false. The wrapper then refuses
    a gate that needs a cost.

    Where the env has action masks, the wrapper and the validation set call :meth:`act_masked`.
    It defaults to :meth:`act`. An expert that knows its action values overrides it to choose
    among the available actions only.

    :param default_threshold: the cost above which this expert takes over by default
        (``None`` where unknown)
    """

    def __init__(self, default_threshold: float | None = None) -> None:
        self.default_threshold = default_threshold

    @property
    def has_cost(self) -> bool:
        """Whether :meth:`cost` is implemented."""
        return type(self).cost is not Expert.cost

    def act(self, obs: Any) -> Any:
        """The expert's action for one (unbatched) observation.

        :param obs: the observation, the expert's view
        """
        raise NotImplementedError(f"{type(self).__name__} does not implement act(obs)")

    def act_masked(self, obs: Any, action_mask: np.ndarray | None) -> Any:
        """The expert's action where only the actions with ``action_mask`` true are available.

        The default is :meth:`act`, which ignores the mask. Override it to respect the mask.

        :param obs: one (unbatched) observation, the expert's view
        :param action_mask: which actions are available in the current state (bool, one per
            action), or None when the env has no ``action_masks()``
        """
        return self.act(obs)

    def cost(self, obs: Any, action: Any) -> float:
        """How bad ``action`` is in ``obs`` according to the expert (higher is worse).

        :param obs: one (unbatched) observation, the expert's view
        :param action: the action to score
        """
        raise NotImplementedError(
            f"{type(self).__name__} has no cost: it cannot drive a ThresholdGate or be used for "
            "validation suboptimality; give it a cost function or use a HumanGate"
        )

    def costs(self, obs: Any, n_actions: int | None = None) -> np.ndarray:
        """The cost of every discrete action in ``obs``, shape ``(n_actions,)``.

        The default loops over :meth:`cost`; experts with a vectorised score override it.

        :param obs: one observation (the expert's view)
        :param n_actions: number of actions (default: the expert's own ``n_actions``)
        """
        n_actions = n_actions or getattr(self, "n_actions", None)
        if n_actions is None:
            raise ValueError(f"{self!r} does not know its number of actions: pass n_actions")
        return np.array([self.cost(obs, a) for a in range(n_actions)], dtype=np.float64)

    def reset(self) -> None:
        """Called when the wrapped env resets (a human expert may re-centre its controls)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(default_threshold={self.default_threshold})"


class CallableExpert(Expert):
    """An expert made of plain functions.

    :param act_fn: ``obs -> action``
    :param cost_fn: ``(obs, action) -> float`` (higher is worse), or ``None`` for no cost
    :param default_threshold: default takeover threshold on ``cost_fn``
    :param n_actions: number of discrete actions (lets :meth:`costs` enumerate them)
    :param name: shown in error messages
    """

    def __init__(
        self,
        act_fn: Callable[[Any], Any],
        cost_fn: Callable[[Any, Any], float] | None = None,
        default_threshold: float | None = None,
        n_actions: int | None = None,
        name: str | None = None,
    ) -> None:
        super().__init__(default_threshold)
        self.act_fn = act_fn
        self.cost_fn = cost_fn
        self.n_actions = n_actions
        self.name = name or getattr(act_fn, "__name__", "act_fn")

    @property
    def has_cost(self) -> bool:
        return self.cost_fn is not None

    def act(self, obs: Any) -> Any:
        return self.act_fn(obs)

    def cost(self, obs: Any, action: Any) -> float:
        if self.cost_fn is None:
            return super().cost(obs, action)
        return self.cost_fn(obs, action)  # as given: the wrapper checks it is a number

    def __repr__(self) -> str:
        return f"CallableExpert({self.name})"


class LinearExpert(Expert):
    """The paper's simulated expert: a linear score over per-action features.

    The observation is a matrix ``f`` of shape ``(n_actions, d)``, row ``a`` holding the features
    ``f(s, a)``. Then ``cost(s, a) = theta . f(s, a)`` and ``act(s) = argmin_a cost(s, a)``.

    :param theta: the weights ``theta_E``, shape ``(d,)``
    :param default_threshold: the takeover threshold ``B_E``
    """

    def __init__(self, theta: np.ndarray | Sequence[float], default_threshold: float | None = None) -> None:
        super().__init__(default_threshold)
        self.theta = np.asarray(theta, dtype=np.float64)
        if self.theta.ndim != 1:
            raise ValueError(f"theta must be a vector of feature weights, got shape {self.theta.shape}")

    def costs(self, obs: Any, n_actions: int | None = None) -> np.ndarray:
        features = np.asarray(obs, dtype=np.float64)
        if features.ndim != 2 or features.shape[1] != len(self.theta):
            raise ValueError(
                f"LinearExpert with {len(self.theta)} weights needs observations of shape "
                f"(n_actions, {len(self.theta)}), got {features.shape}"
            )
        return features @ self.theta

    def act(self, obs: Any) -> int:
        return self.act_masked(obs, None)

    def act_masked(self, obs: Any, action_mask: np.ndarray | None) -> int:
        return masked_argmin(self.costs(obs), action_mask)

    def cost(self, obs: Any, action: Any) -> float:
        return float(self.costs(obs)[int(action)])

    def __repr__(self) -> str:
        return f"LinearExpert(theta={self.theta.tolist()}, default_threshold={self.default_threshold})"


class PolicyExpert(Expert):
    """Any SB3 model (or policy) as an expert: ``act = predict(obs, deterministic=True)``; no cost.

    :param model: an object with SB3's ``predict(obs, deterministic=...)``
    """

    def __init__(self, model: Any) -> None:
        super().__init__(None)
        self.model = model

    def act(self, obs: Any) -> Any:
        action, _ = self.model.predict(obs, deterministic=True)
        return action

    def __repr__(self) -> str:
        return f"PolicyExpert({type(self.model).__name__})"
