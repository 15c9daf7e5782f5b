"""``sb3-eil teleop`` headless: scripted KEYDOWN / KEYUP events (SDL offscreen) drive the takeovers; the
model refits between episodes (or in a worker thread, --online) and keeps its data in --data-dir."""

from __future__ import annotations

import itertools
import re
import signal
from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_eil import cli
from sb3_eil.cli.demo import TABLE_HEADER
from sb3_eil.cli.teleop import SESSION_KEYS, teleop
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION
from sb3_eil.experts.keyboard import pygame

ENV = "sb3_eil/RightTurn-v0"
#: A takeover of steps 2-4 of the first episode: polls come before each iteration's first step and
#: after every step, so the events of poll k reach the gate at step k of the first episode.
TAKEOVER = {2: [("down", pygame.K_LEFT)], 5: [("up", pygame.K_LEFT)]}
#: The first episode's labels for it (6 steps, truncated): the 2 learner steps before the takeover
#: BAD (fewer than alpha_l = 15), the expert's 3 INTERVENTION, the learner's last one GOOD.
FIRST_EPISODE = [BAD, BAD, INTERVENTION, INTERVENTION, INTERVENTION, GOOD]


@pytest.fixture(autouse=True)
def offscreen(monkeypatch):
    """SDL's offscreen video driver: the window opens and takes posted events without a display."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "offscreen")


def scripted(script: dict[int, list[tuple[str, int]]]):
    """An event source that posts the script's key events at its k-th call, then reads pygame's queue."""
    calls = itertools.count()

    def events() -> list:
        for kind, key in script.get(next(calls), []):
            pygame.event.post(pygame.event.Event(pygame.KEYDOWN if kind == "down" else pygame.KEYUP, key=key, mod=0))
        return pygame.event.get()

    return events


def table(out: str) -> list[str]:
    """The iteration table printed after the session's start message: its header, then a row per iteration."""
    lines = out.splitlines()
    return lines[lines.index(TABLE_HEADER) :]


def run(script=TAKEOVER, **options):
    options = {"fps": 0, "max_episode_steps": 6, "max_episodes": 2, **options}
    return teleop("eil", ENV, events=scripted(script), **options)


def test_teleop_drives_headless_takes_over_on_keys_and_refits_between_episodes(capsys):
    model = run()
    buffer = model.replay_buffer
    labels, iterations = buffer.array("labels"), buffer.array("iterations")
    assert labels[:6].tolist() == FIRST_EPISODE
    assert buffer.array("expert_actions")[2:5].tolist() == [46] * 3  # left: the half-left primitive
    assert iterations.tolist() == [0] * 6 + [1] * (len(labels) - 6)
    assert model.n_refits == 2
    assert [h["takeovers"] for h in model.history] == [1, 0]
    assert model.history[0]["expert_samples"] == 3
    assert table(capsys.readouterr().out)[0].split() == [
        "iteration",
        "takeovers",
        "expert",
        "samples",
        "total",
        "samples",
        "suboptimality",
    ]


def test_teleop_keeps_its_data_in_data_dir_and_a_second_run_resumes_it(tmp_path: Path):
    first = run(data_dir=str(tmp_path))
    rows = {name: first.replay_buffer.array(name) for name in ("labels", "actions", "observations")}
    assert len(list(tmp_path.glob("*.npz"))) == 2  # one chunk per closed episode
    second = run(data_dir=str(tmp_path), max_episodes=1, script={})
    buffer = second.replay_buffer
    n = len(rows["labels"])
    for name, values in rows.items():
        np.testing.assert_array_equal(buffer.array(name)[:n], values)
    assert buffer.size() == n + second.history[0]["steps"]
    assert second.n_refits == 2  # the resumed rows fitted before the learner drove, then the new episode
    assert len(list(tmp_path.glob("*.npz"))) == 3


def test_online_refits_in_a_worker_thread_and_swaps_the_weights_in():
    model = run(online=True, refit="minibatch")  # a fixed number of updates per refit
    assert model.replay_buffer.array("labels")[:6].tolist() == FIRST_EPISODE
    assert model._n_updates == 2 * model.gradient_steps  # both background refits swapped in
    assert model.gradient_steps == 1000  # the model's own settings are back after each learn()


def test_auto_refits_a_linear_head_by_lbfgs_and_minibatch_stays_adam():
    auto = run(max_episodes=1)
    assert (auto.refit, auto.refit_method, auto.gradient_steps) == ("auto", "lbfgs", 1000)
    chosen = run(max_episodes=1, refit="minibatch")
    assert (chosen.refit, chosen.refit_method, chosen.gradient_steps) == ("minibatch", "minibatch", 1000)


def test_reset_and_quit_keys_end_the_episode_and_keep_it():
    # r at poll 2 ends the first episode after step 2 (3 steps, truncated: all GOOD); escape at the
    # second episode's poll 2 (call 6) ends it and the session, with no limit on the episodes
    model = run(script={2: [("down", pygame.K_r)], 6: [("down", pygame.K_ESCAPE)]}, max_episodes=None)
    assert model.replay_buffer.array("labels").tolist() == [GOOD] * 6
    assert [h["steps"] for h in model.history] == [3, 3]


