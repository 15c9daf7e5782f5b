"""``sb3-eil benchmark`` as a function: the named experiments' grid, run and reported."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from pathlib import Path

from sb3_eil.benchmark.execution import GridOutcome, record_invocation, run_grid
from sb3_eil.benchmark.experiments import grid
from sb3_eil.benchmark.presets import DQN_TASKS
from sb3_eil.benchmark.report import build_report
from sb3_eil.common.files import atomic_write, write_json


def run_benchmark(
    experiments: Sequence[str],
    results: str | os.PathLike,
    report: str | os.PathLike | None = None,
    seeds: int | None = None,
    workers: int | None = None,
    ray_address: str | None = None,
    command: str = "",
    progress: bool = True,
    peers: Sequence[str] = (),
    peer_seeds: int = 5,
) -> tuple[GridOutcome, Path]:
    """Run the experiments' grid, record the invocation in ``manifest.json``, and write the report.

    Finished runs are kept, never rerun.

    :param experiments: keys of :data:`~sb3_eil.benchmark.experiments.EXPERIMENTS`
    :param results: the results folder
    :param report: the report folder (default ``results/report``)
    :param seeds: seeds per experiment (default: each experiment's own)
    :param workers: local worker processes (default: the CPU count)
    :param ray_address: run on this Ray cluster instead
    :param command: the command line, for the report
    :param progress: show a progress bar
    :param peers: peer libraries to compare with (``"imitation"``: :mod:`sb3_eil.benchmark.peer`)
    :param peer_seeds: seeds of the peer comparison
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
    if "imitation" in peers:
        compare_with_imitation(Path(results) / "peer", range(peer_seeds))
    return outcome, build_report(results, report)


def compare_with_imitation(folder: Path, seeds: Sequence[int]) -> Path:
    """Our four algorithms against imitation's DAgger and BC on CartPole (:mod:`sb3_eil.benchmark.peer`).

    The comparison writes ``runs.json`` and ``table.md`` into ``folder``. Once done for these
    seeds, it is kept and never rerun.

    :param folder: where the comparison goes
    :param seeds: one run per seed and algorithm
    """
    from sb3_eil.benchmark.peer import our_cartpole, peer_table, run_imitation_peer

    table = folder / "table.md"
    runs = folder / "runs.json"
    if table.exists() and runs.exists() and json.loads(runs.read_text()).get("seeds") == list(seeds):
        return table
    ours, theirs = our_cartpole(list(seeds)), run_imitation_peer(list(seeds))
    folder.mkdir(parents=True, exist_ok=True)
    write_json(runs, {"seeds": list(seeds), "ours": ours, "imitation": theirs}, indent=None)
    atomic_write(table, lambda f: f.write(peer_table(ours, theirs).encode()))
    return table
