"""``sb3-eil train | enjoy | eval | train-expert | demo``, and config safety."""

from __future__ import annotations

import contextlib
import io
import sys
import types
from pathlib import Path

import pytest
import yaml
from scripted import CONTRACT_SCALARS
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from sb3_eil import cli
from sb3_eil.config import valid_keys

HALLWAY = "sb3_eil/Hallway-v0"
COUNTER = "sb3_eil/CounterExample-v0"


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple[Path, str]:
    """One tiny `sb3-eil train` run on the hallway: its log folder and what it printed."""
    logs = tmp_path_factory.mktemp("runs") / "logs"
    output = io.StringIO()
    with contextlib.redirect_stdout(output):
        flags = [
            "--no-progress",
            "--verbose",
            "0",
            "--eval-freq",
            "150",
            "--eval-episodes",
            "2",
            "-params",
            "gradient_steps:10",
        ]
        cli.main(["train", "--algo", "eil", "--env", HALLWAY, "-n", "300", "-f", str(logs), "--seed", "0", *flags])
    return logs, output.getvalue()


def test_train_writes_model_config_record_and_tensorboard_figures(trained):
    logs, printed = trained
    run = logs / "eil" / "sb3_eil-Hallway-v0_1"
    model = run / "sb3_eil-Hallway-v0.zip"
    assert model.is_file()

    record = yaml.safe_load((run / "sb3_eil-Hallway-v0" / "config.yml").read_text())
    assert record["n_timesteps"] == 300 and record["gradient_steps"] == 10  # -n and -params applied
    assert record["alpha_l"] == 15 and record["policy"] == "ActionFeaturePolicy"  # from zoo_configs/eil.yml
    assert record["env_wrapper"] == [
        {"sb3_eil.zoo.intervention_wrapper": {"expert": "sb3_eil.envs.driving:default_expert", "threshold": 0.0}}
    ]
    assert yaml.safe_load((run / "sb3_eil-Hallway-v0" / "args.yml").read_text())["seed"] == 0

    (tensorboard,) = (run / "tensorboard").iterdir()
    events = EventAccumulator(str(tensorboard), size_guidance={"images": 0})
    events.Reload()
    assert set(events.Tags()["scalars"]) >= CONTRACT_SCALARS
    assert {"trajectory/labels", "trajectory/policy"} <= set(events.Tags()["images"])

    for line in ("expert samples:", "takeovers / iteration:", "final suboptimality:", "the learner alone:"):
        assert line in printed
    assert str(model) in printed and str(tensorboard) in printed


def test_enjoy_and_eval_run_the_trained_learner_alone(trained, capsys):
    logs, _ = trained
    cli.main(["enjoy", "--algo", "eil", "--env", HALLWAY, "-f", str(logs), "-n", "2"])
    out = capsys.readouterr().out
    assert "EIL alone on sb3_eil/Hallway-v0, 2 episodes" in out
    assert "would-be takeovers" in out and "failures" in out

    model = logs / "eil" / "sb3_eil-Hallway-v0_1" / "sb3_eil-Hallway-v0.zip"
    cli.main(["eval", "--algo", "eil", "--env", HALLWAY, "--model", str(model), "-n", "1"])
    assert "1 episodes" in capsys.readouterr().out


