"""The core runs without the zoo extra; the commands that need it say how to install it."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from sb3_eil import extras

#: The zoo extra's modules (rl_zoo3 and what it brings), all unimportable in the subprocess.
BLOCKED = ("rl_zoo3", "optuna", "huggingface_sb3", "huggingface_hub", "moviepy", "requests")
COUNTER = "sb3_eil/CounterExample-v0"

SCRIPT = textwrap.dedent(
    """
    import importlib.abc
    import sys

    BLOCKED = {blocked!r}

    class Block(importlib.abc.MetaPathFinder):  # as if the zoo extra were not installed
        def find_spec(self, name, path=None, target=None):
            if name.partition(".")[0] in BLOCKED:
                raise ImportError(f"No module named {{name!r}}", name=name)
            return None

    sys.meta_path.insert(0, Block())

    from sb3_eil import cli, zoo

    for run, argv in (
        (cli.main, ["demo", "--env", "{counter}", "--iterations", "1", "--eval-episodes", "1"]),
        (cli.main, ["train", "--env", "{counter}", "-n", "10", "-f", sys.argv[1], "--no-progress", "--verbose", "0"]),
        (cli.main, ["train-expert", "--env", "sb3_eil/CarRacingSteer-v0"]),
        (zoo.main, ["train", "--algo", "eil", "--env", "{counter}"]),
    ):
        try:
            run(argv)
            print("exit 0", flush=True)
        except SystemExit as stop:
            print(f"exit {{stop.code}}", flush=True)
    print("imported:", sorted(name for name in sys.modules if name.partition(".")[0] in BLOCKED))
    """
).format(blocked=set(BLOCKED), counter=COUNTER)


def test_demo_and_train_run_without_the_zoo_extra_and_its_commands_print_the_hint(tmp_path):
    result = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path / "logs")], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr[-3000:]
    exits = [line for line in result.stdout.splitlines() if line.startswith("exit ")]
    assert exits == ["exit 0", "exit 0", "exit 2", "exit 2"]  # demo, train; train-expert, python -m sb3_eil.zoo
    assert "the learner alone on 1 new episodes" in result.stdout
    assert (tmp_path / "logs" / "eil" / "sb3_eil-CounterExample-v0_1" / "sb3_eil-CounterExample-v0.zip").is_file()
    assert result.stdout.splitlines()[-1] == "imported: []"
    hint = ": error: No module named 'rl_zoo3': this command runs rl_zoo3, the zoo extra: pip install 'sb3-eil[zoo]'"
    assert result.stderr.splitlines()[-2:] == [f"sb3-eil train-expert{hint}", f"python -m sb3_eil.zoo{hint}"]


def test_require_zoo_is_silent_when_the_zoo_is_installed_and_names_the_install_otherwise(monkeypatch, capsys):
    extras.require_zoo("cmd")  # installed here: the test extra includes the zoo extra
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(extras, "ZOO_MODULES", ("sb3_eil_no_such_module",))
    with pytest.raises(SystemExit) as exit_info:
        extras.require_zoo("cmd")
    assert exit_info.value.code == 2
    assert capsys.readouterr().err == (
        "cmd: error: No module named 'sb3_eil_no_such_module': this command runs rl_zoo3, the zoo extra: "
        "pip install 'sb3-eil[zoo]'\n"
    )
