"""``sb3-eil data repair DIR --env ID``: mend a data folder whose manifest does not read.

The chunks hold every row, but only the manifest holds the spaces. So the repair takes the
spaces from the env the rows came from, and checks every chunk against them. It writes a new
manifest and keeps the one that did not read beside it
(:func:`sb3_eil.common.data_dir.repair_manifest`).
"""

from __future__ import annotations

import argparse

from sb3_eil.config import ConfigError


def repair(args: argparse.Namespace) -> None:
    """``sb3-eil data repair`` with its parsed arguments.

    :param args: the parsed arguments
    :raises ConfigError: an unknown env id, or a folder the repair refuses (its manifest reads,
        another process writes it, no chunk is of the env's spaces)
    """
    import gymnasium as gym

    from sb3_eil.common.data_dir import DataDirError, repair_manifest

    try:
        env = gym.make(args.env)
    except gym.error.Error as error:
        raise ConfigError(f"--env {args.env!r}: {error}") from None
    try:
        done = repair_manifest(args.data_dir, env.observation_space, env.action_space, env_spec=gym.spec(args.env))
    except DataDirError as error:
        raise ConfigError(str(error)) from None
    finally:
        env.close()
    kept = f"; the manifest that did not read is kept as {done.kept}" if done.kept else ""
    print(f"wrote {args.data_dir}/manifest.json for {args.env}: {done.chunks} chunk(s) read{kept}")
    if done.corrupt:
        print(
            f"{len(done.corrupt)} chunk(s) do not read (data_dir resumes them only with skip_corrupt_data=True):\n  "
            + "\n  ".join(done.corrupt)
        )


#: ``sb3-eil data ACTION`` -> what runs it
ACTIONS = {"repair": repair}


def run(args: argparse.Namespace) -> None:
    """``sb3-eil data ACTION ...`` with its parsed arguments (:func:`sb3_eil.cli.parsers.add_data`).

    :param args: the parsed arguments
    """
    ACTIONS[args.data_command](args)
