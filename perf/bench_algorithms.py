"""Compute targets of the algorithms, measured side by side in one run (ratios, not absolutes).

1. ``EIL.learn`` time per env step against SB3 ``DQN.learn`` on CartPole-v1. Both use the same
   network ([64, 64]), batch size and gradient steps (one per env step).
2. One default refit (100 gradient steps of 256) on 1e4 and 1e5 aggregated samples. The head
   is linear over (64, 5) per-action features, as on the driving tasks (median of 5).
3. Online EIL (a refit after every env step) at 1e3 and 1e4 aggregated rows. The time per step
   must not grow with the data.
4. On 1e3 .. 1e6 aggregated rows: the time and peak traced memory of appending an episode, a
   refit, the exact loss and ``save_replay_buffer``. Peaks are a ratio to the stored rows' bytes
   (tracemalloc). The memory held after filling is printed too.

Run: ``python perf/bench_algorithms.py [--steps 5000] [--seeds 3] [--rows 1000 ... 1000000]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import DQN

from sb3_eil import EIL
from sb3_eil.benchmark.peer import cartpole_env  # README.md's expert and gate on CartPole-v1
from sb3_eil.common.labeling import label_episode


def time_per_step(steps: int, seed: int) -> tuple[float, float]:
    """Seconds per env step of ``DQN.learn`` and ``EIL.learn``: same network, batch and gradient steps.

    :param steps: env steps of each
    :param seed: the models' seed
    """
    dqn = DQN(
        "MlpPolicy",
        "CartPole-v1",
        policy_kwargs={"net_arch": [64, 64]},
        batch_size=64,
        learning_starts=0,
        train_freq=1,
        gradient_steps=1,
        seed=seed,
        device="cpu",
    )
    start = time.perf_counter()
    dqn.learn(steps)
    dqn_time = (time.perf_counter() - start) / dqn.num_timesteps

    eil = EIL(
        "MlpPolicy",
        cartpole_env(),
        policy_kwargs={"net_arch": [64, 64]},
        batch_size=64,
        refit="minibatch",
        gradient_steps=-1,  # one gradient step per env step of the iteration, as DQN above
        n_demo_episodes=0,
        validation_set=None,
        seed=seed,
        device="cpu",
    )
    start = time.perf_counter()
    eil.learn(steps)
    eil_time = (time.perf_counter() - start) / eil.num_timesteps
    return dqn_time, eil_time


def synthetic_episodes(n: int = 50, length: int = 60, seed: int = 0) -> list[tuple[np.ndarray, ...]]:
    """A pool of labelled episodes of (64, 5) features, reused to fill buffers quickly.

    :param n: episodes
    :param length: steps per episode
    :param seed: the random generator's seed
    """
    rng = np.random.default_rng(seed)
    pool = []
    for _ in range(n):
        intervened = np.zeros(length, dtype=bool)
        intervened[rng.integers(10, 50) :][:8] = True
        actions = [rng.integers(0, 64, length) for _ in range(3)]
        pool.append((rng.random((length, 64, 5), dtype=np.float32), *actions, label_episode(intervened, 15)))
    return pool


def synthetic_model(env_id: str = "sb3_eil/RightTurn-v0", **kwargs: Any) -> EIL:
    """EIL with the driving tasks' linear class (64 actions, (64, 5) features), no validation set.

    :param env_id: the task
    :param kwargs: EIL's other arguments
    """
    return EIL(env_id, validation_set=None, seed=0, device="cpu", **kwargs)


def fill(model: EIL, n_rows: int, pool: list[tuple[np.ndarray, ...]]) -> None:
    """Append episodes of the pool to the model's buffer until it holds about ``n_rows`` rows.

    :param model: the model
    :param n_rows: rows to add
    :param pool: from :func:`synthetic_episodes`
    """
    buffer = model.replay_buffer
    for k in range(n_rows // len(pool[0][0])):
        buffer.add_episode(*pool[k % len(pool)], iteration=0)


def traced_peak(operation: Callable[[], Any]) -> int:
    """Peak bytes traced by tracemalloc while ``operation`` runs, the stored rows included.

    :param operation: what to run
    """
    tracemalloc.reset_peak()
    operation()
    return tracemalloc.get_traced_memory()[1]


def storage(n_rows: int, pool: list[tuple[np.ndarray, ...]], folder: Path) -> dict[str, float]:
    """On ``n_rows`` aggregated rows: the time and traced peak of each storage operation.

    The operations are appending one episode and the default refit that follows it (100 gradient
    steps of 256). They also include the exact loss on all rows and ``save_replay_buffer``. Peaks
    are a ratio to the stored rows' bytes. Times are taken under tracemalloc, which slows Python
    code: compare them with each other, not with the refit figures.

    :param n_rows: the rows aggregated first
    :param pool: from :func:`synthetic_episodes`
    :param folder: where the buffer is saved
    """
    model = synthetic_model()
    tracemalloc.start()
    fill(model, n_rows, pool)
    stored = model.replay_buffer.nbytes()
    result: dict[str, float] = {"rows": float(model.replay_buffer.size())}
    result["held"] = tracemalloc.get_traced_memory()[0] / stored

    def append() -> None:
        model.replay_buffer.add_episode(*pool[0], iteration=0)

    model.train(model.gradient_steps, model.batch_size)  # warm-up
    start = time.perf_counter()
    result["append_peak"] = traced_peak(append) / stored
    result["append_ms"] = (time.perf_counter() - start) * 1e3
    # by arithmetic: reading nbytes() must not hide a consolidating buffer's copy before the refit
    stored += stored // int(result["rows"]) * len(pool[0][0])
    # the refit right after an append: where a buffer that consolidates on read would copy
    start = time.perf_counter()
    result["refit_peak"] = traced_peak(lambda: model.train(model.gradient_steps, model.batch_size)) / stored
    result["refit_ms"] = (time.perf_counter() - start) * 1e3
    start = time.perf_counter()
    result["loss_peak"] = traced_peak(model.evaluate_loss) / stored
    result["loss_ms"] = (time.perf_counter() - start) * 1e3
    path = folder / f"buffer_{n_rows}.pkl"
    start = time.perf_counter()
    result["save_peak"] = traced_peak(lambda: model.save_replay_buffer(path)) / stored
    result["save_ms"] = (time.perf_counter() - start) * 1e3
    path.unlink()
    tracemalloc.stop()
    return result


def refit_seconds(n_samples: int, pool: list[tuple[np.ndarray, ...]], repeats: int = 5) -> float:
    """Median wall time of one default refit on ``n_samples`` aggregated rows of (64, 5) features.

    :param n_samples: the rows
    :param pool: from :func:`synthetic_episodes`
    :param repeats: refits timed
    """
    model = synthetic_model()
    fill(model, n_samples, pool)
    model.train(model.gradient_steps, model.batch_size)  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        model.train(model.gradient_steps, model.batch_size)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def online_step_seconds(n_rows: int, pool: list[tuple[np.ndarray, ...]], steps: int = 300) -> float:
    """Seconds per env step of online EIL on RightTurn, a refit of 10 gradient steps after each step.

    :param n_rows: the rows aggregated first
    :param pool: from :func:`synthetic_episodes`
    :param steps: env steps timed
    """
    model = synthetic_model(online=True, gradient_steps=10, n_demo_episodes=0)
    fill(model, n_rows, pool)
    model.learn(total_timesteps=20)  # warm-up (and the first refit on the filled rows)
    start = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    return (time.perf_counter() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--rows", type=int, nargs="+", default=[1_000, 10_000, 100_000, 1_000_000])
    args = parser.parse_args()
    th.set_num_threads(1)

    ratios = []
    for seed in range(args.seeds):
        dqn, eil = time_per_step(args.steps, seed)
        ratios.append(eil / dqn)
        print(
            f"seed {seed}: DQN.learn {dqn * 1e3:.3f} ms/step, EIL.learn {eil * 1e3:.3f} ms/step, ratio {eil / dqn:.2f}"
        )
    print(f"EIL/DQN time per env step: median {np.median(ratios):.2f} (target <= 1.2) over {args.seeds} seeds")

    pool = synthetic_episodes()
    for n, target in ((10_000, 0.1), (100_000, 1.0)):
        seconds = refit_seconds(n, pool)
        print(
            f"refit on {n:>7} samples: {seconds * 1e3:.1f} ms (target <= {target * 1e3:.0f} ms, ratio {seconds / target:.2f})"
        )

    online = {n: online_step_seconds(n, pool) for n in (1_000, 10_000)}
    print(
        f"online step at 1e3 rows {online[1_000] * 1e3:.2f} ms, at 1e4 rows {online[10_000] * 1e3:.2f} ms: "
        f"ratio {online[10_000] / online[1_000]:.2f} (target <= 1.5)"
    )

    print("memory as a multiple of the stored rows' bytes (target <= 1.5), times in ms")
    print("     rows  held   append (peak)    refit (peak)  exact loss (peak)     save (peak)")
    with tempfile.TemporaryDirectory() as folder:
        for n in args.rows:
            r = storage(n, pool, Path(folder))
            print(
                f"{int(r['rows']):>9}  {r['held']:.2f}  {r['append_ms']:7.2f} ({r['append_peak']:.2f})"
                f"  {r['refit_ms']:7.1f} ({r['refit_peak']:.2f})  {r['loss_ms']:9.1f} ({r['loss_peak']:.2f})"
                f"  {r['save_ms']:7.1f} ({r['save_peak']:.2f})"
            )


if __name__ == "__main__":
    main()
