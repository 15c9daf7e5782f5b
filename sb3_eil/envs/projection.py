"""Continuous controls onto the motion-primitive library (the paper's section 5.1).

A human or a scripted controller steers with a continuous angle, while the learner ranks the
library's discrete primitives. The paper projects each sequence of expert controls onto a
primitive: the one whose predicted states are nearest to the visited states, by the discrete
Fréchet distance ``F``::

    argmin_a F((s_t..s_t+N | u_t..u_t+N), (s_t..s_t+N | a))

:func:`project_to_primitive` is that argmin, over all primitives at once with shapely.
:func:`nearest_primitive` labels a step while its sequence is still open. A short segment cannot
tell the primitives' later controls apart. The wrapper breaks such ties toward holding the
expert's mean steering (:func:`hold_distances`).
"""

from __future__ import annotations

import numpy as np


def project_to_primitive(states: np.ndarray, primitive_states: np.ndarray, tie_break: np.ndarray | None = None) -> int:
    """The primitive whose predicted positions have the smallest discrete Fréchet distance to ``states``.

    Both curves are compared as given. So pass the primitives' predictions from the same start,
    over as many steps as were visited (the wrapper passes ``primitive_paths(start)[:, :len(states)]``).
    Over a short segment, primitives that differ only later are equally near, and ``tie_break``
    decides.

    :param states: the visited positions, shape ``(k, 2)`` with ``k >= 2`` (the start included)
    :param primitive_states: each primitive's predicted positions, shape ``(n_primitives, m, 2)``
        with ``m >= 2``
    :param tie_break: a second cost per primitive, shape ``(n_primitives,)``: among the equally
        near (within 1e-9 m), the least wins (e.g. :func:`hold_distances` of the expert's mean
        steering); without it, or on a tie of both, the lowest index
    :return: the index of the nearest primitive
    """
    visited = np.asarray(states, dtype=np.float64)
    predicted = np.asarray(primitive_states, dtype=np.float64)
    if visited.ndim != 2 or visited.shape[0] < 2 or visited.shape[1] != 2:
        raise ValueError(
            f"states has shape {visited.shape}: pass the visited positions as (k, 2) with k >= 2 "
            "(the segment's start and at least one state after it)"
        )
    if predicted.ndim != 3 or predicted.shape[0] < 1 or predicted.shape[1] < 2 or predicted.shape[2] != 2:
        raise ValueError(
            f"primitive_states has shape {predicted.shape}: pass each primitive's predicted positions as "
            "(n_primitives, m, 2) with m >= 2"
        )
    if not (np.isfinite(visited).all() and np.isfinite(predicted).all()):
        raise ValueError("states and primitive_states must be finite (no NaN or inf positions)")
    import shapely  # here, not at the top: 0.1 s of import that the wrapper's users without a continuous expert skip

    distances = shapely.frechet_distance(shapely.linestrings(visited), shapely.linestrings(predicted))
    nearest = np.flatnonzero(distances <= distances.min() + 1e-9)
    if tie_break is None or len(nearest) == 1:
        return int(nearest[0])
    second = np.asarray(tie_break, dtype=np.float64)
    if second.shape != distances.shape:
        raise ValueError(f"tie_break has shape {second.shape}: pass one cost per primitive, {distances.shape}")
    return int(nearest[np.argmin(second[nearest])])


def hold_distances(controls: np.ndarray, steering: float) -> np.ndarray:
    """Each primitive's distance to holding ``steering`` over its horizon: ``sum_k |controls[a, k] - steering|``.

    :param controls: the library's steering sequences, shape ``(n_primitives, H)`` (rad)
    :param steering: the continuous steering angle (rad)
    """
    return np.abs(np.asarray(controls, dtype=np.float64) - float(steering)).sum(axis=1)


def nearest_primitive(controls: np.ndarray, steering: float) -> int:
    """The primitive nearest to holding ``steering`` (least :func:`hold_distances`; the lowest index on a tie).

    It labels a step whose continuous control is not yet projected. It is also the discrete
    action of a continuous expert.

    :param controls: the library's steering sequences, shape ``(n_primitives, H)`` (rad)
    :param steering: the continuous steering angle (rad)
    """
    return int(np.argmin(hold_distances(controls, steering)))
