"""The report's statistics: medians across seeds, their intervals, and what each run gives.

The interval is a 95% bootstrap interval of the median (``scipy.stats.bootstrap``, percentile
method, 2,000 resamples, a fixed generator). For "samples until ...", a seed that never got
there counts as infinitely many samples. The median then reads "n.r." (not reached) when half
the seeds or more did not get there. An interval bound that depends on such a seed is "n.r." too.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

Result = dict[str, Any]
#: Resamples and seed of every bootstrap.
N_RESAMPLES, BOOTSTRAP_SEED = 2_000, 0
#: Stands for "not reached" inside a bootstrap (far above any sample count).
_NOT_REACHED = 1e15


@dataclass(frozen=True)
class Summary:
    """The median of some seeds' values and its 95% bootstrap interval.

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
        """``median [low, high]``, then ``(reached/n)`` when some seeds did not reach.

        :param digits: significant digits
        :param count: show ``(reached/n)`` always
        """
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
    """The :class:`Summary` of one value per seed.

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


def records(result: Result) -> list[dict[str, Any]]:
    """The records of a run that have a validation suboptimality, the initial weights first.

    :param result: a run's result
    """
    return [r for r in result["records"] if r["suboptimality"] is not None]


def first_reach(result: Result, target: float, x: str = "expert_samples") -> float | None:
    """The samples at the first iterate whose suboptimality is at most ``target``.

    :param result: a run's result
    :param target: the suboptimality to reach
    :param x: the sample count (``expert_samples`` or ``total_samples``)
    :return: the count, or ``None`` when no iterate reached the target
    """
    return next((float(r[x]) for r in records(result) if r["suboptimality"] <= target), None)


def normalised_area(result: Result, x: str, x_max: float) -> float:
    """The mean suboptimality over the first ``x_max`` samples.

    It is the area under the step curve from 0 to ``x_max``, divided by ``x_max``. Each
    iterate's suboptimality holds from the samples it was fitted on until the next iterate's.

    :param result: a run's result
    :param x: the sample count (``expert_samples`` or ``total_samples``)
    :param x_max: where the area ends
    """
    if x_max <= 0:
        return math.nan
    points = [(float(r[x]), float(r["suboptimality"])) for r in records(result)]
    area = 0.0
    for (x0, y), (x1, _) in zip(points, [*points[1:], (math.inf, 0.0)], strict=True):
        area += y * max(0.0, min(x1, x_max) - min(x0, x_max))
    return area / x_max


def first_zero_collisions(result: Result, x: str = "expert_samples") -> float | None:
    """The samples at the first evaluated iterate whose learner alone never collided.

    :param result: a run's result
    :param x: the sample count (``expert_samples`` or ``total_samples``)
    """
    return next((float(r[x]) for r in result["records"] if r["collisions"] == 0), None)


def takeovers_after_demonstration(result: Result) -> float:
    """The takeovers of every iteration after the demonstration, summed.

    :param result: a run's result
    """
    return float(sum(r["takeovers"] or 0 for r in result["records"] if r["iteration"] >= 1 and not r["demonstration"]))


def final(result: Result, name: str) -> float | None:
    """A figure of the returned policy (``result["final"]``).

    :param result: a run's result
    :param name: the figure
    """
    value = result["final"].get(name)
    return None if value is None else float(value)


def median_curve(results: Sequence[Result], x: str, y: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per iteration, the median across seeds of ``x`` and of ``y``, and ``y``'s 95% interval.

    :param results: one result per seed
    :param x: the sample count
    :param y: the record's figure
    :return: ``x``, ``y``, and the interval's low and high bounds
    """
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
