"""What the ``InterventionWrapper`` checks at every step, with errors that name the step and the culprit.

Bad values here would not crash. A NaN observation or cost turns the learner's parameters into
NaN, and the run goes on looking fine. A gate that returns a string is always "true". So each is
refused at its step, naming the env, expert or gate responsible.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np
from gymnasium import spaces


def check_discrete(action_space: spaces.Space, who: str) -> None:
    """The algorithms rank actions ``0 .. n-1``: a ``Discrete(n, start != 0)`` space is refused."""
    if isinstance(action_space, spaces.Discrete) and int(action_space.start) != 0:
        raise ValueError(
            f"{who} needs actions 0 .. n-1, got {action_space} (start={int(action_space.start)}): "
            "shift them, e.g. with a gymnasium.ActionWrapper returning action + start"
        )


def n_discrete_actions(action_space: spaces.Space, who: str) -> int:
    """The number of actions of a ``Discrete`` space: what action masks and expert costs run over."""
    if not isinstance(action_space, spaces.Discrete):
        raise TypeError(f"{who} needs a Discrete action space, got {action_space}")
    return int(action_space.n)


def check_observation(obs: Any, step: int, where: str, space: spaces.Space | None = None) -> None:
    """Refuse an observation whose shape differs from ``space``'s, or that holds NaN or inf.

    The shape is checked for a ``Box`` and for the ``Box`` entries of a ``Dict``.

    :param obs: the observation
    :param step: the wrapper's step, for the message
    :param where: ``"reset"`` or ``"step"``, for the message
    :param space: the observation space (None: no shape check)
    """
    parts = obs.items() if isinstance(obs, dict) else [("", obs)]
    for key, value in parts:
        array = np.asarray(value)
        expected = space.spaces.get(key) if isinstance(space, spaces.Dict) else space
        if isinstance(expected, spaces.Box) and array.shape != expected.shape:
            name = f" (key {key!r})" if key else ""
            raise ValueError(
                f"step {step}: the env's {where} observation{name} has shape {array.shape}, and its observation "
                f"space {expected} says {expected.shape}: fix the env, or its observation_space"
            )
        if np.issubdtype(array.dtype, np.floating) and not np.isfinite(array).all():
            bad = "NaN" if np.isnan(array).any() else "inf"
            name = f" (key {key!r})" if key else ""
            raise ValueError(
                f"step {step}: the env's {where} observation{name} holds {bad}: the learner's parameters would "
                "become NaN. Fix the env, or clip/replace the values in an ObservationWrapper"
            )


def _scalar(value: Any) -> Any:
    """A one-element array as its element (an expert may return ``np.array([x])``)."""
    return value.reshape(()).item() if isinstance(value, np.ndarray) and value.size == 1 else value


def _is_real(value: Any) -> bool:
    """A real number, not a bool (``True`` would pass ``numbers.Real`` as 1)."""
    return not isinstance(value, bool) and isinstance(value, numbers.Real)


def check_cost(cost: Any, step: int, expert: Any) -> float:
    """An expert's cost is a real number, not NaN (``+-inf`` is allowed: always / never take over)."""
    cost = _scalar(cost)
    if not _is_real(cost):
        raise TypeError(
            f"step {step}: expert {expert!r} returned cost {cost!r} ({type(cost).__name__}): "
            "cost(obs, action) must return a float (higher is worse)"
        )
    if math.isnan(cost):
        raise ValueError(f"step {step}: expert {expert!r} returned a NaN cost: cost(obs, action) must be a number")
    return float(cost)


def check_control(control: Any, step: int, expert: Any) -> float:
    """A continuous expert's steering is a finite real number."""
    value = _scalar(control)
    if not _is_real(value) or not math.isfinite(value):
        raise ValueError(
            f"step {step}: expert {expert!r} returned control {control!r}: act_continuous(obs) must return a "
            "finite steering angle (rad)"
        )
    return float(value)


def check_gate(decision: Any, step: int, gate: Any) -> bool:
    """A gate decides with a bool (a string or a number would silently count as true)."""
    if not isinstance(decision, bool | np.bool_):
        raise TypeError(
            f"step {step}: gate {gate!r} returned {decision!r} ({type(decision).__name__}): "
            "a gate's __call__(in_control, cost) must return True (the expert is in control) or False"
        )
    return bool(decision)


def check_mask(mask: np.ndarray, n_actions: int, step: int) -> np.ndarray:
    """An action mask has one entry per action and at least one available action."""
    if mask.shape != (n_actions,):
        raise ValueError(
            f"step {step}: the env's action_masks() has shape {mask.shape}, the action space has {n_actions} "
            f"actions: return a boolean array of shape ({n_actions},)"
        )
    if not mask.any():
        raise ValueError(
            f"step {step}: the env's action_masks() marks every action unavailable: at least one must be "
            "available (True) in every state"
        )
    return mask


def check_expert_action(action: int, mask: np.ndarray | None, step: int | str, expert: Any) -> None:
    """An expert never chooses an action the env marks unavailable.

    :param step: the step (or where it is, e.g. ``"validation episode 0, step 3"``), for the message
    """
    if mask is not None and not mask[action]:
        raise ValueError(
            f"{_at(step)}: expert {expert!r} chose action {action}, which the env's action_masks() marks "
            "unavailable: override act_masked(obs, action_mask) to choose among the available actions"
        )


def _at(step: int | str) -> str:
    return f"step {step}" if isinstance(step, int) else step


def as_action(raw: Any, action_space: spaces.Space) -> Any:
    """A ``Discrete`` action as a plain int (SB3 and experts hand over 0-d or 1-element arrays).

    :param raw: the action given
    :param action_space: the env's action space
    """
    if isinstance(action_space, spaces.Discrete):
        array = np.asarray(raw)
        if array.size == 1 and np.issubdtype(array.dtype, np.integer):
            return int(array.reshape(()))
    return raw


def check_expert_choice(
    raw: Any, action_space: spaces.Space, mask: np.ndarray | None, step: int | str, expert: Any
) -> Any:
    """An expert's action is an element of the env's action space and, with masks, an available one.

    For a ``Discrete`` space, a one-element integer array is read as its int.

    :param raw: what the expert's ``act`` returned
    :param action_space: the env's action space
    :param mask: the available actions, or ``None``
    :param step: the step (or where it is), for the message
    :param expert: the expert, for the message
    :return: the action (a plain int for a ``Discrete`` space)
    """
    action = as_action(raw, action_space)
    if not action_space.contains(action):
        raise ValueError(
            f"{_at(step)}: expert {expert!r} returned action {raw!r}, which is not in the env's action space "
            f"{action_space}: make its act(obs) return an element of that space"
        )
    if mask is not None:
        check_expert_action(action, mask, step, expert)
    return action
