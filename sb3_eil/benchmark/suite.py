"""``sb3-eil benchmark`` as a function: the named experiments' grid, run and reported."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path

from sb3_eil.benchmark.execution import GridOutcome, record_invocation, run_grid
from sb3_eil.benchmark.experiments import grid
from sb3_eil.benchmark.presets import DQN_TASKS
from sb3_eil.benchmark.report import build_report


def run_benchmark(
    experiments: Sequence[str],
    results: str | os.PathLike,
    report: str | os.PathLike | None = None,
    seeds: int | None = None,
    workers: int | None = None,
    ray_address: str | None = None,
    command: str = "",
    progress: bool = True,
) -> tuple[GridOutcome, Path]:
    """Run the experiments' grid (resuming: finished runs are kept), record the invocation in
    ``manifest.json`` and write the report.

    :param experiments: keys of :data:`~sb3_eil.benchmark.experiments.EXPERIMENTS`
    :param results: the results folder
    :param report: the report folder (default ``results/report``)
    :param seeds: seeds per experiment (default: each experiment's own)
    :param workers: local worker processes (default: the CPU count)
    :param ray_address: run on this Ray cluster instead
    :param command: the command line, for the report
    :param progress: show a progress bar
    :return: what ran, and the path of ``report.md``
    """
    # the long CarRacing and highway runs first, so that no worker is left alone on one at the end
    specs = sorted(grid(list(experiments), seeds), key=lambda spec: spec.task not in DQN_TASKS)
    started_at, started = time.strftime("%Y-%m-%d %H:%M:%S"), time.perf_counter()
    outcome = run_grid(specs, results, workers, ray_address, progress=progress)
    entry = {
        "command": command,
        "experiments": list(experiments),
        "seeds": seeds,
        "workers": workers or os.cpu_count(),
        "ray": ray_address,
        "ran": len(outcome.ran),
        "skipped": len(outcome.skipped),
        "failed": len(outcome.failed),
        "wall_time": time.perf_counter() - started,
        "started": started_at,
    }
    record_invocation(Path(results), entry)
    return outcome, build_report(results, report)
