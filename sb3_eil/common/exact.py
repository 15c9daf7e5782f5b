"""The exact refit: the minimiser of eq. (14) on a linear head, as a linear program (HiGHS).

The loss is a weighted sum of hinges (:mod:`~sb3_eil.common.hinges`). HiGHS solves its dual, one
bounded variable per hinge and one equality row per weight::

    max d . mu  s.t.  C^T mu = 0,  0 <= mu <= w

The weights are the multipliers of the equality rows. A separable data set has a whole region of
minimisers, and the one of least L1 norm is returned. So the result depends neither on the order
of the rows nor on the starting weights. docs/algorithms.md ("The exact refit's argument") says why.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np
from scipy import sparse
from scipy.optimize import linprog

from sb3_eil.common.hinges import Hinges

#: the value of the tie-break solution may exceed the optimum by this much (relative, plus 1e-12)
VALUE_TOLERANCE = 1e-9
#: the L1 weight of the tie-break, relative to the smallest hinge weight; divided by 100 until
#: the tie-break keeps the optimal value (at most ``TIE_BREAK_TRIES`` times)
TIE_BREAK_EPS, TIE_BREAK_TRIES = 1e-3, 4


class ExactSolution(NamedTuple):
    """The optimum of eq. (14), and how it was found.

    :param value: the optimal value
    :param theta: the weights (least L1 norm among the minimisers)
    :param n_hinges: the hinges of the last program solved
    :param rounds: the rounds of constraint generation
    :param seconds: the time taken
    """

    value: float
    theta: np.ndarray
    n_hinges: int
    rounds: int
    seconds: float


def _dual(hinges: Hinges, n_params: int, eps: float | None) -> tuple[float, np.ndarray] | None:
    """Solve the dual of ``min L(theta)``, or of ``min L(theta) + eps |theta|_1``.

    The weights are scaled to a mean of 1, which leaves the minimiser as it is. ``eps`` and the row
    activities then sit well above HiGHS's absolute tolerances (1e-7).

    :param hinges: the loss
    :param n_params: the number of weights
    :param eps: the weight of the L1 term (``None``: none)
    :return: the optimal value and ``theta``, or ``None`` if HiGHS does not solve it
    """
    c, d, w = hinges
    scale = len(w) / float(w.sum())
    rows = sparse.csr_matrix(c.T)
    bounds = np.stack([np.zeros_like(w), w * scale], axis=1)
    if eps is None:
        result = linprog(-d, A_eq=rows, b_eq=np.zeros(n_params), bounds=bounds, method="highs")
    else:
        stacked = sparse.vstack([rows, -rows], format="csr")
        result = linprog(-d, A_ub=stacked, b_ub=np.full(2 * n_params, eps * scale), bounds=bounds, method="highs")
    if result.status != 0:
        return None
    if eps is None:
        theta = np.asarray(result.eqlin.marginals, dtype=np.float64)
    else:
        marginals = np.asarray(result.ineqlin.marginals, dtype=np.float64)
        theta = marginals[:n_params] - marginals[n_params:]
    return float(-result.fun) / scale, theta


def least_l1_minimiser(hinges: Hinges, n_params: int) -> tuple[float, np.ndarray]:
    """The optimal value of ``L`` and its minimiser of least L1 norm.

    Equal hinges are merged and sorted first, so the rows' order does not matter. The tie-break
    minimises ``L(theta) + eps |theta|_1``, and ``eps`` shrinks until the value is the first
    solve's. After :data:`TIE_BREAK_TRIES` tries the plain minimiser is returned.

    :param hinges: the loss
    :param n_params: the number of weights
    """
    hinges = hinges.merged()
    if len(hinges.w) == 0:  # every theta is optimal: the least L1 norm is 0
        return 0.0, np.zeros(n_params)
    optimum = _dual(hinges, n_params, None)
    if optimum is None:
        raise RuntimeError("HiGHS did not solve the exact refit's linear program (numerical trouble)")
    value, theta = optimum
    eps = TIE_BREAK_EPS * float(hinges.w.min())
    for _ in range(TIE_BREAK_TRIES):
        tie_break = _dual(hinges, n_params, eps)
        if tie_break is not None and hinges.value(tie_break[1]) <= value * (1 + VALUE_TOLERANCE) + 1e-12:
            return value, tie_break[1]
        eps /= 100
    return value, theta


def solve(hinges: Hinges, n_params: int, start: np.ndarray | None = None, near: float = 1.0) -> ExactSolution:
    """The minimiser of least L1 norm of ``L``, in one program or by constraint generation.

    From ``start``, it solves the program on the hinges near their kink. It then adds every hinge
    active at the solution, until none outside is. The hinges left out are inactive at the
    solution, so it minimises the whole loss.

    :param hinges: the loss
    :param n_params: the number of weights
    :param start: the weights whose near-active hinges (``c . theta + d > -near``) start the working
        set (``None``: one program on every hinge)
    :param near: how far below its kink a hinge still joins the working set
    """
    started = time.perf_counter()
    if start is None:
        value, theta = least_l1_minimiser(hinges, n_params)
        return ExactSolution(value, theta, len(hinges.w), 1, time.perf_counter() - started)
    working = hinges.c @ start + hinges.d > -near
    rounds = 0
    while True:
        rounds += 1
        value, theta = least_l1_minimiser(hinges.select(working), n_params)
        z = hinges.c @ theta + hinges.d
        if not np.any((z > 0) & ~working):
            return ExactSolution(value, theta, int(working.sum()), rounds, time.perf_counter() - started)
        working |= z > -near
