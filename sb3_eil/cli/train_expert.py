"""``sb3-eil train-expert``: train a DQN expert the rl-zoo way and write it with its metadata.

rl_zoo3's own training entry (``rl_zoo3.train.train``) trains the DQN. It reads the
hyperparameters of the shipped ``sb3_eil/zoo_configs/dqn_experts.yml``, one entry per env id.
The zoo's ``--gym-packages sb3_eil`` registers the env ids. rl_zoo3 is the ``zoo`` extra,
imported only when training starts; without it the command says how to install it. The
trained model is then:

- re-saved as ``<output-dir>/<name>.zip``, each weight once (:func:`~sb3_eil.experts.training.save_compact`);
- evaluated on ``--eval-episodes`` episodes from ``--eval-seed``, beside a random policy on the same seeds;
- given its default gate threshold (:func:`~sb3_eil.experts.training.gate_threshold`);
- described in ``<output-dir>/<name>.json``, with the command that reproduces it.

``name`` is the env id with ``/`` replaced by ``-``. The package's own expert folder
(:data:`~sb3_eil.experts.shipped.ZOO_DIR`) is refused unless ``--force`` is given. So a shipped
expert is never replaced by mistake. The threshold is the ``--quantile`` quantile of the
expert's cost ``-Q(s, a_E)`` over the states it visits. The metadata holds the env id and
config, the algorithm, hyperparameters, timesteps and seed. It also holds both evaluations with
their seeds, the threshold and how it was computed, the library versions and the wall time.

The expert's side is :mod:`sb3_eil.experts.training`: the compact zip, the threshold, the
metadata's parts. ``python -m sb3_eil.experts.training ARGS`` is the same command. The shipped
experts' metadata record it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import shlex
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, cast
from unittest import mock

import gymnasium as gym
import numpy as np
import torch as th

from sb3_eil.cli.experiment import env_name
from sb3_eil.common.evaluation import run_episodes
from sb3_eil.common.seeds import EVALUATION_SEED
from sb3_eil.config import CONFIG_DIR, ConfigError, load_yaml
from sb3_eil.experts.dqn import DQNExpert, load_dqn
from sb3_eil.experts.shipped import ZOO_DIR
from sb3_eil.experts.training import (
    env_config,
    gate_threshold,
    library_versions,
    random_policy,
    return_summary,
    save_compact,
)
from sb3_eil.extras import (
    TRUST_CONFIG,
    refuse_unshipped_config,
    require_zoo,
)
from sb3_eil.safe_load import UnsafePickleError

#: The rl-zoo hyperparameter file of the shipped experts.
DEFAULT_CONF = CONFIG_DIR / "dqn_experts.yml"


def load_hyperparams(conf: str | os.PathLike, env_id: str) -> dict[str, Any]:
    """The rl-zoo hyperparameters of ``env_id`` in the YAML file ``conf``.

    They are read with the safe reader of ``sb3-eil train`` (:func:`sb3_eil.config.load_yaml`): no
    Python tags, no alias bombs.

    :param conf: an rl-zoo hyperparameter YAML file
    :param env_id: the entry to read
    :raises ConfigError: when the file cannot be read or is not a mapping of entries
    """
    entries = load_yaml(conf) or {}
    if not isinstance(entries, dict):
        raise ConfigError(f"{conf}: expected a mapping of env ids to hyperparameters, got {type(entries).__name__}")
    if env_id not in entries:
        raise KeyError(f"{conf} has no hyperparameters for {env_id!r}; it has: {', '.join(sorted(entries)) or 'none'}")
    return dict(entries[env_id])


def train_with_zoo(env_id: str, conf: Path, timesteps: int, seed: int, log_folder: Path, verbose: int) -> Path:
    """Train a DQN on ``env_id`` with rl_zoo3's training entry.

    :param env_id: a registered env id (``sb3_eil`` is imported by the zoo to register ours)
    :param conf: rl-zoo hyperparameter YAML with an entry for ``env_id``
    :param timesteps: training budget (overrides ``n_timesteps``)
    :param seed: the zoo's seed
    :param log_folder: the zoo's log folder (``-f``)
    :param verbose: the zoo's verbosity
    :return: the path of the saved zip
    """
    from huggingface_sb3 import EnvironmentName
    from rl_zoo3.train import train
    from rl_zoo3.utils import get_latest_run_id

    zoo_argv = [
        "rl_zoo3.train",
        *("--algo", "dqn", "--env", env_id, "--gym-packages", "sb3_eil", "-conf", str(conf)),
        *("-n", str(timesteps), "--seed", str(seed), "--eval-freq", "-1", "--num-threads", "1"),
        *("--device", "cpu", "-f", str(log_folder), "--verbose", str(verbose)),
    ]
    with mock.patch.object(sys, "argv", zoo_argv):  # rl_zoo3's train() parses sys.argv
        train()
    name = EnvironmentName(env_id)
    run_dir = log_folder / "dqn" / f"{name}_{get_latest_run_id(str(log_folder / 'dqn'), name)}"
    return run_dir / f"{name}.zip"


def _relative(path: Path) -> str:
    with contextlib.suppress(ValueError):
        return str(path.resolve().relative_to(Path.cwd()))
    return str(path)


def build_parser() -> argparse.ArgumentParser:
    """The arguments of ``sb3-eil train-expert``."""
    parser = argparse.ArgumentParser(
        prog="sb3-eil train-expert",
        description="Train a DQN expert with rl_zoo3 and write <name>.zip and <name>.json (evaluation, gate threshold)",
    )
    parser.add_argument("--env", required=True, help="env id with an entry in the hyperparameter file")
    parser.add_argument(
        "--conf", type=Path, default=DEFAULT_CONF, help="rl-zoo hyperparameter YAML (default: %(default)s)"
    )
    parser.add_argument("--timesteps", type=int, default=None, help="training steps (default: n_timesteps of --conf)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output-dir", type=Path, default=Path("experts"), help="where the zip and json go")
    parser.add_argument(
        "--force",
        action="store_true",
        help=f"write into the package's own expert folder ({ZOO_DIR}), replacing a shipped expert",
    )
    parser.add_argument("--log-folder", type=Path, default=None, help="the zoo's log folder (default: a temporary one)")
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument(
        "--eval-seed",
        type=int,
        default=EVALUATION_SEED,
        help="episode i is seeded eval_seed + i (default: %(default)s)",
    )
    parser.add_argument("--quantile", type=float, default=0.95, help="of the expert's own cost, for the threshold")
    parser.add_argument("--verbose", type=int, default=1)
    parser.add_argument(
        TRUST_CONFIG,
        action="store_true",
        help="let rl_zoo3 read a --conf that sb3_eil does not ship (it evaluates strings in it)",
    )
    parser.add_argument(
        "--trust",
        action="store_true",
        help="load the trained zip with plain pickle, if it holds objects beyond what SB3 saves (they can run code)",
    )
    return parser


def main(argv: list[str] | None = None) -> None:
    """``sb3-eil train-expert``: train, evaluate and write one DQN expert (see the module docstring).

    :param argv: the arguments (default: ``sys.argv[1:]``)
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.conf.is_file():
        parser.error(f"no hyperparameter file at {args.conf}: pass --conf {DEFAULT_CONF}")
    if not 0.0 < args.quantile < 1.0:
        parser.error(f"--quantile={args.quantile} must be in (0, 1)")
    if args.output_dir.resolve() == ZOO_DIR.resolve() and not args.force:
        parser.error(
            f"--output-dir {args.output_dir} is the package's own expert folder: the shipped experts there "
            "would be replaced. Write to a folder of yours (e.g. --output-dir experts, then "
            "DQNExpert.load(path)), or add --force to replace them"
        )
    try:
        hyperparams = load_hyperparams(args.conf, args.env)
    except KeyError as error:
        parser.error(error.args[0])
    except ConfigError as error:
        parser.error(str(error))
    if not args.trust_config:
        refuse_unshipped_config(parser.prog, args.conf)
    require_zoo(parser.prog)
    th.set_num_threads(1)
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # highway-env: "dummy" renders black frames
    timesteps = int(args.timesteps if args.timesteps is not None else hyperparams["n_timesteps"])
    command_args = [
        *("--env", args.env, "--conf", _relative(args.conf), "--timesteps", str(timesteps), "--seed", str(args.seed)),
        *("--eval-episodes", str(args.eval_episodes), "--eval-seed", str(args.eval_seed)),
        *("--quantile", str(args.quantile), "--output-dir", _relative(args.output_dir)),
        *(("--force",) if args.force else ()),
    ]

    with contextlib.ExitStack() as stack:
        log_folder = args.log_folder or Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="sb3_eil_zoo_")))
        start = time.perf_counter()
        trained = train_with_zoo(args.env, args.conf, timesteps, args.seed, log_folder, args.verbose)
        wall_time = time.perf_counter() - start
        try:
            model = load_dqn(trained, trust=args.trust)
        except UnsafePickleError as error:
            parser.exit(2, f"{parser.prog}: error: {error}\n")

    args.output_dir.mkdir(parents=True, exist_ok=True)
    name = env_name(args.env)
    zip_path = args.output_dir / f"{name}.zip"
    save_compact(model, zip_path)
    expert = DQNExpert.load(zip_path, trust=args.trust)

    env = gym.make(args.env)
    seeds = [args.eval_seed + i for i in range(args.eval_episodes)]
    expert_runs = run_episodes(env, lambda obs, mask: expert.act(obs), seeds)  # the DQN's own argmax
    discrete = cast(gym.spaces.Discrete, env.action_space)  # the DQN expert's env
    random_runs = run_episodes(env, random_policy(discrete, args.eval_seed), seeds)
    expert_returns = [episode.total_reward for episode in expert_runs]
    random_returns = [episode.total_reward for episode in random_runs]
    visited = [obs for episode in expert_runs for obs in episode.observations]
    random_visited = [obs for episode in random_runs for obs in episode.observations]
    random_actions = [action for episode in random_runs for action in episode.actions]
    threshold = gate_threshold(expert, visited, args.quantile, random_visited, random_actions)
    metadata = {
        "env_id": args.env,
        "env_config": env_config(env),
        "algorithm": "DQN",
        "trained_with": "rl_zoo3.train.train",
        "hyperparameters": hyperparams,
        "timesteps": timesteps,
        "seed": args.seed,
        "training_wall_time_s": round(wall_time, 1),
        "hardware": f"{platform.machine()}, {os.cpu_count()} CPU cores, torch on CPU with 1 thread",
        "eval": {
            "episodes": args.eval_episodes,
            "expert": return_summary(expert_returns, seeds),
            "random": {**return_summary(random_returns, seeds), "action_seed": args.eval_seed},
        },
        "default_threshold": threshold,
        "versions": library_versions(),
        "command": shlex.join(["sb3-eil", "train-expert", *command_args]),
        "command_without_cli": shlex.join(["python", "-m", "sb3_eil.experts.training", *command_args]),
        "zip_bytes": zip_path.stat().st_size,
    }
    env.close()
    (args.output_dir / f"{name}.json").write_text(json.dumps(metadata, indent=2) + "\n")
    if args.verbose:
        print(
            f"{zip_path} ({metadata['zip_bytes']} bytes, trained in {wall_time:.0f} s): return over "
            f"{args.eval_episodes} episodes {np.mean(expert_returns):.1f} +- {np.std(expert_returns):.1f} "
            f"(random {np.mean(random_returns):.1f} +- {np.std(random_returns):.1f}); "
            f"default threshold {threshold['value']:.4f}"
        )
