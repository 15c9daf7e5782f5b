"""``sb3-eil train | enjoy | eval | train-expert | demo``, and config safety."""

from __future__ import annotations

import contextlib
import functools
import io
import re
import signal
import subprocess
import sys
import time
from importlib.metadata import version
from pathlib import Path

import pytest
import torch as th
import yaml
from scripted import CONTRACT_SCALARS
from stable_baselines3.common.callbacks import BaseCallback
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import sb3_eil
from sb3_eil import EIL, cli
from sb3_eil.algorithms import ALGOS
from sb3_eil.cli import demo, experiment, train_expert
from sb3_eil.config import CONFIG_DIR, load_yaml, valid_keys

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
            "--save-freq",
            "100",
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
    assert record["alpha_l"] == 15 and record["policy"] == "ActionFeaturePolicy"  # from the shipped eil.yml
    assert record["env_wrapper"] == [
        {"sb3_eil.wrappers.intervention_wrapper": {"expert": "sb3_eil.envs.driving:default_expert", "threshold": 0.0}}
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


def test_train_keeps_checkpoints_and_the_best_model_as_rl_zoo_names_them(trained):
    logs, _ = trained
    run = logs / "eil" / "sb3_eil-Hallway-v0_1"
    # --save-freq 100 over 300 steps; --eval-freq 150 keeps the best of its evaluations
    assert sorted(p.name for p in run.glob("rl_model_*")) == [f"rl_model_{n}_steps.zip" for n in (100, 200, 300)]
    assert experiment.checkpoints(run) == {n: run / f"rl_model_{n}_steps.zip" for n in (100, 200, 300)}
    assert (run / "best_model.zip").is_file()


def _alone(out: str) -> tuple[int, int]:
    """Episodes and steps of enjoy's report."""
    episodes, steps = re.search(r"alone on \S+, (\d+) episodes \((\d+) steps\)", out).groups()
    return int(episodes), int(steps)


def test_enjoy_counts_timesteps_as_rl_zoo_and_episodes_under_n_episodes(trained, capsys):
    logs, _ = trained
    enjoy = ["enjoy", "--algo", "eil", "--env", HALLWAY, "-f", str(logs), "--no-render"]
    cli.main([*enjoy, "--n-episodes", "2"])
    out = capsys.readouterr().out
    assert "would-be takeovers" in out and "failures" in out
    episodes, two_episodes = _alone(out)
    cli.main([*enjoy, "--n-episodes", "1"])
    episodes, first = _alone(capsys.readouterr().out)
    assert (episodes, first < two_episodes) == (1, True)
    # -n: whole episodes until that many steps (episode k seeded seed + k, so the same episodes)
    for n_timesteps, expected in ((1, (1, first)), (first, (1, first)), (first + 1, (2, two_episodes))):
        cli.main([*enjoy, "-n", str(n_timesteps)])
        assert _alone(capsys.readouterr().out) == expected


def test_enjoy_loads_the_final_or_best_model_or_a_checkpoint(trained, capsys):
    logs, _ = trained
    run = logs / "eil" / "sb3_eil-Hallway-v0_1"
    enjoy = ["enjoy", "--algo", "eil", "--env", HALLWAY, "-f", str(logs), "--n-episodes", "1"]
    for flags, loaded in (
        ([], "sb3_eil-Hallway-v0.zip"),
        (["--load-best"], "best_model.zip"),
        (["--load-checkpoint", "200"], "rl_model_200_steps.zip"),
        (["--load-last-checkpoint"], "rl_model_300_steps.zip"),
        (["--model", str(run / "rl_model_100_steps.zip")], "rl_model_100_steps.zip"),
    ):
        cli.main([*enjoy, *flags])
        assert f"Loading {run / loaded}\n" in capsys.readouterr().out
    cli.main(["eval", "--algo", "eil", "--env", HALLWAY, "--model", str(run / "sb3_eil-Hallway-v0.zip"), "-n", "1"])
    assert "EIL alone on sb3_eil/Hallway-v0, 1 episodes" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--load-checkpoint", "150"], "no checkpoint of step 150 in {run} (checkpoints: 100, 200, 300)"),
        (
            ["--load-best", "--load-last-checkpoint"],
            "argument --load-last-checkpoint: not allowed with argument --load-best",
        ),
        (["-n", "0"], "argument -n/--n-timesteps: expected an integer >= 1, got '0'"),
        (["-n", "-3"], "argument -n/--n-timesteps: expected an integer >= 1, got '-3'"),
        (["--n-episodes", "-3"], "argument --n-episodes: expected an integer >= 1, got '-3'"),
        (
            ["--model", "{run}/sb3_eil-Hallway-v0/config.yml"],
            "cannot load {run}/sb3_eil-Hallway-v0/config.yml with EIL.load: ",
        ),
        (["--model", "{run}/0.monitor.csv"], "cannot load {run}/0.monitor.csv with EIL.load: "),
    ],
)
def test_enjoy_refuses_what_it_cannot_load(trained, capsys, flags, message):
    logs, _ = trained
    run = logs / "eil" / "sb3_eil-Hallway-v0_1"
    flags = [flag.format(run=run) for flag in flags]
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["enjoy", "--algo", "eil", "--env", HALLWAY, "-f", str(logs), *flags])
    assert exit_info.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert message.format(run=run) in line


