"""rl-baselines3-zoo integration: ``python -m sb3_eil.zoo train|enjoy ...`` is rl_zoo3's own entry.

``main`` adds EIL, HG-DAgger, DAgger and BC to rl_zoo3's ``ALGOS`` (keys ``eil``,
``hg_dagger``, ``dagger``, ``bc``) and their Optuna samplers to its tables. Then it runs
``rl_zoo3.train.train()`` or ``rl_zoo3.enjoy.enjoy()`` with the remaining arguments, so every
zoo flag works as in the zoo. For these four algorithms only:

- ``-conf`` defaults to the shipped ``sb3_eil/zoo_configs/<algo>.yml``, and ``enjoy``'s
  ``--folder`` to ``logs``;
- the zoo's eval callbacks become :class:`~sb3_eil.common.callbacks.InterventionEvalCallback`
  variants, whose eval env runs in monitor mode (the learner alone);
- ``--objective takeover_rate`` makes the best model and Optuna follow minus the would-be
  takeover rate, not the mean return (``--objective reward``, the default).

The YAML names :func:`sb3_eil.wrappers.intervention_wrapper` as the zoo's ``env_wrapper``.
rl_zoo3 is the ``zoo`` extra (``pip install 'sb3-eil[zoo]'``), imported only when :func:`main`
runs.

rl_zoo3 evaluates strings of the files it reads, and ``enjoy`` reads a run's saved records with
PyYAML's ``UnsafeLoader``. No check beforehand can make that safe. So ``train`` runs the shipped
files as they are, and refuses any other ``-conf`` without ``--trust-config``. ``enjoy`` always
needs ``--trust-config``. Values typed on the command line are evaluated too: they are the
user's own. The names handed to ``intervention_wrapper`` are checked for their kind here too.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any
from unittest import mock

from sb3_eil.algorithms import ALGOS
from sb3_eil.common.callbacks import OBJECTIVES, InterventionEvalCallback
from sb3_eil.config import CONFIG_DIR, ConfigError
from sb3_eil.envs import ensure_registered
from sb3_eil.extras import (
    TRUST_CONFIG,
    refuse_unshipped_config,
    refuse_untrusted_config,
    require_zoo,
)


# -- Optuna samplers (rl_zoo3's signature: trial, n_actions, n_envs, additional_args) -------------
def _sample_shared(trial: Any) -> dict[str, Any]:
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-3, 0.1, log=True),
        # the refit runs until the loss stalls: how soon is the knob (an early stop on a loose one)
        "refit_tolerance": trial.suggest_categorical("refit_tolerance", [1e-2, 1e-3, 1e-5, 1e-9]),
        "batch_size": trial.suggest_categorical("batch_size", [64, 128, 256, 512]),
        "l2": trial.suggest_categorical("l2", [0.0, 1e-4, 1e-3]),
    }


def sample_eil_params(trial: Any, n_actions: int, n_envs: int, additional_args: dict[str, Any]) -> dict[str, Any]:
    """EIL: the shared refit settings, ``alpha_l`` and ``lam``.

    :param trial: the Optuna trial
    :param n_actions: unused (continuous-action noise in the zoo)
    :param n_envs: unused
    :param additional_args: unused (HER settings in the zoo)
    """
    return {
        **_sample_shared(trial),
        "alpha_l": trial.suggest_int("alpha_l", 1, 30),
        "lam": trial.suggest_float("lam", 0.1, 10.0, log=True),
    }


def sample_refit_params(trial: Any, n_actions: int, n_envs: int, additional_args: dict[str, Any]) -> dict[str, Any]:
    """HG-DAgger and BC: the shared refit settings (learning rate, gradient steps, batch, L2).

    :param trial: the Optuna trial
    :param n_actions: unused
    :param n_envs: unused
    :param additional_args: unused
    """
    return _sample_shared(trial)


def sample_dagger_params(trial: Any, n_actions: int, n_envs: int, additional_args: dict[str, Any]) -> dict[str, Any]:
    """DAgger: the shared refit settings and the mixing decay ``p`` (``beta_i = p^(i-1)``).

    :param trial: the Optuna trial
    :param n_actions: unused
    :param n_envs: unused
    :param additional_args: unused
    """
    return {**_sample_shared(trial), "p": trial.suggest_float("p", 0.1, 0.9)}


def convert_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """A trial's parameters as hyperparameters (the samplers use the hyperparameters' names)."""
    return dict(sampled_params)


SAMPLERS: dict[str, Callable[..., dict[str, Any]]] = {
    "eil": sample_eil_params,
    "hg_dagger": sample_refit_params,
    "dagger": sample_dagger_params,
    "bc": sample_refit_params,
}


def register_algorithms() -> None:
    """Add the four algorithms to rl_zoo3's ``ALGOS`` and their samplers to its Optuna tables."""
    from rl_zoo3 import hyperparams_opt, utils

    utils.ALGOS.update(ALGOS)
    hyperparams_opt.HYPERPARAMS_SAMPLER.update(SAMPLERS)
    hyperparams_opt.HYPERPARAMS_CONVERTER.update(dict.fromkeys(ALGOS, convert_params))


