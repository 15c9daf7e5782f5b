"""How the constructor reads its first argument, what env it learns on, and fresh copies of it."""

from __future__ import annotations

import dataclasses
from typing import Any, overload

import gymnasium as gym
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec, WrapperSpec, load_env_creator
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.vec_env import VecEnv

from sb3_eil.common.checks import check_policy_name
from sb3_eil.experts.registry import expert_view, known_experts, make_env, make_expert
from sb3_eil.wrappers.checks import check_discrete
from sb3_eil.wrappers.intervention import InterventionWrapper


def split_policy_and_env(policy: Any, env: Any, policy_aliases: dict[str, type]) -> tuple[Any, Any]:
    """The policy and the env, so that ``EIL(env)``, ``EIL("env-id")`` and ``EIL("MlpPolicy", env)`` all work.

    The first argument is the env when it is a ``gym.Env``, a ``VecEnv``, or a string that is not a
    policy alias. Otherwise it is the policy.

    :param policy: the first argument
    :param env: the second argument
    :param policy_aliases: the algorithm's policy aliases
    """
    if isinstance(policy, str):
        check_policy_name(policy, policy_aliases, gym.registry)
    first_is_env = isinstance(policy, gym.Env | VecEnv) or (isinstance(policy, str) and policy not in policy_aliases)
    if first_is_env:
        if env is not None:
            raise ValueError(f"got an env twice: {policy!r} as the first argument and env={env!r}")
        return None, policy
    return policy, env


def policy_and_env(
    policy: Any, env: Any, policy_aliases: dict[str, type], algorithm: str
) -> tuple[str | type[BasePolicy], gym.Env | VecEnv | None]:
    """The constructor's policy and env: the env wrapped and checked, the policy defaulted.

    :func:`split_policy_and_env` reads the arguments, and :func:`intervention_env` wraps the env.
    :func:`default_policy` gives the policy when none is given.

    :param policy: the first argument (a policy, or the env)
    :param env: the second argument
    :param policy_aliases: the algorithm's policy aliases
    :param algorithm: the algorithm's name, for messages
    """
    policy, env = split_policy_and_env(policy, env, policy_aliases)
    if env is not None:
        env = intervention_env(env)
        check_action_space(env.action_space, algorithm)
    if policy is None:
        if env is None:
            raise ValueError(f"{algorithm} needs an env (or a policy and an env)")
        metadata = env.get_attr("metadata")[0] if isinstance(env, VecEnv) else env.metadata
        policy = default_policy(env.observation_space, metadata or {})
    return policy, env


@overload
def intervention_env(env: str) -> InterventionWrapper: ...
@overload
def intervention_env(env: Any) -> gym.Env | VecEnv: ...
def intervention_env(env: Any) -> gym.Env | VecEnv:
    """The env to learn on, with an ``InterventionWrapper``.

    A wrapped env, or a ``VecEnv`` of wrapped envs, is returned as it is. An env id, or a bare env
    made by ``gym.make``, gets its default expert.

    :param env: an env id, a ``gym.Env`` or a ``VecEnv``
    """
    if isinstance(env, str):
        return InterventionWrapper(make_env(env), _default_expert(env), expert_obs=expert_view(env))
    if isinstance(env, VecEnv):
        if not all(env.env_is_wrapped(InterventionWrapper)):
            raise ValueError(
                "the VecEnv's envs have no InterventionWrapper: build them as "
                "make_vec_env(lambda: InterventionWrapper(gym.make(env_id), expert, gate), n_envs=...)"
            )
        return env
    if is_wrapped(env, InterventionWrapper):
        return env
    spec_id = env.spec.id if env.spec is not None else None
    if spec_id is None:
        raise ValueError(_how_to_wrap(repr(env)))
    return InterventionWrapper(env, _default_expert(spec_id), expert_obs=expert_view(spec_id))


