"""The ``sb3-eil`` command.

- ``sb3-eil demo`` is the main job on a built-in task: it learns with EIL (or a baseline) on a
  motion-primitive driving task with its simulated expert, printing each iteration as it
  finishes, then prints what was learned;
- ``sb3-eil train`` runs an rl-zoo style hyperparameter file (the shipped
  ``sb3_eil/zoo_configs/<algo>.yml`` by default) safely: YAML safe-loaded, objects imported by
  name, unknown hyperparameters refused; it writes the model, a config record, checkpoints, the
  best model of its evaluations and TensorBoard logs under ``<log-folder>/<algo>/<env>_<n>/``
  (rl-zoo's layout and file names) and prints a summary;
- ``sb3-eil enjoy`` (or ``eval``) runs a trained learner alone and counts the takeovers it would get;
- ``sb3-eil train-expert ARGS`` forwards to ``sb3_eil.experts.training.main`` (it needs the
  ``zoo`` extra; nothing else here does).

``demo``, ``train`` and ``enjoy`` run torch on one thread unless ``--num-threads`` says
otherwise: the policies are small, and with a thread per core a busy second core slows a run
several times. Usage errors and bad configs end with a one-line message and exit status 2.

Each subcommand is a parser builder in :data:`PARSERS` and a function in :data:`COMMANDS`; more
(``benchmark``, ``teleop``) plug in the same way.
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import pickle
import random
import re
import shutil
import signal
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.env_util import make_vec_env

import sb3_eil
from sb3_eil import BC, EIL, DAgger, HGDAgger
from sb3_eil.common.callbacks import InterventionEvalCallback
from sb3_eil.common.env_util import intervention_env
from sb3_eil.common.evaluation import evaluate_interventions
from sb3_eil.common.policies import ActionFeaturePolicy
from sb3_eil.config import (
    CONFIG_DIR,
    ConfigError,
    Origins,
    RunConfig,
    load_yaml,
    make_callbacks,
    override,
    parse_overrides,
    prepare,
    read_entry,
    read_yaml,
    wrapper_chain,
)
from sb3_eil.envs.driving import FEATURE_NAMES, PrimitiveDrivingEnv
from sb3_eil.experts import LinearExpert, known_experts, make_expert
from sb3_eil.wrappers import InterventionWrapper
from sb3_eil.wrappers.intervention import has_wrapper_attr

ALGOS = {"eil": EIL, "hg_dagger": HGDAgger, "dagger": DAgger, "bc": BC}
#: What every ``sb3-eil train`` entry gets unless it sets the key: the env's default expert in
#: an InterventionWrapper, and the TensorBoard figures.
ENTRY_DEFAULTS: dict[str, Any] = {
    "env_wrapper": ["sb3_eil.wrappers.intervention_wrapper"],
    "callback": [
        "sb3_eil.common.callbacks.TrajectoryFigureCallback",
        "sb3_eil.common.callbacks.PolicyRolloutCallback",
    ],
}


# -- sb3-eil demo --------------------------------------------------------------------------------------
#: The demo's table: a column's title and width.
COLUMNS = (("iteration", 9), ("takeovers", 9), ("expert samples", 14), ("total samples", 13), ("suboptimality", 13))
#: What the columns mean, printed above the table.
COLUMN_HELP = """\
  takeovers       times the expert took control from the learner in the iteration's episode(s)
  expert samples  env steps so far whose action label came from the expert (every step for
                  DAgger and BC; the demonstration included)
  total samples   env steps so far, the learner's and the expert's
  suboptimality   mean over the validation states (seeded expert rollouts, not counted as samples)
                  of the expert's cost of the learner's action minus that of the expert's own
                  action: 0 = the learner chooses as the expert does (-: the expert has no cost)"""


def iteration_row(record: dict[str, Any]) -> str:
    """One line of the demo's table: an iteration's record from ``model.history``."""
    sub = "-" if record["suboptimality"] is None else f"{record['suboptimality']:.4f}"
    label = "demo" if record["demonstration"] else record["iteration"]
    values = (label, record["takeovers"], record["expert_samples"], record["total_samples"], sub)
    return " ".join(f"{value:>{width}}" for value, (_, width) in zip(values, COLUMNS, strict=True))


class IterationPrinter(BaseCallback):
    """Prints each iteration's line (:func:`iteration_row`) as soon as the iteration has finished.

    An iteration's record joins ``model.history`` after its refit and validation, so the line is
    printed when the next iteration's collection starts, and the last one when training ends.
    """

    def __init__(self) -> None:
        super().__init__()
        self._printed = 0

    def _on_training_start(self) -> None:
        self._printed = len(self.model.history)

    def _print_new(self) -> None:
        for record in self.model.history[self._printed :]:
            print(iteration_row(record), flush=True)
        self._printed = len(self.model.history)

    def _on_rollout_start(self) -> None:
        self._print_new()

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self._print_new()


def describe_weights(model: Any, env: gym.Env, expert: Any) -> str | None:
    """The learned weights of a linear cost ``Q(s, a) = theta . f(s, a)`` and what they weigh (None otherwise).

    :param model: the trained model
    :param env: an env of the task (for the names of its features)
    :param expert: its expert (a linear expert's weights are shown beside the learner's)
    """
    policy = model.policy
    if not isinstance(policy, ActionFeaturePolicy) or policy.net_arch:
        return None
    theta = policy.q_net[0].weight.detach().view(-1).tolist()
    driving = isinstance(env.unwrapped, PrimitiveDrivingEnv)
    features = f"the features ({', '.join(FEATURE_NAMES)})" if driving else "the env's features"
    lines = [f"cost weights theta over {features}:", f"  learner: {[round(w, 3) for w in theta]}"]
    if isinstance(expert, LinearExpert) and len(expert.theta) == len(theta):
        lines.append(f"  expert:  {[round(float(w), 3) for w in expert.theta]}")
    lines.append(
        "  the cost of action a in state s is Q(s, a) = theta . f(s, a), f(s, a) its features; the action of\n"
        "  least cost is taken, so only the direction of theta matters"
    )
    return "\n".join(lines)


def demo(algo: str, env_id: str, iterations: int, seed: int, eval_episodes: int) -> None:
    """Learn on ``env_id`` for ``iterations`` iterations, printing each, then the learner's evaluation.

    :param algo: a key of :data:`ALGOS`
    :param env_id: an env id with a default expert
    :param iterations: iterations after the demonstration
    :param seed: the model's seed
    :param eval_episodes: episodes of the learner alone at the end
    """
    known = known_experts()
    if env_id not in known:
        close = difflib.get_close_matches(env_id, known, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ConfigError(
            f"--env {env_id!r} has no default expert; {hint}demo runs one of: {', '.join(known)} "
            "(other envs: sb3-eil train with a config, or the Python API)"
        )
    model = ALGOS[algo](env_id, seed=seed)
    print(
        f"{type(model).__name__} on {env_id}: {model.n_demo_episodes} expert demonstration(s), then {iterations} "
        "iterations, each line printed as its iteration ends (refit and validation done)",
        COLUMN_HELP,
        " ".join(f"{title:>{width}}" for title, width in COLUMNS),
        sep="\n",
        flush=True,
    )
    model.learn(n_iterations=iterations, callback=IterationPrinter())
    env = intervention_env(env_id)  # wrapped as the model's own: the default expert, with its view
    result = evaluate_interventions(model, env, eval_episodes, seed=1000)
    print(
        f"the learner alone on {eval_episodes} new episodes: {result['takeovers']:.0f} would-be takeovers, "
        f"{result['failures']:.0f} failures, {result['takeover_rate']:.1%} of steps the expert would have driven"
    )
    weights = describe_weights(model, env, env.expert)
    if weights is not None:
        print(weights)
    env.close()


# -- runs on disk (rl-zoo's layout) -----------------------------------------------------------------
def env_name(env_id: str) -> str:
    """The file-name form of an env id, as rl-zoo names runs: ``/`` becomes ``-``."""
    return env_id.replace("/", "-")


#: The exit status after Ctrl-C (128 + SIGINT, as shells report it).
INTERRUPTED = 128 + signal.SIGINT

#: rl_zoo3's names in a run folder: checkpoints ``rl_model_<steps>_steps.zip``, the best evaluated model.
CHECKPOINT_PREFIX = "rl_model"
BEST_MODEL = "best_model.zip"


def checkpoints(folder: Path) -> dict[int, Path]:
    """The checkpoints of a run folder by their step count, in increasing order."""
    pattern = re.compile(rf"^{CHECKPOINT_PREFIX}_(\d+)_steps\.zip$")
    found = {int(m.group(1)): p for p in folder.iterdir() if (m := pattern.match(p.name))}
    return dict(sorted(found.items()))


def run_ids(log_folder: str | Path, algo: str, env_id: str) -> list[int]:
    """The run numbers ``n`` of ``<log_folder>/<algo>/<env>_<n>`` folders, sorted."""
    folder, pattern = Path(log_folder) / algo, re.compile(rf"^{re.escape(env_name(env_id))}_(\d+)$")
    if not folder.is_dir():
        return []
    return sorted(int(m.group(1)) for p in folder.iterdir() if p.is_dir() and (m := pattern.match(p.name)))


def run_dir(log_folder: str | Path, algo: str, env_id: str, exp_id: int) -> Path:
    """The folder of run ``exp_id`` (``0``: the latest) of ``algo`` on ``env_id``."""
    ids = run_ids(log_folder, algo, env_id)
    if exp_id == 0:
        if not ids:
            raise ConfigError(f"no run of {algo} on {env_id} under {Path(log_folder) / algo}: train one first")
        exp_id = ids[-1]
    path = Path(log_folder) / algo / f"{env_name(env_id)}_{exp_id}"
    if not path.is_dir():
        raise ConfigError(f"{path} does not exist (runs: {', '.join(map(str, ids)) or 'none'})")
    return path


def ensure_registered(env_id: str, packages: Sequence[str] = ()) -> None:
    """Import ``packages`` (and highway-env, for its ids) until ``env_id`` is a registered env id."""
    for package in packages:
        importlib.import_module(package)
    if env_id not in gym.registry:
        import highway_env  # noqa: F401  (registers highway-fast-v0 & co.)
    if env_id not in gym.registry:
        close = ", ".join(difflib.get_close_matches(env_id, list(gym.registry), n=3)) or "none close"
        raise ConfigError(
            f"{env_id!r} is not a registered env id (closest: {close}); register it or use --gym-packages"
        )


def _entry(args: argparse.Namespace) -> tuple[dict[str, Any], Origins, str]:
    """The run's entry as ``sb3-eil train`` uses it: the file's (or the defaults), with the
    command line's overrides; where each value was written; where the entry came from."""
    if args.conf_file:
        (entry, origins), where = read_entry(args.conf_file, args.env), f"{args.conf_file} [{args.env}]"
    else:
        path = CONFIG_DIR / f"{args.algo}.yml"
        content = load_yaml(path) if path.is_file() else None
        if isinstance(content, dict) and args.env in content:
            (entry, origins), where = read_entry(path, args.env), f"{path} [{args.env}]"
        else:
            print(f"no entry for {args.env} in {path}: the algorithm's defaults and the env's default expert")
            entry, origins, where = {}, {}, f"defaults [{args.env}]"
    overrides, override_origins = parse_overrides(args.hyperparams or [], "-params")
    entry, origins = {**ENTRY_DEFAULTS, **entry, **overrides}, override(origins, override_origins)
    if args.env_kwargs:
        env_kwargs, env_origins = parse_overrides(args.env_kwargs, "--env-kwargs")
        entry["env_kwargs"] = {**(entry.get("env_kwargs") or {}), **env_kwargs}
        origins = override(origins, env_origins, ("env_kwargs",))
    if args.n_timesteps > 0:
        entry["n_timesteps"] = args.n_timesteps
        origins = override(origins, {("n_timesteps",): f"-n {args.n_timesteps}"})
    return entry, origins, where


