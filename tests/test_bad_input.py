"""Inputs the learner refuses at the step they happen, naming the step and the culprit."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from scripted import CounterEnv, MaskedCounterEnv

from sb3_eil import BC, EIL
from sb3_eil.experts import CallableExpert
from sb3_eil.wrappers import Gate, InterventionWrapper, ThresholdGate

RIGHT_TURN = "sb3_eil/RightTurn-v0"


def scripted_expert() -> CallableExpert:
    """Prefers action 1; any other action costs 3."""
    return CallableExpert(lambda o: 1, lambda o, a: 3.0 * (a != 1), name="scripted")


class NaNAt(CounterEnv):
    """CounterEnv whose observation holds NaN (or inf) from step ``at``."""

    def __init__(self, at: int, value: float = np.nan) -> None:
        super().__init__()
        self.at, self.value = at, value

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        return (obs + self.value if self.at == 0 else obs), info

    def step(self, action):
        obs, *rest = super().step(action)
        return (obs + self.value if self.t >= self.at else obs), *rest


@pytest.mark.parametrize(
    ("at", "value", "where"), [(3, np.nan, "step 3: the env's step"), (0, np.inf, "step 0: the env's reset")]
)
def test_nan_or_inf_observations_are_refused_at_their_step(at, value, where):
    env = InterventionWrapper(NaNAt(at, value), scripted_expert(), ThresholdGate(2.0), mode="gated")
    bad = "NaN" if np.isnan(value) else "inf"
    with pytest.raises(
        ValueError, match=rf"{where} observation holds {bad}: the learner's parameters would become NaN"
    ):
        env.reset(seed=0)
        for _ in range(5):
            env.step(0)


def test_learning_on_nan_observations_stops_with_the_step():
    env = InterventionWrapper(NaNAt(4), CallableExpert(lambda o: 1), mode="expert")
    with pytest.raises(ValueError, match="step 4: the env's step observation holds NaN"):
        BC("MlpPolicy", env, validation_set=None).learn(n_iterations=1)


@pytest.mark.parametrize(
    ("cost", "error", "message"),
    [
        (float("nan"), ValueError, r"step 0: expert CallableExpert\(bad\) returned a NaN cost"),
        (
            "high",
            TypeError,
            r"step 0: expert CallableExpert\(bad\) returned cost 'high' \(str\): cost\(obs, action\) must return a float",
        ),
        (None, TypeError, r"returned cost None \(NoneType\)"),
    ],
)
def test_expert_costs_that_are_not_numbers_are_refused(cost, error, message):
    expert = CallableExpert(lambda o: 0, lambda o, a: cost, name="bad")
    env = InterventionWrapper(CounterEnv(), expert, ThresholdGate(1.0), mode="gated")
    env.reset(seed=0)
    with pytest.raises(error, match=message):
        env.step(0)


def test_infinite_costs_are_allowed():
    expert = CallableExpert(lambda o: 1, lambda o, a: float("inf") if a == 0 else 0.0)
    env = InterventionWrapper(CounterEnv(), expert, ThresholdGate(1.0), mode="gated")
    env.reset(seed=0)
    assert env.step(0)[-1]["intervened"]


def test_a_gate_that_does_not_return_a_bool_is_refused():
    class Yes(Gate):
        needs_cost = False

        def __call__(self, in_control, cost):
            return "yes"

        def __repr__(self):
            return "Yes()"

    env = InterventionWrapper(CounterEnv(), CallableExpert(lambda o: 0), Yes(), mode="gated")
    env.reset(seed=0)
    with pytest.raises(TypeError, match=r"step 0: gate Yes\(\) returned 'yes' \(str\).*must return True .* or False"):
        env.step(0)


@pytest.mark.parametrize(
    ("mask", "message"),
    [
        (np.zeros(3, bool), r"step 0: the env's action_masks\(\) marks every action unavailable"),
        (np.ones(2, bool), r"step 0: the env's action_masks\(\) has shape \(2,\), the action space has 3 actions"),
    ],
)
def test_bad_action_masks_are_refused(mask, message):
    class Masked(MaskedCounterEnv):
        def action_masks(self):
            return mask

    env = InterventionWrapper(Masked(), scripted_expert(), ThresholdGate(2.0), mode="gated")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(0)


def test_discrete_actions_not_starting_at_zero_are_refused():
    class Shifted(CounterEnv):
        def __init__(self):
            super().__init__()
            self.action_space = spaces.Discrete(3, start=1)

    with pytest.raises(
        ValueError, match=r"InterventionWrapper needs actions 0 .. n-1, got Discrete\(3, start=1\).*ActionWrapper"
    ):
        InterventionWrapper(Shifted(), CallableExpert(lambda o: 1))


@pytest.mark.parametrize(
    ("budget", "error", "message"),
    [
        ({"total_timesteps": 0}, ValueError, r"total_timesteps=0: learn\(\) needs at least 1 env steps"),
        ({"total_timesteps": -5}, ValueError, r"total_timesteps=-5"),
        ({"total_timesteps": 100.5}, TypeError, r"total_timesteps=100.5 is not a whole number of env steps"),
        ({"n_iterations": 2.5}, TypeError, r"n_iterations=2.5 is not a whole number of iterations"),
        ({"n_iterations": -1}, ValueError, r"n_iterations=-1: learn\(\) needs at least 0 iterations"),
        ({"n_iterations": True}, TypeError, r"n_iterations=True is not a whole number"),
        ({"total_timesteps": 100, "n_iterations": 2}, ValueError, r"got both total_timesteps=100 and n_iterations=2"),
    ],
)
def test_bad_budgets_are_refused_before_anything_runs(budget, error, message):
    model = EIL(RIGHT_TURN, seed=0)
    with pytest.raises(error, match=message):
        model.learn(**budget)
    assert model.num_timesteps == 0


def test_a_float_budget_that_is_whole_is_read_as_an_int():
    model = EIL(RIGHT_TURN, n_demo_episodes=0, seed=0).learn(total_timesteps=1e2)
    assert model.num_timesteps >= 100


def test_a_misspelt_policy_alias_is_suggested():
    with pytest.raises(
        ValueError, match=r"'MlpPolicyy' is neither a policy alias nor a registered env id: did you mean 'MlpPolicy'\?"
    ):
        EIL("MlpPolicyy", gym.make(RIGHT_TURN))
