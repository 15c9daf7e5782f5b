"""The report: ``report.md`` with tables and PNG plots, regenerated from a results folder alone.

``python -m sb3_eil.benchmark report RESULTS`` reads ``RESULTS/manifest.json`` (which
experiments ran, with how many seeds, by which command, on which machine) and the runs'
results (``RESULTS/runs/*.json``), rebuilds each experiment's grid to find its runs by key, and
writes one section per experiment. Every number is computed from the results; a run of a grid
that is not in the folder is counted as missing.

Statistics across seeds: the median and a 95% confidence interval of the median by
``scipy.stats.bootstrap`` (percentile method, 2,000 resamples, a fixed generator). For "samples
until ..." a seed that never got there counts as infinitely many samples, so the median says
"n.r." (not reached) when half the seeds or more did not, and an interval bound that depends on
such a seed is "n.r." too; the count of seeds that got there follows in parentheses.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from sb3_eil.algorithms import ALGOS
from sb3_eil.benchmark import experiments as ex
from sb3_eil.benchmark.execution import load_results, unique, write_csv
from sb3_eil.benchmark.presets import PRESETS, describe, parts
from sb3_eil.benchmark.runs import RunSpec

Result = dict[str, Any]
#: Resamples and seed of every bootstrap.
N_RESAMPLES, BOOTSTRAP_SEED = 2_000, 0
#: Stands for "not reached" inside a bootstrap (far above any sample count).
_NOT_REACHED = 1e15


# -- statistics ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Summary:
    """The median of some seeds' values and its 95% bootstrap interval (``inf``: not reached).

    :param median: the median (``inf`` when half the seeds or more did not reach)
    :param low: the interval's lower bound (``None`` with fewer than 2 values)
    :param high: the upper bound
    :param n: the seeds
    :param reached: the seeds with a finite value
    """

    median: float
    low: float | None
    high: float | None
    n: int
    reached: int

    def format(self, digits: int = 3, count: bool = False) -> str:
        """``median [low, high]``, with ``(reached/n)`` when some did not reach (or ``count``)."""
        if self.n == 0:
            return "-"
        text = _number(self.median, digits)
        if self.low is not None and self.high is not None and self.n > 1:
            text += f" [{_number(self.low, digits)}, {_number(self.high, digits)}]"
        if count or self.reached < self.n:
            text += f" ({self.reached}/{self.n})"
        return text


def _number(value: float, digits: int) -> str:
    if math.isinf(value):
        return "n.r."
    return f"{value:.{digits}g}" if abs(value) < 10**digits else f"{value:.0f}"


def summarize(values: Sequence[float | None], censored: bool = False) -> Summary:
    """:class:`Summary` of one value per seed.

    :param values: the seeds' values; ``None`` is a missing value (left out), or, when
        ``censored``, a seed that did not reach (as ``inf``)
    :param censored: the values are "samples until ..." (see the module docstring)
    """
    if not censored:
        values = [v for v in values if v is not None]
    finite = [float(v) for v in values if v is not None and not math.isinf(v)]
    data = np.array([_NOT_REACHED if v is None or math.isinf(v) else float(v) for v in values])
    if not len(data):
        return Summary(math.nan, None, None, 0, 0)

    def back(x: float) -> float:  # a value that depends on a seed that did not reach: inf
        return math.inf if x > max(finite, default=-math.inf) else float(x)

    median = back(float(np.median(data)))
    if len(data) < 2:
        return Summary(median, None, None, 1, len(finite))
    if np.all(data == data[0]):
        return Summary(median, median, median, len(data), len(finite))
    from scipy.stats import bootstrap

    interval = bootstrap(
        (data,),
        np.median,
        n_resamples=N_RESAMPLES,
        confidence_level=0.95,
        method="percentile",
        rng=np.random.default_rng(BOOTSTRAP_SEED),
    ).confidence_interval
    return Summary(median, back(float(interval.low)), back(float(interval.high)), len(data), len(finite))


# -- what each run gives -------------------------------------------------------------------------------
def records(result: Result) -> list[dict[str, Any]]:
    """The records with a validation suboptimality (the initial weights first)."""
    return [r for r in result["records"] if r["suboptimality"] is not None]


def first_reach(result: Result, target: float, x: str = "expert_samples") -> float | None:
    """``x`` (a sample count) at the first iterate whose suboptimality is at most ``target``."""
    return next((float(r[x]) for r in records(result) if r["suboptimality"] <= target), None)


def normalised_area(result: Result, x: str, x_max: float) -> float:
    """The mean suboptimality over the first ``x_max`` samples: the area under the step curve
    (each iterate's suboptimality holds from the samples it was fitted on until the next one's)
    from 0 to ``x_max``, divided by ``x_max``."""
    if x_max <= 0:
        return math.nan
    points = [(float(r[x]), float(r["suboptimality"])) for r in records(result)]
    area = 0.0
    for (x0, y), (x1, _) in zip(points, [*points[1:], (math.inf, 0.0)], strict=True):
        area += y * max(0.0, min(x1, x_max) - min(x0, x_max))
    return area / x_max


def first_zero_collisions(result: Result, x: str = "expert_samples") -> float | None:
    """``x`` at the first evaluated iterate whose learner alone did not collide on any episode."""
    return next((float(r[x]) for r in result["records"] if r["collisions"] == 0), None)


def takeovers_after_demonstration(result: Result) -> float:
    """The takeovers of every iteration after the demonstration, summed."""
    return float(sum(r["takeovers"] or 0 for r in result["records"] if r["iteration"] >= 1 and not r["demonstration"]))


def final(result: Result, name: str) -> float | None:
    """A figure of the returned policy (``result["final"]``)."""
    value = result["final"].get(name)
    return None if value is None else float(value)


# -- tables and plots ----------------------------------------------------------------------------------
def name_of(algorithm: str) -> str:
    """The class name of an algorithm key (``hg_dagger`` -> ``HGDAgger``)."""
    return ALGOS[algorithm].__name__


def learner(spec: RunSpec) -> str:
    """The learner a run's curves and rows are shown as: the class name, and its overrides where
    it has any (named by :data:`~sb3_eil.benchmark.experiments.VARIANTS`, where an empty name
    is a setting of the whole experiment): ``EIL (lam=0)``."""
    given = " ".join(f"{k}={v}" for k, v in spec.overrides)
    label = ex.VARIANTS.get(given, given)
    return f"{name_of(spec.algorithm)} ({label})" if label else name_of(spec.algorithm)


def short(task: str) -> str:
    return task.split("/")[-1].removesuffix("-v0")


def table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    """A markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return [*lines, ""]


