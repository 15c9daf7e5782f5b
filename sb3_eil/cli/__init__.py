"""The ``sb3-eil`` command.

- ``sb3-eil demo`` learns on a built-in task with its simulated expert (:mod:`sb3_eil.cli.demo`);
- ``sb3-eil train`` runs an rl-zoo style hyperparameter file, safely (:mod:`sb3_eil.cli.train`);
- ``sb3-eil enjoy`` (or ``eval``) runs a trained learner alone (:mod:`sb3_eil.cli.enjoy`);
- ``sb3-eil benchmark`` runs the paper's experiments and writes a report (:mod:`sb3_eil.cli.benchmark`);
- ``sb3-eil teleop`` lets a person take over with the keyboard (:mod:`sb3_eil.cli.teleop`);
- ``sb3-eil export`` writes a data folder as a Minari dataset (:mod:`sb3_eil.cli.export`);
- ``sb3-eil data repair`` rebuilds a data folder's manifest (:mod:`sb3_eil.cli.data`);
- ``sb3-eil train-expert`` trains a DQN expert (:mod:`sb3_eil.cli.train_expert`, the ``zoo`` extra).

``demo``, ``train``, ``enjoy`` and ``teleop`` run torch on one thread unless ``--num-threads``
says otherwise. The policies are small, and with a thread per core a busy second core slows a
run several times. Usage errors and bad configs end with a one-line message and exit status 2.
``--trust`` loads zips whose pickles hold objects beyond what SB3 and sb3_eil save
(:mod:`sb3_eil.safe_load`). SIGTERM stops a command as Ctrl-C does (:mod:`sb3_eil.cli.signals`).

As a program, the command leaves the working folder off ``sys.path`` (:func:`drop_working_folder`).
So a config naming ``mymod:attr`` imports no ``mymod.py`` that happens to lie where the command
runs. ``PYTHONPATH=.`` puts it back.

Each subcommand is a parser builder in :data:`PARSERS` and a function in :data:`COMMANDS`,
imported when it runs. The builders use argparse alone (:mod:`sb3_eil.cli.parsers`), so
``--help`` and usage errors import no torch.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

import sb3_eil
from sb3_eil.cli import parsers
from sb3_eil.cli.parsing import Parser
from sb3_eil.cli.signals import exit_status, stop_signals_as_interrupts, stopped_how

#: The subcommands' parser builders, in the order of the help.
PARSERS: tuple[Callable[[Any], None], ...] = (
    parsers.add_demo,
    parsers.add_train,
    parsers.add_enjoy,
    parsers.add_train_expert,
    parsers.add_benchmark,
    parsers.add_teleop,
    parsers.add_export,
    parsers.add_data,
)


def command(name: str) -> Callable[[argparse.Namespace], Any]:
    """The function ``module:attr`` as a command, its module imported when the command runs.

    :param name: e.g. ``"sb3_eil.cli.train:train"``
    """
    module, _, attribute = name.partition(":")

    def run(args: argparse.Namespace) -> Any:
        return getattr(importlib.import_module(module), attribute)(args)

    run.__qualname__ = run.__name__ = attribute
    return run


#: subcommand -> what runs it (``train-expert`` forwards its raw arguments instead)
COMMANDS: dict[str, Callable[[argparse.Namespace], Any]] = {
    "demo": command("sb3_eil.cli.demo:run"),
    "train": command("sb3_eil.cli.train:train"),
    "enjoy": command("sb3_eil.cli.enjoy:enjoy"),
    "eval": command("sb3_eil.cli.enjoy:enjoy"),
    "benchmark": command("sb3_eil.cli.benchmark:run"),
    "export": command("sb3_eil.cli.export:run"),
    "teleop": command("sb3_eil.cli.teleop:run"),
    "data": command("sb3_eil.cli.data:run"),
}


def build_parser() -> argparse.ArgumentParser:
    """The ``sb3-eil`` parser with its subcommands."""
    parser = Parser(prog="sb3-eil", description="Learning from expert interventions with Stable-Baselines3")
    parser.add_argument("--version", action="version", version=f"%(prog)s {sb3_eil.__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    for add in PARSERS:
        add(commands)
    return parser


def drop_working_folder() -> None:
    """Take the working folder off ``sys.path``, where ``python -m`` puts it.

    It stays when ``PYTHONPATH`` names it (e.g. ``PYTHONPATH=.``). It also stays when sb3_eil itself
    was imported from it: a source checkout run in place, whose worker processes import it there too.
    """
    try:
        here = os.path.realpath(os.getcwd())
    except OSError:  # the working folder was removed: nothing to import from it
        return

    def is_here(entry: str) -> bool:
        return os.path.realpath(entry or os.curdir) == here

    asked = any(is_here(entry) for entry in os.environ.get("PYTHONPATH", "").split(os.pathsep) if entry)
    package_root = os.path.dirname(os.path.dirname(os.path.realpath(sb3_eil.__file__)))
    if not asked and package_root != here:
        sys.path[:] = [entry for entry in sys.path if not is_here(entry)]


def main(argv: Sequence[str] | None = None) -> None:
    """``sb3-eil COMMAND ...``.

    :param argv: the arguments (default: ``sys.argv[1:]``, and the command runs as a program:
        :func:`drop_working_folder`)
    """
    if argv is None:
        drop_working_folder()
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if args.command == "train-expert":
        from sb3_eil.cli import train_expert

        train_expert.main(extra)
        return
    if extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    import torch as th

    from sb3_eil.config import ConfigError
    from sb3_eil.safe_load import UnsafePickleError, trusting

    if args.num_threads > 0:
        th.set_num_threads(args.num_threads)
    try:
        trust = trusting() if getattr(args, "trust", False) else contextlib.nullcontext()
        with stop_signals_as_interrupts(), trust:  # SIGTERM stops a command as Ctrl-C does
            COMMANDS[args.command](args)
    except (ConfigError, UnsafePickleError) as error:
        parser.exit(2, f"sb3-eil {args.command}: error: {error}\n")
    except KeyboardInterrupt as error:  # outside train's learning and teleop's session, which save first
        parser.exit(exit_status(error), f"\nsb3-eil {args.command}: {stopped_how(error)}\n")
