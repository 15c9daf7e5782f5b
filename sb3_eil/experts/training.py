"""``sb3-eil train-expert``: train a DQN expert the rl-zoo way and write it with its metadata.

The DQN is trained by rl_zoo3's own training entry (``rl_zoo3.train.train``) with the
hyperparameters of the shipped ``sb3_eil/zoo_configs/dqn_experts.yml`` (rl-zoo format, one entry
per env id); the env ids are registered by the zoo's ``--gym-packages sb3_eil``. rl_zoo3 is the
``zoo`` extra, imported only when training starts; without it the command says how to install
it. The trained model is then

- re-saved as ``<output-dir>/<name>.zip`` (``name`` is the env id with ``/`` replaced by ``-``)
  holding each weight once (:func:`save_compact`);
- evaluated on ``--eval-episodes`` seeded episodes, and a random policy on the same seeds;
- given its default gate threshold: the ``--quantile`` quantile of its cost ``-Q(s, a_E)`` of its
  own greedy action over the states it visits in those episodes, so that the gate
  (takeover iff ``cost(s, a_learner) > threshold``) fires on the expert's own action in only
  ``1 - quantile`` of its own states;
- described in ``<output-dir>/<name>.json``: env id and config, algorithm, hyperparameters,
  timesteps, seed, both evaluations with their seeds, the threshold and how it was computed,
  library versions, training wall time and the command that reproduces it.

Equivalent entry points: ``sb3-eil train-expert ARGS`` and ``python -m sb3_eil.experts.training ARGS``.
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import json
import os
import platform
import shlex
import sys
import tempfile
import time
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any
from unittest import mock

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from stable_baselines3 import DQN

from sb3_eil.common.evaluation import Policy, run_episodes
from sb3_eil.config import CONFIG_DIR
from sb3_eil.experts.dqn import DQNExpert
from sb3_eil.extras import require_zoo

#: The rl-zoo hyperparameter file of the shipped experts.
DEFAULT_CONF = CONFIG_DIR / "dqn_experts.yml"
#: The libraries whose versions go into the metadata.
LIBRARIES = ("sb3_eil", "stable_baselines3", "rl_zoo3", "torch", "gymnasium", "highway_env", "numpy")


def expert_name(env_id: str) -> str:
    """The file stem of an env's expert: the env id with ``/`` replaced by ``-`` (as rl-zoo names runs)."""
    return env_id.replace("/", "-")


def load_hyperparams(conf: str | os.PathLike, env_id: str) -> dict[str, Any]:
    """The rl-zoo hyperparameters of ``env_id`` in the YAML file ``conf`` (safe-loaded).

    :param conf: an rl-zoo hyperparameter YAML file
    :param env_id: the entry to read
    """
    with open(conf) as file:
        entries = yaml.safe_load(file) or {}
    if env_id not in entries:
        raise KeyError(f"{conf} has no hyperparameters for {env_id!r}; it has: {', '.join(sorted(entries)) or 'none'}")
    return dict(entries[env_id])


