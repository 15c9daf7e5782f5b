"""The YAML env factory ``sb3_eil.wrappers.intervention_wrapper`` (no rl_zoo3 needed)."""

from __future__ import annotations

import gymnasium as gym
import pytest
from stable_baselines3 import DQN
from stable_baselines3.common.env_util import make_vec_env

from sb3_eil import EIL
from sb3_eil.config import named_objects, wrapper_chain
from sb3_eil.config.names import ConfigError, import_object
from sb3_eil.envs.counter_example import counter_example_expert
from sb3_eil.experts import DQNExpert, LinearExpert, registry
from sb3_eil.wrappers import InterventionWrapper, MinTakeoverGate, ThresholdGate, intervention_wrapper

HALLWAY = "sb3_eil/Hallway-v0"
COUNTER = "sb3_eil/CounterExample-v0"


def test_the_name_the_configs_use_resolves_to_the_factory():
    for name in ("sb3_eil.wrappers.intervention_wrapper", "sb3_eil.wrappers:intervention_wrapper"):
        assert import_object(name, dotted=True) is intervention_wrapper
    wrap = wrapper_chain(named_objects([{"sb3_eil.wrappers.intervention_wrapper": {"threshold": 2.5}}], "env_wrapper"))
    env = wrap(gym.make(HALLWAY))
    assert isinstance(env, InterventionWrapper) and env.gate.threshold == 2.5


def test_wrapper_defaults_to_the_envs_expert_in_monitor_mode():
    env = intervention_wrapper(gym.make(HALLWAY))
    assert isinstance(env, InterventionWrapper) and env.mode == "monitor"
    assert isinstance(env.expert, LinearExpert) and isinstance(env.gate, ThresholdGate)
    assert env.gate.threshold == env.expert.default_threshold


def test_the_default_expert_gets_its_registered_view(monkeypatch):
    def view(env):
        return env.unwrapped.state

    monkeypatch.setattr(registry, "_EXPERTS", dict(registry._EXPERTS))
    registry.register_expert(COUNTER, counter_example_expert, expert_obs=view)  # as HighwayPixels' Kinematics expert
    assert intervention_wrapper(gym.make(COUNTER)).expert_obs is view
    named = intervention_wrapper(gym.make(COUNTER), expert="sb3_eil.envs.counter_example:counter_example_expert")
    assert named.expert_obs is None  # a named expert sees the learner's observation unless told otherwise
    assert intervention_wrapper(gym.make(HALLWAY)).expert_obs is None  # no registered view


def test_validation_set_is_rebuilt_through_the_zoos_monitor():
    # as rl_zoo3 builds its envs: Monitor first, then env_wrapper
    env = make_vec_env(lambda: gym.make(HALLWAY), n_envs=1, seed=0, wrapper_class=intervention_wrapper)
    model = EIL(env, seed=0, gradient_steps=1, validation_set=1)
    model.learn(n_iterations=1)
    assert model.validation_suboptimality() is not None


def test_wrapper_builds_the_named_expert_and_gate(tmp_path):
    env = intervention_wrapper(
        gym.make(COUNTER), expert="sb3_eil.envs.counter_example:counter_example_expert", threshold=5.0, release=1.0
    )
    assert (env.gate.threshold, env.gate.release) == (5.0, 1.0)
    env = intervention_wrapper(
        gym.make(COUNTER),
        gate="sb3_eil.wrappers:MinTakeoverGate",
        gate_kwargs={"gate": ThresholdGate(9.0), "min_steps": 2},
        mode="gated",
    )
    assert isinstance(env.gate, MinTakeoverGate) and env.mode == "gated"

    path = tmp_path / "dqn.zip"
    DQN("MlpPolicy", gym.make(COUNTER), buffer_size=10, learning_starts=0).save(path)
    env = intervention_wrapper(gym.make(COUNTER), expert=str(path), expert_kwargs={"default_threshold": 0.5})
    assert isinstance(env.expert, DQNExpert) and env.gate.threshold == 0.5


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"gate": "sb3_eil.wrappers:ThresholdGate", "threshold": 1.0}, ValueError, "either a gate or a threshold"),
        ({"release": 1.0}, ValueError, "release is given without a threshold"),
        ({"expert_kwargs": {"theta": [1.0]}}, ValueError, "expert_kwargs are given without an expert"),
        (
            {"expert": "numpy:zeros", "expert_kwargs": {"shape": 2}},
            ConfigError,
            "expert 'numpy:zeros' is the function numpy.zeros, not an sb3_eil expert: expert takes a subclass of "
            "sb3_eil.experts.Expert or a factory registered for it",
        ),
        ({"gate": "os:system", "gate_kwargs": {"command": "true"}}, ConfigError, "not an sb3_eil gate"),
        ({"expert_obs": "os.path:join"}, ConfigError, "expert_obs 'os.path:join' is not in sb3_eil"),
        ({"expert": "sb3_eil.nowhere:expert"}, ConfigError, "cannot import module 'sb3_eil.nowhere'"),
    ],
)
def test_wrapper_refuses_inconsistent_settings(kwargs, error, message):
    with pytest.raises(error, match=message):
        intervention_wrapper(gym.make(COUNTER), **kwargs)
