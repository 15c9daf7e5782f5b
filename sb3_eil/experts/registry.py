"""Default experts of the registered envs: ``make_expert(env_id)``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sb3_eil.experts.base import Expert

_EXPERTS: dict[str, Callable[[], Expert]] = {}
_EXPERT_VIEWS: dict[str, Callable[[Any], Any]] = {}


def register_expert(env_id: str, factory: Callable[[], Expert], expert_obs: Callable[[Any], Any] | None = None) -> None:
    """Make ``factory()`` the default expert of ``env_id`` (used by ``make_expert`` and ``EIL(env_id)``).

    :param env_id: the Gymnasium id
    :param factory: builds the expert
    :param expert_obs: ``env -> observation`` for the expert where it differs from the learner's
        (given to the ``InterventionWrapper`` that ``EIL(env_id)`` builds)
    """
    _EXPERTS[env_id] = factory
    if expert_obs is not None:
        _EXPERT_VIEWS[env_id] = expert_obs


def expert_view(env_id: str) -> Callable[[Any], Any] | None:
    """The registered ``expert_obs`` of ``env_id`` (None: the expert sees the learner's observation)."""
    return _EXPERT_VIEWS.get(env_id)


def known_experts() -> list[str]:
    """The env ids that have a default expert."""
    import sb3_eil.envs  # noqa: F401  (registers the built-in envs and their experts)

    return sorted(_EXPERTS)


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