def train_with_zoo(env_id: str, conf: Path, timesteps: int, seed: int, log_folder: Path, verbose: int) -> Path:
    """Train a DQN on ``env_id`` with rl_zoo3's training entry; return the path of its saved zip.

    :param env_id: a registered env id (``sb3_eil`` is imported by the zoo to register ours)
    :param conf: rl-zoo hyperparameter YAML with an entry for ``env_id``
    :param timesteps: training budget (overrides ``n_timesteps``)
    :param seed: the zoo's seed
    :param log_folder: the zoo's log folder (``-f``)
    :param verbose: the zoo's verbosity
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


def save_compact(model: DQN, path: Path) -> None:
    """Save ``model`` holding each weight once: no Adam moments, no separate target network.

    The optimizer is replaced by a fresh one, and the target network is synchronised with the
    online network and made to share its tensors, which ``torch.save`` then stores once (the
    expert only reads the online network; fine-tuning the loaded model starts as after a target
    update). Together this makes the zip about a third of what SB3 would write.

    :param model: the trained DQN (changed in place as described)
    :param path: the zip to write
    """
    policy = model.policy
    for target, online in zip(policy.q_net_target.parameters(), policy.q_net.parameters(), strict=True):
        target.data = online.data
    policy.optimizer = policy.optimizer_class(  # as DQNPolicy builds it: over the online network only
        policy.q_net.parameters(), lr=model.lr_schedule(1), **policy.optimizer_kwargs
    )
    model.save(path)


def random_policy(action_space: gym.spaces.Discrete, seed: int) -> Policy:
    """Uniformly random actions (masks ignored) from a generator seeded with ``seed``."""
    rng = np.random.default_rng(seed)
    return lambda obs, mask: int(rng.integers(action_space.n))


def gate_threshold(
    expert: DQNExpert,
    observations: Sequence[np.ndarray],
    quantile: float,
    random_observations: Sequence[np.ndarray],
    random_actions: Sequence[int],
) -> dict[str, Any]:
    """The default gate threshold: a quantile of the expert's cost of its own action on its own states.

    Also reports how often the gate would fire: on the expert's own states, for its own action
    and for each other action; and along a random policy's episodes, for the random actions.

    :param expert: the expert (``cost = -Q(s, a)``)
    :param observations: states the expert visited
    :param quantile: in ``(0, 1)``
    :param random_observations: states a random policy visited
    :param random_actions: the random policy's actions in them
    """
    costs = np.stack([expert.costs(obs) for obs in observations])
    rows = np.arange(len(costs))
    greedy = costs.argmin(axis=1)
    own = costs[rows, greedy]
    threshold = float(np.quantile(own, quantile))
    others = np.ones_like(costs, dtype=bool)
    others[rows, greedy] = False
    random_costs = np.array([expert.cost(obs, a) for obs, a in zip(random_observations, random_actions, strict=True)])
    return {
        "value": threshold,
        "quantile": quantile,
        "cost": expert.cost_kind,
        "n_states": len(costs),
        "rule": (
            f"the {quantile:.0%} quantile of the expert's cost -Q(s, a_E) of its own greedy action a_E over the "
            f"{len(costs)} states of its evaluation episodes (cost = -Q, higher is worse): the gate takes over iff cost(s, a) > threshold, so "
            f"it fires on the expert's own action in {1 - quantile:.0%} of the expert's own states"
        ),
        "fires_on_expert_action": float(np.mean(own > threshold)),
        "fires_on_other_actions": float(np.mean(costs[others] > threshold)),
        "fires_on_random_policy": float(np.mean(random_costs > threshold)),
        "cost_quantiles": {f"{q:.2f}": float(np.quantile(own, q)) for q in (0.05, 0.25, 0.5, 0.75, 0.95)},
    }


def env_config(env: gym.Env) -> dict[str, Any]:
    """What defines the env: its spec, the entry point's defaults, and highway-env's ``config``."""
    spec = env.spec
    config: dict[str, Any] = {"id": spec.id, "max_episode_steps": spec.max_episode_steps, "kwargs": dict(spec.kwargs)}
    entry_point = spec.entry_point
    if isinstance(entry_point, str):
        module, _, attr = entry_point.partition(":")
        config["entry_point"] = entry_point
        factory = getattr(__import__(module, fromlist=[attr]), attr)
        if inspect.isfunction(factory):
            config["entry_point_defaults"] = {
                name: p.default
                for name, p in inspect.signature(factory).parameters.items()
                if p.default is not inspect.Parameter.empty
            }
    config["wrappers"] = str(env)
    highway_config = getattr(env.unwrapped, "config", None)
    if isinstance(highway_config, dict):
        config["highway_env_config"] = highway_config
    return json.loads(json.dumps(config, default=_jsonable))


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic | np.ndarray):
        return value.tolist()
    if isinstance(value, tuple | set):
        return list(value)
    return repr(value)


def library_versions() -> dict[str, str]:
    """Versions of the libraries that produced an expert, and Python's."""
    versions = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            versions[name] = version(name.replace("_", "-"))
        except PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def _summary(returns: list[float], seeds: list[int]) -> dict[str, Any]:
    return {"mean": float(np.mean(returns)), "std": float(np.std(returns)), "returns": returns, "seeds": seeds}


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
    parser.add_argument("--log-folder", type=Path, default=None, help="the zoo's log folder (default: a temporary one)")
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--eval-seed", type=int, default=1000, help="episode i is seeded eval_seed + i")
    parser.add_argument("--quantile", type=float, default=0.95, help="of the expert's own cost, for the threshold")
    parser.add_argument("--verbose", type=int, default=1)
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
    try:
        hyperparams = load_hyperparams(args.conf, args.env)
    except KeyError as error:
        parser.error(error.args[0])
    require_zoo(parser.prog)
    th.set_num_threads(1)
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # highway-env: "dummy" renders black frames
    timesteps = int(args.timesteps if args.timesteps is not None else hyperparams["n_timesteps"])
    command_args = [
        *("--env", args.env, "--conf", _relative(args.conf), "--timesteps", str(timesteps), "--seed", str(args.seed)),
        *("--eval-episodes", str(args.eval_episodes), "--eval-seed", str(args.eval_seed)),
        *("--quantile", str(args.quantile), "--output-dir", _relative(args.output_dir)),
    ]

    with contextlib.ExitStack() as stack:
        log_folder = args.log_folder or Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="sb3_eil_zoo_")))
        start = time.perf_counter()
        trained = train_with_zoo(args.env, args.conf, timesteps, args.seed, log_folder, args.verbose)
        wall_time = time.perf_counter() - start
        model = DQN.load(trained, buffer_size=1, device="cpu")

    args.output_dir.mkdir(parents=True, exist_ok=True)
    name = expert_name(args.env)
    zip_path = args.output_dir / f"{name}.zip"
    save_compact(model, zip_path)
    expert = DQNExpert.load(zip_path)

    env = gym.make(args.env)
    seeds = [args.eval_seed + i for i in range(args.eval_episodes)]
    expert_runs = run_episodes(env, lambda obs, mask: expert.act(obs), seeds)  # the DQN's own argmax
    random_runs = run_episodes(env, random_policy(env.action_space, args.eval_seed), seeds)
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
            "expert": _summary(expert_returns, seeds),
            "random": {**_summary(random_returns, seeds), "action_seed": args.eval_seed},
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


if __name__ == "__main__":
    main()
