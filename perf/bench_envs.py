"""Step rates of the registered tasks, single process, against CartPole-v1 measured in the same run.

Run::

    python perf/bench_envs.py            # CartPole and the motion-primitive tasks
    python perf/bench_envs.py --all      # also CarRacingSteer and the highway-env presets
    python perf/bench_envs.py --expert   # the default expert and gate on the driving tasks

Each env is built with ``gymnasium.make``, so with its checker and order wrappers. It is stepped
with uniformly random actions, and reset when an episode ends. The motion-primitive tasks are
also driven by their default expert, its ``act`` included in the time. Each rate is the median
of ``--repeats`` runs. The target for the motion-primitive tasks is 5,000 steps/s.

``--expert`` checks the default expert and its gate instead, over ``--seeds`` seeds per task.
It prints the expert's collisions, successes and highest cost of its own action. That cost must
be at most ``B_E``, so that the expert hands control back. Then, with the default
``ThresholdGate``, it prints the share of steps the expert takes over and the collisions. The
learners are fixed bad ones, and the expert's weights with log-normal noise (sigma 0.5, bias kept).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # highway-env's pixels; "dummy" renders black

import gymnasium as gym
import numpy as np

import sb3_eil  # noqa: F401  (registers the envs)
from sb3_eil.common.evaluation import run_episodes
from sb3_eil.envs.driving import DRIVING_ENVS
from sb3_eil.envs.driving import EXPERT_THETA as DRIVING_EXPERT_THETA
from sb3_eil.experts import make_expert
from sb3_eil.wrappers import InterventionWrapper


def episode_infos(env, act, seed):
    """The step infos of one seeded episode of ``act(obs)``, by the shared episode runner.

    :param env: the env
    :param act: the policy
    :param seed: the reset seed
    """
    return run_episodes(env, lambda obs, mask: act(obs), [seed])[0].infos


def steps_per_second(env_id: str, n_steps: int, policy: Callable[[object], int] | None, seed: int = 0) -> float:
    """Steps per second over ``n_steps`` steps.

    :param env_id: the env id
    :param n_steps: steps timed
    :param policy: the actions' policy (None: uniformly random actions)
    :param seed: the reset seed and the random actions' seed
    """
    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    n_actions = int(env.action_space.n)
    obs, _ = env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(n_steps):
        action = int(rng.integers(n_actions)) if policy is None else policy(obs)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return n_steps / elapsed


def expert_alone(env_id: str, n_seeds: int) -> None:
    """Print the default expert in control: collisions, successes, its own action's highest cost.

    :param env_id: the task
    :param n_seeds: episodes, one per seed
    """
    expert = make_expert(env_id)
    env = gym.make(env_id)
    own_costs: list[float] = []

    def drive(obs: np.ndarray) -> int:
        action = expert.act(obs)
        own_costs.append(expert.cost(obs, action))
        return action

    runs = [episode_infos(env, drive, seed) for seed in range(n_seeds)]
    print(
        f"{env_id}: expert alone over {n_seeds} seeds: {sum(run[-1]['collision'] for run in runs)} collisions, "
        f"{sum(run[-1]['is_success'] for run in runs)} successes, max own cost {max(own_costs):.3f} "
        f"(B_E = {expert.default_threshold}), min clearance "
        f"{min(info['obstacle_distance'] for run in runs for info in run):.2f} m"
    )


def expert_report(n_seeds: int) -> None:
    """Print the default expert alone, and its gate on bad and near-expert learners (see the module doc).

    :param n_seeds: episodes per task and learner
    """
    rng = np.random.default_rng(0)
    theta_e = np.asarray(DRIVING_EXPERT_THETA)
    noisy = theta_e * np.exp(0.5 * rng.standard_normal((10, theta_e.size)))
    noisy[:, -1] = theta_e[-1]
    learners: dict[str, list[Callable[[np.ndarray], int]]] = {
        "hardest-left": [lambda obs: obs.shape[0] - 1],
        "zero weights": [lambda obs: 0],
        "path only": [lambda obs: int(np.argmin(obs[:, 3]))],
        "near-expert": [lambda obs, theta=theta: int(np.argmin(obs @ theta)) for theta in noisy],
    }
    for env_id in DRIVING_ENVS:
        expert_alone(env_id, n_seeds)
        env = gym.make(env_id)
        gated_env = InterventionWrapper(gym.make(env_id), make_expert(env_id), mode="gated")
        for name, policies in learners.items():
            alone = [episode_infos(env, policy, seed) for policy in policies for seed in range(n_seeds)]
            gated = [episode_infos(gated_env, policy, seed) for policy in policies for seed in range(n_seeds)]
            control = np.mean([info["intervened"] for run in gated for info in run])
            print(
                f"  {name:13s} alone: {sum(run[-1]['collision'] for run in alone):4d}/{len(alone)} collide | "
                f"gated: expert in control {control:6.1%} of steps, "
                f"{sum(run[-1]['collision'] for run in gated)} collide, "
                f"{sum(run[-1]['is_success'] for run in gated)} succeed"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20_000, help="steps per run for the fast envs")
    parser.add_argument("--slow-steps", type=int, default=200, help="steps per run for CarRacing and highway-env")
    parser.add_argument("--repeats", type=int, default=3, help="runs per env; the median is reported")
    parser.add_argument("--all", action="store_true", help="also time CarRacingSteer and the highway-env presets")
    parser.add_argument("--expert", action="store_true", help="check the default expert and gate instead")
    parser.add_argument("--seeds", type=int, default=100, help="seeds per task for --expert")
    args = parser.parse_args()
    if args.expert:
        expert_report(args.seeds)
        return

    cases: list[tuple[str, str, int, Callable[[object], int] | None]] = [("CartPole-v1", "random", args.steps, None)]
    for env_id in DRIVING_ENVS:
        cases.append((env_id, "random", args.steps, None))
        cases.append((env_id, "expert", args.steps, make_expert(env_id).act))
    if args.all:
        for env_id in ("sb3_eil/CarRacingSteer-v0", "sb3_eil/HighwayKinematics-v0", "sb3_eil/HighwayPixels-v0"):
            cases.append((env_id, "random", args.slow_steps, None))

    print(f"{'env':32s} {'actions':8s} {'steps/s':>10s} {'/ CartPole':>11s}")
    reference = None
    for env_id, label, n_steps, policy in cases:
        rate = statistics.median(steps_per_second(env_id, n_steps, policy, seed) for seed in range(args.repeats))
        reference = reference or rate
        print(f"{env_id:32s} {label:8s} {rate:10,.0f} {rate / reference:11.3f}", flush=True)


if __name__ == "__main__":
    main()
