"""``sb3-eil benchmark``: the paper's experiments side by side, as a resumable grid of runs.

- :mod:`~sb3_eil.benchmark.presets`: the conditions (``default``, ``paper``, ``human_like``)
  and the B_E scale (:func:`~sb3_eil.benchmark.presets.threshold_for`);
- :mod:`~sb3_eil.benchmark.runs`: one run and what it records per iteration;
- :mod:`~sb3_eil.benchmark.experiments`: the named grids of the report;
- :mod:`~sb3_eil.benchmark.execution`: a process pool or a Ray cluster, resumable;
- :mod:`~sb3_eil.benchmark.report`: ``report.md`` from a results folder alone;
- :mod:`~sb3_eil.benchmark.sections`: one report section per experiment;
- :mod:`~sb3_eil.benchmark.stats`: medians, intervals and what each run gives;
- :mod:`~sb3_eil.benchmark.plots`: the report's plots;
- :mod:`~sb3_eil.benchmark.peer`: the imitation library's DAgger and BC, in their own venv;
- :mod:`~sb3_eil.benchmark.suite`: all of it as one call.

The names below are imported on first access: torch, matplotlib and scipy come with them.
"""

from typing import TYPE_CHECKING

from sb3_eil.lazy import lazy_attributes

if TYPE_CHECKING:
    from sb3_eil.benchmark.execution import run_grid
    from sb3_eil.benchmark.experiments import EXPERIMENTS
    from sb3_eil.benchmark.presets import PRESETS, threshold_for
    from sb3_eil.benchmark.report import build_report
    from sb3_eil.benchmark.runs import RunSpec, run_one
    from sb3_eil.benchmark.suite import run_benchmark

__all__ = ["EXPERIMENTS", "PRESETS", "RunSpec", "build_report", "run_benchmark", "run_grid", "run_one", "threshold_for"]

__getattr__, __dir__ = lazy_attributes(
    __name__,
    {
        "EXPERIMENTS": "sb3_eil.benchmark.experiments",
        "PRESETS": "sb3_eil.benchmark.presets",
        "RunSpec": "sb3_eil.benchmark.runs",
        "build_report": "sb3_eil.benchmark.report",
        "run_benchmark": "sb3_eil.benchmark.suite",
        "run_grid": "sb3_eil.benchmark.execution",
        "run_one": "sb3_eil.benchmark.runs",
        "threshold_for": "sb3_eil.benchmark.presets",
    },
)
