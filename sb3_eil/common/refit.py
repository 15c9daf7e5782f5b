"""The refit of Algorithm 1 (Follow-the-Leader): minimise eq. (14) on the aggregated rows.

- :func:`lbfgs_refit`: L-BFGS on the smoothed hinges of a linear head (:mod:`~sb3_eil.common.hinges`);
- :func:`epoch_refit`: passes of minibatches until the full-data loss stops improving, for any head;
- :func:`minibatch_refit`: a fixed number of optimizer steps on minibatches.

The exact refit, a linear program, is in :mod:`~sb3_eil.common.exact`. docs/algorithms.md ("The
refit") says which refit runs when, and why.
"""

from __future__ import annotations

import copy
import functools
import itertools
from collections.abc import Callable, Iterable, Iterator

import numpy as np
import torch as th
from scipy.optimize import minimize
from threadpoolctl import ThreadpoolController

from sb3_eil.common.buffers import InterventionSamples
from sb3_eil.common.hinges import Hinges

#: L-BFGS stops when a step lowers the loss by less than this, relative to the loss (absolute below 1)
LBFGS_TOLERANCE = 1e-9
#: the widths of the smoothed hinge, in margins: from wide (a quadratic model that sees far) to a
#: millionth (within a millionth of a margin per hinge of the hinge itself)
SMOOTHING = (1.0, 1e-2, 1e-4, 1e-6)
#: an epoch refit divides the learning rate by ``1 / EPOCH_LR_FACTOR`` after two passes that lower
#: the best loss by less than ``EPOCH_TOLERANCE`` (relative), and stops at the ``EPOCH_CUTS``-th cut
EPOCH_TOLERANCE, EPOCH_LR_FACTOR, EPOCH_CUTS = 1e-3, 0.2, 2

#: a batch's loss: ``(rows, scale) -> loss`` (``scale``: rows in the data / rows in the batch)
BatchLoss = Callable[[InterventionSamples, float], th.Tensor]


@functools.cache
def blas_threads() -> ThreadpoolController:
    """The loaded BLAS libraries (torch's and scipy's), found once: a scan per refit costs ~2 ms."""
    return ThreadpoolController()


def smoothed_loss(theta: np.ndarray, hinges: Hinges, width: float, l2: float = 0.0) -> tuple[float, np.ndarray]:
    """The hinges smoothed over ``width``, plus ``l2 |theta|^2``, and its gradient.

    A smoothed hinge is Huber's function of the hinge's argument ``z``: ``z^2 / 2 width`` up to
    ``width``, then ``z - width / 2``.

    :param theta: the weights
    :param hinges: the loss
    :param width: the width of the quadratic part
    :param l2: the L2 penalty's weight
    """
    z = hinges.c @ theta + hinges.d
    inside = np.clip(z, 0.0, width)
    value = (hinges.w @ (inside * inside)) / (2 * width) + hinges.w @ np.maximum(z - width, 0.0)
    gradient = hinges.c.T @ (hinges.w * inside / width)
    if l2:
        value += l2 * float(theta @ theta)
        gradient = gradient + 2 * l2 * theta
    return float(value), np.asarray(gradient)


