"""The report's sections: one function per experiment, writing its markdown lines and plots.

Each section reads its own runs and a :class:`Context`. :data:`SECTIONS` maps an experiment to
its section's title and writer.
"""

from __future__ import annotations

import dataclasses
import math
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_eil.algorithms import ALGOS
from sb3_eil.benchmark import experiments as ex
from sb3_eil.benchmark.plots import curves_png, levels_png, sweep_png
from sb3_eil.benchmark.presets import describe, parts
from sb3_eil.benchmark.runs import RunSpec
from sb3_eil.benchmark.stats import (
    Result,
    Summary,
    final,
    first_reach,
    first_zero_collisions,
    normalised_area,
    summarize,
    takeovers_after_demonstration,
)

Found = list[tuple[RunSpec, Result]]


# -- tables ----------------------------------------------------------------------------------------------
def name_of(algorithm: str) -> str:
    """The class name of an algorithm key (``hg_dagger`` -> ``HGDAgger``).

    :param algorithm: a key of :data:`~sb3_eil.algorithms.ALGOS`
    """
    return ALGOS[algorithm].__name__


def learner(spec: RunSpec) -> str:
    """The name a run's curves and rows show: the class name, then its overrides if any.

    :data:`~sb3_eil.benchmark.experiments.VARIANTS` names the overrides, as in ``EIL (lam=0)``.
    An empty name there is a setting of the whole experiment.

    :param spec: the run
    """
    given = " ".join(f"{k}={v}" for k, v in spec.overrides)
    label = ex.VARIANTS.get(given, given)
    return f"{name_of(spec.algorithm)} ({label})" if label else name_of(spec.algorithm)


def short(task: str) -> str:
    """A task's short name (``sb3_eil/RightTurn-v0`` -> ``RightTurn``).

    :param task: an env id
    """
    return task.split("/")[-1].removesuffix("-v0")


def table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    """A markdown table, then a blank line.

    :param header: the column titles
    :param rows: the cells
    """
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return [*lines, ""]


def groups(found: Sequence[tuple[RunSpec, Result]], *fields: str) -> dict[tuple[Any, ...], list[Result]]:
    """The results grouped by spec fields, in first-seen order.

    :param found: the runs and their results
    :param fields: the ``RunSpec`` fields to group by
    """
    grouped: dict[tuple[Any, ...], list[Result]] = defaultdict(list)
    for spec, result in found:
        grouped[tuple(getattr(spec, f) for f in fields)].append(result)
    return grouped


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
    """The results by task, then by :func:`learner`, both in first-seen order.

    :param found: the runs and their results
    """
    grouped: dict[str, dict[str, list[Result]]] = defaultdict(lambda: defaultdict(list))
    for spec, result in found:
        grouped[spec.task][learner(spec)].append(result)
    return {task: dict(by_learner) for task, by_learner in grouped.items()}


# -- the sections ----------------------------------------------------------------------------------------
def section_curves(found: Found, context: Context) -> list[str]:
    """Fig. 5's analysis of any grid of algorithms and tasks: curves, samples to the target, areas.

    :param found: the experiment's runs and their results
    :param context: what else the section reads
    """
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
    """Table 2's analysis, per task: samples to zero collisions, then the returned policy's figures.

    The figures are jerkiness, obstacle proximity, collisions and suboptimality.

    :param found: the experiment's runs and their results
    :param context: what else the section reads
    """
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
    """Per preset of the runs: what it models, then Fig. 5's and Table 2's analyses of its runs.

    :param found: the experiment's runs and their results
    :param context: what else the section reads
    """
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
    """Fig. 6's analysis: the final suboptimality and the expert samples across B_E.

    :param found: the experiment's runs and their results
    :param context: what else the section reads
    """
    by = groups(found, "algorithm", "overrides")
    thresholds = {dict(spec.overrides)["gate.b_e"]: result["threshold"] for spec, result in found}
    sweep = sorted(thresholds)
    rows = []
    algorithms = list(dict.fromkeys(spec.algorithm for spec, _ in found))
    summaries: dict[tuple[str, float], list[Summary]] = {
        (a, b_e): [summarize([final(r, name) for r in by.get((a, (("gate.b_e", b_e),)), [])]) for name in FIG6]
        for a in algorithms
        for b_e in sweep
    }
    for b_e in sweep:
        for a in algorithms:
            sub, expert = summaries[a, b_e]
            rows.append([f"{b_e:+.2f}", f"{thresholds[b_e]:.4g}", name_of(a), sub.format(4), expert.format(4)])
    medians = {
        name_of(a): [[summaries[a, b_e][k].median for b_e in sweep] for k in range(len(FIG6))] for a in algorithms
    }
    path = context.out / f"{context.stem}.png"
    sweep_png(sweep, medians, path)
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
    """Fig. 8's analysis: the curves on CarRacing and highway, and the learner's return.

    :param found: the experiment's runs and their results
    :param context: what else the section reads
    """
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
    """A table of labelled conditions, with medians [95% CI] across seeds.

    Per task, it shows the final suboptimality, the expert samples to the task's target and the
    final collisions.

    :param rows_by_label: per condition, its runs and their results
    :param targets: per task, the suboptimality to reach
    """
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
    """Per task, HG-DAgger's median final suboptimality in the paper preset, without overrides.

    :param found: runs and their results
    """
    return {
        task: summarize([final(r, "suboptimality") for r in results]).median
        for (task, algorithm, preset, overrides), results in groups(
            found, "task", "algorithm", "preset", "overrides"
        ).items()
        if algorithm == "hg_dagger" and preset == "paper" and not overrides
    }