def make_env_fn(env_id: str, run: RunConfig) -> Callable[[], gym.Env]:
    """A function building one env of the run: ``gym.make`` with ``env_kwargs``, then ``env_wrapper``."""
    wrap = wrapper_chain(run.env_wrapper)

    def make_env() -> gym.Env:
        env = gym.make(env_id, **run.env_kwargs)
        return wrap(env) if wrap is not None else env

    return make_env


# -- sb3-eil train -----------------------------------------------------------------------------------
def train(args: argparse.Namespace) -> Path:
    """Train ``--algo`` on ``--env`` from its config entry; return the run folder.

    Everything in the entry is checked, and its callbacks built, before the run folder is
    created. Ctrl-C while learning saves the last iterate as the run's model (the config
    record is already written), says where, and exits with status 130.
    """
    algorithm = ALGOS[args.algo]
    ensure_registered(args.env, args.gym_packages)
    entry, origins, where = _entry(args)
    run = prepare(entry, algorithm, where, origins)
    callbacks = make_callbacks(run.callback)
    seed = args.seed if args.seed >= 0 else random.randrange(2**31)

    name = env_name(args.env)
    folder = (
        Path(args.log_folder) / args.algo / f"{name}_{(run_ids(args.log_folder, args.algo, args.env) or [0])[-1] + 1}"
    )
    tensorboard_log = args.tensorboard_log or str(folder / "tensorboard")
    make_env = make_env_fn(args.env, run)
    env = None
    try:
        env = make_vec_env(make_env, n_envs=run.n_envs, seed=seed, monitor_dir=str(folder))
        model = algorithm(
            env=env,
            tensorboard_log=tensorboard_log,
            seed=seed,
            verbose=args.verbose,
            device=args.device,
            **run.hyperparameters,
        )
    except (KeyError, TypeError, ValueError, OSError, gym.error.Error) as error:
        if env is not None:
            env.close()
        shutil.rmtree(folder, ignore_errors=True)  # new, and only the monitor file in it: no run took place
        raise ConfigError(f"{where}: {'cannot build the env: ' if env is None else ''}{error}") from error
    print(f"{'=' * 10} {args.env} {'=' * 10}\nSeed: {seed}\nConfig: {where}\nLog path: {folder}")
    config_path = folder / name / "config.yml"
    config_path.parent.mkdir()
    _write_yaml(config_path, dict(sorted(run.record.items())))
    _write_yaml(
        folder / name / "args.yml", {**vars(args), "seed": seed, "conf_file": where, "version": sb3_eil.__version__}
    )
    if args.save_freq > 0:  # as rl_zoo3: every save_freq env steps, all envs together
        callbacks.append(
            CheckpointCallback(
                max(args.save_freq // run.n_envs, 1), str(folder), name_prefix=CHECKPOINT_PREFIX, verbose=args.verbose
            )
        )
    eval_freq = args.eval_freq if args.eval_freq != 0 else max((run.n_timesteps or 10_000) // 10, 1)
    if eval_freq > 0:
        eval_env = make_vec_env(make_env, n_envs=1, seed=seed + 1_000)
        callbacks.append(
            InterventionEvalCallback(
                eval_env,
                n_eval_episodes=args.eval_episodes,
                eval_freq=max(eval_freq // run.n_envs, 1),
                log_path=str(folder),
                best_model_save_path=str(folder),
                verbose=args.verbose,
            )
        )
    model_path = folder / f"{name}.zip"
    try:
        model.learn(
            total_timesteps=run.n_timesteps,
            callback=callbacks,
            tb_log_name=algorithm.__name__,
            progress_bar=not args.no_progress,
        )
    except KeyboardInterrupt:
        # as rl_zoo3 on Ctrl-C: keep what was learned; a second Ctrl-C must not cut the save short
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        model.save(model_path)
        env.close()
        print(
            f"\ninterrupted after {model.num_timesteps} env steps: the last iterate is saved in {model_path}, "
            f"the config record in {config_path} (sb3-eil enjoy loads them)",
            flush=True,
        )
        raise SystemExit(INTERRUPTED) from None
    model.save(model_path)
    env.close()
    print(summary(model, make_env(), args.eval_episodes, seed + 2_000, model_path, config_path))
    return folder


def summary(model: Any, env: gym.Env, n_episodes: int, seed: int, model_path: Path, config_path: Path) -> str:
    """The end-of-run report: samples, takeovers per iteration, suboptimality, the learner alone, paths.

    :param model: the trained model
    :param env: an env to run the learner alone on (closed here)
    :param n_episodes: episodes of that run
    :param seed: seed of its first episode
    :param model_path: where the model was saved
    :param config_path: where the config record was written
    """
    history = [h for h in model.history if not h["demonstration"]]
    takeovers = " ".join(str(h["takeovers"]) for h in history) or "-"
    suboptimality = model.validation_suboptimality()
    lines = [
        f"{type(model).__name__} on {env.spec.id if env.spec else env}: {len(history)} iterations, {model.num_timesteps} env steps",
        f"  expert samples:        {model.expert_samples} ({model.expert_samples / max(model.num_timesteps, 1):.1%} of steps)",
        f"  takeovers / iteration: {takeovers}",
        "  final suboptimality:   "
        + ("n/a (the expert has no cost)" if suboptimality is None else f"{suboptimality:.4f} (validation set D_T)"),
    ]
    if has_wrapper_attr(env, "set_mode"):
        result = evaluate_interventions(model, env, n_episodes, seed=seed)
        lines.append(
            f"  the learner alone:     {n_episodes} episodes, mean return {result['mean_reward']:.3f}, "
            f"{result['takeovers']:.0f} would-be takeovers ({result['takeover_rate']:.1%} of steps), "
            f"{result['failures']:.0f} failures"
        )
    env.close()
    lines += [
        f"  model:                 {model_path}",
        f"  config record:         {config_path}",
        f"  TensorBoard:           tensorboard --logdir {model.logger.dir}",
    ]
    return "\n".join(lines)


def _write_yaml(path: Path, data: dict[str, Any]) -> None:
    path.write_text(yaml.safe_dump(data, sort_keys=False))


# -- sb3-eil enjoy / eval ------------------------------------------------------------------------------
def model_file(folder: Path, args: argparse.Namespace) -> Path:
    """The zip that ``enjoy`` loads from a run folder: the final model, the best one or a checkpoint (as rl_zoo3)."""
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
    """The learner alone (monitor mode) for whole episodes: ``n_episodes``, or until ``n_timesteps`` steps.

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
    """Run a trained learner alone (monitor mode) and print its return, would-be takeovers and failures."""
    algorithm = ALGOS[args.algo]
    ensure_registered(args.env, args.gym_packages)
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


# -- sb3-eil train-expert --------------------------------------------------------------------------------
def train_expert(argv: list[str]) -> None:
    """Forward ``argv`` to ``sb3_eil.experts.training.main`` (imported only now)."""
    try:
        training = importlib.import_module("sb3_eil.experts.training")
    except ModuleNotFoundError as error:
        if error.name != "sb3_eil.experts.training":
            raise
        raise SystemExit(
            "sb3-eil train-expert: not available in this installation (the module sb3_eil.experts.training is missing)"
        ) from error
    training.main(argv)


# -- the parser -----------------------------------------------------------------------------------------
class Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line: the problem and where the help is."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} -h)\n")


def at_least(minimum: int) -> Callable[[str], int]:
    """An argparse ``type``: an integer ``>= minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = minimum - 1
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}")
        return value

    return parse


def thread_count(text: str) -> int:
    """An argparse ``type`` for ``--num-threads``: a positive integer, or -1 for torch's default."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1 and value != -1:
        raise argparse.ArgumentTypeError(f"expected a positive integer or -1 (torch's default), got {text!r}")
    return value


def _add_num_threads(run: argparse.ArgumentParser) -> None:
    run.add_argument(
        "--num-threads",
        type=thread_count,
        default=1,
        help="torch threads (default: 1, fastest for these small policies; -1: torch's default, one per core)",
    )


def _add_demo(commands: Any) -> None:
    run = commands.add_parser(
        "demo",
        help="learn on a built-in task with its simulated expert and print the result",
        description="Learn on a built-in task with its simulated expert, printing each iteration as it finishes, "
        "then run the learner alone.",
    )
    run.add_argument("--algo", choices=sorted(ALGOS), default="eil")
    run.add_argument("--env", default="sb3_eil/RightTurn-v0", help="an env id with a default expert")
    run.add_argument("--iterations", type=at_least(1), default=EIL.default_iterations, help="after the demonstration")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--eval-episodes", type=at_least(1), default=5, help="episodes of the learner alone at the end")
    _add_num_threads(run)


def _add_train(commands: Any) -> None:
    run = commands.add_parser(
        "train",
        help="train from an rl-zoo style hyperparameter file (read safely)",
        description="Train from the shipped sb3_eil/zoo_configs/<algo>.yml (or -conf FILE); see docs/zoo.md.",
    )
    run.add_argument("--algo", choices=sorted(ALGOS), default="eil", help="algorithm (default: eil)")
    run.add_argument("--env", required=True, help="env id, e.g. sb3_eil/RightTurn-v0")
    run.add_argument(
        "-conf", "--conf-file", default=None, help="hyperparameter YAML (default: sb3_eil/zoo_configs/<algo>.yml)"
    )
    run.add_argument("-n", "--n-timesteps", type=int, default=-1, help="override n_timesteps (env steps)")
    run.add_argument("--seed", type=int, default=-1, help="random seed (default: a random one, recorded)")
    run.add_argument("-tb", "--tensorboard-log", default="", help="TensorBoard folder (default: <run>/tensorboard)")
    run.add_argument("-f", "--log-folder", default="logs", help="runs go to <log-folder>/<algo>/<env>_<n>/")
    run.add_argument(
        "-params", "--hyperparams", nargs="+", default=None, metavar="KEY:VALUE", help="override hyperparameters"
    )
    run.add_argument("--env-kwargs", nargs="+", default=None, metavar="KEY:VALUE", help="gym.make keyword arguments")
    run.add_argument(
        "--eval-freq",
        type=int,
        default=0,
        help="evaluate the learner alone every N steps, keeping the best as best_model.zip (0: 10 times; -1: never)",
    )
    run.add_argument("--eval-episodes", type=at_least(1), default=5, help="episodes per evaluation and for the summary")
    run.add_argument(
        "--save-freq",
        type=int,
        default=-1,
        help="save a checkpoint rl_model_<steps>_steps.zip every N env steps (default -1: none)",
    )
    run.add_argument("--gym-packages", nargs="+", default=[], help="modules to import to register env ids")
    run.add_argument("--device", default="auto")
    _add_num_threads(run)
    run.add_argument("--verbose", type=int, default=1, help="0: summary only, 1: iteration logs")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_enjoy(commands: Any) -> None:
    run = commands.add_parser(
        "enjoy", aliases=["eval"], help="run a trained learner alone and count the takeovers it would get"
    )
    run.add_argument("--algo", choices=sorted(ALGOS), default="eil")
    run.add_argument("--env", required=True)
    run.add_argument("-f", "--folder", default="logs", help="the log folder of `sb3-eil train`")
    run.add_argument("--exp-id", type=int, default=0, help="run number (default: the latest)")
    which = run.add_mutually_exclusive_group()
    which.add_argument("--model", default=None, help="a model zip instead of a run folder")
    which.add_argument("--load-best", action="store_true", help="the run's best_model.zip (its best evaluation)")
    which.add_argument("--load-checkpoint", type=int, metavar="STEPS", help="the run's rl_model_<STEPS>_steps.zip")
    which.add_argument("--load-last-checkpoint", action="store_true", help="the run's latest checkpoint")
    run.add_argument(
        "-n",
        "--n-timesteps",
        type=at_least(1),
        default=1000,
        help="run whole episodes until this many steps are done (default: 1000, as rl_zoo3)",
    )
    run.add_argument("--n-episodes", type=at_least(1), default=None, help="run this many episodes instead")
    run.add_argument("--seed", type=int, default=0, help="episode k is reset with seed + k")
    run.add_argument(
        "--no-render",
        action="store_true",
        help="accepted as in rl_zoo3 (this command never renders; python -m sb3_eil.zoo enjoy does)",
    )
    run.add_argument("--gym-packages", nargs="+", default=[])
    run.add_argument("--device", default="auto")
    _add_num_threads(run)


def _add_train_expert(commands: Any) -> None:
    commands.add_parser(
        "train-expert",
        add_help=False,
        help="train a DQN expert (arguments go to sb3_eil.experts.training; needs the zoo extra)",
    )


#: The subcommands' parser builders, in the order of the help.
PARSERS: tuple[Callable[[Any], None], ...] = (_add_demo, _add_train, _add_enjoy, _add_train_expert)
#: subcommand -> what runs it (``train-expert`` forwards its raw arguments instead)
COMMANDS: dict[str, Callable[[argparse.Namespace], Any]] = {
    "demo": lambda a: demo(a.algo, a.env, a.iterations, a.seed, a.eval_episodes),
    "train": train,
    "enjoy": enjoy,
    "eval": enjoy,
}


def build_parser() -> argparse.ArgumentParser:
    """The ``sb3-eil`` parser with its subcommands."""
    parser = Parser(prog="sb3-eil", description="Learning from expert interventions with Stable-Baselines3")
    parser.add_argument("--version", action="version", version=f"%(prog)s {sb3_eil.__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    for add in PARSERS:
        add(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    """``sb3-eil COMMAND ...``.

    :param argv: the arguments (default: ``sys.argv[1:]``)
    """
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if args.command == "train-expert":
        train_expert(extra)
        return
    if extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    if args.num_threads > 0:
        th.set_num_threads(args.num_threads)
    try:
        COMMANDS[args.command](args)
    except ConfigError as error:
        parser.exit(2, f"sb3-eil {args.command}: error: {error}\n")
    except KeyboardInterrupt:  # outside train's learning, where it saves the model first
        parser.exit(INTERRUPTED, f"\nsb3-eil {args.command}: interrupted\n")


if __name__ == "__main__":
    main()
