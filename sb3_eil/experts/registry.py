"""Default experts of the registered envs: one table, read by ``make_expert``, ``expert_view`` and ``make_env``.

Each env id maps to a :class:`DefaultExpert`: the expert's factory, its view and the package
that registers the id. The built-in tasks' factories are here, and import their task when
called. Other factories and the views may be ``"module:attr"`` names, imported when used. So
importing this module loads no task, and registers nothing. :func:`register_expert` adds an
entry.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
from gymnasium.envs.registration import load_env_creator

from sb3_eil.experts.base import CallableExpert, Expert, LinearExpert


@dataclass(frozen=True)
class DefaultExpert:
    """The default expert of one env id.

    :param factory: builds the expert from ``kwargs``: a callable, or its ``"module:attr"`` name
        (imported when the expert is made)
    :param kwargs: the factory's keyword arguments
    :param expert_obs: ``env -> observation`` for the expert where it differs from the learner's,
        or its ``"module:attr"`` name; None: the expert sees the learner's observation
    :param gym_package: the module that registers the id with Gymnasium when imported (another
        package's ids, e.g. ``"highway_env"``), imported by :func:`make_env` when the id is made
    """

    factory: str | Callable[..., Expert]
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    expert_obs: str | Callable[[Any], Any] | None = None
    gym_package: str | None = None


def driving_expert() -> LinearExpert:
    """The simulated expert of the driving tasks: a linear cost over their features (section 5.1)."""
    from sb3_eil.envs.driving import EXPERT_THETA, EXPERT_THRESHOLD

    return LinearExpert(EXPERT_THETA, default_threshold=EXPERT_THRESHOLD)


def counter_example_expert() -> CallableExpert:
    """The expert of Appendix B's MDP: it takes over on entering ``s1`` and demonstrates ``(s1, L)``.

    Its cost is ``-V(s)`` whatever the action, with threshold 9.
    """
    from sb3_eil.envs.counter_example import EXPERT_POLICY, EXPERT_THRESHOLD, EXPERT_VALUE, state_of

    return CallableExpert(
        act_fn=lambda obs: int(EXPERT_POLICY[state_of(obs)]),
        cost_fn=lambda obs, action: float(-EXPERT_VALUE[state_of(obs)]),
        default_threshold=EXPERT_THRESHOLD,
        n_actions=2,
        name="counter_example_expert",
    )


def _shipped(env_id: str, **options: Any) -> DefaultExpert:
    """The DQN expert shipped for ``env_id`` (:mod:`sb3_eil.experts.shipped`)."""
    return DefaultExpert("sb3_eil.experts.shipped:load_shipped_expert", {"env_id": env_id}, **options)


_DRIVING = DefaultExpert(driving_expert)
#: The pixel learner's expert, and highway-env's own id's, reads the presets' Kinematics observation.
_KINEMATICS_VIEW = "sb3_eil.envs.highway:kinematics_observation"

#: env id -> its default expert: the built-in tasks' (see ``sb3_eil/envs/__init__.py``), then
#: those added by :func:`register_expert`.
_EXPERTS: dict[str, DefaultExpert] = {
    "sb3_eil/Hallway-v0": _DRIVING,
    "sb3_eil/HallwayHard-v0": _DRIVING,
    "sb3_eil/RightTurn-v0": _DRIVING,
    "sb3_eil/Track-v0": _DRIVING,
    "sb3_eil/CounterExample-v0": DefaultExpert(counter_example_expert),
    "sb3_eil/CarRacingSteer-v0": _shipped("sb3_eil/CarRacingSteer-v0"),
    "sb3_eil/HighwayKinematics-v0": _shipped("sb3_eil/HighwayKinematics-v0"),
    "sb3_eil/HighwayPixels-v0": _shipped("sb3_eil/HighwayPixels-v0", expert_obs=_KINEMATICS_VIEW),
    "highway-fast-v0": _shipped("highway-fast-v0", expert_obs=_KINEMATICS_VIEW, gym_package="highway_env"),
}


def register_expert(
    env_id: str,
    factory: str | Callable[[], Expert],
    expert_obs: str | Callable[[Any], Any] | None = None,
    gym_package: str | None = None,
) -> None:
    """Make ``factory()`` the default expert of ``env_id`` (used by ``make_expert`` and ``EIL(env_id)``).

    :param env_id: the Gymnasium id
    :param factory: builds the expert (or its ``"module:attr"`` name, imported when the expert is made)
    :param expert_obs: ``env -> observation`` for the expert where it differs from the learner's
        (given to the ``InterventionWrapper`` that ``EIL(env_id)`` builds), or its ``"module:attr"`` name
    :param gym_package: the module that registers ``env_id`` with Gymnasium when imported (for
        another package's ids, e.g. ``"highway_env"``); :func:`make_env` imports it when needed
    """
    _EXPERTS[env_id] = DefaultExpert(factory, expert_obs=expert_obs, gym_package=gym_package)


def make_env(env_id: str, **kwargs: Any) -> gym.Env:
    """``gym.make(env_id, **kwargs)``, importing first the package that registers ``env_id`` (if one was given).

    Gymnasium's own ``"module:env_id"`` form does the import. So ``EIL("highway-fast-v0")`` works
    without ``import highway_env``, and ``import sb3_eil`` does not pay for it (about a second).

    :param env_id: a Gymnasium id
    :param kwargs: ``gym.make``'s keyword arguments
    """
    entry = _EXPERTS.get(env_id)
    package = entry.gym_package if entry else None
    return gym.make(f"{package}:{env_id}" if package else env_id, **kwargs)


def expert_view(env_id: str) -> Callable[[Any], Any] | None:
    """The registered ``expert_obs`` of ``env_id`` (None: the expert sees the learner's observation).

    :param env_id: a Gymnasium id
    """
    entry = _EXPERTS.get(env_id)
    return _resolve(entry.expert_obs) if entry and entry.expert_obs is not None else None


def known_experts() -> list[str]:
    """The env ids that have a default expert."""
    return sorted(_EXPERTS)


def make_expert(env_id: str) -> Expert:
    """The default expert of a registered env, with its ``default_threshold`` set.

    :param env_id: a Gymnasium id, e.g. ``"sb3_eil/CounterExample-v0"``
    """
    if env_id not in _EXPERTS:
        raise KeyError(
            f"no default expert for {env_id!r}; known: {', '.join(known_experts()) or 'none'}. "
            "Wrap the env yourself: InterventionWrapper(env, expert, gate)"
        )
    entry = _EXPERTS[env_id]
    return _resolve(entry.factory)(**entry.kwargs)


def _resolve(target: str | Callable[..., Any]) -> Callable[..., Any]:
    """A callable, or the one a ``"module:attr"`` name imports (as Gymnasium resolves entry points)."""
    return load_env_creator(target) if isinstance(target, str) else target
