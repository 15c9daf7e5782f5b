"""The run of ``sb3-eil train``, as rl_zoo3's ``exp_manager.py`` runs ``train.py``'s arguments.

:class:`Experiment` takes a checked run config, which :mod:`sb3_eil.cli.train` builds from the
command line and the YAML entry. It makes the run folder in rl-zoo's layout
(``<log-folder>/<algo>/<env>_<n>/``), the envs, the model and the config record. It adds the
checkpoint and evaluation callbacks, learns, saves the model and prints the summary. The folder
helpers (:func:`run_dir`, :func:`checkpoints`, ...) serve ``sb3-eil enjoy`` too.
"""

from __future__ import annotations

import dataclasses
import pickle
import re
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import yaml
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import configure_logger
from stable_baselines3.common.vec_env import VecEnv

import sb3_eil
from sb3_eil.algorithms import ALGOS
from sb3_eil.cli.demo import TABLE_HEADER, IterationPrinter
from sb3_eil.cli.signals import exit_status, stop_signals_as_interrupts, stop_signals_ignored, stopped_how
from sb3_eil.common.callbacks import InterventionEvalCallback
from sb3_eil.common.checks import check_device
from sb3_eil.common.evaluation import evaluate_interventions
from sb3_eil.common.intervention_algorithm import InterventionAlgorithm
from sb3_eil.common.seeds import EVALUATION_SEED
from sb3_eil.config import ConfigError, RunConfig, wrapper_chain
from sb3_eil.envs import ensure_registered
from sb3_eil.wrappers.intervention import has_wrapper_attr

#: The exit status after Ctrl-C (128 + SIGINT, as shells report it; SIGTERM gives 128 + SIGTERM).
#: rl_zoo3's names in a run folder: checkpoints ``rl_model_<steps>_steps.zip``, the best evaluated model.
CHECKPOINT_PREFIX = "rl_model"
BEST_MODEL = "best_model.zip"


# -- runs on disk (rl-zoo's layout) -----------------------------------------------------------------
def env_name(env_id: str) -> str:
    """The file-name form of an env id, as rl-zoo names runs: ``/`` becomes ``-``.

    :param env_id: the env id
    """
    return env_id.replace("/", "-")


def checkpoints(folder: Path) -> dict[int, Path]:
    """The checkpoints of a run folder by their step count, in increasing order.

    :param folder: the run folder
    """
    pattern = re.compile(rf"^{CHECKPOINT_PREFIX}_(\d+)_steps\.zip$")
    found = {int(m.group(1)): p for p in folder.iterdir() if (m := pattern.match(p.name))}
    return dict(sorted(found.items()))


def run_ids(log_folder: str | Path, algo: str, env_id: str) -> list[int]:
    """The run numbers ``n`` of the ``<log_folder>/<algo>/<env>_<n>`` folders, sorted.

    :param log_folder: the log folder
    :param algo: the algorithm key
    :param env_id: the env id
    """
    folder, pattern = Path(log_folder) / algo, re.compile(rf"^{re.escape(env_name(env_id))}_(\d+)$")
    if not folder.is_dir():
        return []
    return sorted(int(m.group(1)) for p in folder.iterdir() if p.is_dir() and (m := pattern.match(p.name)))


def run_dir(log_folder: str | Path, algo: str, env_id: str, exp_id: int) -> Path:
    """The folder of one run of ``algo`` on ``env_id``.

    :param log_folder: the log folder
    :param algo: the algorithm key
    :param env_id: the env id
    :param exp_id: the run's number (``0``: the latest)
    """
    ids = run_ids(log_folder, algo, env_id)
    if exp_id == 0:
        if not ids:
            raise ConfigError(f"no run of {algo} on {env_id} under {Path(log_folder) / algo}: train one first")
        exp_id = ids[-1]
    path = Path(log_folder) / algo / f"{env_name(env_id)}_{exp_id}"
    if not path.is_dir():
        raise ConfigError(f"{path} does not exist (runs: {', '.join(map(str, ids)) or 'none'})")
    return path


def check_run_flags(env_id: str, packages: Sequence[str] = (), device: str = "auto") -> None:
    """Check the flags ``train`` and ``enjoy`` share, before anything is made.

    ``--device`` must name a torch device. ``--env`` must be a registered id once
    ``--gym-packages`` are imported (:func:`ensure_registered`).

    :param env_id: the env id
    :param packages: the modules to import first
    :param device: the torch device
    :raises ConfigError: naming the flag, the value and the fix
    """
    try:
        check_device(device)
    except ValueError as error:
        raise ConfigError(f"--{error}") from None
    ensure_registered(env_id, packages)