class InterventionTrialEvalCallback(InterventionEvalCallback):
    """rl_zoo3's ``TrialEvalCallback`` on :class:`InterventionEvalCallback`: reports each
    evaluation's objective to the Optuna trial and stops a pruned trial.

    :param eval_env: the eval env
    :param trial: the Optuna trial
    :param n_eval_episodes: episodes per evaluation
    :param eval_freq: evaluate every this many steps
    :param deterministic: passed to ``evaluate_policy``
    :param verbose: verbosity
    :param best_model_save_path: where to save the best model (or ``None``)
    :param log_path: where to write ``evaluations.npz`` (or ``None``)
    :param objective: ``"reward"`` or ``"takeover_rate"``
    """

    def __init__(
        self,
        eval_env: Any,
        trial: Any,
        n_eval_episodes: int = 5,
        eval_freq: int = 10_000,
        deterministic: bool = True,
        verbose: int = 0,
        best_model_save_path: str | None = None,
        log_path: str | None = None,
        objective: str = "reward",
    ) -> None:
        super().__init__(
            eval_env,
            n_eval_episodes=n_eval_episodes,
            eval_freq=eval_freq,
            deterministic=deterministic,
            verbose=verbose,
            best_model_save_path=best_model_save_path,
            log_path=log_path,
            objective=objective,
        )
        self.trial = trial
        self.eval_idx = 0
        self.is_pruned = False

    def _on_step(self) -> bool:
        if self.eval_freq <= 0 or self.n_calls % self.eval_freq != 0:
            return True
        super()._on_step()
        self.eval_idx += 1
        self.trial.report(self.last_mean_reward, self.eval_idx)
        if self.trial.should_prune():
            self.is_pruned = True
            return False
        return True


def _zoo_evaluation(objective: str) -> contextlib.AbstractContextManager[Any]:
    """rl_zoo3's eval callbacks replaced by the intervention-aware ones while the zoo runs."""
    from rl_zoo3 import exp_manager

    return mock.patch.multiple(
        exp_manager,
        EvalCallback=partial(InterventionEvalCallback, objective=objective),
        TrialEvalCallback=partial(InterventionTrialEvalCallback, objective=objective),
    )


def check_env_flag(argv: Sequence[str]) -> None:
    """Refuse a zoo ``--env`` that is not registered once its ``--gym-packages`` are imported.

    The zoo itself would end in a traceback. The refusal is one line, with the closest ids.

    :param argv: the zoo's arguments
    :raises ConfigError: naming the id, or the package that does not import
    """
    flags = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    flags.add_argument("--env", default=None)
    flags.add_argument("--gym-packages", nargs="+", default=[])
    known, _ = flags.parse_known_args(list(argv))
    if known.env is not None:
        import rl_zoo3.import_envs  # noqa: F401  (the zoo's own env packages register their ids, as its train does)

        ensure_registered(known.env, known.gym_packages)


