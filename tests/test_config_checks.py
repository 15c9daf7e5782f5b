"""The numbers of a config entry: checked by ``sb3-eil train`` before any run folder exists."""

from __future__ import annotations

import math

import gymnasium as gym
import pytest

from sb3_eil import EIL, cli
from sb3_eil.config import prepare

HALLWAY = "sb3_eil/Hallway-v0"
WRAPPER = "sb3_eil.wrappers.intervention_wrapper"
NAN = "is NaN: no setting takes NaN (a threshold may be .inf or -.inf: never or always take over)"


def refused(tmp_path, capsys, argv: list[str]) -> str:
    """``sb3-eil train ARGV``'s one-line error; it must exit with status 2 and create no log folder."""
    logs = tmp_path / "logs"
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["train", "--env", HALLWAY, "-f", str(logs), "--no-progress", "--verbose", "0", *argv])
    assert exit_info.value.code == 2
    assert not logs.exists()
    (line,) = capsys.readouterr().err.splitlines()
    return line.replace(str(tmp_path), "TMP")


@pytest.mark.parametrize(
    ("param", "message"),
    [
        ("batch_size:0", "batch_size must be an integer >= 1, got 0"),
        ("batch_size:2.5", "batch_size must be an integer >= 1, got 2.5"),
        ("batch_size:true", "batch_size must be an integer >= 1, got True"),
        (
            "gradient_steps:-2",
            "gradient_steps must be an integer >= 0 or -1 (at most 1,000,000), got -2: 0 is no refit, -1 one update "
            "per env step collected",
        ),
        (
            "gradient_steps:1.0e+12",
            "gradient_steps must be an integer >= 0 or -1 (at most 1,000,000), got 1000000000000.0: 0 is no refit, "
            "-1 one update per env step collected",
        ),
        ("n_demo_episodes:1.0e+12", "n_demo_episodes must be an integer >= 0 (at most 1,000,000), got 1000000000000.0"),
        (
            "batch_size:100000000000000000000000",
            "batch_size must be an integer >= 1, got 100000000000000000000000: no setting takes an integer above "
            "9,223,372,036,854,775,807 (int64)",
        ),
        ("validation_seed:abc", "validation_seed must be an integer >= 0 (at most 4,294,967,295), got 'abc'"),
        ("online:'false'", "online must be true or false, got 'false', a string: write false without quotes"),
        ("keep_best:'maybe'", "keep_best must be true or false, got 'maybe'"),
        ("data_dir:5", "data_dir must be a folder path (a string) or null, got 5"),
        (
            "learning_rate:1.0e+300",
            "learning_rate must be a finite number > 0 or lin_<number> (linear decay to 0), got 1e+300: it is beyond "
            "float32's range (+-3.4e+38), where it becomes inf",
        ),
        (
            "lam:1.0e+300",
            "lam must be a finite number >= 0, got 1e+300: it is beyond float32's range (+-3.4e+38), where it becomes inf",
        ),
        (
            "margin:-1.0e+300",
            "margin must be a finite number >= 0, got -1e+300",
        ),
        ("n_epochs:0", "n_epochs must be an integer >= 1 (at most 1,000,000) or null, got 0"),
        ("train_freq:0", "train_freq must be an integer >= 1, got 0"),
        ("train_freq:[0, step]", "train_freq must be an integer >= 1, got 0"),
        ("train_freq:[2, steps]", "train_freq must be an integer >= 1 or [n, episode] / [n, step], got [2, 'steps']"),
        ("n_demo_episodes:-1", "n_demo_episodes must be an integer >= 0 (at most 1,000,000), got -1"),
        ("validation_set:-1", "validation_set must be an integer >= 0 (at most 1,000,000) or null, got -1"),
        ("margin:-0.5", "margin must be a finite number >= 0, got -0.5"),
        ("l2:-0.001", "l2 must be a finite number >= 0, got -0.001"),
        ("lam:-1.0", "lam must be a finite number >= 0, got -1.0"),
        ("lam:.inf", "lam must be a finite number >= 0, got inf"),
        ("bound:.inf", "bound must be a finite number, got inf"),
        ("bound:-.inf", "bound must be a finite number, got -inf"),
        (
            "alpha_l:.inf",
            "alpha_l must be an integer >= 0 (steps) or a float in [0, 1] (a fraction of the segment), got inf",
        ),
        (
            "alpha_l:1.5",
            "alpha_l must be an integer >= 0 (steps) or a float in [0, 1] (a fraction of the segment), got 1.5: a "
            "float is a fraction; pass an int to count steps (e.g. alpha_l=2)",
        ),
        (
            "alpha_e:-1",
            "alpha_e must be an integer >= 0 (steps) or a float in [0, 1] (a fraction of the segment), got -1: pass "
            "a number of steps >= 0, e.g. alpha_e=0",
        ),
        ("learning_rate:0", "learning_rate must be a finite number > 0 or lin_<number> (linear decay to 0), got 0"),
        (
            "learning_rate:lin_-1",
            "learning_rate must be a finite number > 0 or lin_<number> (linear decay to 0), got 'lin_-1'",
        ),
        ("n_timesteps:0", "n_timesteps must be an integer >= 1, got 0"),
        (
            "lam:1e-3",
            "lam must be a finite number >= 0, got '1e-3', a string: YAML reads 1e-3 as a string (a float needs a dot "
            "and a signed exponent): write 1.0e-3",
        ),
        ("batch_size:'64'", "batch_size must be an integer >= 1, got '64', a string: write 64 without quotes"),
        ("bound:.nan", f"bound {NAN}"),
        ("policy_kwargs:{net_arch: [4, .nan]}", f"policy_kwargs.net_arch {NAN}"),
        (f"env_wrapper:[{{{WRAPPER}: {{threshold: .nan}}}}]", f"env_wrapper.threshold {NAN}"),
        (
            f"env_wrapper:[{{{WRAPPER}: {{release: 1e-3}}}}]",
            "release must be a number (.inf and -.inf allowed) or null, got '1e-3', a string: YAML reads 1e-3 as a "
            "string (a float needs a dot and a signed exponent): write 1.0e-3",
        ),
    ],
)
def test_each_number_rule_is_checked_before_a_run_folder(param, message, tmp_path, capsys):
    assert refused(tmp_path, capsys, ["-params", param]) == f"sb3-eil train: error: -params {param}: {message}"