def test_ctrl_c_during_train_saves_the_last_iterate_and_exits_130(tmp_path, capsys):
    logs = tmp_path / "logs"
    flags = ["-f", str(logs), "--seed", "0", "--no-progress", "--verbose", "0", "--eval-freq", "-1"]
    flags += ["-params", "validation_set:0", "gradient_steps:5"]  # learning starts sooner
    command = [sys.executable, "-m", "sb3_eil", "train", "--env", HALLWAY, "-n", "1000000", *flags]
    # a shell that starts the tests in the background hands them SIGINT ignored: restore it
    restore = functools.partial(signal.signal, signal.SIGINT, signal.SIG_DFL)
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=restore)
    run = logs / "eil" / "sb3_eil-Hallway-v0_1"
    monitor = run / "0.monitor.csv"
    deadline = time.monotonic() + 120
    try:  # learning has started once the monitor has an episode (after its two header lines)
        while not (monitor.is_file() and len(monitor.read_text().splitlines()) > 2):
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "no episode within 120 s"
            time.sleep(0.05)
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 130, err
    assert "Traceback" not in err
    model, record = run / "sb3_eil-Hallway-v0.zip", run / "sb3_eil-Hallway-v0" / "config.yml"
    assert re.search(
        rf"interrupted after \d+ env steps: the last iterate is saved in {re.escape(str(model))}, "
        rf"the config record in {re.escape(str(record))} \(sb3-eil enjoy loads them\)\n$",
        out,
    )
    assert model.is_file() and record.is_file()
    cli.main(["enjoy", "--env", HALLWAY, "-f", str(logs), "--n-episodes", "1"])
    assert f"Loading {model}\nEIL alone on {HALLWAY}, 1 episodes" in capsys.readouterr().out


def test_enjoy_without_a_run_says_so(tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli.main(["enjoy", "--algo", "bc", "--env", HALLWAY, "-f", str(tmp_path)])
    assert "no run of bc on sb3_eil/Hallway-v0" in capsys.readouterr().err


def test_runs_are_numbered_as_rl_zoo_does(tmp_path):
    for n in (1, 2, 10):
        (tmp_path / "eil" / f"sb3_eil-Hallway-v0_{n}").mkdir(parents=True)
    (tmp_path / "eil" / "sb3_eil-Track-v0_7").mkdir()
    assert experiment.run_ids(tmp_path, "eil", HALLWAY) == [1, 2, 10]
    assert experiment.run_dir(tmp_path, "eil", HALLWAY, 0).name == "sb3_eil-Hallway-v0_10"
    assert experiment.run_dir(tmp_path, "eil", HALLWAY, 2).name == "sb3_eil-Hallway-v0_2"


def test_shipped_configs_are_valid_for_their_algorithms():
    for algo, algorithm in ALGOS.items():
        content = load_yaml(CONFIG_DIR / f"{algo}.yml")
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
        "bad.yml:2:18: learning_rate must be a finite number > 0 or lin_<number> (linear decay to 0), got '1e-3', "
        "a string: YAML reads 1e-3 as a string (a float needs a dot and a signed exponent): write 1.0e-3",
    ),
    "bad budget": (
        "sb3_eil/Hallway-v0:\n  n_timesteps: lots\n",
        "bad.yml:2:16: n_timesteps must be an integer >= 1, got 'lots'",
    ),
    "no entry": ("sb3_eil/Track-v0:\n  lam: 1.0\n", "no entry for 'sb3_eil/Hallway-v0'"),
    "not a mapping": ("- sb3_eil/Hallway-v0\n", "expected a mapping of env ids"),
    "bad value": ("sb3_eil/Hallway-v0:\n  lam: -1.0\n", "bad.yml:2:8: lam must be a finite number >= 0, got -1.0"),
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
    assert "valid: " + ", ".join(valid_keys(ALGOS["dagger"])) in err