def labelled(rows: Sequence[tuple[str, RunSpec]], results: dict[str, Result]) -> dict[str, Found]:
    """The runs of labelled specs that are in the results, by label.

    :param rows: the labels and their specs
    :param results: the results by key
    """
    by_label: dict[str, Found] = defaultdict(list)
    for label, spec in rows:
        if spec.key in results:
            by_label[label].append((spec, results[spec.key]))
    return dict(by_label)


def section_inconsistency(found: Found, context: Context) -> list[str]:
    """The inconsistent expert: each gate setting's levels against Fig. 5's consistent runs.

    :param found: the experiment's runs and their results
    :param context: what else the section reads
    """
    by = groups(found, "overrides", "algorithm")
    panels = []
    rows = []
    for key, levels in ex.INCONSISTENCY.items():
        medians = {}
        for algorithm in ex.PAIR:
            values: list[float] = []
            medians[name_of(algorithm)] = values
            for level in (0, *levels):  # 0: the consistent expert
                results = by.get(((((key, level),) if level else ()), algorithm), [])
                sub = summarize([final(r, "suboptimality") for r in results])
                values.append(sub.median)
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
        panels.append((key.removeprefix("gate."), (0, *levels), medians))
    path = context.out / f"{context.stem}.png"
    levels_png(panels, path)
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
    """Appendix B: takeovers per iteration from the trap, and the learner alone at the end.

    :param found: the experiment's runs and their results
    :param context: what else the section reads
    """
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


def section_regularisation(found: Found, context: Context) -> list[str]:
    """The L2 penalty under the converged refit, per weight, task and algorithm.

    :param found: the experiment's runs and their results
    :param context: what else the section reads
    """
    return _grid_section(
        "The L2 weight against the paper preset's `l2=0` (target: HG-DAgger's median final suboptimality "
        "in the paper preset, where there is one):",
        ex.regularisation_runs(context.seeds),
        context,
    )


def section_ablations(found: Found, context: Context) -> list[str]:
    """One table per ablation factor (:data:`~sb3_eil.benchmark.experiments.ABLATIONS`).

    :param found: the experiment's runs and their results
    :param context: what else the section reads
    """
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
    """The EIL variants beyond the paper, against the paper preset's EIL and HG-DAgger.

    :param found: the experiment's runs and their results
    :param context: what else the section reads
    """
    return _grid_section(
        "EIL variants beyond the paper against the paper preset's EIL and HG-DAgger (target: HG-DAgger's "
        "median final suboptimality in the paper preset):",
        ex.beyond_runs(context.seeds),
        context,
    )


def _grid_section(intro: str, rows: list[tuple[str, RunSpec]], context: Context) -> list[str]:
    """An introduction, then the table of a labelled grid's results."""
    return [intro, "", *section_grid_table(labelled(rows, context.results), context.targets)]


#: Experiment -> its section's title and its writer.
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
    "quick": ("Quick: the tiny grid", section_conditions),  # per preset, Fig. 5's and Table 2's analyses
}
