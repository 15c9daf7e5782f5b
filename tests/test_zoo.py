"""rl_zoo3 integration: the env wrapper, registration, samplers, and real zoo runs."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import optuna
import pytest
from stable_baselines3 import DQN
from stable_baselines3.common.env_util import make_vec_env
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from sb3_eil import EIL, zoo
from sb3_eil.cli import ALGOS
from sb3_eil.config import ConfigError, valid_keys
from sb3_eil.experts import DQNExpert, LinearExpert
from sb3_eil.wrappers import InterventionWrapper, MinTakeoverGate, ThresholdGate

HALLWAY = "sb3_eil/Hallway-v0"
COUNTER = "sb3_eil/CounterExample-v0"


# -- the env wrapper ---------------------------------------------------------------------------------
def test_wrapper_defaults_to_the_envs_expert_in_monitor_mode():
    env = zoo.intervention_wrapper(gym.make(HALLWAY))
    assert isinstance(env, InterventionWrapper) and env.mode == "monitor"
    assert isinstance(env.expert, LinearExpert) and isinstance(env.gate, ThresholdGate)
    assert env.gate.threshold == env.expert.default_threshold


def test_validation_set_is_rebuilt_through_the_zoos_monitor():
    # as rl_zoo3 builds its envs: Monitor first, then env_wrapper
    env = make_vec_env(lambda: gym.make(HALLWAY), n_envs=1, seed=0, wrapper_class=zoo.intervention_wrapper)
    model = EIL(env, seed=0, gradient_steps=1, validation_set=1)
    model.learn(n_iterations=0)  # the demonstration only
    assert model.validation_suboptimality() is not None


def test_wrapper_builds_the_named_expert_and_gate(tmp_path):
    env = zoo.intervention_wrapper(
        gym.make(COUNTER), expert="sb3_eil.envs.counter_example:counter_example_expert", threshold=5.0, release=1.0
    )
    assert (env.gate.threshold, env.gate.release) == (5.0, 1.0)
    env = zoo.intervention_wrapper(
        gym.make(COUNTER),
        gate="sb3_eil.wrappers:MinTakeoverGate",
        gate_kwargs={"gate": ThresholdGate(9.0), "min_steps": 2},
        mode="gated",
    )
    assert isinstance(env.gate, MinTakeoverGate) and env.mode == "gated"

    path = tmp_path / "dqn.zip"
    DQN("MlpPolicy", gym.make(COUNTER), buffer_size=10, learning_starts=0).save(path)
    env = zoo.intervention_wrapper(gym.make(COUNTER), expert=str(path), expert_kwargs={"default_threshold": 0.5})
    assert isinstance(env.expert, DQNExpert) and env.gate.threshold == 0.5


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"gate": "sb3_eil.wrappers:ThresholdGate", "threshold": 1.0}, ValueError, "either a gate or a threshold"),
        ({"release": 1.0}, ValueError, "release is given without a threshold"),
        ({"expert_kwargs": {"theta": [1.0]}}, ValueError, "expert_kwargs are given without an expert"),
        ({"expert": "numpy:zeros", "expert_kwargs": {"shape": 2}}, TypeError, "not an sb3_eil.experts.Expert"),
        ({"expert": "sb3_eil.nowhere:expert"}, ConfigError, "cannot import module 'sb3_eil.nowhere'"),
    ],
)
def test_wrapper_refuses_inconsistent_settings(kwargs, error, message):
    with pytest.raises(error, match=message):
        zoo.intervention_wrapper(gym.make(COUNTER), **kwargs)


# -- registration and samplers ----------------------------------------------------------------------
def test_register_adds_the_algorithms_and_their_samplers_to_rl_zoo3():
    from rl_zoo3 import hyperparams_opt, utils

    zoo.register_algorithms()
    for key, algorithm in ALGOS.items():
        assert utils.ALGOS[key] is algorithm
        assert key in hyperparams_opt.HYPERPARAMS_SAMPLER and key in hyperparams_opt.HYPERPARAMS_CONVERTER
    assert utils.ALGOS["dqn"] is DQN  # the zoo's own are kept


@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_samplers_give_constructor_arguments(algo):
    trial = optuna.create_study().ask()
    params = zoo.SAMPLERS[algo](trial, 0, 1, {})
    assert set(params) <= set(valid_keys(ALGOS[algo]))
    assert zoo.convert_params(trial.params) == params  # what `--trial-id` reloads
    ALGOS[algo](COUNTER, **params)


# -- real zoo runs --------------------------------------------------------------------------------------
def test_zoo_train_runs_through_rl_zoo3_and_enjoy_loads_the_model(tmp_path, capsys):
    logs, tensorboard = tmp_path / "logs", tmp_path / "tb"
    flags = ["-f", str(logs), "-tb", str(tensorboard), "--seed", "0", "--eval-freq", "100", "--eval-episodes", "1"]
    flags += ["-params", "gradient_steps:5"]
    result = subprocess.run(
        [sys.executable, "-m", "sb3_eil.zoo", "train", "--algo", "eil", "--env", HALLWAY, "-n", "200", *flags],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    run = logs / "eil" / "sb3_eil-Hallway-v0_1"
    assert (run / "sb3_eil-Hallway-v0.zip").is_file() and (run / "sb3_eil-Hallway-v0" / "config.yml").is_file()
    assert len(np.load(run / "evaluations.npz")["takeover_rates"]) == 2  # the zoo's EvalCallback, in monitor mode

    (events_dir,) = (tensorboard / "sb3_eil-Hallway-v0").iterdir()
    events = EventAccumulator(str(events_dir))
    events.Reload()
    assert {"eval/mean_reward", "eval/takeover_rate", "eval/suboptimality", "rollout/expert_samples"} <= set(
        events.Tags()["scalars"]
    )
    assert "trajectory/labels" in events.Tags()["images"]  # the YAML's callbacks

    zoo.main(["enjoy", "--algo", "eil", "--env", HALLWAY, "-f", str(logs), "--no-render", "-n", "70"])
    assert "Mean reward" in capsys.readouterr().out


def test_two_trial_optimization_shared_through_a_journal_file(tmp_path):
    storage = tmp_path / "study.log"
    argv = ["train", "--algo", "eil", "--env", COUNTER, "-n", "30", "-f", str(tmp_path / "logs"), "-optimize"]
    argv += ["--storage", str(storage), "--study-name", "eil-counter", "--max-total-trials", "2", "--n-jobs", "2"]
    argv += ["--n-evaluations", "1", "--eval-episodes", "2", "--no-optim-plots", "--objective", "takeover_rate"]
    zoo.main(argv)
    zoo.main(argv)  # a second worker on the same study: the budget of 2 trials is already spent

    study = optuna.load_study(
        study_name="eil-counter",
        storage=optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(storage))),
    )
    trials = study.get_trials(states=[optuna.trial.TrialState.COMPLETE])
    assert len(study.trials) == 2 and len(trials) == 2
    for trial in trials:
        assert -1.0 <= trial.value <= 0.0  # minus the would-be takeover rate
        assert {"alpha_l", "lam", "learning_rate", "gradient_steps"} <= set(trial.params)


def test_objective_is_only_for_training_our_algorithms():
    with pytest.raises(SystemExit):
        zoo.main(["enjoy", "--algo", "eil", "--env", HALLWAY, "--objective", "takeover_rate"])
    with pytest.raises(SystemExit):
        zoo.main(["train", "--algo", "dqn", "--env", "CartPole-v1", "--objective", "takeover_rate"])
