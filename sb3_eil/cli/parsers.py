"""The parsers of the ``sb3-eil`` subcommands, built with argparse alone.

``sb3-eil --help``, a subcommand's ``--help`` and a usage error import no torch, SB3 or pygame.
So this module imports only the standard library and :mod:`sb3_eil.cli.parsing`. The names it
offers as choices (algorithms, experiments, peers) are written here. ``tests/test_cli.py``
checks them against their tables. The module that runs a command is imported when it runs
(:data:`sb3_eil.cli.COMMANDS`).
"""

from __future__ import annotations

import argparse
from typing import Any

from sb3_eil.cli.parsing import add_num_threads, at_least, seed_value
from sb3_eil.common.checks import REFITS

#: ``--algo`` choices: the keys of :data:`sb3_eil.algorithms.ALGOS`.
ALGORITHMS = ("bc", "dagger", "eil", "hg_dagger")
#: ``benchmark --experiments`` choices: the keys of :data:`sb3_eil.benchmark.experiments.EXPERIMENTS`.
EXPERIMENTS = (
    "fig5",
    "table2",
    "fig6",
    "fig8",
    "inconsistency",
    "appendix_b",
    "ablations",
    "beyond",
    "neural",
    "estop",
    "no_demo",
    "unseen",
    "regularisation",
    "quick",
)
#: ``benchmark --peer`` choices: :data:`sb3_eil.benchmark.experiments.PEERS`.
PEERS = ("imitation",)
#: ``benchmark --results`` when none is given.
DEFAULT_RESULTS = "benchmark_results"
#: the formats ``export --format`` accepts
FORMATS = ("minari",)


def add_trust(parser: argparse.ArgumentParser, what: str) -> None:
    """Add ``--trust``: load zips whose pickles hold objects beyond the allow-list (:mod:`sb3_eil.safe_load`).

    :param parser: a subcommand's parser
    :param what: the files it loads, for the help
    """
    parser.add_argument(
        "--trust",
        action="store_true",
        help=f"load {what} even if they hold pickled objects beyond what SB3 and sb3_eil save "
        "(a pickle can run code: only for files you made or trust)",
    )


def add_demo(commands: Any) -> None:
    """Add ``demo`` and its flags to the subcommands of ``sb3-eil``.

    :param commands: the ``sb3-eil`` parser's subparsers
    """
    parser = commands.add_parser(
        "demo",
        help="learn on a built-in task with its simulated expert and print the result",
        description="Learn on a built-in task with its simulated expert, printing each iteration as it finishes, "
        "then run the learner alone.",
    )
    parser.add_argument("--algo", choices=ALGORITHMS, default="eil")
    parser.add_argument("--env", default="sb3_eil/RightTurn-v0", help="an env id with a default expert")
    parser.add_argument(
        "--iterations",
        type=at_least(1),
        default=None,
        help="after the demonstration (default: the algorithm's default_iterations, 24)",
    )
    parser.add_argument("--seed", type=seed_value, default=0)
    parser.add_argument("--eval-episodes", type=at_least(1), default=5, help="episodes of the learner alone at the end")
    parser.add_argument(
        "--compare",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="then EIL against HG-DAgger on the paper's Appendix B counter-example (a few seconds)",
    )
    add_num_threads(parser)