def groups(found: Sequence[tuple[RunSpec, Result]], *fields: str) -> dict[tuple[Any, ...], list[Result]]:
    """The results grouped by spec fields (in first-seen order)."""
    grouped: dict[tuple[Any, ...], list[Result]] = defaultdict(list)
    for spec, result in found:
        grouped[tuple(getattr(spec, f) for f in fields)].append(result)
    return grouped


def median_curve(results: Sequence[Result], x: str, y: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Iteration by iteration, the median across seeds of ``x`` and of ``y`` and ``y``'s 95% interval."""
    rows = [[r for r in result["records"] if r[y] is not None] for result in results]
    length = min(len(r) for r in rows)
    xs, ys, lows, highs = [], [], [], []
    for i in range(length):
        summary = summarize([row[i][y] for row in rows])
        xs.append(float(np.median([row[i][x] for row in rows])))
        ys.append(summary.median)
        lows.append(summary.low if summary.low is not None else summary.median)
        highs.append(summary.high if summary.high is not None else summary.median)
    return np.array(xs), np.array(ys), np.array(lows), np.array(highs)


def curves_png(
    panels: Sequence[tuple[str, dict[str, list[Result]]]], path: Path, y: str = "suboptimality", y_label: str = ""
) -> str:
    """A grid of panels (rows: tasks; columns: against expert samples, against total samples), one
    line per algorithm: the median across seeds, iteration by iteration, with its 95% band."""
    figure = Figure(figsize=(10, 3.6 * len(panels)), layout="constrained")
    axes = figure.subplots(len(panels), 2, squeeze=False)
    for row, (title, by_algorithm) in zip(axes, panels, strict=True):
        for ax, x in zip(row, ("expert_samples", "total_samples"), strict=True):
            for name, results in by_algorithm.items():
                xs, ys, lows, highs = median_curve(results, x, y)
                (line,) = ax.plot(xs, ys, marker=".", label=name)
                ax.fill_between(xs, lows, highs, color=line.get_color(), alpha=0.15)
            ax.set_xlabel(x.replace("_", " "))
            ax.set_ylabel(y_label or y.replace("_", " "))
            ax.set_title(title)
            if y == "suboptimality":
                ax.set_yscale("symlog", linthresh=1e-3)
            ax.grid(alpha=0.3)
            ax.legend()
    figure.savefig(path, dpi=110)
    return f"![{path.stem}]({path.name})"


# -- the sections ----------------------------------------------------------------------------------------
Found = list[tuple[RunSpec, Result]]


@dataclass(frozen=True)
class Context:
    """What a section may read besides its own runs.

    :param out: the report folder (its plots go there)
    :param stem: the experiment's name (its plots' file names)
    :param seeds: the experiment's seeds (``None``: its own default)
    :param results: every result of the folder, by key
    :param targets: per task, HG-DAgger's median final suboptimality in the paper preset
    """

    out: Path
    stem: str
    seeds: int | None
    results: dict[str, Result]
    targets: dict[str, float]


def by_task_and_learner(found: Found) -> dict[str, dict[str, list[Result]]]:
    """The results by task, then by :func:`learner` (both in first-seen order)."""
    grouped: dict[str, dict[str, list[Result]]] = defaultdict(lambda: defaultdict(list))
    for spec, result in found:
        grouped[spec.task][learner(spec)].append(result)
    return {task: dict(by_learner) for task, by_learner in grouped.items()}


def section_curves(found: Found, context: Context) -> list[str]:
    """Fig. 5's analysis of any algorithms x tasks grid: the curves, the headline and the areas."""
    lines = []
    by_task = by_task_and_learner(found)
    panels = [(short(task), by_algorithm) for task, by_algorithm in by_task.items()]
    lines += [curves_png(panels, context.out / f"{context.stem}.png"), ""]
    for task, by_algorithm in by_task.items():
        lines.append(f"**{short(task)}**")
        lines.append("")
        hg = by_algorithm.get(name_of("hg_dagger"))
        if hg:
            target = summarize([final(r, "suboptimality") for r in hg]).median
            lines.append(
                f"Target: HG-DAgger's median final suboptimality, {target:.4g}. Samples until an iterate's "
                "suboptimality is first at most that (the initial weights and each refit):"
            )
            lines.append("")
            rows = []
            medians = {}
            for name, results in by_algorithm.items():
                expert = summarize([first_reach(r, target, "expert_samples") for r in results], censored=True)
                total = summarize([first_reach(r, target, "total_samples") for r in results], censored=True)
                medians[name] = expert.median
                rows.append([name, expert.format(4, count=True), total.format(4, count=True)])
            lines += table(["algorithm", "expert samples to the target", "total samples to the target"], rows)
            eil = medians.get(name_of("eil"))
            ratios = [
                f"EIL / {name}: {eil / m:.2f}"
                for name, m in medians.items()
                if name != name_of("eil") and eil is not None and m and math.isfinite(m) and math.isfinite(eil)
            ]
            if ratios:
                lines += ["Ratios of the medians (expert samples to the target): " + "; ".join(ratios) + ".", ""]
        for x in ("expert_samples", "total_samples"):
            x_max = min(float(r["final"][x]) for rs in by_algorithm.values() for r in rs)
            rows = [
                [name, summarize([normalised_area(r, x, x_max) for r in rs]).format(4)]
                for name, rs in by_algorithm.items()
            ]
            lines.append(
                f"Area under the suboptimality curve against {x.replace('_', ' ')}, over the first {x_max:.0f} "
                "(the smallest budget of any run here), divided by that: the mean suboptimality over them"
            )
            lines.append("")
            lines += table(["algorithm", "normalised area"], rows)
        rows = [
            [
                name,
                summarize([final(r, "suboptimality") for r in rs]).format(4),
                summarize([final(r, "expert_samples") for r in rs]).format(4),
                summarize([final(r, "total_samples") for r in rs]).format(4),
                summarize([final(r, "collisions") for r in rs]).format(3),
                summarize([final(r, "successes") for r in rs]).format(3),
                summarize([takeovers_after_demonstration(r) for r in rs]).format(3),
            ]
            for name, rs in by_algorithm.items()
        ]
        episodes = found[0][0].eval_episodes
        lines.append(
            f"The returned policy (the best iterate on D_T), alone on {episodes} fixed seeds, and the takeovers "
            "of all iterations after the demonstration:"
        )
        lines.append("")
        header = ["algorithm", "final suboptimality", "expert samples", "total samples", "collisions", "successes"]
        lines += table([*header, "takeovers after the demonstration"], rows)
    return lines


def section_table2(found: Found, context: Context) -> list[str]:
    """Table 2's analysis, per task: samples to a zero-collision policy, jerkiness and proximity
    at the end, final collisions and suboptimality."""
    spec = found[0][0]
    lines = [
        f"Samples until an iterate's learner alone has no collision on {spec.eval_episodes} fixed seeds (scored "
        f"after each refit); then the returned policy after {spec.n_iterations} iterations: jerkiness "
        "(sum over an episode of |steering change|, rad) and obstacle proximity (mean distance to the "
        "nearest obstacle, m), means over its episodes.",
        "",
    ]
    for task, by_learner in by_task_and_learner(found).items():
        rows = [
            [
                name,
                summarize([first_zero_collisions(r, "expert_samples") for r in rs], censored=True).format(
                    4, count=True
                ),
                summarize([first_zero_collisions(r, "total_samples") for r in rs], censored=True).format(4, count=True),
                summarize([final(r, "jerkiness") for r in rs]).format(3),
                summarize([final(r, "proximity") for r in rs]).format(3),
                summarize([final(r, "collisions") for r in rs]).format(3),
                summarize([final(r, "suboptimality") for r in rs]).format(3),
            ]
            for name, rs in by_learner.items()
        ]
        header = ["algorithm", "expert samples to 0 collisions", "total samples to 0 collisions", "jerkiness"]
        header += ["obstacle proximity (m)", "final collisions", "final suboptimality"]
        lines += [f"**{short(task)}**", "", *table(header, rows)]
    return lines


def section_conditions(found: Found, context: Context) -> list[str]:
    """Per preset of the runs: what it models (its conditions' documentation), then Fig. 5's and
    Table 2's analyses of its runs (curves, samples to the target and to zero collisions, final
    collisions)."""
    lines: list[str] = []
    for (preset,), _ in groups(found, "preset").items():
        runs = [(spec, result) for spec, result in found if spec.preset == preset]
        stem = f"{context.stem}_{preset.replace('+', '_')}"
        lines += [f"### Preset `{preset}`", ""]
        lines += [f"- **{name}**: {describe(name)}" for name in parts(preset)[1:]] + [""]
        lines += section_curves(runs, dataclasses.replace(context, stem=stem))
        lines += section_table2(runs, context)
    return lines


#: Fig. 6's figures of the returned policy, one panel each.
FIG6 = ("suboptimality", "expert_samples")


def section_fig6(found: Found, context: Context) -> list[str]:
    """Fig. 6's analysis: final suboptimality and expert samples across B_E."""
    by = groups(found, "algorithm", "overrides")
    thresholds = {dict(spec.overrides)["gate.b_e"]: result["threshold"] for spec, result in found}
    sweep = sorted(thresholds)
    figure = Figure(figsize=(10, 3.6), layout="constrained")
    axes = figure.subplots(1, 2)
    rows = []
    algorithms = list(dict.fromkeys(spec.algorithm for spec, _ in found))
    summaries = {
        (a, b_e): [summarize([final(r, name) for r in by.get((a, (("gate.b_e", b_e),)), [])]) for name in FIG6]
        for a in algorithms
        for b_e in sweep
    }
    for b_e in sweep:
        for a in algorithms:
            sub, expert = summaries[a, b_e]
            rows.append([f"{b_e:+.2f}", f"{thresholds[b_e]:.4g}", name_of(a), sub.format(4), expert.format(4)])
    for a in algorithms:
        for k, ax in enumerate(axes):
            ax.plot(sweep, [summaries[a, b_e][k].median for b_e in sweep], marker="o", label=name_of(a))
    for ax, label in zip(axes, ("final suboptimality", "expert samples"), strict=True):
        ax.set_xlabel("B_E (-1 aggressive, +1 passive)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend()
    axes[0].set_yscale("symlog", linthresh=1e-3)
    path = context.out / f"{context.stem}.png"
    figure.savefig(path, dpi=110)
    spec = found[0][0]
    defaults = {
        r["threshold"]
        for r in context.results.values()
        if (r["spec"]["task"], r["spec"]["preset"], r["spec"]["overrides"]) == (spec.task, "paper", [])
    }
    place = ""
    if len(defaults) == 1 and -1.0 in thresholds and 1.0 in thresholds:
        (default,) = defaults
        b_e = -1.0 + 2.0 * (default - thresholds[-1.0]) / (thresholds[1.0] - thresholds[-1.0])
        place = f" The expert's default threshold, {default:.4g} (the other experiments'), is B_E = {b_e:+.2f}."
    return [
        f"After {spec.total_timesteps} env steps (the demonstration included) on {short(spec.task)}; B_E is "
        f"the threshold on the expert's cost Q_E = theta_E . f itself, as in the paper (`threshold_for`).{place} "
        "Medians across seeds:",
        "",
        f"![{context.stem}]({path.name})",
        "",
        *table(["B_E", "threshold", "algorithm", "final suboptimality", "expert samples"], rows),
    ]


def section_fig8(found: Found, context: Context) -> list[str]:
    """Fig. 8's analysis: the curves on CarRacing and highway, and the learner's return."""
    lines = section_curves(found, context)
    panels = [(short(task), by_algorithm) for task, by_algorithm in by_task_and_learner(found).items()]
    every = found[0][0].eval_every
    lines += [
        f"The learner alone, its mean return on the evaluation episodes of every {every}th iterate:",
        "",
        curves_png(
            panels, context.out / f"{context.stem}_return.png", y="mean_return", y_label="mean return (learner alone)"
        ),
        "",
    ]
    return lines


def section_grid_table(rows_by_label: dict[str, list[tuple[RunSpec, Result]]], targets: dict[str, float]) -> list[str]:
    """A table of labelled conditions: per task, the final suboptimality, the expert samples to
    the task's target and the final collisions (medians [95% CI] across seeds)."""
    tasks = list(dict.fromkeys(spec.task for rows in rows_by_label.values() for spec, _ in rows))
    header = ["setting", "algorithm"]
    for task in tasks:
        header += [f"{short(task)}: final suboptimality", "expert samples to the target", "final collisions"]
    rows = []
    for label, found in rows_by_label.items():
        for (algorithm,), _ in groups(found, "algorithm").items():
            row = [label, name_of(algorithm)]
            for task in tasks:
                results = [r for s, r in found if s.task == task and s.algorithm == algorithm]
                target = targets.get(task)
                row += [
                    summarize([final(r, "suboptimality") for r in results]).format(3),
                    summarize([first_reach(r, target) for r in results], censored=True).format(3, count=True)
                    if target is not None
                    else "-",
                    summarize([final(r, "collisions") for r in results]).format(3),
                ]
            rows.append(row)
    return table(header, rows)


def hg_targets(found: Found) -> dict[str, float]:
    """Per task, HG-DAgger's median final suboptimality in the paper preset (no overrides)."""
    return {
        task: summarize([final(r, "suboptimality") for r in results]).median
        for (task, algorithm, preset, overrides), results in groups(
            found, "task", "algorithm", "preset", "overrides"
        ).items()
        if algorithm == "hg_dagger" and preset == "paper" and not overrides
    }


def labelled(rows: Sequence[tuple[str, RunSpec]], results: dict[str, Result]) -> dict[str, Found]:
    by_label: dict[str, Found] = defaultdict(list)
    for label, spec in rows:
        if spec.key in results:
            by_label[label].append((spec, results[spec.key]))
    return dict(by_label)


def section_inconsistency(found: Found, context: Context) -> list[str]:
    """The inconsistent expert: each gate setting's levels against Fig. 5's consistent run."""
    by = groups(found, "overrides", "algorithm")
    figure = Figure(figsize=(12, 3.2), layout="constrained")
    axes = figure.subplots(1, len(ex.INCONSISTENCY), squeeze=False)[0]
    rows = []
    for ax, (key, levels) in zip(axes, ex.INCONSISTENCY.items(), strict=True):
        for algorithm in ex.PAIR:
            medians = []
            for level in (0, *levels):  # 0: the consistent expert
                results = by.get(((((key, level),) if level else ()), algorithm), [])
                sub = summarize([final(r, "suboptimality") for r in results])
                medians.append(sub.median)
                rows.append(
                    [
                        key.removeprefix("gate."),
                        level,
                        name_of(algorithm),
                        sub.format(3),
                        summarize([final(r, "collisions") for r in results]).format(3),
                        summarize([final(r, "expert_samples") for r in results]).format(4),
                    ]
                )
            ax.plot((0, *levels), medians, marker="o", label=name_of(algorithm))
        ax.set_title(key.removeprefix("gate."))
        ax.set_xlabel("level")
        ax.set_ylabel("final suboptimality")
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.grid(alpha=0.3)
        ax.legend()
    path = context.out / f"{context.stem}.png"
    figure.savefig(path, dpi=110)
    spec = found[0][0]
    return [
        f"{short(spec.task)}, the paper preset with one gate setting changed; level 0 is the consistent "
        "expert (Fig. 5's runs). Medians [95% CI] across seeds:",
        "",
        f"![{context.stem}]({path.name})",
        "",
        *table(
            ["gate setting", "level", "algorithm", "final suboptimality", "final collisions", "expert samples"], rows
        ),
    ]


def section_appendix_b(found: Found, context: Context) -> list[str]:
    """Appendix B: takeovers per iteration from the trap, and the learner alone at the end."""
    rows = []
    for (algorithm,), results in groups(found, "algorithm").items():
        per_iteration = [[r["takeovers"] for r in result["records"] if r["iteration"] >= 1] for result in results]
        length = min(len(p) for p in per_iteration)
        medians = [float(np.median([p[i] for p in per_iteration])) for i in range(length)]
        escaped = sum(final(r, "would_takeovers") == 0 for r in results)
        rows.append(
            [
                name_of(algorithm),
                ", ".join(f"{m:g}" for m in medians),
                summarize([final(r, "would_takeovers") for r in results]).format(3),
                f"{escaped}/{len(results)}",
            ]
        )
    return [
        "From the trap (Q(s0, L) < Q(s0, R)), no demonstration; EIL with alpha_l = alpha_e = 1:",
        "",
        *table(
            [
                "algorithm",
                "takeovers per iteration (median across seeds)",
                "would-be takeovers of the returned policy",
                "seeds free of takeovers",
            ],
            rows,
        ),
    ]


def section_quick(found: Found, context: Context) -> list[str]:
    """The quick grid: per preset, Fig. 5's and Table 2's analyses of its runs."""
    return section_conditions(found, context)


def section_regularisation(found: Found, context: Context) -> list[str]:
    """The L2 penalty under the converged refit: per weight, task and algorithm, the final
    suboptimality, the expert samples to the target and the final collisions."""
    return [
        "The L2 weight against the paper preset's `l2=0` (target: HG-DAgger's median final suboptimality "
        "in the paper preset, where there is one):",
        "",
        *section_grid_table(labelled(ex.regularisation_runs(context.seeds), context.results), context.targets),
    ]


def section_ablations(found: Found, context: Context) -> list[str]:
    """One table per ablation factor (:data:`~sb3_eil.benchmark.experiments.ABLATIONS`)."""
    lines = [
        "One factor at a time from the paper preset; the first row of each table is the paper preset "
        "itself (Fig. 5's runs). Target: HG-DAgger's median final suboptimality in the paper preset.",
        "",
    ]
    for factor, rows in ex.ablation_runs(context.seeds).items():
        by_label = labelled(rows, context.results)
        if by_label:
            lines += [f"**{factor}**", "", *section_grid_table(by_label, context.targets)]
    return lines


def section_beyond(found: Found, context: Context) -> list[str]:
    """The EIL variants beyond the paper, against the paper preset's EIL and HG-DAgger."""
    return [
        "EIL variants beyond the paper against the paper preset's EIL and HG-DAgger (target: HG-DAgger's "
        "median final suboptimality in the paper preset):",
        "",
        *section_grid_table(labelled(ex.beyond_runs(context.seeds), context.results), context.targets),
    ]


#: experiment -> its section's title and what writes it.
SECTIONS: dict[str, tuple[str, Callable[[Found, Context], list[str]]]] = {
    "fig5": ("Fig. 5: suboptimality against expert and total samples", section_curves),
    "table2": ("Table 2: a zero-collision RightTurn with the human-like expert", section_table2),
    "fig6": ("Fig. 6: the expert threshold B_E", section_fig6),
    "fig8": ("Fig. 8: CarRacing and highway with DQN experts", section_fig8),
    "inconsistency": ("Observation 4: an inconsistent expert", section_inconsistency),
    "appendix_b": ("Appendix B: the counter-example", section_appendix_b),
    "ablations": ("Why EIL and HG-DAgger tie: ablations", section_ablations),
    "beyond": ("Beyond the paper", section_beyond),
    "neural": ("Conditions: a non-linear cost", section_conditions),
    "estop": ("Conditions: the expert only stops", section_conditions),
    "no_demo": ("Conditions: the expert only corrects", section_conditions),
    "unseen": ("Conditions: unseen starts and obstacles", section_conditions),
    "regularisation": ("The L2 penalty under the converged refit", section_regularisation),
    "quick": ("Quick: the tiny grid", section_quick),
}


def experiment_seeds(manifest: dict[str, Any]) -> dict[str, int | None]:
    """Each experiment's seeds, from the latest invocation that ran it."""
    seeds: dict[str, int | None] = {}
    for invocation in manifest.get("invocations", []):
        for name in invocation["experiments"]:
            seeds[name] = invocation.get("seeds")
    return seeds


def header(manifest: dict[str, Any], results: dict[str, Result]) -> list[str]:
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
