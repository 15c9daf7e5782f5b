"""SIGTERM stops ``sb3-eil train`` and ``sb3-eil teleop`` as Ctrl-C does: the episode in progress
kept, the model saved, the exit status 128 + the signal's number."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from test_data_safety import rows_in

from sb3_eil.cli.signals import Stopped, exit_status, stop_signals_as_interrupts, stopped_how

#: ``python -c CHILD STEP ARGS...``: ``sb3-eil ARGS...``, which sends itself SIGTERM once the
#: learner has stored its STEP-th env step (the signal's handler runs right after ``os.kill``).
CHILD = """
import os, signal, sys
from sb3_eil.common.intervention_algorithm import InterventionAlgorithm
real = InterventionAlgorithm._on_step
def _on_step(self):
    if self.num_timesteps == int(sys.argv[1]):
        os.kill(os.getpid(), signal.SIGTERM)
    return real(self)
InterventionAlgorithm._on_step = _on_step
from sb3_eil.cli import main
main(sys.argv[2:])
"""


def sigterm_at(step: int, args: list[str]) -> subprocess.CompletedProcess:
    env = {**os.environ, "SDL_VIDEODRIVER": "offscreen"}
    return subprocess.run(
        [sys.executable, "-c", CHILD, str(step), *args], capture_output=True, text=True, timeout=300, env=env
    )


def test_sigterm_raises_the_interrupt_ctrl_c_raises_and_names_its_exit_status():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt) as error, stop_signals_as_interrupts():
        os.kill(os.getpid(), signal.SIGTERM)
    assert isinstance(error.value, Stopped)
    assert (exit_status(error.value), stopped_how(error.value)) == (143, "stopped by SIGTERM")
    assert (exit_status(KeyboardInterrupt()), stopped_how(KeyboardInterrupt())) == (130, "interrupted")
    assert signal.getsignal(signal.SIGTERM) is before  # put back after the block


@pytest.mark.slow
def test_sigterm_during_train_keeps_the_episode_saves_the_model_and_exits_143(tmp_path):
    logs, data = tmp_path / "logs", tmp_path / "data"
    flags = ["-f", str(logs), "--seed", "0", "--no-progress", "--verbose", "0", "--eval-freq", "-1"]
    flags += ["-params", "validation_set:0", "gradient_steps:5", f"data_dir:{data}"]
    result = sigterm_at(150, ["train", "--env", "sb3_eil/Hallway-v0", "-n", "100000", *flags])
    assert result.returncode == 143, result.stderr
    assert "Traceback" not in result.stderr
    model = logs / "eil" / "sb3_eil-Hallway-v0_1" / "sb3_eil-Hallway-v0.zip"
    assert f"stopped by SIGTERM after 150 env steps: the last iterate is saved in {model}" in result.stdout
    assert model.is_file()
    assert rows_in(data) == 150  # the episode in progress too


@pytest.mark.slow
def test_sigterm_during_teleop_keeps_the_episode_saves_the_model_and_exits_143(tmp_path):
    data, model = tmp_path / "data", tmp_path / "model.zip"
    flags = ["--fps", "0", "--max-episode-steps", "50", "--data-dir", str(data), "--save", str(model)]
    result = sigterm_at(4, ["teleop", "--env", "sb3_eil/RightTurn-v0", *flags])
    assert result.returncode == 143, result.stderr
    assert "stopped by SIGTERM: 0 iterations, the episode in progress kept as truncated" in result.stdout
    assert result.stderr.strip().endswith("sb3-eil teleop: stopped by SIGTERM")
    assert model.is_file()
    (chunk,) = data.glob("chunk_*.npz")
    with np.load(chunk) as rows:
        assert len(rows["labels"]) == 4 and bool(rows["closed"]) and rows["truncated"][-1]
