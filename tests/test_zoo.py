"""rl_zoo3 integration (the zoo extra): registration, samplers, and real zoo runs.

The env factory of the YAML files, which needs no rl_zoo3, is tested in test_factory.py.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import optuna
import pytest
from stable_baselines3 import DQN
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from sb3_eil import zoo
from sb3_eil.algorithms import ALGOS
from sb3_eil.common.callbacks import InterventionEvalCallback
from sb3_eil.config import CONFIG_DIR, valid_keys
from sb3_eil.extras import is_shipped_config

HALLWAY = "sb3_eil/Hallway-v0"
COUNTER = "sb3_eil/CounterExample-v0"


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

    enjoy = ["enjoy", "--algo", "eil", "--env", HALLWAY, "-f", str(logs), "--no-render", "-n", "70"]
    with pytest.raises(SystemExit) as exit_info:
        zoo.main(enjoy)  # it reads the run's records with an unsafe loader
    assert exit_info.value.code == 2 and "UnsafeLoader" in capsys.readouterr().err
    zoo.main([*enjoy, "--trust-config"])
    assert "Mean reward" in capsys.readouterr().out


def test_zoo_train_runs_a_conf_sb3_eil_does_not_ship_only_with_trust_config(tmp_path, capsys):
    marker = tmp_path / "marker"
    write = f"__import__('pathlib').Path({str(marker)!r}).write_text('ran')"
    conf = tmp_path / "eil.yml"
    conf.write_text(
        f'{HALLWAY}:\n  n_timesteps: 20\n  policy: ActionFeaturePolicy\n  policy_kwargs: "{write} and dict(net_arch=[])"\n'
        "  env_wrapper: [sb3_eil.wrappers.intervention_wrapper]\n"
    )
    argv = ["train", "--algo", "eil", "--env", HALLWAY, "-conf", str(conf), "-f", str(tmp_path / "logs")]
    argv += ["--eval-freq", "-1", "-params", "gradient_steps:1"]
    copy = tmp_path / "copy.yml"
    copy.write_text((CONFIG_DIR / "eil.yml").read_text())
    for refused in (argv, [*argv[:5], f"--conf-file={copy}", *argv[7:]]):
        with pytest.raises(SystemExit) as exit_info:
            zoo.main(refused)
        assert exit_info.value.code == 2 and not marker.exists() and not (tmp_path / "logs").exists()
        err = capsys.readouterr().err
        assert "is not a file sb3_eil ships, and rl_zoo3 evaluates the strings" in err and "--trust-config" in err
    zoo.main([*argv, "--trust-config"])
    assert marker.read_text() == "ran"  # rl_zoo3 evaluated the string, as it does
    assert is_shipped_config(CONFIG_DIR / "eil.yml") and is_shipped_config(CONFIG_DIR / "dqn_experts.yml")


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
        assert {"alpha_l", "lam", "learning_rate", "refit_tolerance"} <= set(trial.params)


def test_objective_is_only_for_training_our_algorithms():
    with pytest.raises(SystemExit):
        zoo.main(["enjoy", "--algo", "eil", "--env", HALLWAY, "--objective", "takeover_rate"])
    with pytest.raises(SystemExit):
        zoo.main(["train", "--algo", "dqn", "--env", "CartPole-v1", "--objective", "takeover_rate"])


def test_zoo_evaluation_replaces_the_eval_callbacks_only_while_the_zoo_runs():
    from rl_zoo3 import exp_manager

    saved = exp_manager.EvalCallback, exp_manager.TrialEvalCallback
    with zoo._zoo_evaluation("takeover_rate"):
        assert exp_manager.EvalCallback.func is InterventionEvalCallback
        assert exp_manager.TrialEvalCallback.func is zoo.InterventionTrialEvalCallback
        assert (
            exp_manager.EvalCallback.keywords
            == exp_manager.TrialEvalCallback.keywords
            == {"objective": "takeover_rate"}
        )
    assert (exp_manager.EvalCallback, exp_manager.TrialEvalCallback) == saved
