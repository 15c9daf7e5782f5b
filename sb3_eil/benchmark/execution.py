"""Running a grid of runs: a local process pool or a Ray cluster, resumable, with a progress bar.

Results live in one folder:

- ``runs/<key>.json``: one file per finished run;
- ``iterations.csv``: every record of every run, one row each;
- ``manifest.json``: each invocation's command, experiments, seeds, machine, versions and wall time.

This process writes each run's file atomically as the run returns. So a killed grid keeps every
run that finished. A run whose file exists is never rerun. Its key
(:attr:`~sb3_eil.benchmark.runs.RunSpec.key`) changes with any setting and with the package
version, so a changed run gets a new file.
"""

from __future__ import annotations

import csv
import io
import json
import os
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from sb3_eil.benchmark.runs import RECORD_FIELDS, RunSpec, loaded_versions, machine, run_one
from sb3_eil.common.files import atomic_write, write_json

RunFunction = Callable[[RunSpec], dict[str, Any]]
#: Columns of ``iterations.csv`` that say which run a record belongs to.
RUN_COLUMNS = ("key", "algorithm", "task", "preset", "seed", "overrides")


def run_path(results: Path, spec: RunSpec) -> Path:
    """Where the result of ``spec`` is, or will be, stored.

    :param results: the results folder
    :param spec: the run
    """
    return Path(results) / "runs" / f"{spec.key}.json"


def load_results(results: Path) -> dict[str, dict[str, Any]]:
    """Every finished run in the folder, by key.

    :param results: the results folder
    """
    folder = Path(results) / "runs"
    found = {}
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        data = json.loads(path.read_text())
        found[data["key"]] = data
    return found


def write_csv(results: Path, found: dict[str, dict[str, Any]] | None = None) -> Path:
    """``iterations.csv``: every record of every run in the folder, with the run's identity first.

    :param results: the results folder
    :param found: its runs, when already read (:func:`load_results`)
    """
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow([*RUN_COLUMNS, *RECORD_FIELDS])
    for key, result in sorted((load_results(results) if found is None else found).items()):
        spec = result["spec"]
        identity = [key, spec["algorithm"], spec["task"], spec["preset"], spec["seed"], json.dumps(spec["overrides"])]
        for record in result["records"]:
            writer.writerow([*identity, *("" if record.get(f) is None else record.get(f) for f in RECORD_FIELDS)])
    text = buffer.getvalue().encode()
    return atomic_write(Path(results) / "iterations.csv", lambda f: f.write(text))


def record_invocation(results: Path, entry: dict[str, Any]) -> Path:
    """Append an invocation to ``manifest.json``, with the machine and versions it ran on.

    :param results: the results folder
    :param entry: the invocation: command, experiments, seeds, wall time and counts of runs
    """
    path = Path(results) / "manifest.json"
    manifest = json.loads(path.read_text()) if path.is_file() else {"invocations": []}
    manifest["invocations"].append({**entry, "machine": machine(), "versions": loaded_versions()})
    return write_json(path, manifest, indent=1, sort_keys=True)


def unique(specs: Iterable[RunSpec]) -> list[RunSpec]:
    """The specs in order, each key once: experiments share runs, and a shared run runs once.

    :param specs: the runs
    """
    seen: dict[str, RunSpec] = {}
    for spec in specs:
        seen.setdefault(spec.key, spec)
    return list(seen.values())


@dataclass
class GridOutcome:
    """What :func:`run_grid` did.

    :param ran: the runs finished now
    :param skipped: the runs found finished
    :param failed: the runs that failed: label -> traceback
    """

    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)  # small policies; a thread per core would fight the other workers


def _run_in_worker(run: RunFunction, spec: RunSpec) -> dict[str, Any]:
    """A worker's task, and a Ray task's body: one thread for torch, then the run."""
    _init_worker()
    return run(spec)


def run_grid(
    specs: Iterable[RunSpec],
    results: str | os.PathLike,
    workers: int | None = None,
    ray_address: str | None = None,
    run: RunFunction = run_one,
    progress: bool = True,
) -> GridOutcome:
    """Run every spec whose result is not in ``results`` yet, and write each result as it returns.

    :param specs: the grid (duplicates run once)
    :param results: the results folder
    :param workers: local worker processes (default: the CPU count); 1 runs in this process
    :param ray_address: run on the Ray cluster at this address instead (``ray.init(address=...)``;
        when Ray is already initialised in this process, that session is used)
    :param run: what runs one spec (:func:`~sb3_eil.benchmark.runs.run_one`); picklable for a pool or Ray
    :param progress: show a progress bar (tqdm)
    """
    folder = Path(results)
    outcome = GridOutcome()
    pending = []
    for spec in unique(specs):
        if run_path(folder, spec).is_file():
            outcome.skipped.append(spec.label())
        else:
            pending.append(spec)
    if not pending:
        return outcome
    bar = tqdm(total=len(pending), desc="benchmark runs", unit="run", disable=not progress)

    def finished(spec: RunSpec, result: dict[str, Any] | None, error: str | None) -> None:
        if result is not None:
            write_json(run_path(folder, spec), result, indent=1, sort_keys=True)
            outcome.ran.append(spec.label())
        else:
            outcome.failed[spec.label()] = error or "unknown error"
        bar.update(1)
        bar.set_postfix(failed=len(outcome.failed), refresh=False)

    try:
        if ray_address is not None:
            _run_on_ray(pending, ray_address, run, finished)
        elif (workers or os.cpu_count() or 1) <= 1:
            for spec in pending:
                try:
                    result = run(spec)
                except Exception:
                    finished(spec, None, traceback.format_exc())
                else:
                    finished(spec, result, None)
        else:
            _run_in_pool(pending, min(workers or os.cpu_count() or 1, len(pending)), run, finished)
    finally:
        bar.close()
        if outcome.ran:
            write_csv(folder)
    return outcome


def _run_in_pool(
    pending: list[RunSpec], workers: int, run: RunFunction, finished: Callable[[RunSpec, Any, str | None], None]
) -> None:
    # spawn: a fresh interpreter per worker (forking a process whose torch threads are running can hang)
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker) as pool:
        futures: dict[Future[dict[str, Any]], RunSpec] = {pool.submit(run, spec): spec for spec in pending}
        try:
            for future in as_completed(futures):
                error = future.exception()
                trace = "".join(traceback.format_exception(error)) if error is not None else None
                finished(futures[future], None if error is not None else future.result(), trace)
        except BaseException:  # Ctrl-C: start no queued run (the pool's exit waits for running ones only)
            for future in futures:
                future.cancel()
            raise


def _run_on_ray(
    pending: list[RunSpec], address: str, run: RunFunction, finished: Callable[[RunSpec, Any, str | None], None]
) -> None:
    try:
        import ray
    except ImportError as error:
        raise RuntimeError("--ray needs Ray: pip install 'sb3-eil[ray]'") from error
    if not ray.is_initialized():
        ray.init(address=address)
    task = ray.remote(num_cpus=1)(_run_in_worker)
    refs = {task.remote(run, spec): spec for spec in pending}
    while refs:
        done, _ = ray.wait(list(refs), num_returns=1)
        for ref in done:
            spec = refs.pop(ref)
            try:
                result = ray.get(ref)
            except Exception:
                finished(spec, None, traceback.format_exc())
            else:
                finished(spec, result, None)
