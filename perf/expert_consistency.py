"""How consistent are the shipped DQN experts' costs on near-identical observations?

The paper (section 5.3, Observation 4) blames the CarRacing performance ceiling on its DQN
expert. It "scores very inconsistently, often giving very different scores for states that
appear to be visually similar". For each shipped expert, this script rolls the expert out on
seeded episodes. On the states it visits, it measures the cost ``-Q(s, a)`` and the decisions
built on it: the greedy action, and the gate's ``cost > default_threshold``. It compares them
across:

- **noise**: ``--copies`` noisy copies of each observation, at two noise levels;
- **consecutive frames**: successive observations of the expert's own trajectory that differ by at most ``eps``;
- **look-alikes**: states at least ``--min-gap`` steps apart that differ by at most ``eps``.

On CarRacing, the noise is Gaussian on the 64 grass fractions, clipped to [0, 1]. On highway,
it is Gaussian on the normalised x, y, vx, vy of the vehicles present. The noise study reports
the spread (std) of each action's cost across the copies. It also reports how often the greedy
action and the gate's decision flip. A difference is the largest feature difference. Look-alikes
may also come from different episodes: different places that look alike. For scale, the script
prints the interquartile range of the expert's own cost over the visited states. It also prints
the median action gap: the second-best cost minus the best.

Run: ``python perf/expert_consistency.py`` (about a minute on one core). The figures in
docs/expert_consistency.md come from it.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # highway-env renders black frames with "dummy"

import gymnasium as gym
import numpy as np
import torch as th
from scipy.spatial.distance import cdist

import sb3_eil  # noqa: F401  (registers the envs and the shipped experts)
from sb3_eil.experts import DQNExpert, make_expert

#: The experts studied (HighwayPixels-v0 shares HighwayKinematics-v0's) and how.
STUDIES: dict[str, dict[str, Any]] = {
    # grass fractions of 8x8 blocks: sigma 0.02 = 2% of a block's pixels; full episodes
    "sb3_eil/CarRacingSteer-v0": {"sigmas": [0.02, 0.1], "columns": None, "eps": 0.1, "episodes": 3},
    # normalised Kinematics: sigma 0.005 ~ 1 m in x, 6 cm in y, 0.4 m/s in vx and vy
    "sb3_eil/HighwayKinematics-v0": {"sigmas": [0.005, 0.02], "columns": [1, 2, 3, 4], "eps": 0.05, "episodes": 20},
}


def visited_states(env_id: str, expert: DQNExpert, episodes: int, seed: int) -> list[np.ndarray]:
    """The observations of the expert's own seeded episodes, one array per episode.

    :param env_id: the task
    :param expert: the expert
    :param episodes: episodes
    :param seed: the first episode's seed
    """
    env = gym.make(env_id)
    trajectories = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        states, done = [], False
        while not done:
            states.append(np.asarray(obs, dtype=np.float32))
            obs, _, terminated, truncated, _ = env.step(expert.act(obs))
            done = terminated or truncated
        trajectories.append(np.stack(states))
    env.close()
    return trajectories


def perturb(
    obs: np.ndarray, sigma: float, columns: list[int] | None, copies: int, rng: np.random.Generator
) -> np.ndarray:
    """``copies`` noisy versions of one observation (see :data:`STUDIES`).

    :param obs: the observation
    :param sigma: the noise's standard deviation
    :param columns: the feature columns to perturb (None: all, clipped to [0, 1])
    :param copies: the copies
    :param rng: the random generator
    """
    batch = np.repeat(obs[None], copies, axis=0)
    if columns is None:
        return np.clip(batch + rng.normal(0.0, sigma, batch.shape), 0.0, 1.0).astype(np.float32)
    present = obs[:, :1] > 0.5  # only the vehicles that are there
    noise = rng.normal(0.0, sigma, (copies, *obs.shape)) * present
    batch[..., columns] += noise[..., columns]
    return np.clip(batch, -1.0, 1.0).astype(np.float32)


def batch_costs(expert: DQNExpert, observations: np.ndarray) -> np.ndarray:
    """``-Q(s, .)`` of a batch of observations, shape ``(n, n_actions)``.

    :param expert: the expert
    :param observations: the batch
    """
    with th.no_grad():
        q = expert.model.q_net(th.as_tensor(observations))
    return -q.numpy().astype(np.float64)


def noise_figures(
    expert: DQNExpert,
    states: np.ndarray,
    base: np.ndarray,
    sigma: float,
    columns: list[int] | None,
    copies: int,
    seed: int,
) -> dict[str, float]:
    """Cost spread, greedy flips and gate flips over noisy copies of each state.

    :param expert: the expert
    :param states: the visited states
    :param base: their costs
    :param sigma: the noise's standard deviation
    :param columns: the feature columns to perturb
    :param copies: copies per state
    :param seed: the noise's seed
    """
    rng = np.random.default_rng(seed)
    threshold = expert.default_threshold
    greedy = base.argmin(axis=1)
    gap = np.diff(np.sort(base, axis=1)[:, :2], axis=1)[:, 0]
    spread, flips, gate_own, gate_all = [], [], [], []
    for s, obs in enumerate(states):
        noisy = batch_costs(expert, perturb(obs, sigma, columns, copies, rng))
        spread.append(noisy.std(axis=0))
        noisy_greedy = noisy.argmin(axis=1)
        flips.append(np.mean(noisy_greedy != greedy[s]))
        # the gate on the expert's own (noisy-greedy) action, and on every action
        gate_own.append(np.mean((noisy.min(axis=1) > threshold) != (base[s].min() > threshold)))
        gate_all.append(np.mean((noisy > threshold) != (base[s] > threshold)))
    spread = np.stack(spread)
    return {
        "median cost std": float(np.median(spread)),
        "90th percentile cost std": float(np.quantile(spread, 0.9)),
        "states whose best-action std exceeds the gap": float(np.mean(spread[np.arange(len(spread)), greedy] > gap)),
        "greedy flip rate (per copy)": float(np.mean(flips)),
        "states with a greedy flip": float(np.mean(np.asarray(flips) > 0)),
        "gate flip rate, own action": float(np.mean(gate_own)),
        "gate flip rate, all actions": float(np.mean(gate_all)),
        "states with a gate flip": float(np.mean(np.asarray(gate_all) > 0)),
    }


def pair_figures(costs: np.ndarray, threshold: float, first: np.ndarray, second: np.ndarray) -> dict[str, float]:
    """Disagreement between the two states of each pair ``(first[k], second[k])``.

    :param costs: the states' costs
    :param threshold: the gate's threshold
    :param first: each pair's first state
    :param second: each pair's second state
    """
    if len(first) == 0:
        return {"pairs": 0}
    own = costs.min(axis=1)
    greedy = costs.argmin(axis=1)
    return {
        "pairs": len(first),
        "greedy action differs": float(np.mean(greedy[first] != greedy[second])),
        "median |cost change|, same action": float(np.median(np.abs(costs[first] - costs[second]))),
        "90th percentile |own cost change|": float(np.quantile(np.abs(own[first] - own[second]), 0.9)),
        "gate decision differs": float(np.mean((own[first] > threshold) != (own[second] > threshold))),
    }


def study(env_id: str, args: argparse.Namespace) -> dict[str, dict[str, float]]:
    """The consistency figures of one shipped expert (see the module docstring).

    :param env_id: the task
    :param args: the parsed command line
    """
    config = STUDIES[env_id]
    expert = make_expert(env_id)
    assert isinstance(expert, DQNExpert) and expert.default_threshold is not None
    trajectories = visited_states(env_id, expert, args.episodes or config["episodes"], args.seed)
    states = np.concatenate(trajectories)
    flat = states.reshape(len(states), -1)
    costs = batch_costs(expert, states)
    own = costs.min(axis=1)
    q25, q75 = np.quantile(own, [0.25, 0.75])
    figures: dict[str, dict[str, float]] = {
        "scale": {
            "states": len(states),
            "episodes": len(trajectories),
            "own cost IQR over states": float(q75 - q25),
            "median action gap": float(np.median(np.diff(np.sort(costs, axis=1)[:, :2], axis=1))),
            "threshold": expert.default_threshold,
            "states over the threshold": float(np.mean(own > expert.default_threshold)),
        }
    }
    for sigma in config["sigmas"]:
        figures[f"noise sigma {sigma}"] = noise_figures(
            expert, states, costs, sigma, config["columns"], args.copies, args.seed
        )

    episode = np.concatenate([np.full(len(t), i) for i, t in enumerate(trajectories)])
    step = np.concatenate([np.arange(len(t)) for t in trajectories])
    distance = cdist(flat, flat, metric="chebyshev")
    close = distance <= config["eps"]
    consecutive = np.flatnonzero(
        (episode[1:] == episode[:-1]) & close[np.arange(len(flat) - 1), np.arange(1, len(flat))]
    )
    figures[f"consecutive frames (max change <= {config['eps']})"] = pair_figures(
        costs, expert.default_threshold, consecutive, consecutive + 1
    )
    apart = (episode[:, None] != episode[None, :]) | (np.abs(step[:, None] - step[None, :]) >= args.min_gap)
    first, second = np.nonzero(np.triu(close & apart, k=1))
    figures[f"look-alikes (max difference <= {config['eps']}, >= {args.min_gap} steps apart)"] = pair_figures(
        costs, expert.default_threshold, first, second
    )
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", nargs="+", default=list(STUDIES), choices=list(STUDIES))
    parser.add_argument("--episodes", type=int, default=None, help="per expert (default: CarRacing 3, highway 20)")
    parser.add_argument("--copies", type=int, default=20, help="noisy copies per state")
    parser.add_argument("--min-gap", type=int, default=50, help="steps between the two states of a look-alike pair")
    parser.add_argument("--seed", type=int, default=2000, help="episode i is seeded seed + i; also the noise's seed")
    args = parser.parse_args()
    th.set_num_threads(1)
    for env_id in args.env:
        start = time.perf_counter()
        figures = study(env_id, args)
        print(f"{env_id} ({time.perf_counter() - start:.0f} s)")
        for section, values in figures.items():
            print(f"  {section}")
            for name, value in values.items():
                print(f"    {name:48s} {value:.4g}")


if __name__ == "__main__":
    main()
