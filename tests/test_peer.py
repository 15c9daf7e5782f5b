"""The imitation peer (sb3_eil.benchmark.peer): what runs without its venv.

The peer itself is opt-in and never runs here (no venv is built): our CartPole measurement on one
seed, the venv's pip command, its reuse and errors, the script's command line and JSON lines, and
the report's table.
"""

from __future__ import annotations

import ast
import json
import subprocess
from pathlib import Path

import pytest

from sb3_eil.benchmark import peer


def test_our_cartpole_stops_at_the_expert_sample_budget():
    # the demonstration alone is a full expert episode: 500 expert samples, the whole budget
    (record,) = peer.our_cartpole([0], algorithms=("eil",), max_expert_samples=500)
    assert (record["algorithm"], record["library"], record["seed"]) == ("eil", "sb3-eil", 0)
    assert record["curve"] == [[500, 500, 111.9]]
    assert (record["reached"], record["expert_samples"], record["total_samples"]) == (False, None, None)


def test_our_cartpole_reports_the_samples_at_the_first_score_at_the_target():
    (record,) = peer.our_cartpole([0], algorithms=("hg_dagger",), max_iterations=1)
    assert record["curve"] == [[500, 500, 111.9], [561, 649, 500.0]]
    assert (record["reached"], record["expert_samples"], record["total_samples"]) == (True, 561, 649)


def test_our_cartpole_scores_the_last_refit_when_the_iterations_run_out():
    # no demonstration: one iteration from the random weights does not reach the target
    (record,) = peer.our_cartpole([0], algorithms=("eil",), max_iterations=1, algorithm_kwargs={"n_demo_episodes": 0})
    assert record["curve"] == [[73, 136, 9.8]]
    assert not record["reached"]


def test_our_cartpole_and_the_peer_refuse_unknown_algorithms_before_running():
    with pytest.raises(ValueError, match="algorithm='ppo' is unknown: use one of 'eil', 'hg_dagger'"):
        peer.our_cartpole([0], algorithms=("ppo",))
    with pytest.raises(ValueError, match="algorithm='eil' is unknown: use one of 'dagger', 'bc'"):
        peer.run_imitation_peer([0], algorithms=("eil",))  # refused before any venv is built
    with pytest.raises(ValueError, match=r"seeds=\[\].*each need at least one entry"):
        peer.our_cartpole([])


def test_the_venv_installs_torch_first_isolated_from_our_path():
    python = Path("/cache/venv/bin/python")
    command = peer.pip_install_command(python)
    assert command == [str(python), "-I", "-m", "pip", "install", "torch==2.13.0", "imitation==1.0.1"]


def fake_venv(folder: Path) -> Path:
    python = peer.venv_python(folder)
    python.parent.mkdir(parents=True)
    python.write_text("")
    return python


def test_a_complete_venv_is_reused_without_running_anything(tmp_path, monkeypatch):
    fake_venv(tmp_path)
    (tmp_path / peer.MARKER).write_text("imitation==1.0.1\n")
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: pytest.fail(f"ran {a}"))
    assert peer.ensure_imitation_venv(tmp_path) == tmp_path


def test_a_folder_that_is_not_a_venv_is_never_emptied(tmp_path, monkeypatch):
    (tmp_path / "notes.txt").write_text("mine")
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: pytest.fail(f"ran {a}"))
    with pytest.raises(ValueError, match=f"cache_dir {tmp_path} is not empty and not a venv: pass a new or empty"):
        peer.ensure_imitation_venv(tmp_path)
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_a_failed_pip_install_says_what_failed_and_what_to_try(tmp_path, monkeypatch):
    commands = []

    def run(command, **kwargs):
        commands.append(command)
        failed = "pip" in command
        output = "\n".join(f"line {i}" for i in range(40)) + "\nERROR: No matching distribution found"
        return subprocess.CompletedProcess(command, int(failed), stdout=output if failed else "", stderr="")

    monkeypatch.setattr(subprocess, "run", run)
    with pytest.raises(RuntimeError) as error:
        peer.ensure_imitation_venv(tmp_path / "venv")
    message = str(error.value)
    assert "while installing torch==2.13.0 imitation==1.0.1 (exit code 1)" in message
    assert "ERROR: No matching distribution found" in message and "line 11\n" in message
    assert "line 10\n" not in message  # the last 30 lines only
    assert f"delete {tmp_path / 'venv'} to start afresh" in message
    assert [c[1:3] for c in commands] == [["-m", "venv"], ["-I", "-m"]]
    assert not (tmp_path / "venv" / peer.MARKER).exists()  # incomplete: rebuilt next time