def test_pause_holds_the_learner_while_the_window_keeps_reading_keys():
    # paused from poll 1 to poll 4: the takeover key pressed at poll 3 reaches step 1
    model = run(
        script={1: [("down", pygame.K_p)], 3: [("down", pygame.K_SPACE)], 4: [("down", pygame.K_p)]}, max_episodes=1
    )
    assert model.replay_buffer.array("labels").tolist()[:2] == [BAD, INTERVENTION]


def test_the_panel_shows_control_iteration_takeovers_cost_and_keys(monkeypatch):
    from sb3_eil.cli.teleop import TeleopSession

    seen = []
    lines = TeleopSession.lines

    def spy(self):
        shown = lines(self)
        seen.append([text for text, _ in shown])
        return shown

    monkeypatch.setattr(TeleopSession, "lines", spy)
    run(max_episodes=1)
    during = seen[3]  # after step 2: the person in control
    assert during[1:4] == ["in control: YOU", "iteration 1, step 3", "takeovers so far: 1"]
    assert during[4].startswith("learner's cost Q(s, a): ")
    assert during[-len(SESSION_KEYS) - 4 :][:4] == [
        "left/a: left (shift: full left)",
        "up/w: straight",
        "right/d: right (shift: full right)",
        "space (hold): take over, straight",
    ]
    assert seen[1][1] == "in control: the learner"


def test_the_command_runs_headless_and_refuses_an_unknown_env(capsys):
    cli.main(["teleop", "--env", ENV, "--fps", "0", "--max-episodes", "1", "--max-episode-steps", "3"])
    assert table(capsys.readouterr().out)[1].split()[0] == "1"
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["teleop", "--env", "sb3_eil/Nowhere-v0", "--max-episodes", "1"])
    assert exit_info.value.code == 2
    assert "--env 'sb3_eil/Nowhere-v0'" in capsys.readouterr().err


@pytest.mark.parametrize("refit", ["minibatch", "lbfgs"])
def test_a_deferred_learn_changes_no_weight_and_the_background_refit_does(refit):
    from sb3_eil.common.interactive import BackgroundRefit
    from sb3_eil.eil import EIL

    model = EIL("sb3_eil/Hallway-v0", refit=refit, n_demo_episodes=0, validation_set=None, seed=0)
    refits = BackgroundRefit(model)
    before = [p.detach().clone() for p in model.policy.parameters()]
    with refits.deferred():
        model.learn(n_iterations=1)
    assert all(th.equal(a, b) for a, b in zip(before, model.policy.parameters(), strict=True))
    assert (model.gradient_steps, model.refit, model.n_refits) == (1000, refit, 1)
    refits.start(model.history[-1]["steps"])
    refits.wait()
    assert not refits.running
    assert not all(th.equal(a, b) for a, b in zip(before, model.policy.parameters(), strict=True))
    assert model._n_updates > 0


def test_the_session_prints_the_keys_warns_when_nothing_is_kept_and_counts_what_it_resumes(tmp_path, capsys):
    run(max_episodes=1)
    out, err = capsys.readouterr()
    assert out.splitlines()[:2] == ["keys (motion primitives):", "  left/a: left (shift: full left)"]
    assert all(f"  {key}" in out.splitlines() for key in SESSION_KEYS)
    assert "nothing of this session will be kept" in err and "--data-dir DIR" in err and "--save FILE" in err
    run(data_dir=str(tmp_path))
    first = capsys.readouterr()
    assert "resumed" not in first.out and "nothing" not in first.err
    assert f"every episode's rows are kept in {tmp_path}" in first.out
    run(data_dir=str(tmp_path), max_episodes=1, script={})
    assert re.search(
        rf"resumed 2 episodes \(\d+ rows to train on\) from {re.escape(str(tmp_path))}", capsys.readouterr().out
    )


def interrupted_at(k: int, script=TAKEOVER):
    """The scripted events, with Ctrl-C at the k-th poll (after the episode's step k - 1, before it is stored)."""
    events, calls = scripted(script), itertools.count()

    def source() -> list:
        if next(calls) == k:
            raise KeyboardInterrupt
        return events()

    return source


def test_ctrl_c_keeps_the_episode_in_progress_and_saves_the_model(tmp_path, capsys):
    handlers = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt):
        teleop("eil", ENV, events=interrupted_at(4), fps=0, data_dir=str(tmp_path), save=str(tmp_path / "model.zip"))
    (chunk,) = tmp_path.glob("chunk_*.npz")
    with np.load(chunk) as data:  # steps 0-2 stored: learner, learner, you (the takeover of poll 2)
        assert bool(data["closed"]) and data["truncated"].tolist() == [False, False, True]
        assert data["labels"].tolist() == [BAD, BAD, INTERVENTION]
    assert (tmp_path / "model.zip").is_file()
    assert "interrupted: 0 iterations, the episode in progress kept as truncated" in capsys.readouterr().out
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == handlers  # put back
