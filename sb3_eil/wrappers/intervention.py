"""``InterventionWrapper``: gives any Gymnasium env an expert who may take over."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_eil.experts.base import Expert
from sb3_eil.wrappers.checks import (
    check_cost,
    check_discrete,
    check_expert_action,
    check_gate,
    check_mask,
    check_observation,
    n_discrete_actions,
)
from sb3_eil.wrappers.gates import Gate, ThresholdGate

MODES = ("gated", "label", "expert", "monitor")


def check_probability(value: float, name: str) -> float:
    """Validate a probability (``beta``)."""
    if not 0.0 <= float(value) <= 1.0:
        raise ValueError(f"{name}={value} is outside [0, 1]: it is a probability")
    return float(value)


class InterventionWrapper(gym.Wrapper):
    """An env whose steps an expert may take over.

    ``step(learner_action)`` executes the learner's action or the expert's, by mode:

    - ``"gated"`` (EIL, HG-DAgger): the gate decides, step by step, who acts;
    - ``"label"`` (DAgger): the learner acts; the expert labels every step and its action is
      executed instead with probability ``beta``;
    - ``"expert"`` (BC): the expert always acts;
    - ``"monitor"`` (the default: evaluation): the learner always acts; the gate, when there
      is one, still runs, and the takeovers it would make are counted in ``would_takeovers``.
      So a wrapped env handed to SB3's ``evaluate_policy`` or ``EvalCallback`` scores the
      learner alone; each algorithm switches its training env to the mode it learns in for the
      duration of ``learn()``.

    Every step's ``info`` has ``intervened`` (the expert's action was executed),
    ``expert_sample`` (the step's action label came from the expert), ``takeover`` (a takeover
    started this step), ``would_intervene`` (monitor mode: the gate would have the expert in
    control), ``learner_action``, ``expert_action``, ``executed_action``, ``expert_cost`` (cost
    of the learner's action, ``None`` when the expert has none) and, when the env has
    ``action_masks()``, ``action_mask``: the mask of the state the action was taken in.

    :param env: the env to wrap
    :param expert: the expert (see :class:`sb3_eil.experts.Expert`)
    :param gate: decides takeovers in gated and monitor modes; default
        ``ThresholdGate(expert.default_threshold)`` when the expert has a cost and a threshold
    :param mode: one of ``"monitor"`` (default), ``"gated"``, ``"label"``, ``"expert"`` (settable later,
        also through ``VecEnv.env_method("set_mode", mode)``)
    :param expert_obs: ``env -> observation`` for the expert, where it differs from the
        learner's (a pixel learner and a state-based expert); called before each step
    :param beta: label mode's probability of executing the expert's action
    """

    def __init__(
        self,
        env: gym.Env,
        expert: Expert,
        gate: Gate | None = None,
        mode: str = "monitor",
        expert_obs: Callable[[gym.Env], Any] | None = None,
        beta: float = 0.0,
    ) -> None:
        super().__init__(env)
        check_discrete(env.action_space, "InterventionWrapper")
        if not isinstance(expert, Expert):
            raise TypeError(
                f"expert must be an sb3_eil.experts.Expert, got {type(expert).__name__}; "
                "wrap functions with CallableExpert(act_fn, cost_fn) or a model with PolicyExpert(model)"
            )
        self.expert = expert
        if gate is None and expert.has_cost and expert.default_threshold is not None:
            gate = ThresholdGate(expert.default_threshold)
        if gate is not None and gate.needs_cost and not expert.has_cost:
            raise ValueError(
                f"{gate!r} needs the expert's cost, but {expert!r} has none: give the expert a cost "
                "(CallableExpert(act_fn, cost_fn)) or use a gate that reads none (HumanGate)"
            )
        self.gate = gate
        self.expert_obs = expert_obs
        self.demonstrator: Expert | None = None
        self._mode = "monitor"
        self.set_mode(mode)
        self.beta = check_probability(beta, "beta")
        self._rng = np.random.default_rng()
        self._has_masks = has_wrapper_attr(env, "action_masks")
        self._obs: Any = None
        self._in_control = False
        self.total_steps = 0
        self.expert_samples = 0
        self.takeovers = 0
        self.would_takeovers = 0

    # -- settings the algorithms switch -------------------------------------------------------
    @property
    def mode(self) -> str:
        return self._mode

    @mode.setter
    def mode(self, mode: str) -> None:
        self.set_mode(mode)

    def set_mode(self, mode: str) -> None:
        """Switch mode (``"gated"``, ``"label"``, ``"expert"`` or ``"monitor"``)."""
        self.check_mode(mode)
        if mode != self._mode:
            self._in_control = False
        self._mode = mode

    def check_mode(self, mode: str) -> None:
        """Raise unless this wrapper can run in ``mode`` (gated mode needs a gate)."""
        if mode not in MODES:
            raise ValueError(f"mode={mode!r} is unknown: use one of {', '.join(map(repr, MODES))}")
        # monitor mode without a gate counts nothing: a cost-less expert (BC, DAgger) still wraps
        if mode == "gated" and self.gate is None:
            hint = "ThresholdGate(threshold)" if self.expert.has_cost else "HumanGate(pressed)"
            raise ValueError(
                f"mode={mode!r} needs a gate and none could be derived from {self.expert!r}: "
                f"pass gate={hint} to InterventionWrapper"
            )

    def set_demonstrator(self, demonstrator: Expert | None) -> None:
        """Let ``demonstrator`` act instead of the expert in expert mode (``None``: the expert again).

        The algorithms set it for their demonstration: every algorithm gets the same example
        trajectory even when the acting expert is another (a jerky, human-like one).
        """
        self.demonstrator = demonstrator

    def set_beta(self, beta: float) -> None:
        """Set label mode's probability of executing the expert's action."""
        self.beta = check_probability(beta, "beta")

    def counters(self) -> dict[str, int]:
        """Steps, expert samples, takeovers and would-be takeovers since construction."""
        return {
            "total_steps": self.total_steps,
            "expert_samples": self.expert_samples,
            "takeovers": self.takeovers,
            "would_takeovers": self.would_takeovers,
        }

    # -- gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        check_observation(obs, self.total_steps, "reset")
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if self.gate is not None:
            self.gate.reset(seed)
        self.expert.reset()
        self._in_control = False
        self._obs = obs
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._obs is None:
            raise RuntimeError("InterventionWrapper.step() called before reset()")
        learner_action = self._normalise(action)
        step = self.total_steps
        mask = None
        if self._has_masks:
            raw_mask = np.asarray(self.env.get_wrapper_attr("action_masks")(), dtype=bool)
            mask = check_mask(raw_mask, n_discrete_actions(self.action_space, "an env with action_masks()"), step)
        view = self.expert_obs(self.env) if self.expert_obs is not None else self._obs
        expert_action = self._expert_action(view, mask)
        cost = check_cost(self.expert.cost(view, learner_action), step, self.expert) if self.expert.has_cost else None

        was_in_control = self._in_control
        if self._mode in ("gated", "monitor") and self.gate is not None:
            self._in_control = check_gate(self.gate(was_in_control, cost), step, self.gate)
        intervened = {
            "gated": self._in_control,
            "monitor": False,
            "label": bool(self._rng.random() < self.beta),
            "expert": True,
        }[self._mode]
        expert_sample = intervened or self._mode == "label"
        takeover = self._in_control and not was_in_control and self._mode == "gated"
        would = self._in_control if self._mode == "monitor" else intervened

        executed = expert_action if intervened else learner_action
        obs, reward, terminated, truncated, info = self.env.step(executed)
        check_observation(obs, step + 1, "step")
        self._obs = obs
        self.total_steps += 1
        self.expert_samples += int(expert_sample)
        self.takeovers += int(takeover)
        self.would_takeovers += int(self._mode == "monitor" and self._in_control and not was_in_control)
        info.update(
            intervened=intervened,
            expert_sample=expert_sample,
            takeover=takeover,
            would_intervene=would,
            learner_action=learner_action,
            expert_action=expert_action,
            executed_action=executed,
            expert_cost=cost,
        )
        if mask is not None:
            info["action_mask"] = mask
        return obs, reward, terminated, truncated, info

    # -- helpers --------------------------------------------------------------------------------
    def _normalise(self, action: Any) -> Any:
        """Discrete actions as plain ints (SB3 hands over 0-d or 1-element arrays)."""
        if isinstance(self.action_space, spaces.Discrete):
            arr = np.asarray(action)
            if arr.size == 1 and np.issubdtype(arr.dtype, np.integer):
                return int(arr.reshape(()))
        return action

    def _expert_action(self, view: Any, mask: np.ndarray | None) -> Any:
        # in expert mode a demonstrator, when set, gives the action (the demonstration)
        expert = self.demonstrator if self.demonstrator is not None and self._mode == "expert" else self.expert
        raw = expert.act_masked(view, mask)  # act(view) for experts that ignore masks
        action = self._normalise(raw)
        if not self.action_space.contains(action):
            raise ValueError(
                f"step {self.total_steps}: expert {expert!r} returned action {raw!r}, which is not in the "
                f"env's action space {self.action_space}: make its act(obs) return an element of that space"
            )
        check_expert_action(action, mask, self.total_steps, expert)
        return action


def has_wrapper_attr(env: gym.Env, name: str) -> bool:
    """Whether ``env`` or one of the envs it wraps has attribute ``name``."""
    try:
        env.get_wrapper_attr(name)
    except AttributeError:
        return False
    return True