def test_the_peer_command_runs_the_script_isolated_with_our_seeds(tmp_path):
    python, out = Path("/v/bin/python"), tmp_path / "runs.jsonl"
    command = peer.peer_command(python, out, [0, 1], eval_seeds=[1000, 1001])
    assert command == [
        str(python), "-I", str(peer.SCRIPT), "--out", str(out), "--seeds", "0", "1",
        "--algorithms", "dagger", "bc", "--eval-seeds", "1000", "1001",
        "--target", "475.0", "--max-expert-samples", "5000",
    ]  # fmt: skip


def test_the_script_imports_nothing_from_sb3_eil():
    tree = ast.parse(peer.SCRIPT.read_text())
    modules = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    modules |= {node.module or "" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert not [m for m in modules if m.startswith("sb3_eil")]
    assert {"imitation.algorithms.dagger", "imitation.data.wrappers"} <= modules


def test_a_failed_peer_run_shows_its_output(tmp_path, monkeypatch):
    monkeypatch.setattr(peer, "ensure_imitation_venv", lambda cache_dir: tmp_path)
    error_text = "ModuleNotFoundError: No module named 'imitation'"
    monkeypatch.setattr(subprocess, "run", lambda c, **k: subprocess.CompletedProcess(c, 1, "", error_text))
    with pytest.raises(RuntimeError, match=f"exit code 1(.|\n)*{error_text}(.|\n)*delete {tmp_path}"):
        peer.run_imitation_peer([0])


RUN = {
    "algorithm": "dagger",
    "library": "imitation",
    "seed": 0,
    "reached": True,
    "expert_samples": 2195,
    "total_samples": 2195,
    "curve": [[500, 500, 73.5], [2195, 2195, 500.0]],
    "seconds": 3.7,
}


def test_the_scripts_json_lines_are_read_back():
    text = json.dumps(RUN) + "\n\n" + json.dumps({**RUN, "seed": 1, "reached": False, "expert_samples": None}) + "\n"
    assert peer.parse_peer_lines(text) == [RUN, {**RUN, "seed": 1, "reached": False, "expert_samples": None}]


def test_bad_json_lines_are_named():
    with pytest.raises(ValueError, match="line 2 of the peer's output is not JSON"):
        peer.parse_peer_lines(json.dumps(RUN) + "\nTraceback (most recent call last):\n")
    with pytest.raises(ValueError, match="line 1 of the peer's output is not a JSON object"):
        peer.parse_peer_lines("[1, 2]")
    partial = {key: value for key, value in RUN.items() if key not in ("reached", "curve")}
    with pytest.raises(ValueError, match="line 1 of the peer's output lacks reached, curve"):
        peer.parse_peer_lines(json.dumps(partial))


def run(algorithm: str, library: str, samples: int | None) -> dict:
    return {"algorithm": algorithm, "library": library, "reached": samples is not None, "expert_samples": samples}


def test_the_peer_table_counts_seeds_that_never_reached_as_infinitely_many_samples():
    ours = [run("eil", "sb3-eil", 500), run("eil", "sb3-eil", 672), run("bc", "sb3-eil", None)]
    ours.append(run("bc", "sb3-eil", 1000))
    theirs = [run("dagger", "imitation", 2195), run("dagger", "imitation", None), run("dagger", "imitation", 1500)]
    assert peer.peer_table(ours, theirs) == (
        "| algorithm | library | median expert samples | range | seeds reached |\n"
        "|---|---|---|---|---|\n"
        "| EIL | sb3-eil | 586 | 500-672 | 2/2 |\n"
        "| BC | sb3-eil | not reached | 1000-1000 | 1/2 |\n"
        "| DAgger | imitation | 2195 | 1500-2195 | 2/3 |"
    )
