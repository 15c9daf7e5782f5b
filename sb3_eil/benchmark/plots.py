"""The report's plots, each written as a PNG file."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from matplotlib.figure import Figure

from sb3_eil.benchmark.stats import Result, median_curve


def curves_png(
    panels: Sequence[tuple[str, dict[str, list[Result]]]], path: Path, y: str = "suboptimality", y_label: str = ""
) -> str:
    """Learning curves: one row of panels per task, one line per algorithm.

    The left panel is against expert samples, the right one against total samples. A line is
    the median across seeds, iteration by iteration, with its 95% band.

    :param panels: per task, its title and the results of each algorithm
    :param path: the PNG file
    :param y: the record's figure to plot
    :param y_label: the y axis's label (default: ``y``)
    :return: the markdown line that shows the plot
    """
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


def sweep_png(sweep: Sequence[float], medians: Mapping[str, Sequence[Sequence[float]]], path: Path) -> None:
    """Fig. 6: the final suboptimality and the expert samples across B_E, one line per algorithm.

    :param sweep: the B_E values
    :param medians: per algorithm, the medians of each panel's figure at each B_E
    :param path: the PNG file
    """
    figure = Figure(figsize=(10, 3.6), layout="constrained")
    axes = figure.subplots(1, 2)
    for name, panels in medians.items():
        for ax, values in zip(axes, panels, strict=True):
            ax.plot(sweep, values, marker="o", label=name)
    for ax, label in zip(axes, ("final suboptimality", "expert samples"), strict=True):
        ax.set_xlabel("B_E (-1 aggressive, +1 passive)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend()
    axes[0].set_yscale("symlog", linthresh=1e-3)
    figure.savefig(path, dpi=110)


def levels_png(panels: Sequence[tuple[str, Sequence[float], Mapping[str, Sequence[float]]]], path: Path) -> None:
    """The final suboptimality across the levels of each gate setting, one line per algorithm.

    :param panels: per gate setting, its title, its levels and each algorithm's medians
    :param path: the PNG file
    """
    figure = Figure(figsize=(12, 3.2), layout="constrained")
    axes = figure.subplots(1, len(panels), squeeze=False)[0]
    for ax, (title, levels, medians) in zip(axes, panels, strict=True):
        for name, values in medians.items():
            ax.plot(levels, values, marker="o", label=name)
        ax.set_title(title)
        ax.set_xlabel("level")
        ax.set_ylabel("final suboptimality")
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.grid(alpha=0.3)
        ax.legend()
    figure.savefig(path, dpi=110)