def test_dagger_mixing_probability_and_env_kwargs_nan(tmp_path, capsys):
    line = refused(tmp_path, capsys, ["--algo", "dagger", "-params", "p:1.5"])
    assert line == "sb3-eil train: error: -params p:1.5: p must be a finite number >= 0 and <= 1, got 1.5"
    line = refused(tmp_path, capsys, ["--env-kwargs", "speed:.nan"])
    assert line == f"sb3-eil train: error: --env-kwargs speed:.nan: env_kwargs.speed {NAN}"


def test_a_file_names_the_line_and_column_of_the_number(tmp_path, capsys):
    conf = tmp_path / "bad.yml"
    conf.write_text(f"{HALLWAY}:\n  env_wrapper:\n    - {WRAPPER}:\n        threshold: .nan\n  batch_size: 0\n")
    line = refused(tmp_path, capsys, ["-conf", str(conf)])
    assert line == f"sb3-eil train: error: TMP/bad.yml:4:20: env_wrapper.threshold {NAN}"
    conf.write_text(f"{HALLWAY}:\n  batch_size: 0\n")
    line = refused(tmp_path, capsys, ["-conf", str(conf)])
    assert line == "sb3-eil train: error: TMP/bad.yml:2:15: batch_size must be an integer >= 1, got 0"


def test_a_bad_callback_is_refused_before_the_run_folder(tmp_path, capsys):
    conf = tmp_path / "bad.yml"
    conf.write_text(f"{HALLWAY}:\n  callback:\n    - sb3_eil.common.callbacks.PolicyRolloutCallback: {{no_such: 1}}\n")
    line = refused(tmp_path, capsys, ["-conf", str(conf)])
    assert line.startswith(
        "sb3-eil train: error: TMP/bad.yml:3:65: callback sb3_eil.common.callbacks.PolicyRolloutCallback: "
        "unknown argument(s) 'no_such'; valid: every, n_episodes,"
    )


@pytest.mark.parametrize("threshold", [math.inf, -math.inf])
def test_a_threshold_may_be_infinite(threshold):
    # +inf: the expert never takes over; -inf: it always does
    run = prepare({"env_wrapper": [{WRAPPER: {"threshold": threshold}}]}, EIL, "test")
    (wrapper,) = run.env_wrapper
    env = wrapper.target(gym.make(HALLWAY), **wrapper.kwargs)
    env.reset(seed=0)
    assert env.gate.threshold == threshold
    env.set_mode("gated")
    _, _, _, _, info = env.step(0)
    assert info["intervened"] is (threshold < 0)


def test_numbers_are_given_to_the_algorithm_as_it_takes_them():
    run = prepare({"batch_size": 64.0, "train_freq": [2, "step"], "n_timesteps": 1.0e3, "lam": 0.5}, EIL, "test")
    assert run.hyperparameters == {"batch_size": 64, "train_freq": (2, "step"), "lam": 0.5}
    assert isinstance(run.hyperparameters["batch_size"], int) and run.n_timesteps == 1000
