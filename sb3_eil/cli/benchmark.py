"""``sb3-eil benchmark``: the paper's experiments as a resumable grid of runs, then the report.

``sb3-eil benchmark`` runs the grid and writes ``report.md`` with its plots. Finished runs in
``--results`` are kept, never rerun. ``sb3-eil benchmark report RESULTS`` only rewrites the
report of a results folder (:mod:`sb3_eil.benchmark`).
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from sb3_eil.benchmark.experiments import FULL_REPORT
from sb3_eil.cli.parsers import DEFAULT_RESULTS
from sb3_eil.config import ConfigError


def experiments_of(args: argparse.Namespace) -> list[str]:
    """The experiments to run: ``quick``, every one of the full report (``all``), or those named.

    :param args: the parsed arguments
    """
    if args.quick:
        if args.experiments:
            raise ConfigError("--quick runs the quick grid: leave out --experiments, or drop --quick")
        return ["quick"]
    names = args.experiments or ["all"]
    return list(FULL_REPORT) if "all" in names else list(dict.fromkeys(names))


def command_of(args: argparse.Namespace) -> str:
    """The command line of a run with these arguments: the flags given, in canonical form.

    :param args: the parsed arguments
    """
    words = ["sb3-eil", "benchmark"]
    words += ["--quick"] if args.quick else ["--experiments", *(args.experiments or ["all"])]
    given = (
        ("--results", args.results),
        ("--report", args.report),
        ("--workers", args.workers),
        ("--ray", args.ray),
        ("--seeds", args.seeds),
    )
    for flag, value in given:
        if value is not None and not (flag == "--results" and value == DEFAULT_RESULTS):
            words += [flag, str(value)]
    if args.peer:
        words += ["--peer", *args.peer]
    return shlex.join(words)


def run(args: argparse.Namespace) -> None:
    """``sb3-eil benchmark`` with its parsed arguments (:func:`sb3_eil.cli.parsers.add_benchmark`).

    :param args: the parsed arguments
    :raises ConfigError: for arguments that do not fit together, or a results folder without runs
    :raises SystemExit: (status 1) when runs failed, naming them, with the first one's traceback
    """
    # matplotlib and scipy only for this command, not for every sb3-eil command's start
    from sb3_eil.benchmark.report import build_report
    from sb3_eil.benchmark.suite import run_benchmark

    if args.action == "report":
        folder = Path(args.folder or args.results)
        if not (folder / "runs").is_dir():
            raise ConfigError(f"{folder} holds no benchmark results (no runs/ folder): run sb3-eil benchmark first")
        print(f"wrote {build_report(folder, args.report)}")
        return
    if args.folder is not None:
        raise ConfigError(f"unexpected {args.folder!r}: a folder follows 'report' only; use --results DIR")
    if args.peer and args.quick:
        raise ConfigError("--peer builds another library's venv and runs it: not with --quick")
    outcome, report = run_benchmark(
        experiments_of(args),
        args.results,
        args.report,
        seeds=args.seeds,
        workers=args.workers,
        ray_address=args.ray,
        command=command_of(args),
        progress=not args.no_progress,
        peers=args.peer,
    )
    print(
        f"{len(outcome.ran)} runs done, {len(outcome.skipped)} found done in {args.results}, "
        f"{len(outcome.failed)} failed; wrote {report}"
    )
    if outcome.failed:
        label, trace = next(iter(outcome.failed.items()))
        raise SystemExit(
            f"sb3-eil benchmark: {len(outcome.failed)} run(s) failed (rerun to retry only those): "
            f"{', '.join(outcome.failed)}\nthe first, {label}:\n{trace}"
        )
