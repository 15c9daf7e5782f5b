"""Episode labels of the paper's section 4.1 (Fig. 3), as pure functions.

An episode is a sequence of control flags: ``intervened[t]`` says the expert's action ran at
step ``t``. Each step gets bit flags:

- ``GOOD``: a learner step the expert let pass (eq. 4), constraint ``Q(s, a) <= B``;
- ``BAD``: one of the last ``alpha_l`` learner steps before a takeover, or of the first
  ``alpha_e`` expert steps (eq. 5), constraint ``Q(s, a) > B``;
- ``INTERVENTION``: every expert step (eq. 6), constraint ``Q(s, a_E) < Q(s, a')``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from numbers import Integral
from typing import cast

import numpy as np

from sb3_eil.common import checks

GOOD = np.uint8(1)
BAD = np.uint8(2)
INTERVENTION = np.uint8(4)
#: the labels by name, for messages
LABEL_NAMES = {"GOOD": GOOD, "BAD": BAD, "INTERVENTION": INTERVENTION}

Alpha = int | float


def check_alpha(alpha: Alpha, name: str = "alpha") -> Alpha:
    """Validate an ``alpha``: an ``int >= 0`` counts steps, a ``float`` in ``[0, 1]`` is a fraction.

    It is the rule of :func:`sb3_eil.common.checks.alpha`, which the YAML reader applies too.

    :param alpha: the value to check
    :param name: its name in the error message
    :return: ``alpha`` unchanged
    :raises TypeError: not a number
    :raises ValueError: a negative int, or a float outside ``[0, 1]``
    """
    return cast(Alpha, checks.alpha(name, alpha))


def alpha_steps(alpha: Alpha, segment_length: int) -> int:
    """How many steps of a segment of ``segment_length`` steps ``alpha`` covers.

    An int is a step count (capped at the segment); a float is a fraction, rounded up.
    """
    if isinstance(alpha, Integral):
        return min(int(alpha), segment_length)
    # The tolerance keeps 0.1 * 30 = 3.0000000000000004 at 3 steps.
    return min(math.ceil(float(alpha) * segment_length - 1e-9), segment_length)


def segments(intervened: np.ndarray) -> list[tuple[int, int, bool]]:
    """Split control flags into maximal runs ``(start, stop, expert_in_control)``."""
    n = len(intervened)
    if n == 0:
        return []
    change = np.flatnonzero(intervened[1:] != intervened[:-1]) + 1
    bounds = np.concatenate(([0], change, [n]))
    return [(int(a), int(b), bool(intervened[a])) for a, b in itertools.pairwise(bounds)]


def label_episode(
    intervened: Sequence[bool] | np.ndarray,
    alpha_l: Alpha = 15,
    alpha_e: Alpha = 0,
    failed: bool = False,
) -> np.ndarray:
    """Label one episode's steps with ``GOOD | BAD | INTERVENTION`` bit flags.

    :param intervened: per step, whether the expert's action was executed
    :param alpha_l: learner steps before each takeover labelled BAD (int: steps, float in [0, 1]:
        fraction of that learner segment, rounded up). A learner segment shorter than this
        before a takeover is all BAD.
    :param alpha_e: first expert steps of each takeover also labelled BAD (same convention)
    :param failed: the episode ended in a failure (a termination that is not a success): its
        final learner segment then gets its last ``alpha_l`` steps BAD, as if the expert had
        taken over; otherwise a learner segment that ends the episode is all GOOD
    :return: ``np.ndarray`` of ``uint8`` flags, one per step
    """
    check_alpha(alpha_l, "alpha_l")
    check_alpha(alpha_e, "alpha_e")
    flags = np.asarray(intervened, dtype=bool)
    if flags.ndim != 1:
        raise ValueError(f"intervened must be one flag per step (1-D), got shape {flags.shape}")
    labels = np.zeros(len(flags), dtype=np.uint8)
    runs = segments(flags)
    for i, (start, stop, expert) in enumerate(runs):
        length = stop - start
        if expert:
            labels[start:stop] = INTERVENTION
            labels[start : start + alpha_steps(alpha_e, length)] |= BAD
            continue
        labels[start:stop] = GOOD
        ends_episode = i == len(runs) - 1
        if ends_episode and not failed:
            continue
        n_bad = alpha_steps(alpha_l, length)
        labels[stop - n_bad : stop] = BAD
    return labels


def label_all(n_steps: int) -> np.ndarray:
    """Labels for an episode in which the expert labelled every step (DAgger, BC)."""
    return np.full(n_steps, INTERVENTION, dtype=np.uint8)


def settled_steps(intervened: Sequence[bool] | np.ndarray, alpha_l: Alpha = 15, alpha_e: Alpha = 0) -> int:
    """How many leading steps of an *open* episode have labels that later steps cannot change.

    It lets data be aggregated while an episode still runs (the fully online setting). The last
    ``alpha_l`` learner steps may still turn BAD if the expert takes over. A fractional alpha
    depends on the final segment's length. A takeover shorter than ``alpha_e`` may still gain
    BAD steps.
    """
    runs = segments(np.asarray(intervened, dtype=bool))
    if not runs:
        return 0
    start, stop, expert = runs[-1]
    if expert:
        final = alpha_e == 0 or (isinstance(alpha_e, Integral) and stop - start >= alpha_e)
        return stop if final else start
    return max(start, stop - int(alpha_l)) if isinstance(alpha_l, Integral) else start
