"""Does the teleop window keep real time? Frame times of ``sb3-eil teleop``, headless.

A person drives the learner at the env's real time. On the driving tasks that is ``render_fps``
5, a 200 ms budget per frame. The script runs the session unpaced on RightTurn (``fps=0``, SDL's
offscreen driver, a scripted takeover every 20 steps). Its ``data_dir`` already holds about
``--rows`` aggregated rows, written first by a quick EIL run. It measures, in one run:

- the frame time while the learner drives and no refit runs;
- with ``--online``, the frame time while a refit runs in the worker thread;
- in the batch setting, the pause between two episodes, for ``refit="auto"`` and ``"minibatch"``.

A frame is one env step, the learner's choice, the frame and the panel drawn, and the keys read.
The pause between episodes holds the label, the aggregation, the refit on all rows and the reset.

Run::

    python perf/bench_teleop.py --rows 10000 --episodes 6
"""

from __future__ import annotations

import argparse
import itertools
import os
import shutil
import tempfile
import time
from typing import Any
from unittest import mock

import numpy as np
import torch as th

ENV = "sb3_eil/RightTurn-v0"


def fill(data_dir: str, rows: int) -> int:
    """Write about ``rows`` rows of EIL on RightTurn to ``data_dir``, with cheap refits of 1 step.

    :param data_dir: the data folder
    :param rows: the rows to write
    :return: the rows written
    """
    from sb3_eil import EIL

    model = EIL(ENV, data_dir=data_dir, gradient_steps=1, validation_set=0, seed=0)
    while model.replay_buffer.size() < rows:
        model.learn(n_iterations=20, reset_num_timesteps=False)
    size = model.replay_buffer.size()
    model.get_env().close()
    return size


def session(data_dir: str, episodes: int, online: bool, refit: str) -> dict[str, list[float]]:
    """One teleop session on ``data_dir``, and its frame times by what ran beside them.

    :param data_dir: the data folder
    :param episodes: the session's episodes
    :param online: refit in the background (``--online``)
    :param refit: the model's ``refit``
    """
    from sb3_eil.cli import teleop as teleop_module
    from sb3_eil.experts.keyboard import pygame

    calls = itertools.count()

    def events() -> list[Any]:  # hold Left for 5 steps every 20: takeovers, BAD and INTERVENTION rows
        k = next(calls)
        if k % 20 in (10, 15):
            kind = pygame.KEYDOWN if k % 20 == 10 else pygame.KEYUP
            pygame.event.post(pygame.event.Event(kind, key=pygame.K_LEFT, mod=0))
        return pygame.event.get()

    from sb3_eil.common.intervention_algorithm import InterventionAlgorithm

    times: dict[str, list[float]] = {"driving": [], "refitting": [], "between episodes": [], "of which the refit": []}
    last: list[float | None] = [None]  # when the previous step's frame was done
    Session = teleop_module.TeleopSession
    on_step, on_rollout_start = Session._on_step, Session._on_rollout_start

    def timed_step(self: Any) -> bool:  # one frame: from the last frame's end to this one's
        result = on_step(self)
        now = time.perf_counter()
        if last[0] is not None:
            running = self.refits is not None and self.refits.running
            times["refitting" if running else "driving"].append(now - last[0])
        last[0] = now
        return result

    def timed_start(self: Any) -> None:  # from the last step of an episode to the next one's first frame
        on_rollout_start(self)
        now = time.perf_counter()
        if last[0] is not None:
            times["between episodes"].append(now - last[0])
        last[0] = now

    train = InterventionAlgorithm.train

    def timed_train(self: Any, *args: Any, **kwargs: Any) -> None:  # the batch refit (not the worker's)
        start = time.perf_counter()
        train(self, *args, **kwargs)
        if not online:
            times["of which the refit"].append(time.perf_counter() - start)

    with (
        mock.patch.object(Session, "_on_step", timed_step),
        mock.patch.object(Session, "_on_rollout_start", timed_start),
        mock.patch.object(InterventionAlgorithm, "train", timed_train),
    ):
        teleop_module.teleop(
            "eil", ENV, fps=0, online=online, data_dir=data_dir, max_episodes=episodes, events=events, refit=refit
        )
    return times


def describe(values: list[float]) -> str:
    """Median, 95th percentile and maximum of some durations, in ms.

    :param values: the durations (s)
    """
    if not values:
        return "-"
    ms = np.asarray(values) * 1e3
    return f"median {np.median(ms):6.1f} ms, 95th pct {np.percentile(ms, 95):6.1f} ms, max {ms.max():6.1f} ms (n={len(ms)})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=10_000)
    parser.add_argument("--episodes", type=int, default=6)
    args = parser.parse_args()
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
    th.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        source = os.path.join(tmp, "data")
        size = fill(source, args.rows)
        print(f"RightTurn, {size} aggregated rows to start with; frame budget at real time (5 fps): 200 ms")
        for online, refit in ((False, "auto"), (False, "minibatch"), (True, "auto")):
            data_dir = os.path.join(tmp, f"run_{online}_{refit}")
            shutil.copytree(source, data_dir)
            times = session(data_dir, args.episodes, online, refit)
            name = f"{'--online' if online else 'batch'}, refit={refit}"
            print(f"{name}:")
            for kind, values in times.items():
                if values:
                    print(f"  {kind:>16}: {describe(values)}")


if __name__ == "__main__":
    main()
