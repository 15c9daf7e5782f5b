"""``sb3-eil export --format minari DATA_DIR [--dataset-id ID] [--env ENV_ID]``: a run's ``data_dir``
as a Minari dataset, written under ``MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``), which
``minari.load_dataset(ID)`` loads back (:func:`sb3_eil.common.datasets.export_minari`)."""

from __future__ import annotations

import argparse
from typing import Any

import gymnasium as gym

from sb3_eil.cli.parsing import add_num_threads
from sb3_eil.common.data_dir import DataDirError
from sb3_eil.config import ConfigError

#: the formats ``--format`` accepts
FORMATS = ("minari",)


def run(args: argparse.Namespace) -> None:
    """``sb3-eil export`` with its parsed arguments (:func:`add_parser`).

    :raises ConfigError: a folder that is not a data folder or cannot be exported as it is, an id
        taken or malformed, or the minari extra missing
    """
    from sb3_eil.common.datasets import export_minari

    try:
        dataset = export_minari(
            args.data_dir,
            args.dataset_id,
            env=args.env,
            author=args.author,
            author_email=args.author_email,
            description=args.description,
        )
    except (DataDirError, ImportError, gym.error.Error) as error:  # gym's: an unknown --env
        raise ConfigError(str(error)) from None
    except ValueError as error:  # Minari's: an id already taken or malformed
        raise ConfigError(f"{error} (pass another --dataset-id, or `minari delete ID` first)") from None
    spec = dataset.spec
    print(
        f"wrote the Minari dataset {spec.dataset_id!r}: {spec.total_episodes} episodes, {spec.total_steps} steps "
        f"(minari.load_dataset({spec.dataset_id!r}))"
    )


def add_parser(commands: Any) -> None:
    """Add ``export`` and its flags to the subcommands of ``sb3-eil``.

    :param commands: the ``sb3-eil`` parser's subparsers
    """
    parser = commands.add_parser(
        "export",
        help="write a data_dir as a dataset other tools read (Minari)",
        description="Write a run's data_dir as a Minari dataset: every step of every episode, the executed "
        "actions, rewards and end flags, and in the step infos the labels, the learner's and the expert's "
        "actions and the takeovers. Written under MINARI_DATASETS_PATH (default ~/.minari/datasets); needs "
        "the minari extra.",
    )
    parser.add_argument("data_dir", help="the data_dir of a run")
    parser.add_argument("--format", choices=FORMATS, default="minari", help="the dataset format (default: minari)")
    parser.add_argument(
        "--dataset-id", default=None, help="the Minari id, e.g. right-turn/eil-v0 (default: <folder>-v0)"
    )
    parser.add_argument(
        "--env",
        default=None,
        help="the env id the rows came from, when the manifest records none (a folder of format 1)",
    )
    parser.add_argument("--author", default=None, help="recorded in the dataset")
    parser.add_argument("--author-email", default=None, help="recorded in the dataset")
    parser.add_argument("--description", default=None, help="recorded in the dataset")
    add_num_threads(parser)
