"""What every ``sb3-eil`` subcommand's parser shares: one-line usage errors, checked numbers, ``--num-threads``."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import NoReturn

from sb3_eil.common.checks import SEED_MAX


class Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line: the problem and where the help is."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} -h)\n")


def at_least(minimum: int) -> Callable[[str], int]:
    """An argparse ``type``: an integer ``>= minimum``.

    :param minimum: the smallest value accepted
    """

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = minimum - 1
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}")
        return value

    return parse


def seed_value(text: str) -> int:
    """An argparse ``type`` for ``--seed``: an integer in ``[0, 2**32 - 1]``.

    :param text: the flag's value
    """
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"expected a seed, an integer from 0 to {SEED_MAX}, got {text!r}")
    return value


def thread_count(text: str) -> int:
    """An argparse ``type`` for ``--num-threads``: a positive integer, or -1 for torch's default.

    :param text: the flag's value
    """
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1 and value != -1:
        raise argparse.ArgumentTypeError(f"expected a positive integer or -1 (torch's default), got {text!r}")
    return value


def add_num_threads(parser: argparse.ArgumentParser) -> None:
    """Add ``--num-threads`` (default 1), which :func:`sb3_eil.cli.main` applies before the command runs.

    :param parser: a subcommand's parser
    """
    parser.add_argument(
        "--num-threads",
        type=thread_count,
        default=1,
        help="torch threads (default: 1, fastest for these small policies; -1: torch's default, one per core)",
    )
