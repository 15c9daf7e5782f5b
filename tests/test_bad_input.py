"""Inputs the learner refuses at the step they happen, naming the step and the culprit."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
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


# -- the constructors: the rules the YAML reader applies too ---------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"batch_size": 0}, r"batch_size must be an integer >= 1, got 0"),
        ({"train_freq": 0}, r"train_freq must be an integer >= 1, got 0"),
        ({"l2": -1}, r"l2 must be a finite number >= 0, got -1"),
        ({"n_demo_episodes": -1}, r"n_demo_episodes must be an integer >= 0 \(at most 1,000,000\), got -1"),
        ({"n_demo_episodes": 10**12}, r"n_demo_episodes must be an integer >= 0 \(at most 1,000,000\), got 10+"),
        ({"gradient_steps": 10**12}, r"gradient_steps must be an integer >= 0 or -1 \(at most 1,000,000\), got 10+"),
        ({"margin": float("nan")}, r"margin must be a finite number >= 0, got nan"),
        ({"lam": float("inf")}, r"lam must be a finite number >= 0, got inf"),
        ({"lam": 1e300}, r"lam must be a finite number >= 0, got 1e\+300: it is beyond float32's range"),
        ({"learning_rate": 0}, r"learning_rate must be a finite number > 0, got 0"),
        ({"validation_set": -1}, r"validation_set must be an integer >= 0 \(at most 1,000,000\) or null, got -1"),
        ({"validation_set": "3"}, r"validation_set must be an integer >= 0 .* or null, got '3'"),
        ({"validation_seed": -1}, r"validation_seed must be an integer >= 0 \(at most 4,294,967,295\), got -1"),
        ({"seed": -5}, r"seed must be an integer >= 0 \(at most 4,294,967,295\) or null, got -5"),
        ({"online": "false"}, r"online must be true or false, got 'false'"),
        ({"keep_best": "maybe"}, r"keep_best must be true or false, got 'maybe'"),
        ({"data_dir": ""}, r"data_dir must be a folder path, got '': '' is the working folder; name one"),
        ({"data_dir": 5}, r"data_dir must be a folder path \(a string\) or null, got 5"),
        ({"alpha_l": 1.5}, r"alpha_l must be .*got 1.5: a float is a fraction; pass an int .*alpha_l=2"),
        ({"initial_parameters": [0.0, np.nan] + [0.0] * 62}, r"initial_parameters holds NaN at \(1,\): the policy"),
    ],
)
def test_the_constructors_refuse_what_the_yaml_reader_refuses(kwargs, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # data_dir='' would write here
    with pytest.raises((TypeError, ValueError), match=message):
        EIL(RIGHT_TURN, **kwargs)
    assert list(tmp_path.iterdir()) == []


def test_gradient_steps_0_is_no_refit():
    model = EIL(RIGHT_TURN, gradient_steps=0, validation_set=None, seed=0)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(n_iterations=1)
    assert model.n_refits == 2 and all(th.equal(a, b) for a, b in zip(before, model.policy.parameters(), strict=True))


def test_nan_demonstrations_and_missing_masks_are_refused_when_the_model_is_made():
    observations = np.zeros((3, 1), np.float32)
    observations[1, 0] = np.nan
    env = InterventionWrapper(CounterEnv(), scripted_expert(), ThresholdGate(2.0))
    with pytest.raises(ValueError, match=r"the demonstration, episode 0: the observations .*holds NaN at \(1, 0\)"):
        BC("MlpPolicy", env, demonstrations=(observations, np.ones(3, np.int64)))
    masked = InterventionWrapper(MaskedCounterEnv(), scripted_expert(), ThresholdGate(2.0))
    with pytest.raises(ValueError, match=r"demonstration episode 0 has no action masks, and this env has them"):
        BC("MlpPolicy", masked, demonstrations=(np.zeros((3, 1), np.float32), np.ones(3, np.int64)))


def test_a_refit_that_makes_the_weights_nan_raises_naming_the_step_and_keeps_the_weights_before():
    model = EIL("sb3_eil/Hallway-v0", refit="minibatch", learning_rate=3e38, gradient_steps=20, validation_set=None)
    before = [p.detach().clone() for p in model.policy.parameters()]
    with pytest.raises(
        FloatingPointError,
        match=r"refit 1 \(after env step \d+, refit='minibatch'\) made the policy's weights (inf|NaN); the weights before it are kept. Likely cause: learning_rate=3e\+38",
    ):
        model.learn(n_iterations=1)
    assert all(th.equal(a, b) for a, b in zip(before, model.policy.parameters(), strict=True))


# -- elsewhere in the API -------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["threshold", "release"])
def test_a_nan_threshold_gate_is_refused(name):
    kwargs = {"threshold": 1.0, name: float("nan")}
    with pytest.raises(ValueError, match=rf"{name}=nan: .*every comparison with NaN is false"):
        ThresholdGate(**kwargs)


@pytest.mark.parametrize(
    ("masks", "message"),
    [
        (np.zeros(3, bool), r"action_masks marks every action unavailable in row 0"),
        (np.ones(2, bool), r"action_masks has shape \(2,\), expected \(3,\) for one observation"),
        (np.ones((2, 3), bool), r"action_masks has shape \(2, 3\), expected \(3,\) for one observation"),
    ],
)
def test_predict_refuses_masks_of_no_action_or_of_the_wrong_shape(masks, message):
    model = EIL("MlpPolicy", InterventionWrapper(MaskedCounterEnv(), scripted_expert(), ThresholdGate(2.0)))
    with pytest.raises(ValueError, match=message):
        model.predict(np.zeros(1, np.float32), action_masks=masks)


def test_observations_of_another_shape_than_the_space_are_refused_at_their_step():
    class Wrong(CounterEnv):
        def step(self, action):
            _, *rest = super().step(action)
            return np.zeros(2, np.float32), *rest

    env = InterventionWrapper(Wrong(), scripted_expert(), ThresholdGate(2.0), mode="gated")
    env.reset(seed=0)
    with pytest.raises(
        ValueError,
        match=r"step 1: the env's step observation has shape \(2,\), and its observation space .* says \(1,\)",
    ):
        env.step(0)


def test_an_expert_returning_an_action_outside_the_space_is_refused_in_the_validation_rollouts_too():
    expert = CallableExpert(lambda o: -1, lambda o, a: 0.0, name="minus one")
    env = InterventionWrapper(gym.make("CartPole-v1"), expert, ThresholdGate(2.0))  # a spec: D_T is collected
    with pytest.raises(
        ValueError,
        match=r"collecting the validation set \(its step 0\): expert .*minus one.* returned action -1, which is not in the env's action space Discrete\(2\)",
    ):
        EIL("MlpPolicy", env).learn(n_iterations=1)


def test_a_demonstration_longer_than_the_step_budget_is_refused_before_a_step():
    model = EIL(RIGHT_TURN, n_demo_episodes=50, seed=0)
    with pytest.raises(
        ValueError,
        match=r"n_demo_episodes=50 expert episodes take at least as many env steps, more than total_timesteps=10",
    ):
        model.learn(total_timesteps=10)
    assert model.num_timesteps == 0
