"""Compute targets of the algorithms, measured side by side in one run (ratios, not absolutes).

1. ``EIL.learn`` time per env step against SB3 ``DQN.learn`` with the same network ([64, 64]),
   env (CartPole-v1), batch size and number of gradient steps (one per env step).
2. One refit (default settings: 100 gradient steps of 256, then the exact loss on all rows) on
   1e4 and 1e5 aggregated samples with a linear head over (64, 5) per-action features, as on the
   driving tasks (median of 5 refits).
3. Memory held per stored sample against the size of its arrays.

Run: ``python benchmarks/bench_algorithms.py [--steps 5000] [--seeds 3]``
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import DQN

from sb3_eil import EIL
from sb3_eil.common.labeling import label_episode
from sb3_eil.experts import CallableExpert
from sb3_eil.wrappers import InterventionWrapper, ThresholdGate


def cartpole_expert_action(obs: np.ndarray) -> int:
    return int(obs[2] + 0.5 * obs[3] > 0)


def cartpole_env() -> gym.Env:
    expert = CallableExpert(
        cartpole_expert_action, lambda obs, a: float(a != cartpole_expert_action(obs)) * abs(obs[2])
    )
    return InterventionWrapper(gym.make("CartPole-v1"), expert, ThresholdGate(0.05))


def time_per_step(steps: int, seed: int) -> tuple[float, float]:
    """Seconds per env step of DQN.learn and EIL.learn, same network, batch and gradient steps."""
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


def refit_seconds(n_samples: int, seed: int = 0, repeats: int = 5) -> float:
    """Median wall time of one default refit on ``n_samples`` aggregated rows of (64, 5) features."""
    rng = np.random.default_rng(seed)
    env = gym.make("sb3_eil/CounterExample-v0")  # any env: the data below is synthetic
    model = EIL(
        "ActionFeaturePolicy",
        InterventionWrapper(env, CallableExpert(lambda o: 0, lambda o, a: 0.0), ThresholdGate(1.0)),
        validation_set=None,
        seed=seed,
        device="cpu",
        _init_setup_model=False,
    )
    model.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(64, 5), dtype=np.float32)
    model.action_space = gym.spaces.Discrete(64)
    model._setup_model()
    episode = 60
    for _ in range(n_samples // episode):
        intervened = np.zeros(episode, dtype=bool)
        intervened[rng.integers(10, 50) :][:8] = True
        model.replay_buffer.add_episode(
            rng.random((episode, 64, 5), dtype=np.float32),
            rng.integers(0, 64, episode),
            rng.integers(0, 64, episode),
            rng.integers(0, 64, episode),
            label_episode(intervened, 15),
            iteration=0,
        )
    model.train(model.gradient_steps, model.batch_size)  # warm-up (consolidates the chunks)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        model.train(model.gradient_steps, model.batch_size)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def memory_ratio(n_samples: int = 20_000) -> tuple[float, float]:
    """(bytes the buffer reports, bytes traced by tracemalloc) per row over the row's array size."""
    model = EIL(cartpole_env(), validation_set=None, seed=0, device="cpu")
    buffer = model.replay_buffer
    row = 4 * 4 + 3 * 8 + 1 + 4  # obs float32 x4, three int64 actions, label, iteration (CartPole has no masks)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for _ in range(n_samples // 500):
        buffer.add_episode(
            np.zeros((500, 4), np.float32), np.zeros(500), np.zeros(500), np.zeros(500), np.ones(500, np.uint8), 0
        )
    for name in buffer.fields:
        buffer.array(name)
    traced = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    n = buffer.size()
    return buffer.nbytes() / (n * row), traced / (n * row)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--seeds", type=int, default=3)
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

    for n, target in ((10_000, 0.1), (100_000, 1.0)):
        seconds = refit_seconds(n)
        print(
            f"refit on {n:>7} samples: {seconds * 1e3:.1f} ms (target <= {target * 1e3:.0f} ms, ratio {seconds / target:.2f})"
        )

    reported, traced = memory_ratio()
    print(f"memory per stored sample / its arrays' size: reported {reported:.2f}, traced {traced:.2f} (target <= 1.0)")


if __name__ == "__main__":
    main()
