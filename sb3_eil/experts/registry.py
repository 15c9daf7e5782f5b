"""Default experts of the registered envs: ``make_expert(env_id)``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym

from sb3_eil.experts.base import Expert

_EXPERTS: dict[str, Callable[[], Expert]] = {}
_EXPERT_VIEWS: dict[str, Callable[[Any], Any]] = {}
_GYM_PACKAGES: dict[str, str] = {}


def register_expert(
    env_id: str,
    factory: Callable[[], Expert],
    expert_obs: Callable[[Any], Any] | None = None,
    gym_package: str | None = None,
) -> None:
    """Make ``factory()`` the default expert of ``env_id`` (used by ``make_expert`` and ``EIL(env_id)``).

    :param env_id: the Gymnasium id
    :param factory: builds the expert
    :param expert_obs: ``env -> observation`` for the expert where it differs from the learner's
        (given to the ``InterventionWrapper`` that ``EIL(env_id)`` builds)
    :param gym_package: the module that registers ``env_id`` with Gymnasium when imported (for
        another package's ids, e.g. ``"highway_env"``); :func:`make_env` imports it when needed
    """
    _EXPERTS[env_id] = factory
    if expert_obs is not None:
        _EXPERT_VIEWS[env_id] = expert_obs
    if gym_package is not None:
        _GYM_PACKAGES[env_id] = gym_package


def make_env(env_id: str, **kwargs: Any) -> gym.Env:
    """``gym.make(env_id, **kwargs)``, importing first the package that registers ``env_id`` (if one was given).

    Gymnasium's own ``"module:env_id"`` form does the import, so ``EIL("highway-fast-v0")`` works
    without ``import highway_env``, and ``import sb3_eil`` does not pay for highway-env's imports
    (about a second) until one of its ids is made.

    :param env_id: a Gymnasium id
    :param kwargs: ``gym.make``'s keyword arguments
    """
    _load_builtin()
    package = _GYM_PACKAGES.get(env_id)
    return gym.make(f"{package}:{env_id}" if package else env_id, **kwargs)


def expert_view(env_id: str) -> Callable[[Any], Any] | None:
    """The registered ``expert_obs`` of ``env_id`` (None: the expert sees the learner's observation)."""
    return _EXPERT_VIEWS.get(env_id)


def known_experts() -> list[str]:
    """The env ids that have a default expert."""
    _load_builtin()
    return sorted(_EXPERTS)


def _load_builtin() -> None:
    import sb3_eil.envs  # noqa: F401  (registers the built-in envs and their experts)


def make_expert(env_id: str) -> Expert:
    """The default expert of a registered env, with its ``default_threshold`` set.

    :param env_id: a Gymnasium id, e.g. ``"sb3_eil/CounterExample-v0"``
    """
    known = known_experts()
    if env_id not in _EXPERTS:
        raise KeyError(
            f"no default expert for {env_id!r}; known: {', '.join(known) or 'none'}. "
            "Wrap the env yourself: InterventionWrapper(env, expert, gate)"
        )
    return _EXPERTS[env_id]()