def _has_flag(argv: Sequence[str], *flags: str) -> bool:
    return any(arg in flags or arg.startswith(tuple(f"{flag}=" for flag in flags)) for arg in argv)


def _flag_values(argv: Sequence[str], *flags: str) -> list[str]:
    """The values given to ``flags`` (``-conf FILE`` or ``--conf-file=FILE``), in order."""
    values = []
    for i, arg in enumerate(argv):
        if arg in flags and i + 1 < len(argv):
            values.append(argv[i + 1])
        elif arg.startswith(tuple(f"{flag}=" for flag in flags)):
            values.append(arg.partition("=")[2])
    return values


def check_trusted(prog: str, command: str, rest: Sequence[str]) -> None:
    """Without ``--trust-config``, refuse a ``-conf`` the package does not ship, and ``enjoy``.

    ``enjoy`` reads the run folder's records unsafely. The refusal exits with status 2, saying why.

    :param prog: the command, as its messages start
    :param command: ``train`` or ``enjoy``
    :param rest: the arguments handed to rl_zoo3
    """
    if command == "enjoy":
        refuse_untrusted_config(
            f"{prog} enjoy",
            "rl_zoo3's enjoy reads the run folder's config.yml and args.yml with PyYAML's UnsafeLoader and "
            "evaluates strings in them",
            "sb3-eil enjoy replays the runs of sb3-eil train safely",
        )
    for conf in _flag_values(rest, "-conf", "--conf-file"):
        refuse_unshipped_config(f"{prog} {command}", conf)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m sb3_eil.zoo train|enjoy [rl_zoo3 flags] [--objective reward|takeover_rate]``.

    :param argv: the arguments (default: ``sys.argv[1:]``)
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="python -m sb3_eil.zoo",
        description="rl_zoo3's train / enjoy with EIL, HG-DAgger, DAgger and BC registered "
        "(run `python -m sb3_eil.zoo train -h` for the zoo's flags)",
        add_help=False,
        allow_abbrev=False,
    )
    parser.add_argument("command", choices=["train", "enjoy"])
    parser.add_argument(
        "--objective",
        choices=OBJECTIVES,
        default="reward",
        help="train, our algorithms: what the best model and Optuna follow, the eval episodes' mean return "
        "or minus the learner's would-be takeover rate",
    )
    parser.add_argument("--algo", default=None, help="eil, hg_dagger, dagger, bc, or one of the zoo's")
    parser.add_argument(
        TRUST_CONFIG,
        action="store_true",
        help="let rl_zoo3 read a -conf that sb3_eil does not ship, or (enjoy) a run folder's records: it "
        "evaluates strings in them, which can run code",
    )
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return
    args, rest = parser.parse_known_args(argv)
    ours = args.algo in ALGOS
    if args.algo is not None:
        rest = ["--algo", args.algo, *rest]
    if args.objective != "reward" and (args.command != "train" or not ours):
        parser.error(f"--objective is for `train` with --algo {' | '.join(ALGOS)}")
    if ours and args.command == "train" and not _has_flag(rest, "-conf", "--conf-file"):
        rest += ["--conf-file", str(CONFIG_DIR / f"{args.algo}.yml")]
    if ours and args.command == "enjoy" and not _has_flag(rest, "-f", "--folder"):
        rest += ["--folder", "logs"]
    if not args.trust_config and not _has_flag(rest, "-h", "--help"):
        check_trusted(parser.prog, args.command, rest)

    require_zoo(parser.prog)
    try:
        check_env_flag(rest)
    except ConfigError as error:
        parser.exit(2, f"{parser.prog} {args.command}: error: {error}\n")
    register_algorithms()
    if args.command == "train":
        from rl_zoo3.train import train as run
    else:
        from rl_zoo3.enjoy import enjoy as run
    evaluation = _zoo_evaluation(args.objective) if ours else contextlib.nullcontext()
    with evaluation, mock.patch.object(sys, "argv", [f"{parser.prog} {args.command}", *rest]):
        try:
            run()
        except ConfigError as error:
            parser.exit(2, f"{parser.prog} {args.command}: error: {error}\n")


if __name__ == "__main__":
    main()
