"""``sb3-eil export --format minari DATA_DIR``: a run's data folder as a Minari dataset.

The dataset is written under ``MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``).
``minari.load_dataset(ID)`` loads it back (:func:`sb3_eil.common.datasets.export_minari`).
"""

from __future__ import annotations

import argparse
import warnings

import gymnasium as gym

import sb3_eil
from sb3_eil.common.data_dir import DataDirError
from sb3_eil.config import ConfigError

#: Minari's advice when no author is given: the flags say it (``--author``, ``--author-email``).
AUTHOR_ADVICE = r"`author(_email)?` is set to None\. For longevity purposes"


def run(args: argparse.Namespace) -> None:
    """``sb3-eil export`` with its parsed arguments (:func:`sb3_eil.cli.parsers.add_export`).

    :param args: the parsed arguments
    :raises ConfigError: a folder that is not a data folder or cannot be exported as it is, an id
        taken or malformed, or the minari extra missing
    """
    from sb3_eil.common.datasets import export_minari

    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=AUTHOR_ADVICE, category=UserWarning)
            dataset = export_minari(
                args.data_dir,
                args.dataset_id,
                env=args.env,
                author=args.author,
                author_email=args.author_email,
                description=args.description,
                code_permalink=args.code_permalink or f"sb3-eil=={sb3_eil.__version__}",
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
