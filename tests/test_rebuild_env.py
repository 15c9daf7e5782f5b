"""rebuild_env: a fresh copy of an env from its spec, as it was under the InterventionWrapper, less Monitor."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import ClipReward, OrderEnforcing, PassiveEnvChecker, RescaleObservation, TimeLimit
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.monitor import Monitor

import sb3_eil  # noqa: F401  (registers the envs)
from sb3_eil.common.env_util import rebuild_env
from sb3_eil.envs.counter_example import CounterExampleEnv
from sb3_eil.experts import make_expert
from sb3_eil.wrappers import InterventionWrapper

COUNTER = "sb3_eil/CounterExample-v0"


class Unrecorded(gym.Wrapper):
    """A wrapper that does not record its arguments, so a spec cannot rebuild it."""


def wrappers_of(env: gym.Env) -> list[type]:
    types = []
    while isinstance(env, gym.Wrapper):
        types.append(type(env))
        env = env.env
    return types


def wrapped(inner: gym.Env) -> gym.Env:
    """Monitor between two rebuildable wrappers, the InterventionWrapper, and one more outside it."""
    env = RescaleObservation(Monitor(ClipReward(inner, -1.0, 1.0)), 0.0, 2.0)
    return ClipReward(InterventionWrapper(env, make_expert(COUNTER)), -0.5, 0.5)


def test_rebuild_keeps_the_wrappers_under_the_intervention_wrapper_less_monitor():
    env = wrapped(gym.make(COUNTER))
    fresh = rebuild_env(env)
    # gym.make's own wrappers, then ClipReward(-1, 1) and RescaleObservation: no Monitor, no
    # InterventionWrapper, nor the ClipReward outside it (rl_zoo3, once imported, patches TimeLimit)
    types = wrappers_of(fresh)
    assert types[:2] == [RescaleObservation, ClipReward] and issubclass(types[2], TimeLimit)
    assert types[3:] == [OrderEnforcing, PassiveEnvChecker]
    assert [(w.name, w.kwargs) for w in fresh.spec.additional_wrappers] == [
        ("ClipReward", {"min_reward": -1.0, "max_reward": 1.0}),
        ("RescaleObservation", {"min_obs": 0.0, "max_obs": 2.0}),
    ]
    obs, _ = fresh.reset(seed=0)
    expected, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, expected)
    assert fresh.unwrapped is not env.unwrapped


def test_rebuild_reads_a_vec_envs_env_as_rl_zoo3_builds_it():
    # Monitor first, then the env wrapper: what the zoo and make_vec_env do
    venv = make_vec_env(COUNTER, n_envs=2, wrapper_class=lambda env: InterventionWrapper(env, make_expert(COUNTER)))
    fresh = rebuild_env(venv, index=1)
    types = wrappers_of(fresh)
    assert issubclass(types[0], TimeLimit) and types[1:] == [OrderEnforcing, PassiveEnvChecker]
    assert fresh.spec.id == COUNTER and fresh.spec.max_episode_steps == 10 and fresh.spec.additional_wrappers == ()


def test_rebuild_refuses_an_env_without_spec_or_with_an_unrecorded_wrapper():
    with pytest.raises(
        ValueError, match=r"the env has no spec to rebuild a fresh copy from: make it with gym.make\(env_id\)"
    ):
        rebuild_env(InterventionWrapper(CounterExampleEnv(), make_expert(COUNTER)))
    with pytest.raises(ValueError, match="Unrecorded wrapper does not inherit from .*RecordConstructorArgs"):
        rebuild_env(InterventionWrapper(Unrecorded(gym.make(COUNTER)), make_expert(COUNTER)))
