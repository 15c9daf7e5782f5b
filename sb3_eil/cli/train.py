"""``sb3-eil train``'s arguments, as rl_zoo3's ``train.py``: the command line and the YAML entry.

They become a checked run (:class:`~sb3_eil.cli.experiment.Experiment`), which
:mod:`sb3_eil.cli.experiment` runs. The entry is the ``--env`` entry of ``-conf FILE``. The
default file is the shipped ``sb3_eil/zoo_configs/<algo>.yml``; without an entry for the env
there, the algorithm's defaults apply. :data:`ENTRY_DEFAULTS` lie under the entry, and
``-params``, ``--env-kwargs`` and ``-n`` on top. Everything in it is checked, and its callbacks
built, before any run folder exists.
"""

from __future__ import annotations

import argparse
import random
from pathlib import Path
from typing import Any

from sb3_eil.algorithms import ALGOS
from sb3_eil.cli.experiment import Experiment, check_run_flags
from sb3_eil.config import (
    CONFIG_DIR,
    Origins,
    load_yaml,
    make_callbacks,
    override,
    parse_overrides,
    prepare,
    read_entry,
)

#: What every ``sb3-eil train`` entry gets unless it sets the key: the env's default expert in
#: an InterventionWrapper, and the TensorBoard figures (``sb3-eil enjoy`` reads saved records
#: under the same defaults).
ENTRY_DEFAULTS: dict[str, Any] = {
    "env_wrapper": ["sb3_eil.wrappers.intervention_wrapper"],
    "callback": [
        "sb3_eil.common.callbacks.TrajectoryFigureCallback",
        "sb3_eil.common.callbacks.PolicyRolloutCallback",
    ],
}


def read_run_entry(args: argparse.Namespace) -> tuple[dict[str, Any], Origins, str]:
    """The run's entry as ``sb3-eil train`` uses it: the file's or the defaults, with the overrides.

    :param args: ``sb3-eil train``'s parsed arguments (:func:`sb3_eil.cli.parsers.add_train`)
    :return: the entry, where each value was written, and where the entry came from
    :raises ConfigError: for a file or an override that cannot be read
    """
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
    if args.n_timesteps is not None:
        entry["n_timesteps"] = args.n_timesteps
        origins = override(origins, {("n_timesteps",): f"-n {args.n_timesteps}"})
    return entry, origins, where


def experiment(args: argparse.Namespace) -> Experiment:
    """The run ``sb3-eil train ARGS`` describes, checked, its callbacks built; nothing created yet.

    :param args: ``sb3-eil train``'s parsed arguments (:func:`sb3_eil.cli.parsers.add_train`)
    :raises ConfigError: for an env id, entry or override that cannot be used
    """
    check_run_flags(args.env, args.gym_packages, args.device)
    entry, origins, where = read_run_entry(args)
    run = prepare(entry, ALGOS[args.algo], where, origins)
    callbacks = make_callbacks(run.callback)
    return Experiment(
        algo=args.algo,
        env_id=args.env,
        config=run,
        where=where,
        seed=args.seed if args.seed is not None else random.randrange(2**31),
        callbacks=callbacks,
        log_folder=args.log_folder,
        tensorboard_log=args.tensorboard_log,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        save_freq=args.save_freq,
        device=args.device,
        verbose=args.verbose,
        progress_bar=not args.no_progress,
        command_line=vars(args),
    )


def train(args: argparse.Namespace) -> Path:
    """Train ``--algo`` on ``--env`` from its config entry.

    Everything in the entry is checked, and its callbacks built, before the run folder is created.
    The run is :meth:`Experiment.run <sb3_eil.cli.experiment.Experiment.run>`.

    :param args: ``sb3-eil train``'s parsed arguments (:func:`sb3_eil.cli.parsers.add_train`)
    :return: the run folder
    """
    return experiment(args).run()
