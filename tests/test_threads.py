"""``learn()``'s torch threads (one for a small policy, the caller's count restored) and its default progress bar.

The suite runs torch on one thread (conftest), so the threads are measured in a fresh interpreter.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

from sb3_eil import BC
from sb3_eil.common.threads import SMALL_POLICY, check_num_threads

COUNTER = "sb3_eil/CounterExample-v0"

THREADS_DURING_LEARN = textwrap.dedent(
    """
    import json, torch as th
    from stable_baselines3.common.callbacks import BaseCallback
    from sb3_eil import BC

    class Threads(BaseCallback):
        def __init__(self, fail=False):
            super().__init__()
            self.seen, self.fail = set(), fail

        def _on_step(self):
            self.seen.add(th.get_num_threads())
            if self.fail:
                raise RuntimeError("stop")
            return True

    def during(**kwargs):
        th.set_num_threads(3)
        spy = Threads(kwargs.pop("fail", False))
        try:
            BC("MlpPolicy", "sb3_eil/CounterExample-v0", seed=0, **kwargs).learn(n_iterations=1, callback=spy)
        except RuntimeError:
            pass
        return sorted(spy.seen), th.get_num_threads()

    print(json.dumps({
        "auto": during(),
        "raises": during(fail=True),
        "large": during(policy_kwargs={"net_arch": [400, 400]}),
        "two": during(num_threads=2),
        "none": during(num_threads=None),
    }))
    """
)


@pytest.mark.slow  # a fresh interpreter: the suite forces one thread
def test_learn_trains_a_small_policy_on_one_thread_and_restores_the_callers_count():
    result = subprocess.run(
        [sys.executable, "-c", THREADS_DURING_LEARN], capture_output=True, text=True, timeout=120, check=False
    )
    assert result.returncode == 0, result.stderr[-2000:]
    # policy: threads seen at every env step, and the count after learn()
    assert json.loads(result.stdout.splitlines()[-1]) == {
        "auto": [[1], 3],  # a few thousand parameters: one thread, the caller's 3 restored
        "raises": [[1], 3],  # restored when learn() raises too
        "large": [[3], 3],  # more than SMALL_POLICY parameters: torch's setting
        "two": [[2], 3],
        "none": [[3], 3],  # the opt-out: torch's setting, untouched
    }


def test_num_threads_is_checked_and_left_out_of_the_zip_as_the_device(tmp_path):
    for bad in (0, -1, 1.5, "one", True):
        with pytest.raises(ValueError, match="num_threads="):
            check_num_threads(bad)
    with pytest.raises(ValueError, match=f"at most {SMALL_POLICY:,} parameters"):
        BC(COUNTER, num_threads=0)
    BC(COUNTER, num_threads=None).save(tmp_path / "bc")
    assert BC.load(tmp_path / "bc").num_threads == "auto"


def test_the_command_leaves_learn_on_the_threads_of_num_threads(tmp_path, monkeypatch):
    import torch as th

    from sb3_eil import cli
    from sb3_eil.cli import experiment

    built = []
    monkeypatch.setattr(experiment.Experiment, "_learn", lambda self, model, *args: built.append(model))
    monkeypatch.setattr(experiment, "summary", lambda *args: "")
    before = th.get_num_threads()
    try:
        cli.main(["train", "--env", COUNTER, "-f", str(tmp_path), "--eval-freq", "-1", "--num-threads", "2"])
    finally:
        th.set_num_threads(before)
    assert [model.num_threads for model in built] == [None]  # torch's setting: the flag's 2


@pytest.mark.parametrize(
    ("terminal", "budget", "progress_bar", "shown"),
    [
        (True, {"total_timesteps": 30}, None, True),  # a step budget of at least progress_steps, on a terminal
        (False, {"total_timesteps": 30}, None, False),  # not a terminal (a log, a notebook, a test)
        (True, {"total_timesteps": 10}, None, False),  # a short run
        (True, {"n_iterations": 3}, None, False),  # an iteration budget: its steps are only estimated
        (True, {"total_timesteps": 30}, False, False),
        (False, {"n_iterations": 1}, True, True),
    ],
)
def test_progress_bar_by_default_on_a_terminal_for_long_step_budgets(
    terminal, budget, progress_bar, shown, monkeypatch
):
    monkeypatch.setattr(BC, "progress_steps", 20)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: terminal)
    asked = []
    setup_learn = BC._setup_learn
    monkeypatch.setattr(BC, "_setup_learn", lambda self, *args: asked.append(args[-1]) or setup_learn(self, *args))
    BC(COUNTER, seed=0).learn(**budget, progress_bar=progress_bar)
    assert asked == [shown]