def make_env_fn(env_id: str, run: RunConfig) -> Callable[[], gym.Env]:
    """A function building one env of the run: ``gym.make`` with ``env_kwargs``, then ``env_wrapper``.

    :param env_id: the env id
    :param run: the run's config
    """
    wrap = wrapper_chain(run.env_wrapper)

    def make_env() -> gym.Env:
        env = gym.make(env_id, **run.env_kwargs)
        return wrap(env) if wrap is not None else env

    return make_env


def _write_yaml(path: Path, data: dict[str, Any]) -> None:
    path.write_text(yaml.safe_dump(data, sort_keys=False))


# -- the run -----------------------------------------------------------------------------------------
@dataclasses.dataclass
class Experiment:
    """One ``sb3-eil train`` run, from its checked config to the saved model and the summary.

    :param algo: a key of :data:`~sb3_eil.algorithms.ALGOS`
    :param env_id: a registered env id
    :param config: the entry, checked and resolved (:func:`sb3_eil.config.prepare`)
    :param where: where the entry came from (``file [env id]``), for messages and ``args.yml``
    :param seed: the model's seed; the evaluations' envs are seeded ``seed + EVALUATION_SEED``
        (:mod:`sb3_eil.common.seeds`)
    :param callbacks: the entry's callbacks, already built
    :param log_folder: runs go to ``<log_folder>/<algo>/<env>_<n>/``
    :param tensorboard_log: TensorBoard folder (``""``: ``<run>/tensorboard``)
    :param eval_freq: evaluate the learner alone every this many env steps (``0``: 10 times in
        the run; ``-1``: never), keeping the best as ``best_model.zip``
    :param eval_episodes: episodes per evaluation and of the summary
    :param save_freq: a checkpoint every this many env steps (``<= 0``: none)
    :param device: the model's torch device
    :param verbose: the model's verbosity; ``1`` prints a line per iteration (SB3's logger table
        goes to TensorBoard only), ``2`` SB3's table and the evaluations' and checkpoints' lines too
    :param progress_bar: show SB3's progress bar while learning
    :param command_line: the parsed command line, recorded in ``args.yml``
    """

    algo: str
    env_id: str
    config: RunConfig
    where: str
    seed: int
    callbacks: list[BaseCallback] = dataclasses.field(default_factory=list)
    log_folder: str = "logs"
    tensorboard_log: str = ""
    eval_freq: int = 0
    eval_episodes: int = 5
    save_freq: int = -1
    device: str = "auto"
    verbose: int = 1
    progress_bar: bool = True
    command_line: dict[str, Any] = dataclasses.field(default_factory=dict)

    def run(self) -> Path:
        """Create the next run folder, learn, save the model and print the summary.

        A run whose env or model cannot be built removes the folder it had started. On Ctrl-C or
        SIGTERM while learning, the episodes in progress are kept. The last iterate is saved as the
        run's model, and the config record is already written. The command says where, then exits with
        status ``128 +`` the signal's number (130, 143).

        :return: the run folder
        :raises ConfigError: when the env or the model cannot be built from the config
        """
        name = env_name(self.env_id)
        number = (run_ids(self.log_folder, self.algo, self.env_id) or [0])[-1] + 1
        folder = Path(self.log_folder) / self.algo / f"{name}_{number}"
        make_env = make_env_fn(self.env_id, self.config)
        env, model = self._setup(folder, make_env)
        print(f"{'=' * 10} {self.env_id} {'=' * 10}\nSeed: {self.seed}\nConfig: {self.where}\nLog path: {folder}")
        config_path = folder / name / "config.yml"
        config_path.parent.mkdir()
        _write_yaml(config_path, dict(sorted(self.config.record.items())))
        _write_yaml(
            folder / name / "args.yml",
            {**self.command_line, "seed": self.seed, "conf_file": self.where, "version": sb3_eil.__version__},
        )
        model_path = folder / f"{name}.zip"
        callbacks = [*self.callbacks, *self._run_callbacks(folder, make_env), *self._iteration_lines(model)]
        self._learn(model, env, callbacks, model_path, config_path)
        print(summary(model, make_env(), self.eval_episodes, self.seed + EVALUATION_SEED, model_path, config_path))
        return folder

    @property
    def hyperparameters(self) -> dict[str, Any]:
        """The entry's hyperparameters.

        ``num_threads`` is None unless the entry sets it: the command has set torch's threads already.
        """
        hyperparameters: dict[str, Any] = {"num_threads": None}
        hyperparameters.update(self.config.hyperparameters)
        return hyperparameters

    def _setup(self, folder: Path, make_env: Callable[[], gym.Env]) -> tuple[VecEnv, InterventionAlgorithm]:
        """The training envs (their monitor files in ``folder``) and the model."""
        env = None
        try:
            env = make_vec_env(make_env, n_envs=self.config.n_envs, seed=self.seed, monitor_dir=str(folder))
            model = ALGOS[self.algo](
                env=env,
                tensorboard_log=self.tensorboard_log or str(folder / "tensorboard"),
                seed=self.seed,
                verbose=self.verbose,
                device=self.device,
                **self.hyperparameters,
            )
        except (KeyError, TypeError, ValueError, OSError, gym.error.Error, pickle.UnpicklingError) as error:
            if env is not None:
                env.close()
            shutil.rmtree(folder, ignore_errors=True)  # new, and only the monitor file in it: no run took place
            raise ConfigError(f"{self.where}: {'cannot build the env: ' if env is None else ''}{error}") from error
        return env, model

    def _iteration_lines(self, model: InterventionAlgorithm) -> list[BaseCallback]:
        """At ``verbose=1``, a line per iteration (the demo's table) instead of SB3's logger table.

        SB3's table then goes to TensorBoard only. It is printed at ``verbose=2``.
        """
        if self.verbose != 1:
            return []
        model.set_logger(configure_logger(0, model.tensorboard_log, type(model).__name__))
        print(TABLE_HEADER, flush=True)
        return [IterationPrinter()]

    def _run_callbacks(self, folder: Path, make_env: Callable[[], gym.Env]) -> list[BaseCallback]:
        """The checkpoints (``save_freq``) and the evaluations of the learner alone (``eval_freq``)."""
        callbacks: list[BaseCallback] = []
        n_envs = self.config.n_envs
        quiet = max(self.verbose - 1, 0)  # their lines at verbose 2, beside SB3's table
        if self.save_freq > 0:  # as rl_zoo3: every save_freq env steps, all envs together
            callbacks.append(
                CheckpointCallback(
                    max(self.save_freq // n_envs, 1), str(folder), name_prefix=CHECKPOINT_PREFIX, verbose=quiet
                )
            )
        eval_freq = self.eval_freq if self.eval_freq != 0 else max((self.config.n_timesteps or 10_000) // 10, 1)
        if eval_freq > 0:
            eval_env = make_vec_env(make_env, n_envs=1, seed=self.seed + EVALUATION_SEED)
            callbacks.append(
                InterventionEvalCallback(
                    eval_env,
                    n_eval_episodes=self.eval_episodes,
                    eval_freq=max(eval_freq // n_envs, 1),
                    log_path=str(folder),
                    best_model_save_path=str(folder),
                    verbose=quiet,
                )
            )
        return callbacks

    def _learn(
        self,
        model: InterventionAlgorithm,
        env: VecEnv,
        callbacks: list[BaseCallback],
        model_path: Path,
        config_path: Path,
    ) -> None:
        """``model.learn`` over the budget, then the open episodes written and the model saved.

        On Ctrl-C or SIGTERM it saves too, then exits with ``128 +`` the signal's number.
        """
        try:
            with stop_signals_as_interrupts():
                model.learn(
                    total_timesteps=self.config.n_timesteps,
                    callback=callbacks,
                    tb_log_name=type(model).__name__,
                    progress_bar=self.progress_bar,
                )
                model.end_episodes()  # a step budget leaves the cut episode open: nothing waits in memory
        except KeyboardInterrupt as error:  # learn() kept the episodes it cut
            # as rl_zoo3 on Ctrl-C: keep what was learned; a second signal must not cut the save short
            with stop_signals_ignored():
                model.save(model_path)
                env.close()
            print(
                f"\n{stopped_how(error)} after {model.num_timesteps} env steps: the last iterate is saved in {model_path}, "
                f"the config record in {config_path} (sb3-eil enjoy loads them)",
                flush=True,
            )
            raise SystemExit(exit_status(error)) from None
        model.save(model_path)
        env.close()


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