def lbfgs_refit(
    hinges: Hinges,
    theta: np.ndarray,
    max_evaluations: int,
    margin: float = 1.0,
    l2: float = 0.0,
    tolerance: float = LBFGS_TOLERANCE,
) -> tuple[np.ndarray, int]:
    """Minimise ``L`` plus ``l2 |theta|^2`` from ``theta``, with scipy's L-BFGS-B.

    A quasi-Newton method stalls at the kinks of a hinge. So the stages smooth the hinges
    (:func:`smoothed_loss`) over the widths of :data:`SMOOTHING`, from wide to narrow. Each stage
    starts where the last ended. Only the hinges within a margin of their kink take part. When
    the solution activates any other, it joins and the stages run again.

    :param hinges: the loss
    :param theta: the starting weights
    :param max_evaluations: the most loss evaluations, all stages together
    :param margin: the hinge margin (the unit of the widths; 1 when it is 0)
    :param l2: the L2 penalty's weight
    :param tolerance: scipy's ``ftol``: the relative decrease of the loss at which a stage stops
    :return: the weights and the number of loss evaluations
    """
    unit = margin if margin > 0 else 1.0
    theta = np.asarray(theta, dtype=np.float64)
    evaluations = 0
    with blas_threads().limit(limits=1, user_api="blas"):  # BLAS threads cost more than they give here
        working = hinges.c @ theta + hinges.d > -unit
        while evaluations < max_evaluations:
            part = hinges.select(working)
            for width in SMOOTHING:
                if evaluations >= max_evaluations:
                    break
                result = minimize(
                    smoothed_loss,
                    theta,
                    args=(part, width * unit, l2),
                    jac=True,
                    method="L-BFGS-B",
                    options={"maxfun": max_evaluations - evaluations, "ftol": tolerance, "gtol": 0.0},
                )
                theta, evaluations = result.x, evaluations + int(result.nfev)
            z = hinges.c @ theta + hinges.d
            if not np.any((z > 0) & ~working):
                break
            working |= z > -unit
    return theta, evaluations


def minibatch_refit(
    optimizer: th.optim.Optimizer, batches: Iterable[tuple[InterventionSamples, float]], batch_loss: BatchLoss
) -> int:
    """One optimizer step per minibatch of ``batches``.

    :param optimizer: the policy's optimizer
    :param batches: ``(batch, scale)`` pairs
    :param batch_loss: the loss of a minibatch
    :return: the number of steps taken
    """
    steps = 0
    for batch, scale in batches:
        loss = batch_loss(batch, scale)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        steps += 1
        del batch, loss  # one minibatch in memory at a time
    return steps


def epoch_refit(
    module: th.nn.Module,
    optimizer: th.optim.Optimizer,
    epoch: Callable[[], Iterator[tuple[InterventionSamples, float]]],
    batch_loss: BatchLoss,
    full_loss: Callable[[], float],
    max_steps: int,
    tolerance: float = EPOCH_TOLERANCE,
) -> tuple[int, int]:
    """Passes of shuffled minibatches until the full-data loss stops improving.

    Minibatch steps are noisy, so a plateau cuts the learning rate (torch's ``ReduceLROnPlateau``).
    Two passes in a row that do not lower the best loss by ``tolerance`` divide the rate by 5. The
    refit ends at the second cut. The weights of the best pass (or the starting ones) are kept, and
    the rate is put back.

    :param module: the policy whose ``state_dict`` is kept at the best pass
    :param optimizer: the policy's optimizer
    :param epoch: one pass over the rows, as ``(batch, scale)`` pairs
    :param batch_loss: the loss of a minibatch
    :param full_loss: the objective on all rows (the regulariser included)
    :param max_steps: the most optimizer steps of the refit
    :param tolerance: the relative improvement of the best loss that counts
    :return: the optimizer steps and the passes
    """
    rates = [group["lr"] for group in optimizer.param_groups]
    plateau = th.optim.lr_scheduler.ReduceLROnPlateau(
        optimizer, factor=EPOCH_LR_FACTOR, patience=1, threshold=tolerance
    )
    best, best_state = full_loss(), copy.deepcopy(module.state_dict())
    steps = passes = 0
    while steps < max_steps and optimizer.param_groups[0]["lr"] > rates[0] * EPOCH_LR_FACTOR**EPOCH_CUTS * 1.001:
        steps += minibatch_refit(optimizer, itertools.islice(epoch(), max_steps - steps), batch_loss)
        passes += 1
        loss = full_loss()
        if loss < best:
            best, best_state = loss, copy.deepcopy(module.state_dict())
        plateau.step(loss)
    module.load_state_dict(best_state)
    for group, rate in zip(optimizer.param_groups, rates, strict=True):
        group["lr"] = rate
    return steps, passes
