"""What SB3's ``evaluate_policy`` scores on a model's own wrapped training env: the learner alone?

An untrained learner is evaluated twice on the same seeds. Once on ``model.get_env()``, the
``InterventionWrapper`` env it learns on, and once on the bare env. With the wrapper in monitor
mode (the default), the two agree. A wrapper left in gated mode scores the expert's rescues instead.

Run: ``python perf/bench_evaluation.py [--episodes 10]``
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import torch as th
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_eil import EIL
from sb3_eil.benchmark.peer import cartpole_env  # README.md's expert and gate on CartPole-v1


def scores(model: EIL, env_id: str, episodes: int, seed: int = 0) -> tuple[float, float]:
    """Mean return of the model on its own training env and on the bare env, on the same seeds.

    :param model: the model
    :param env_id: the bare env's id
    :param episodes: episodes of each evaluation
    :param seed: the first episode's seed
    """
    wrapped = model.get_env()
    wrapped.seed(seed)
    on_wrapped, _ = evaluate_policy(model, wrapped, n_eval_episodes=episodes)
    bare = DummyVecEnv([lambda: Monitor(gym.make(env_id))])
    bare.seed(seed)
    alone, _ = evaluate_policy(model, bare, n_eval_episodes=episodes)
    return float(on_wrapped), float(alone)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()
    th.set_num_threads(1)
    cases = {
        "sb3_eil/RightTurn-v0": EIL("sb3_eil/RightTurn-v0", seed=0),
        "CartPole-v1": EIL("MlpPolicy", cartpole_env(), validation_set=None, seed=0),
    }
    for env_id, model in cases.items():
        on_wrapped, alone = scores(model, env_id, args.episodes)
        print(
            f"{env_id}: untrained learner, evaluate_policy on model.get_env() {on_wrapped:.2f}, "
            f"on the bare env {alone:.2f} ({args.episodes} episodes)"
        )


if __name__ == "__main__":
    main()