def test_enjoy_without_a_run_says_so(tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli.main(["enjoy", "--algo", "bc", "--env", HALLWAY, "-f", str(tmp_path)])
    assert "no run of bc on sb3_eil/Hallway-v0" in capsys.readouterr().err


def test_runs_are_numbered_as_rl_zoo_does(tmp_path):
    for n in (1, 2, 10):
        (tmp_path / "eil" / f"sb3_eil-Hallway-v0_{n}").mkdir(parents=True)
    (tmp_path / "eil" / "sb3_eil-Track-v0_7").mkdir()
    assert cli.run_ids(tmp_path, "eil", HALLWAY) == [1, 2, 10]
    assert cli.run_dir(tmp_path, "eil", HALLWAY, 0).name == "sb3_eil-Hallway-v0_10"
    assert cli.run_dir(tmp_path, "eil", HALLWAY, 2).name == "sb3_eil-Hallway-v0_2"


def test_shipped_configs_are_valid_for_their_algorithms():
    for algo, algorithm in cli.ALGOS.items():
        content = yaml.safe_load((cli.CONFIG_DIR / f"{algo}.yml").read_text())
        assert {
            HALLWAY,
            "sb3_eil/RightTurn-v0",
            "sb3_eil/Track-v0",
            "sb3_eil/CarRacingSteer-v0",
            "highway-fast-v0",
        } <= set(content)
        for env_id, entry in content.items():
            assert set(entry) <= set(valid_keys(algorithm)), (algo, env_id)
            assert "n_timesteps" in entry and "policy" in entry and "env_wrapper" in entry


# -- config safety ---------------------------------------------------------------------------------
BAD_CONFIGS = {
    "does not parse": (
        "sb3_eil/Hallway-v0:\n  n_timesteps: 10\n   lam: 1\n",
        "bad.yml:3:7: the config file does not parse: mapping values are not allowed here",
    ),
    "python tag": (
        'sb3_eil/Hallway-v0:\n  policy: !!python/object/apply:os.system ["touch {marker}"]\n',
        "bad.yml:2:11: the config file does not parse: could not determine a constructor for the tag",
    ),
    "code in policy_kwargs": (
        "sb3_eil/Hallway-v0:\n  policy_kwargs: \"__import__('os').system('touch {marker}')\"\n",
        "policy_kwargs is a string",
    ),
    "unknown hyperparameter": (
        "sb3_eil/Hallway-v0:\n  alpha_L: 3\n",
        "unknown hyperparameter(s) for EIL: 'alpha_L' (did you mean 'alpha_l'",
    ),
    "command-line key": ("sb3_eil/Hallway-v0:\n  seed: 3\n", "'seed' is set on the command line (--seed)"),
    "object that does not import": (
        "sb3_eil/Hallway-v0:\n  env_wrapper: [no_such_module.wrap]\n",
        "cannot import module 'no_such_module'",
    ),
    "PyYAML float without a dot": (
        "sb3_eil/Hallway-v0:\n  learning_rate: 1e-3\n",
        "learning_rate must be a number or lin_<number>",
    ),
    "bad budget": ("sb3_eil/Hallway-v0:\n  n_timesteps: lots\n", "n_timesteps must be a positive integer"),
    "no entry": ("sb3_eil/Track-v0:\n  lam: 1.0\n", "no entry for 'sb3_eil/Hallway-v0'"),
    "not a mapping": ("- sb3_eil/Hallway-v0\n", "expected a mapping of env ids"),
    "bad value": ("sb3_eil/Hallway-v0:\n  lam: -1.0\n", "lam=-1.0 is negative"),
}


@pytest.mark.parametrize("name", BAD_CONFIGS)
def test_bad_configs_are_rejected_with_their_message(name, tmp_path, capsys):
    text, message = BAD_CONFIGS[name]
    marker = tmp_path / "marker"
    conf = tmp_path / "bad.yml"
    conf.write_text(text.replace("{marker}", str(marker)))
    logs = tmp_path / "logs"
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["train", "--env", HALLWAY, "-conf", str(conf), "-f", str(logs), "--no-progress", "--verbose", "0"])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not marker.exists()  # nothing was executed
    assert not (logs / "eil" / "sb3_eil-Hallway-v0_1").exists()  # and no run was started


def test_unknown_hyperparameter_error_lists_the_valid_ones(tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli.main(["train", "--algo", "dagger", "--env", HALLWAY, "-f", str(tmp_path), "-params", "q:1"])
    err = capsys.readouterr().err
    assert "unknown hyperparameter(s) for DAgger: 'q'" in err
    assert "valid: " + ", ".join(valid_keys(cli.ALGOS["dagger"])) in err


def test_overrides_must_be_key_value(tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli.main(["train", "--env", HALLWAY, "-f", str(tmp_path), "-params", "lam=2"])
    assert "override 'lam=2' is not of the form key:value" in capsys.readouterr().err


# -- the other subcommands ----------------------------------------------------------------------------
def test_train_expert_forwards_its_arguments(monkeypatch):
    received = []
    monkeypatch.setitem(sys.modules, "sb3_eil.experts.training", types.SimpleNamespace(main=received.append))
    cli.main(["train-expert", "--env", "sb3_eil/CarRacingSteer-v0", "--help"])
    assert received == [["--env", "sb3_eil/CarRacingSteer-v0", "--help"]]


def test_train_expert_says_when_it_is_not_installed(monkeypatch):
    monkeypatch.setitem(sys.modules, "sb3_eil.experts.training", None)
    with pytest.raises(SystemExit, match="train-expert: not available in this installation"):
        cli.main(["train-expert", "--env", "sb3_eil/CarRacingSteer-v0"])


def test_other_subcommands_refuse_unknown_flags(capsys):
    with pytest.raises(SystemExit):
        cli.main(["enjoy", "--env", HALLWAY, "--no-such-flag"])
    assert "unrecognized arguments: --no-such-flag" in capsys.readouterr().err


def test_demo_still_runs(capsys):
    cli.main(["demo", "--env", COUNTER, "--iterations", "1", "--eval-episodes", "1"])
    out = capsys.readouterr().out
    assert "EIL on sb3_eil/CounterExample-v0: 1 iterations after 1 expert demonstration(s)" in out
    assert "would-be takeovers" in out
