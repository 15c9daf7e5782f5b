"""The car model and its motion-primitive library (the paper's MuSHR MPC, section 5.1).

The car is a kinematic bicycle at constant speed, controlled by its steering angle. A motion
primitive is a sequence of ``H`` steering controls and the states they predict in the car's
frame. The controller executes the first control of the chosen primitive and re-plans at the
next step (receding horizon).

The library is chosen by dispersion, as MuSHR's planner does. The mother set holds two-segment
sequences: steer ``phi_1`` for ``switch_step`` steps, then ``phi_2`` until the horizon. Each
angle is one of ``n_levels`` evenly spaced in ``[-max_steering, max_steering]``. Greedy
farthest-point sampling thins the set, starting from the straight primitive. Its metric is the
mean distance between two primitives' predicted positions. The chosen primitives are sorted by
``(phi_1, phi_2)``: index 0 is the hardest right turn, the last the hardest left.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def bicycle_step(
    pose: np.ndarray, steering: np.ndarray | float, speed: float, wheelbase: float, dt: float
) -> np.ndarray:
    """Advance poses ``(..., 3)`` of ``(x, y, heading)`` by ``dt`` at constant speed and steering.

    The arc is integrated exactly, so a primitive's predicted states and the executed steps
    agree to rounding.

    :param pose: poses, the last axis ``(x, y, heading)``
    :param steering: steering angles (rad), broadcast against ``pose[..., 0]``
    :param speed: forward speed (m/s)
    :param wheelbase: distance between the axles (m)
    :param dt: time step (s)
    """
    x, y, heading = pose[..., 0], pose[..., 1], pose[..., 2]
    yaw_rate = speed * np.tan(steering) / wheelbase
    new_heading = heading + yaw_rate * dt
    straight = np.abs(yaw_rate) < 1e-9
    safe_rate = np.where(straight, 1.0, yaw_rate)
    dx = np.where(straight, speed * dt * np.cos(heading), speed / safe_rate * (np.sin(new_heading) - np.sin(heading)))
    dy = np.where(straight, speed * dt * np.sin(heading), speed / safe_rate * (np.cos(heading) - np.cos(new_heading)))
    return np.stack([x + dx, y + dy, new_heading], axis=-1)


def rollout(controls: np.ndarray, speed: float, wheelbase: float, dt: float) -> np.ndarray:
    """Predicted states ``(n, H, 3)`` of steering sequences ``(n, H)`` from the origin, heading 0.

    :param controls: steering angles (rad), one row per sequence
    :param speed: forward speed (m/s)
    :param wheelbase: distance between the axles (m)
    :param dt: time step (s)
    """
    pose = np.zeros((controls.shape[0], 3))
    states = np.empty((*controls.shape, 3))
    for k in range(controls.shape[1]):
        pose = bicycle_step(pose, controls[:, k], speed, wheelbase, dt)
        states[:, k] = pose
    return states


@dataclass(frozen=True)
class PrimitiveLibrary:
    """A motion-primitive library in the car's frame.

    :param controls: steering sequences, shape ``(n_primitives, H)`` (rad)
    :param states: predicted ``(x, y, heading)`` after each control, shape ``(n_primitives, H, 3)``
    :param max_steering: the steering limit the controls are bounded by (rad)
    """

    controls: np.ndarray
    states: np.ndarray
    max_steering: float

    @property
    def n_primitives(self) -> int:
        return self.controls.shape[0]

    @property
    def horizon(self) -> int:
        return self.controls.shape[1]

    def curvature(self) -> np.ndarray:
        """Mean absolute curvature from each predicted state to the next, over the horizon.

        Normalised by the curvature at full steering, so in ``[0, 1]``; shape ``(n_primitives,)``.
        """
        return np.mean(np.abs(np.tan(self.controls)), axis=1) / np.tan(self.max_steering)


def build_library(
    n_primitives: int = 64,
    horizon: int = 15,
    switch_step: int = 5,
    n_levels: int = 9,
    max_steering: float = 0.34,
    speed: float = 1.0,
    wheelbase: float = 0.33,
    dt: float = 0.2,
) -> PrimitiveLibrary:
    """The dispersion-chosen library of two-segment steering sequences (see the module docstring).

    :param n_primitives: library size (at most ``n_levels ** 2``)
    :param horizon: controls per primitive, ``H``
    :param switch_step: steps of the first steering segment
    :param n_levels: steering angles per segment in the mother set (odd, so that 0 is one)
    :param max_steering: steering limit (rad)
    :param speed: forward speed (m/s)
    :param wheelbase: distance between the axles (m)
    :param dt: time step (s)
    """
    if n_levels % 2 == 0:
        raise ValueError(f"n_levels={n_levels} must be odd so that driving straight is in the mother set")
    if not 1 <= n_primitives <= n_levels**2:
        raise ValueError(f"n_primitives={n_primitives} must be in [1, n_levels**2 = {n_levels**2}]")
    if not 0 < switch_step <= horizon:
        raise ValueError(f"switch_step={switch_step} must be in [1, horizon={horizon}]")
    levels = np.linspace(-max_steering, max_steering, n_levels)
    levels[n_levels // 2] = 0.0
    first, second = np.meshgrid(levels, levels, indexing="ij")
    pairs = np.stack([first.ravel(), second.ravel()], axis=1)
    mother = np.repeat(pairs, [switch_step, horizon - switch_step], axis=1)
    positions = rollout(mother, speed, wheelbase, dt)[..., :2]

    straight = (n_levels // 2) * n_levels + n_levels // 2
    chosen = [straight]
    gap = np.linalg.norm(positions - positions[chosen[0]], axis=-1).mean(axis=1)
    while len(chosen) < n_primitives:
        best = int(np.argmax(gap))
        chosen.append(best)
        gap = np.minimum(gap, np.linalg.norm(positions - positions[best], axis=-1).mean(axis=1))
    chosen.sort()  # the mother set is ordered by (phi_1, phi_2)
    controls = mother[chosen]
    return PrimitiveLibrary(
        controls=controls, states=rollout(controls, speed, wheelbase, dt), max_steering=max_steering
    )
