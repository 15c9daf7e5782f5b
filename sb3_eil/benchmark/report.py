"""The report: ``report.md`` with its tables and PNG plots, written from a results folder alone.

``sb3-eil benchmark report RESULTS`` reads ``RESULTS/manifest.json`` and the runs' results
(``RESULTS/runs/*.json``). The manifest says which experiments ran, with how many seeds, by
which command, on which machine. The report rebuilds each experiment's grid to find its runs by
key, and writes one section per experiment (:mod:`~sb3_eil.benchmark.sections`). Every number
is computed from the results (:mod:`~sb3_eil.benchmark.stats`). A run of a grid that is not in
the folder counts as missing.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from sb3_eil.benchmark import experiments as ex
from sb3_eil.benchmark.execution import load_results, unique, write_csv
from sb3_eil.benchmark.presets import PRESETS, describe
from sb3_eil.benchmark.sections import SECTIONS, Context, hg_targets, table
from sb3_eil.benchmark.stats import Result


def experiment_seeds(manifest: dict[str, Any]) -> dict[str, int | None]:
    """Each experiment's seeds, from the latest invocation that ran it.

    :param manifest: the results folder's manifest
    """
    seeds: dict[str, int | None] = {}
    for invocation in manifest.get("invocations", []):
        for name in invocation["experiments"]:
            seeds[name] = invocation.get("seeds")
    return seeds


def header(manifest: dict[str, Any], results: dict[str, Result]) -> list[str]:
    """The report's first lines: the invocations, the versions, the runs and the presets.

    :param manifest: the results folder's manifest
    :param results: its results, by key
    """
    lines = ["# sb3-eil benchmark report", ""]
    invocations = manifest.get("invocations", [])
    rows = [
        [
            f"`{inv['command']}`",
            ", ".join(inv["experiments"]),
            inv.get("seeds") or "default",
            f"{inv['ran']} ran, {inv['skipped']} found, {inv['failed']} failed",
            f"{inv['wall_time'] / 60:.1f} min",
            f"{inv['machine']['cpu_count']} CPUs, {inv['machine']['platform']}",
        ]
        for inv in invocations
    ]
    lines += table(["command", "experiments", "seeds", "runs", "wall time", "machine"], rows)
    if invocations:
        versions = invocations[-1]["versions"]
        lines += ["Versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()) + ".", ""]
    core = sum(r["wall_time"] for r in results.values())
    lines += [f"{len(results)} runs in the results folder, {core / 60:.1f} core-minutes in all.", ""]
    lines += ["## Presets", "", "Bases and the conditions that compose with them (`neural+no_demo`):", ""]
    lines += [f"- **{name}**: {describe(name)}" for name in PRESETS]
    return [*lines, ""]


def build_report(results_dir: str | os.PathLike, report_dir: str | os.PathLike | None = None) -> Path:
    """Write ``report.md`` and its PNG plots from a results folder alone.

    :param results_dir: the results folder (``manifest.json`` and ``runs/``)
    :param report_dir: where to write (default: ``results_dir/report``)
    :return: the path of ``report.md``
    """
    folder = Path(results_dir)
    out = Path(report_dir) if report_dir is not None else folder / "report"
    out.mkdir(parents=True, exist_ok=True)
    manifest_path = folder / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.is_file() else {"invocations": []}
    results = load_results(folder)
    if results:
        write_csv(folder, results)
    lines = header(manifest, results)
    seeds = experiment_seeds(manifest)
    paper_runs = [(spec, results[spec.key]) for spec in ex.fig5(seeds.get("fig5")) if spec.key in results]
    targets = hg_targets(paper_runs)
    for name, n_seeds in seeds.items():
        specs = unique(ex.EXPERIMENTS[name](n_seeds))
        found = [(spec, results[spec.key]) for spec in specs if spec.key in results]
        title, write = SECTIONS[name]
        lines += [f"## {title}", ""]
        core = sum(result["wall_time"] for _, result in found)
        lines += [
            f"{len(found)} of {len(specs)} runs ({len(specs) - len(found)} missing), {core / 60:.1f} core-minutes, "
            f"{np.median([r['wall_time'] for _, r in found]) if found else 0:.1f} s per run (median).",
            "",
        ]
        if found:
            lines += write(found, Context(out, name, n_seeds, results, targets))
    peer = folder / "peer" / "table.md"
    lines += ["## Peer comparison", ""]
    if peer.exists():
        lines += [
            "Expert samples until the learner alone reaches a mean return >= 475 on CartPole-v1 (10 evaluation "
            "episodes on fixed seeds after every refit or round), with the hand-coded expert "
            "`a = int(theta + 0.5 theta_dot > 0)`; the imitation library's DAgger and BC in their own venv "
            "(`sb3_eil.benchmark.peer`):",
            "",
            peer.read_text(),
            "",
        ]
    else:
        lines += ["The imitation library's DAgger and BC: skipped (not requested: `--peer imitation`).", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    return report
