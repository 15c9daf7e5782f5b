"""The env factory of the YAML configs: an env in an :class:`InterventionWrapper`, built from names.

Both readers of the shipped configs call it as rl-zoo's ``env_wrapper``: ``sb3-eil train`` and
``python -m sb3_eil.zoo``. It needs neither rl_zoo3 nor any other optional dependency. The zoo's
reader hands over the file's strings as written. So each name for ``expert``, ``gate`` or
``expert_obs`` is checked here for its kind before it is called
(:func:`~sb3_eil.config.names.resolve_name`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import gymnasium as gym

from sb3_eil.config.names import resolve_name
from sb3_eil.experts import DQNExpert, Expert, make_expert
from sb3_eil.experts.registry import expert_view
from sb3_eil.wrappers.gates import Gate, ThresholdGate
from sb3_eil.wrappers.intervention import InterventionWrapper

T = TypeVar("T")


def intervention_wrapper(
    env: gym.Env,
    expert: str | Expert | Callable[..., Expert] | None = None,
    expert_kwargs: dict[str, Any] | None = None,
    threshold: float | None = None,
    release: float | None = None,
    gate: str | Gate | Callable[..., Gate] | None = None,
    gate_kwargs: dict[str, Any] | None = None,
    expert_obs: str | Callable[[gym.Env], Any] | None = None,
    mode: str = "monitor",
    project_every: int | None = None,
) -> gym.Env:
    """Wrap ``env`` in an :class:`InterventionWrapper`: the ``env_wrapper`` of our algorithms' configs.

    In YAML: ``env_wrapper: [{sb3_eil.wrappers.intervention_wrapper: {threshold: 0.0}}]``. The
    env starts in monitor mode, so an eval env scores the learner alone. The algorithms switch
    their training env to their own mode when learning starts.

    :param env: the env (as the zoo passes it)
    :param expert: the default expert of the env's id when omitted; a ``.zip`` path (a DQN,
        loaded with ``DQNExpert.load(path, **expert_kwargs)``); a ``package.module:attr`` name of
        an ``Expert`` subclass or a registered expert factory, or a callable, building the expert
        with ``expert_kwargs``; or an ``Expert``
    :param expert_kwargs: arguments of the expert's factory
    :param threshold: gate: ``ThresholdGate(threshold, release)``; default: the expert's
        ``default_threshold``
    :param release: the ``ThresholdGate``'s hand-back level (default: ``threshold``)
    :param gate: another gate instead: a ``package.module:attr`` name of a ``Gate`` subclass or
        a registered gate factory, or a callable, built with ``gate_kwargs``; or a ``Gate``
    :param gate_kwargs: arguments of the gate's factory
    :param expert_obs: ``env -> observation`` for the expert, where it differs from the
        learner's: a ``package.module:attr`` name of a function defined in ``sb3_eil``, or a
        callable; default: with the default expert, its registered view (as ``EIL(env_id)``
        wraps the env), else the learner's observation
    :param mode: the starting mode
    :param project_every: a continuous expert's longest segment before it is projected (default:
        the primitives' horizon; see :class:`InterventionWrapper`)
    """
    view: Callable[[gym.Env], Any] | None
    if isinstance(expert_obs, str):
        view = resolve_name(expert_obs, "expert_obs")
    elif expert_obs is None and expert is None and env.spec is not None:
        view = expert_view(env.spec.id)
    else:
        view = expert_obs
    for name, value in (("expert_kwargs", expert_kwargs), ("gate_kwargs", gate_kwargs)):
        if value is not None and not isinstance(value, dict):
            raise TypeError(
                f"{name} must be a mapping of the {name.partition('_')[0]}'s keyword arguments (e.g. {{name: value}}) "
                f"or null, got {value!r}"
            )
    expert_, gate_ = _expert(expert, expert_kwargs, env), _gate(gate, gate_kwargs, threshold, release)
    return InterventionWrapper(env, expert_, gate_, mode=mode, expert_obs=view, project_every=project_every)


def _expert(expert: Any, kwargs: dict[str, Any] | None, env: gym.Env) -> Expert:
    kwargs = kwargs or {}
    if "trust" in kwargs:
        # a file that names a zip cannot vouch for the zip
        raise ValueError(
            "expert_kwargs cannot set trust: a config cannot vouch for the zip it names; pass --trust to "
            "sb3-eil, or build the env inside sb3_eil.safe_load.trusting() in Python"
        )
    if expert is None:
        if kwargs:
            raise ValueError("expert_kwargs are given without an expert: name the expert's factory in 'expert'")
        if env.spec is None:
            raise ValueError("the env has no id to find its default expert: name one in 'expert'")
        return make_expert(env.spec.id)
    if isinstance(expert, str) and expert.endswith(".zip"):
        return DQNExpert.load(expert, **kwargs)
    return _built("expert", expert, kwargs, Expert, "sb3_eil.experts.Expert")


def _gate(gate: Any, kwargs: dict[str, Any] | None, threshold: float | None, release: float | None) -> Gate | None:
    if gate is not None and (threshold is not None or release is not None):
        raise ValueError("give either a gate or a threshold (and release), not both")
    if gate is None:
        if threshold is None:
            if release is not None:
                raise ValueError("release is given without a threshold")
            return None
        return ThresholdGate(threshold, release)
    return _built("gate", gate, kwargs or {}, Gate, "sb3_eil.wrappers.Gate")


def _built(kind: str, given: Any, kwargs: dict[str, Any], cls: type[T], class_name: str) -> T:
    """``given`` if it is a ``cls`` already, else what its factory builds from ``kwargs``."""
    if isinstance(given, cls):
        return given
    factory = resolve_name(given, kind) if isinstance(given, str) else given
    built = factory(**kwargs)
    if not isinstance(built, cls):
        raise TypeError(f"{kind} {given!r} built {built!r}, not an {class_name}")
    return built
