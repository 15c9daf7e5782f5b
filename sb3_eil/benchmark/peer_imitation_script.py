"""The ``imitation`` side of the peer benchmark, run in imitation's own venv.

That venv has gymnasium 0.29 and SB3 2.2, so this script imports nothing from sb3_eil.
``sb3_eil.benchmark.peer`` starts it there. It runs CartPole-v1 with the hand-coded expert
``a = int(theta + 0.5 * theta_dot > 0)`` (return 500). Per seed:

- DAgger runs rounds of at least ``--round-steps`` env steps and ``--round-episodes`` episodes;
- each round's steps are all labelled by the expert (imitation's default beta schedule);
- each round trains ``--round-epochs`` BC epochs on all data so far;
- BC learns from the first ``k`` steps of seeded expert episodes, for each ``k`` of ``--bc-samples``;
- each ``k`` trains a fresh learner for ``--bc-batches`` batches, so only the data varies.

This script runs ``SimpleDAggerTrainer``'s rounds one at a time, to score the learner after
each. After each round (or each ``k``), the learner alone plays one episode per ``--eval-seeds``
seed. The run stops at the first mean return >= ``--target``, or once it used
``--max-expert-samples`` expert samples. Each run is one JSON line appended to ``--out``; stdout
is left to the libraries. A line holds ``algorithm``, ``library``, ``seed`` and ``reached``. It
holds ``expert_samples`` and ``total_samples`` at the first success (else null). It also holds
``curve`` (``[expert samples, total samples, mean return]`` per score), ``seconds``,
``settings`` and ``versions``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Callable, Sequence
from importlib.metadata import version
from typing import Any, cast

import gymnasium as gym
import numpy as np
import torch as th
from imitation.algorithms import bc
from imitation.algorithms.dagger import SimpleDAggerTrainer
from imitation.data import rollout
from imitation.data.wrappers import RolloutInfoWrapper
from imitation.util import logger as imitation_logger
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.common.vec_env import DummyVecEnv

ENV_ID = "CartPole-v1"


class HandCodedExpert(BasePolicy):
    """``a = int(theta + 0.5 * theta_dot > 0)`` as an SB3 policy: ``SimpleDAggerTrainer`` checks its spaces."""

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        obs = cast(th.Tensor, observation)  # CartPole's Box observations: a tensor, never a dict
        return (obs[:, 2] + 0.5 * obs[:, 3] > 0).long()


def make_venv(seed: int) -> DummyVecEnv:
    """One CartPole env, seeded, with the ``RolloutInfoWrapper`` that imitation's rollouts need.

    :param seed: the env's seed
    """
    venv = DummyVecEnv([lambda: RolloutInfoWrapper(gym.make(ENV_ID))])
    venv.seed(seed)
    return venv


def mean_return(policy: BasePolicy, seeds: Sequence[int]) -> float:
    """The learner's mean return alone, greedy, one episode per seed.

    :param policy: the learner
    :param seeds: the episodes' reset seeds
    """
    env = gym.make(ENV_ID)
    total = 0.0
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            action, _ = policy.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(int(action))
            total += float(reward)
            done = terminated or truncated
    env.close()
    return total / len(seeds)


def quiet_logger(folder: str) -> imitation_logger.HierarchicalLogger:
    """imitation's logger, writing nowhere visible: its default prints tables to stdout.

    :param folder: a scratch folder
    """
    return imitation_logger.configure(folder, format_strs=[])


def new_learner(venv: DummyVecEnv, seed: int, folder: str) -> bc.BC:
    """imitation's BC with its default policy, its weights seeded by ``seed``.

    :param venv: the env
    :param seed: the weights' seed
    :param folder: a scratch folder for its logger
    """
    th.manual_seed(seed)
    return bc.BC(
        observation_space=venv.observation_space,
        action_space=venv.action_space,
        rng=np.random.default_rng(seed),
        custom_logger=quiet_logger(folder),
    )


def until_target(
    steps: Callable[[], tuple[int, int, BasePolicy] | None], eval_seeds: Sequence[int], target: float
) -> dict[str, Any]:
    """Score the learner after each step of a run, until it reaches ``target`` or the run ends.

    :param steps: called once per round: ``(expert samples, total samples, learner)`` so far,
        or ``None`` when the budget is spent
    :param eval_seeds: the evaluation episodes' seeds
    :param target: the mean return to reach
    :return: ``reached``, ``expert_samples``, ``total_samples`` and ``curve``
    """
    curve: list[list[float]] = []
    while (step := steps()) is not None:
        expert_samples, total_samples, learner = step
        score = mean_return(learner, eval_seeds)
        curve.append([expert_samples, total_samples, score])
        if score >= target:
            return {"reached": True, "expert_samples": expert_samples, "total_samples": total_samples, "curve": curve}
    return {"reached": False, "expert_samples": None, "total_samples": None, "curve": curve}


def run_dagger(seed: int, args: argparse.Namespace) -> dict[str, Any]:
    """imitation's DAgger, scored after every round; each round's steps are all labelled by the expert.

    :param seed: the run's seed
    :param args: the parsed command line
    """
    venv = make_venv(seed)
    expert = HandCodedExpert(venv.observation_space, venv.action_space)
    with tempfile.TemporaryDirectory() as scratch:
        learner = new_learner(venv, seed, scratch)
        trainer = SimpleDAggerTrainer(
            venv=venv,
            scratch_dir=scratch,
            expert_policy=expert,
            bc_trainer=learner,
            rng=np.random.default_rng(seed),
            custom_logger=learner.logger,
        )
        sample_until = rollout.make_sample_until(
            min_timesteps=max(args.round_steps, learner.batch_size), min_episodes=args.round_episodes
        )
        labelled = 0

        def one_round() -> tuple[int, int, BasePolicy] | None:
            nonlocal labelled
            if labelled >= args.max_expert_samples:
                return None
            # SimpleDAggerTrainer.train's round: the collector executes the learner with
            # probability 1 - beta and records the expert's action at every step
            collector = trainer.create_trajectory_collector()
            trajectories = rollout.generate_trajectories(
                policy=expert, venv=collector, sample_until=sample_until, deterministic_policy=True, rng=collector.rng
            )
            labelled += sum(len(trajectory) for trajectory in trajectories)
            trainer.extend_and_update({"n_epochs": args.round_epochs, "log_rollouts_venv": None, "progress_bar": False})
            return labelled, labelled, trainer.policy

        result = until_target(one_round, args.eval_seeds, args.target)
    venv.close()
    return {**result, "settings": {k: vars(args)[k] for k in ("round_steps", "round_episodes", "round_epochs")}}


def run_bc(seed: int, args: argparse.Namespace) -> dict[str, Any]:
    """imitation's BC from the first ``k`` expert transitions, for each ``k`` in turn.

    :param seed: the run's seed
    :param args: the parsed command line
    """
    venv = make_venv(seed)
    expert = HandCodedExpert(venv.observation_space, venv.action_space)
    sizes = iter(sorted(k for k in args.bc_samples if k <= args.max_expert_samples))
    most = max(args.bc_samples)
    demonstrations = rollout.flatten_trajectories(
        rollout.generate_trajectories(
            expert, venv, rollout.make_min_timesteps(most), rng=np.random.default_rng(seed), deterministic_policy=True
        )
    )
    with tempfile.TemporaryDirectory() as scratch:

        def next_size() -> tuple[int, int, BasePolicy] | None:
            k = next(sizes, None)
            if k is None:
                return None
            learner = new_learner(venv, seed, scratch)
            learner.set_demonstrations(demonstrations[:k])
            learner.train(n_batches=args.bc_batches, progress_bar=False)
            return k, k, learner.policy

        result = until_target(next_size, args.eval_seeds, args.target)
    venv.close()
    return {**result, "settings": {"bc_batches": args.bc_batches, "bc_samples": args.bc_samples}}


RUNS = {"dagger": run_dagger, "bc": run_bc}


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="the JSON-lines file each run is appended to")
    parser.add_argument("--seeds", type=int, nargs="+", required=True)
    parser.add_argument("--algorithms", nargs="+", choices=sorted(RUNS), default=sorted(RUNS))
    parser.add_argument("--eval-seeds", type=int, nargs="+", required=True)
    parser.add_argument("--target", type=float, default=475.0)
    parser.add_argument("--max-expert-samples", type=int, default=5000)
    parser.add_argument("--round-steps", type=int, default=200)
    parser.add_argument("--round-episodes", type=int, default=1)
    parser.add_argument("--round-epochs", type=int, default=4)
    parser.add_argument("--bc-batches", type=int, default=2000)
    parser.add_argument("--bc-samples", type=int, nargs="+", default=[250, 500, 1000, 1500, 2000, 3000, 4000, 5000])
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    th.set_num_threads(1)  # two cores, shared
    versions = {name: version(name) for name in ("imitation", "stable-baselines3", "gymnasium", "torch")}
    for seed in args.seeds:
        for algorithm in args.algorithms:
            start = time.perf_counter()
            result = RUNS[algorithm](seed, args)
            record = {"algorithm": algorithm, "library": "imitation", "seed": seed, **result}
            record |= {"seconds": time.perf_counter() - start, "versions": versions}
            with open(args.out, "a") as out:
                out.write(json.dumps(record) + "\n")


if __name__ == "__main__":
    main()
