"""``sb3-eil enjoy`` (or ``eval``): a trained learner alone, as rl_zoo3's ``enjoy.py`` replays a run.

It loads a run's model: the final one, ``--load-best``, a checkpoint, or ``--model FILE``. It
rebuilds the env from the run's config record, read safely under the train defaults. Then the
learner runs alone in monitor mode. The command prints its return, would-be takeovers and failures.
"""

from __future__ import annotations

import argparse
import pickle
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_eil.algorithms import ALGOS
from sb3_eil.cli.experiment import BEST_MODEL, check_run_flags, checkpoints, env_name, make_env_fn, run_dir
from sb3_eil.cli.train import ENTRY_DEFAULTS
from sb3_eil.common.evaluation import evaluate_interventions
from sb3_eil.config import ConfigError, prepare, read_yaml
from sb3_eil.experts import make_expert
from sb3_eil.wrappers import InterventionWrapper
from sb3_eil.wrappers.intervention import has_wrapper_attr


def model_file(folder: Path, args: argparse.Namespace) -> Path:
    """The zip that ``enjoy`` loads from a run folder: the final model, the best one or a checkpoint.

    :param folder: the run folder
    :param args: ``sb3-eil enjoy``'s parsed arguments (``--load-best``, ``--load-checkpoint``, ...)
    """
    if args.load_best:
        path = folder / BEST_MODEL
        if not path.is_file():
            raise ConfigError(f"no {BEST_MODEL} in {folder}: sb3-eil train keeps one when it evaluates (--eval-freq)")
        return path
    if args.load_checkpoint is not None or args.load_last_checkpoint:
        saved = checkpoints(folder)
        if not saved:
            raise ConfigError(f"no checkpoint in {folder}: train with --save-freq N to write them")
        step = max(saved) if args.load_last_checkpoint else args.load_checkpoint
        if step not in saved:
            raise ConfigError(f"no checkpoint of step {step} in {folder} (checkpoints: {', '.join(map(str, saved))})")
        return saved[step]
    return folder / f"{env_name(args.env)}.zip"


def run_alone(model: Any, env: gym.Env, seed: int, n_timesteps: int, n_episodes: int | None = None) -> dict[str, float]:
    """The learner alone in monitor mode, for ``n_episodes`` whole episodes or ``n_timesteps`` steps.

    :param model: the learner
    :param env: an ``InterventionWrapper`` env
    :param seed: episode ``k`` is reset with ``seed + k``
    :param n_timesteps: without ``n_episodes``, run episodes until this many steps are done
    :param n_episodes: the number of episodes instead
    :return: :func:`~sb3_eil.common.evaluation.evaluate_interventions`' figures over all the
        episodes, and ``episodes``
    """
    runs: list[dict[str, float]] = []
    while (len(runs) < n_episodes) if n_episodes is not None else (sum(r["steps"] for r in runs) < n_timesteps):
        runs.append(evaluate_interventions(model, env, 1, seed=seed + len(runs)))
    steps = np.array([r["steps"] for r in runs])
    return {
        "episodes": float(len(runs)),
        "steps": float(steps.sum()),
        "takeovers": sum(r["takeovers"] for r in runs),
        "takeover_rate": float(np.dot([r["takeover_rate"] for r in runs], steps) / max(steps.sum(), 1)),
        "failures": sum(r["failures"] for r in runs),
        "mean_reward": float(np.mean([r["mean_reward"] for r in runs])),
    }


def enjoy(args: argparse.Namespace) -> None:
    """Run a trained learner alone in monitor mode; print its return, would-be takeovers and failures.

    :param args: ``sb3-eil enjoy``'s parsed arguments (:func:`sb3_eil.cli.parsers.add_enjoy`)
    :raises ConfigError: for a run, model or config record that cannot be used
    """
    algorithm = ALGOS[args.algo]
    check_run_flags(args.env, args.gym_packages, args.device)
    name = env_name(args.env)
    if args.model:
        model_path, config_path = Path(args.model), Path(args.model).parent / name / "config.yml"
    else:
        folder = run_dir(args.folder, args.algo, args.env, args.exp_id)
        model_path, config_path = model_file(folder, args), folder / name / "config.yml"
    if not model_path.is_file():
        raise ConfigError(f"no model at {model_path}")
    try:
        model = algorithm.load(model_path, device=args.device)
    except (ValueError, KeyError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile) as error:
        raise ConfigError(f"cannot load {model_path} with {algorithm.__name__}.load: {error}") from error
    try:
        entry, origins = read_yaml(config_path) if config_path.is_file() else ({}, {})
    except ConfigError as error:
        raise ConfigError(
            f"{error}; a run of `python -m sb3_eil.zoo train` replays with `python -m sb3_eil.zoo enjoy`"
        ) from error
    if not isinstance(entry, dict):
        raise ConfigError(f"{config_path}: expected a mapping of hyperparameters")
    run = prepare({**ENTRY_DEFAULTS, **entry}, algorithm, str(config_path), origins)
    env = make_env_fn(args.env, run)()
    if not has_wrapper_attr(env, "set_mode"):
        env = InterventionWrapper(env, make_expert(args.env), mode="monitor")
    print(f"Loading {model_path}")
    result = run_alone(model, env, args.seed, args.n_timesteps, args.n_episodes)
    env.close()
    print(
        f"{type(model).__name__} alone on {args.env}, {result['episodes']:.0f} episodes ({result['steps']:.0f} steps): "
        f"mean return {result['mean_reward']:.3f}, {result['takeovers']:.0f} would-be takeovers "
        f"({result['takeover_rate']:.1%} of steps the expert would have driven), {result['failures']:.0f} failures"
    )