def add_train(commands: Any) -> None:
    """Add ``train`` and its flags (rl_zoo3's names) to the subcommands of ``sb3-eil``.

    :param commands: the ``sb3-eil`` parser's subparsers
    """
    parser = commands.add_parser(
        "train",
        help="train from an rl-zoo style hyperparameter file (read safely)",
        description="Train from the shipped sb3_eil/zoo_configs/<algo>.yml (or -conf FILE); see docs/zoo.md.",
    )
    parser.add_argument("--algo", choices=ALGORITHMS, default="eil", help="algorithm (default: eil)")
    parser.add_argument("--env", required=True, help="env id, e.g. sb3_eil/RightTurn-v0")
    parser.add_argument(
        "-conf", "--conf-file", default=None, help="hyperparameter YAML (default: sb3_eil/zoo_configs/<algo>.yml)"
    )
    parser.add_argument(
        "-n", "--n-timesteps", type=at_least(1), default=None, help="override n_timesteps (env steps, >= 1)"
    )
    parser.add_argument("--seed", type=seed_value, default=None, help="random seed (default: a random one, recorded)")
    parser.add_argument("-tb", "--tensorboard-log", default="", help="TensorBoard folder (default: <run>/tensorboard)")
    parser.add_argument("-f", "--log-folder", default="logs", help="runs go to <log-folder>/<algo>/<env>_<n>/")
    parser.add_argument(
        "-params", "--hyperparams", nargs="+", default=None, metavar="KEY:VALUE", help="override hyperparameters"
    )
    parser.add_argument("--env-kwargs", nargs="+", default=None, metavar="KEY:VALUE", help="gym.make keyword arguments")
    parser.add_argument(
        "--eval-freq",
        type=at_least(-1),
        default=0,
        help="evaluate the learner alone every N steps, keeping the best as best_model.zip (0: 10 times; -1: never)",
    )
    parser.add_argument(
        "--eval-episodes", type=at_least(1), default=5, help="episodes per evaluation and for the summary"
    )
    parser.add_argument(
        "--save-freq",
        type=int,
        default=-1,
        help="save a checkpoint rl_model_<steps>_steps.zip every N env steps (default -1: none)",
    )
    parser.add_argument("--gym-packages", nargs="+", default=[], help="modules to import to register env ids")
    parser.add_argument("--device", default="auto")
    add_num_threads(parser)
    parser.add_argument(
        "--verbose",
        type=int,
        default=1,
        help="0: the summary only; 1: a line per iteration; 2: SB3's logger table of every iteration and the "
        "evaluations too",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_trust(parser, "the expert zips the config names")


def add_enjoy(commands: Any) -> None:
    """Add ``enjoy`` (alias ``eval``) and its flags, with rl_zoo3's names, to the subcommands.

    :param commands: the ``sb3-eil`` parser's subparsers
    """
    parser = commands.add_parser(
        "enjoy", aliases=["eval"], help="run a trained learner alone and count the takeovers it would get"
    )
    parser.add_argument("--algo", choices=ALGORITHMS, default="eil")
    parser.add_argument("--env", required=True)
    parser.add_argument("-f", "--folder", default="logs", help="the log folder of `sb3-eil train`")
    parser.add_argument("--exp-id", type=int, default=0, help="run number (default: the latest)")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--model", default=None, help="a model zip instead of a run folder")
    which.add_argument("--load-best", action="store_true", help="the run's best_model.zip (its best evaluation)")
    which.add_argument("--load-checkpoint", type=int, metavar="STEPS", help="the run's rl_model_<STEPS>_steps.zip")
    which.add_argument("--load-last-checkpoint", action="store_true", help="the run's latest checkpoint")
    parser.add_argument(
        "-n",
        "--n-timesteps",
        type=at_least(1),
        default=1000,
        help="run whole episodes until this many steps are done (default: 1000, as rl_zoo3)",
    )
    parser.add_argument("--n-episodes", type=at_least(1), default=None, help="run this many episodes instead")
    parser.add_argument("--seed", type=seed_value, default=0, help="episode k is reset with seed + k")
    parser.add_argument(
        "--no-render",
        action="store_true",
        help="accepted as in rl_zoo3 (this command never renders; python -m sb3_eil.zoo enjoy does)",
    )
    parser.add_argument("--gym-packages", nargs="+", default=[])
    parser.add_argument("--device", default="auto")
    add_num_threads(parser)
    add_trust(parser, "the model (and the expert zips its config names)")


def add_train_expert(commands: Any) -> None:
    """Add ``train-expert`` to the subcommands of ``sb3-eil``, by name only.

    Its arguments are parsed by :func:`sb3_eil.cli.train_expert.build_parser`.

    :param commands: the ``sb3-eil`` parser's subparsers
    """
    commands.add_parser(
        "train-expert",
        add_help=False,
        help="train a DQN expert (arguments go to sb3_eil.cli.train_expert; needs the zoo extra)",
    )


def add_benchmark(commands: Any) -> None:
    """Add ``benchmark`` and its flags to the subcommands of ``sb3-eil``.

    :param commands: the ``sb3-eil`` parser's subparsers
    """
    parser = commands.add_parser(
        "benchmark",
        help="run the paper's experiments (resumable) and write a report with plots",
        description="Run the paper's experiments as a grid of runs (finished runs are kept and never rerun), "
        "then write report.md with its plots; 'benchmark report RESULTS' only rewrites the report.",
    )
    parser.add_argument(
        "action", nargs="?", choices=("run", "report"), default="run", help="run the grid (default) or only report"
    )
    parser.add_argument("folder", nargs="?", default=None, help="report: the results folder (default: --results)")
    parser.add_argument(
        "--experiments",
        nargs="+",
        choices=[*EXPERIMENTS, "all"],
        default=None,
        metavar="NAME",
        help=f"experiments to run: {', '.join(EXPERIMENTS)}, or all (default: all but quick)",
    )
    parser.add_argument("--quick", action="store_true", help="the quick grid and its report (under 2 minutes)")
    parser.add_argument("--results", default=DEFAULT_RESULTS, help=f"results folder (default: {DEFAULT_RESULTS})")
    parser.add_argument("--report", default=None, help="report folder (default: RESULTS/report)")
    parser.add_argument("--workers", type=at_least(1), default=None, help="worker processes (default: CPU count)")
    parser.add_argument(
        "--ray", metavar="ADDRESS", default=None, help="run on this Ray cluster (pip install 'sb3-eil[ray]')"
    )
    parser.add_argument(
        "--seeds", type=at_least(1), default=None, help="seeds per experiment (default: 10; 5 on CarRacing/highway)"
    )
    parser.add_argument(
        "--peer",
        action="append",
        choices=PEERS,
        default=[],
        help="a peer library to compare with on CartPole (opt-in: builds its own venv once, ~1.7 GB)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_num_threads(parser)


def add_teleop(commands: Any) -> None:
    """Add ``teleop`` and its flags to the subcommands of ``sb3-eil``.

    :param commands: the ``sb3-eil`` parser's subparsers
    """
    parser = commands.add_parser(
        "teleop",
        help="drive with the learner in a window and take over with the keyboard",
        description="The learner drives in a pygame window at real time; hold a control key to take over, "
        "let go to hand back. Each episode is an iteration: labelled, aggregated, refitted.",
    )
    parser.add_argument("--algo", choices=ALGORITHMS, default="eil")
    parser.add_argument("--env", default="sb3_eil/RightTurn-v0", help="an env id that renders rgb_array frames")
    parser.add_argument(
        "--fps", type=at_least(0), default=None, help="env steps per second (default: real time; 0: unpaced)"
    )
    parser.add_argument(
        "--online", action="store_true", help="refit in a worker thread while the next episode runs on the old weights"
    )
    parser.add_argument("--data-dir", default=None, help="keep every episode's rows here; resume those already there")
    parser.add_argument("--max-episodes", type=at_least(1), default=None, help="stop after this many iterations")
    parser.add_argument("--max-episode-steps", type=at_least(1), default=None, help="a time limit on the episodes")
    parser.add_argument(
        "--demo-episodes", type=at_least(0), default=0, help="episodes you drive first (a demonstration)"
    )
    parser.add_argument("--seed", type=seed_value, default=0)
    parser.add_argument("--save", default=None, help="save the model there at the end (a .zip)")
    parser.add_argument(
        "--refit",
        choices=REFITS,
        default="auto",
        help="how the model refits (auto: L-BFGS for a linear head, else epochs until the loss stops improving)",
    )
    add_num_threads(parser)


def add_export(commands: Any) -> None:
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
    parser.add_argument(
        "--code-permalink", default=None, help="the code that wrote the data, recorded (default: sb3-eil==<version>)"
    )
    add_num_threads(parser)


def add_data(commands: Any) -> None:
    """Add ``data`` and its actions (``repair``) to the subcommands of ``sb3-eil``.

    :param commands: the ``sb3-eil`` parser's subparsers
    """
    parser = commands.add_parser(
        "data",
        help="mend a data_dir (repair: rebuild a manifest that does not read)",
        description="Mend a data_dir whose manifest does not read: the chunks hold every row, the manifest the "
        "spaces, which the repair takes from the env the rows came from.",
    )
    actions = parser.add_subparsers(dest="data_command", required=True)
    fix = actions.add_parser(
        "repair",
        help="rebuild the manifest from the chunks and the env's spaces",
        description="Rebuild DATA_DIR/manifest.json from its chunks and the spaces of --env, the env the rows came "
        "from; every chunk is checked against them, and the manifest that did not read is kept beside.",
    )
    fix.add_argument("data_dir", help="the data_dir of a run")
    fix.add_argument("--env", required=True, help="the env id the rows came from, e.g. sb3_eil/RightTurn-v0")
    add_num_threads(fix)