def test_overrides_must_be_key_value(tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli.main(["train", "--env", HALLWAY, "-f", str(tmp_path), "-params", "lam=2"])
    assert "override 'lam=2' is not of the form key:value" in capsys.readouterr().err


# -- the other subcommands ----------------------------------------------------------------------------
def test_train_expert_forwards_its_arguments(monkeypatch):
    received = []
    monkeypatch.setattr(train_expert, "main", received.append)
    cli.main(["train-expert", "--env", "sb3_eil/CarRacingSteer-v0", "--help"])
    assert received == [["--env", "sb3_eil/CarRacingSteer-v0", "--help"]]


def test_other_subcommands_refuse_unknown_flags(capsys):
    with pytest.raises(SystemExit):
        cli.main(["enjoy", "--env", HALLWAY, "--no-such-flag"])
    assert "unrecognized arguments: --no-such-flag" in capsys.readouterr().err


def test_demo_explains_its_columns_and_prints_every_iteration(capsys):
    cli.main(["demo", "--env", COUNTER, "--iterations", "2", "--eval-episodes", "1"])
    out = capsys.readouterr().out
    assert out.startswith("EIL on sb3_eil/CounterExample-v0: 1 expert demonstration(s), then 2 iterations")
    assert (
        "suboptimality   mean over the validation states" in out and "0 = the learner chooses as the expert does" in out
    )
    lines = out.splitlines()
    header = lines.index("iteration takeovers expert samples total samples suboptimality")
    assert [line.split()[0] for line in lines[header + 1 : header + 4]] == ["demo", "1", "2"]
    assert lines[header + 4].startswith("the learner alone on 1 new episodes:")


def test_iteration_lines_are_printed_as_the_iterations_finish(capsys):
    printed_at_start = []

    class Probe(BaseCallback):  # after the printer: what stdout holds when each collection starts
        def _on_rollout_start(self) -> None:
            printed_at_start.append(capsys.readouterr().out)

        def _on_step(self) -> bool:
            return True

    model = EIL(COUNTER, seed=0, gradient_steps=5)
    model.learn(n_iterations=2, callback=[demo.IterationPrinter(), Probe()])
    rows = [demo.iteration_row(record) + "\n" for record in model.history]
    # nothing before the demonstration; then the previous iteration's line, at once
    assert printed_at_start == ["", rows[0], rows[1]]
    assert capsys.readouterr().out == rows[2]  # the last one when training ends


def test_demo_prints_the_learned_and_the_experts_weights(capsys):
    cli.main(["demo", "--env", HALLWAY, "--iterations", "1", "--eval-episodes", "1"])
    out = capsys.readouterr().out
    assert "cost weights theta over the features (boundary, curvature, proximity, path_distance, bias):\n" in out
    assert (
        "  expert:  [10.0, 0.2, 2.0, 1.0, -2.0]\n  the cost of action a in state s is Q(s, a) = theta . f(s, a)" in out
    )
    assert re.search(r"^  learner: \[(-?\d+\.\d+(, )?){5}\]$", out, re.MULTILINE)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["demo", "--algo", "ppo"], "sb3-eil demo: error: argument --algo: invalid choice: 'ppo'"),
        (
            ["demo", "--env", "sb3_eil/RightTurn-v9"],
            "--env 'sb3_eil/RightTurn-v9' has no default expert; did you mean 'sb3_eil/RightTurn-v0'?",
        ),
        (["demo", "--env", "CartPole-v1"], "--env 'CartPole-v1' has no default expert; demo runs one of: "),
        (["demo", "--iterations", "0"], "argument --iterations: expected an integer >= 1, got '0'"),
        (["demo", "--eval-episodes", "x"], "argument --eval-episodes: expected an integer >= 1, got 'x'"),
        (["train", "--env", HALLWAY, "--num-threads", "0"], "--num-threads: expected a positive integer or -1"),
        (["nothing"], "sb3-eil: error: argument command: invalid choice: 'nothing'"),
    ],
)
def test_usage_errors_are_one_line_messages_with_status_2(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    assert exit_info.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert message in line


@pytest.mark.parametrize(
    ("flags", "threads"), [([], [1]), (["--num-threads", "3"], [3]), (["--num-threads", "-1"], [])]
)
@pytest.mark.parametrize("command", ["demo", "train", "enjoy"])
def test_one_torch_thread_unless_num_threads_says_otherwise(command, flags, threads, monkeypatch):
    calls = []
    monkeypatch.setattr(th, "set_num_threads", calls.append)
    monkeypatch.setitem(cli.COMMANDS, command, lambda args: None)
    cli.main([command, "--env", HALLWAY, *flags])
    assert calls == threads


def test_version_is_the_packages(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out == f"sb3-eil {sb3_eil.__version__}\n"
    assert sb3_eil.__version__ == version("sb3-eil")


def test_demo_compares_eil_and_hg_dagger_on_the_counter_example(capsys):
    # measured live: EIL leaves the trap after one takeover, HG-DAgger is taken over every time
    cli.main(["demo", "--env", COUNTER, "--iterations", "1", "--eval-episodes", "2"])
    out = capsys.readouterr().out
    tail = out[out.index("EIL against HG-DAgger") :].splitlines()
    rows = {line.split(":")[0].strip(): line for line in tail if "alone on" in line}
    assert rows["EIL"].split(":")[1].split("alone")[0].split() == ["1", "0", "0", "0", "0", "0"]
    assert rows["HGDAgger"].split(":")[1].split("alone")[0].split() == ["1"] * 6
    assert rows["EIL"].endswith("0 would-be takeovers") and rows["HGDAgger"].endswith("2 would-be takeovers")


def test_demo_no_compare_skips_the_comparison(capsys):
    cli.main(["demo", "--env", COUNTER, "--iterations", "1", "--eval-episodes", "1", "--no-compare"])
    assert "EIL against HG-DAgger" not in capsys.readouterr().out


def test_the_parsers_offer_the_tables_choices():
    from sb3_eil.benchmark import experiments
    from sb3_eil.cli import parsers

    assert tuple(sorted(ALGOS)) == parsers.ALGORITHMS
    assert tuple(experiments.EXPERIMENTS) == parsers.EXPERIMENTS and parsers.PEERS == experiments.PEERS
    assert cli.build_parser().parse_args(["demo"]).iterations is None  # demo runs default_iterations


def test_train_prints_a_line_per_iteration_by_default_and_sb3s_table_at_verbose_2(tmp_path, capsys):
    argv = ["train", "--env", HALLWAY, "-n", "200", "-f", str(tmp_path / "logs"), "--seed", "0", "--no-progress"]
    cli.main([*argv, "-params", "gradient_steps:10"])
    out = capsys.readouterr().out.splitlines()
    start, end = out.index(demo.TABLE_HEADER), next(i for i, line in enumerate(out) if line.startswith("EIL on "))
    iterations = int(out[end].split(": ")[1].split()[0])
    assert [row.split()[0] for row in out[start + 1 : end]] == ["demo", *map(str, range(1, iterations + 1))]
    assert len(out) == start + 1 + (iterations + 1) + 8  # the header, a line per iteration, the summary
    assert not any(line.startswith(("|", "---", "Eval ")) for line in out)
    cli.main([*argv, "--verbose", "2", "-params", "gradient_steps:10"])
    out = capsys.readouterr().out.splitlines()
    assert demo.TABLE_HEADER not in out and "|    total_samples       | 200      |" in out
    assert any(line.startswith("Eval num_timesteps=") for line in out)