def rebuild_spec(env: gym.Env | VecEnv, index: int = 0) -> EnvSpec:
    """The spec of ``env`` as it was before the ``InterventionWrapper``.

    It keeps the wrappers up to the first ``InterventionWrapper``, less SB3's ``Monitor``. rl_zoo3
    and ``make_vec_env`` put a ``Monitor`` under the wrapper, but it changes no observation and
    cannot be rebuilt from a spec.

    :param env: a ``gym.Env`` or a ``VecEnv`` (e.g. a model's training env)
    :param index: which of a ``VecEnv``'s envs
    :raises ValueError: the env has no spec (it was not made by ``gym.make``)
    """
    spec = env.get_attr("spec", [index])[0] if isinstance(env, VecEnv) else env.spec
    if spec is None:
        raise ValueError("the env has no spec to rebuild a fresh copy from: make it with gym.make(env_id)")
    wrappers = spec.additional_wrappers
    inner = next((k for k, w in enumerate(wrappers) if _is_wrapper(w, InterventionWrapper)), len(wrappers))
    kept = tuple(w for w in wrappers[:inner] if not _is_wrapper(w, Monitor))
    return dataclasses.replace(spec, additional_wrappers=kept)


def rebuild_env(env: gym.Env | VecEnv, index: int = 0) -> gym.Env:
    """A fresh copy of ``env`` as it was before the ``InterventionWrapper``, rebuilt from its spec.

    The validation set rolls out the expert on it, and
    :class:`~sb3_eil.common.callbacks.PolicyRolloutCallback` the learner.

    :param env: a ``gym.Env`` or a ``VecEnv`` (e.g. a model's training env)
    :param index: which of a ``VecEnv``'s envs to copy
    :raises ValueError: the env has no spec (it was not made by ``gym.make``), or a wrapper under
        the ``InterventionWrapper`` cannot be rebuilt from it
    """
    spec = rebuild_spec(env, index)
    try:
        return gym.make(spec)
    except (ValueError, gym.error.Error) as error:
        raise ValueError(
            f"cannot rebuild {spec.id!r} from its spec ({error}): a wrapper applied after gym.make must "
            "inherit gymnasium.utils.RecordConstructorArgs to be rebuilt"
        ) from error


def _is_wrapper(wrapper: WrapperSpec, cls: type) -> bool:
    """Whether a spec's wrapper is ``cls`` or a subclass of it.

    A wrapper that cannot be imported is not.
    """
    try:
        loaded = load_env_creator(wrapper.entry_point)
    except (ImportError, AttributeError, ValueError):
        return False
    return isinstance(loaded, type) and issubclass(loaded, cls)


def check_action_space(action_space: spaces.Space, algorithm: str) -> None:
    """Raise unless the action space is ``Discrete``: these algorithms rank a finite set of actions.

    :param action_space: the env's action space
    :param algorithm: the algorithm's name, for messages
    """
    if not isinstance(action_space, spaces.Discrete):
        raise ValueError(
            f"{algorithm} needs a discrete action space (Discrete(n)), got {action_space}: the policy is "
            "argmin_a Q(s, a) over a finite set. Discretise the controls into a library of motion "
            "primitives (as sb3_eil/RightTurn-v0 does) or a few fixed actions (as sb3_eil/CarRacingSteer-v0)"
        )
    check_discrete(action_space, algorithm)


def default_policy(observation_space: spaces.Space, metadata: dict[str, Any]) -> str:
    """The policy alias for an env's observations.

    It is ``ActionFeaturePolicy`` where the env declares per-action features, ``MultiInputPolicy``
    for dicts, ``CnnPolicy`` for images, else ``MlpPolicy``.

    :param observation_space: the env's observation space
    :param metadata: the env's metadata (``"action_features": True`` declares per-action features)
    """
    if metadata.get("action_features"):
        return "ActionFeaturePolicy"
    if isinstance(observation_space, spaces.Dict):
        return "MultiInputPolicy"
    if is_image_space(observation_space):
        return "CnnPolicy"
    return "MlpPolicy"


def _default_expert(env_id: str):
    if env_id not in known_experts():
        raise ValueError(_how_to_wrap(repr(env_id)))
    return make_expert(env_id)


def _how_to_wrap(what: str) -> str:
    return (
        f"{what} has no InterventionWrapper and no known default expert (known: {', '.join(known_experts()) or 'none'}): "
        "wrap it yourself, e.g. InterventionWrapper(env, CallableExpert(act_fn, cost_fn), ThresholdGate(threshold))"
    )
