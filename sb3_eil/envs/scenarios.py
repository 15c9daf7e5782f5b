"""Scenario geometry of the motion-primitive tasks, and the distance fields read at every step.

A scenario is plain data in metres: rectangles of free space (``free``) and of obstacles
(``obstacles``), and a reference path of waypoints (``path``; ``closed_path`` for a lap).
:class:`DrivingMap` rasterises it once into an occupancy grid and distance fields. The features
and the collision check look them up.

The first three scenarios follow the paper's Fig. 4 with 1.6 m wide corridors:

- a straight hallway;
- a sharp right turn whose reference path cuts the tip of the inner corner by 0.14 m (a pure
  path follower hits it);
- a rectangular lap with four such corners.

The fourth, the hard hallway, takes Fig. 4 literally: "the reference path may ... pass through
obstacles". Its path runs through the edge of one obstacle.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.ndimage import distance_transform_edt

#: A straight corridor, y in [-0.8, 0.8]; the 12 m reference path runs along its centre.
HALLWAY: dict[str, Any] = {
    "free": [[-1.0, -0.8, 16.5, 0.8]],
    "obstacles": [],
    "path": [[0.0, 0.0], [12.0, 0.0]],
    "closed_path": False,
}

#: A straight 2.4 m corridor (y in [-1.2, 1.2], room to pass an obstacle) with a 12.5 m reference path
#: along its centre that runs 0.15 m deep through the edge of one box, x in [7.0, 7.4], y in
#: [-0.15, 0.6]: about 63 steps of which the quarter that see the box are the key states (a
#: pure path follower hits it; the way round is the 1.05 m gap below it).
HALLWAY_HARD: dict[str, Any] = {
    "free": [[-1.0, -1.2, 16.5, 1.2]],
    "obstacles": [[7.0, -0.15, 7.4, 0.6]],
    "path": [[0.0, 0.0], [12.5, 0.0]],
    "closed_path": False,
}

#: A corridor along +x that turns right into one along -y; the inner corner's tip is at
#: (5.2, -0.8), and the 12 m reference path's diagonal x + y = 4.2 cuts through it.
RIGHT_TURN: dict[str, Any] = {
    "free": [[-1.0, -0.8, 6.8, 0.8], [5.2, -11.5, 6.8, 0.8]],
    "obstacles": [],
    "path": [[0.0, 0.0], [4.2, 0.0], [6.0, -1.8], [6.0, -7.0]],
    "closed_path": False,
}

#: A clockwise rectangular lap (centreline 7 m x 5 m) around an inner block; the 19.8 m
#: reference path cuts each of the four inner corners as the right turn does.
TRACK: dict[str, Any] = {
    "free": [[-0.8, -5.8, 7.8, 0.8]],
    "obstacles": [[0.8, -4.2, 6.2, -0.8]],
    "path": [
        [2.0, 0.0],
        [5.2, 0.0],
        [7.0, -1.8],
        [7.0, -3.2],
        [5.2, -5.0],
        [1.8, -5.0],
        [0.0, -3.2],
        [0.0, -1.8],
        [1.8, 0.0],
        [2.0, 0.0],
    ],
    "closed_path": True,
}


def polyline_distance(points: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
    """Euclidean distance from each point ``(..., 2)`` to the polyline through ``waypoints``."""
    start, end = waypoints[:-1], waypoints[1:]
    seg = end - start
    rel = points[..., None, :] - start
    t = np.clip(np.sum(rel * seg, axis=-1) / np.sum(seg * seg, axis=-1), 0.0, 1.0)
    return np.min(np.linalg.norm(rel - t[..., None] * seg, axis=-1), axis=-1)


def _inside(points: np.ndarray, rectangle: np.ndarray) -> np.ndarray:
    """Which points ``(..., 2)`` lie in the rectangle ``[x_min, y_min, x_max, y_max]``."""
    return np.all((points >= rectangle[:2]) & (points <= rectangle[2:]), axis=-1)


def resample(waypoints: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``spacing`` metres along a polyline, and their arc lengths."""
    seg_len = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    cumulative = np.concatenate([[0.0], np.cumsum(seg_len)])
    arc = np.linspace(0.0, cumulative[-1], max(2, int(np.ceil(cumulative[-1] / spacing)) + 1))
    points = np.stack([np.interp(arc, cumulative, waypoints[:, i]) for i in range(2)], axis=1)
    return points, arc


class DrivingMap:
    """A scenario rasterised: occupancy, wall clearance and distance to the reference path.

    Cells are ``resolution`` metres. Everything outside the ``free`` rectangles is wall, and the
    grid has a ``margin`` of wall around them. Lookups take the nearest cell; points off the grid
    read its border, which is wall.

    :param scenario: a dict with ``free``, ``obstacles``, ``path`` and ``closed_path``
    :param resolution: cell size (m)
    :param path_extension: how far an open path's distance field continues past its end (m),
        so that primitives looking beyond the goal are not pulled back to it
    :param margin: wall thickness around the free space (m)
    """

    def __init__(
        self, scenario: dict[str, Any], resolution: float = 0.05, path_extension: float = 0.0, margin: float = 0.5
    ) -> None:
        free = np.asarray(scenario["free"], dtype=np.float64).reshape(-1, 4)
        obstacles = np.asarray(scenario["obstacles"], dtype=np.float64).reshape(-1, 4)
        self.waypoints = np.asarray(scenario["path"], dtype=np.float64)
        if self.waypoints.ndim != 2 or self.waypoints.shape[0] < 2 or self.waypoints.shape[1] != 2:
            raise ValueError(f"path must be a list of at least two [x, y] waypoints, got {scenario['path']!r}")
        if np.any(np.all(np.diff(self.waypoints, axis=0) == 0, axis=1)):
            raise ValueError(f"path has repeated consecutive waypoints: {scenario['path']!r}")
        self.closed = bool(scenario["closed_path"])
        self.resolution = float(resolution)
        self.origin = free[:, :2].min(axis=0) - margin
        upper = free[:, 2:].max(axis=0) + margin
        self.shape = tuple(np.ceil((upper - self.origin) / resolution).astype(int)[::-1])  # (ny, nx)
        #: the grid's (x_min, x_max, y_min, y_max) in metres
        self.extent = (
            self.origin[0],
            self.origin[0] + self.shape[1] * resolution,
            self.origin[1],
            self.origin[1] + self.shape[0] * resolution,
        )

        ys, xs = np.indices(self.shape)
        centres = np.stack([xs, ys], axis=-1) * resolution + self.origin + resolution / 2
        self.free = np.zeros(self.shape, dtype=bool)
        for rectangle in free:
            self.free |= _inside(centres, rectangle)
        for rectangle in obstacles:
            self.free &= ~_inside(centres, rectangle)
        self.free[[0, -1], :] = False
        self.free[:, [0, -1]] = False
        #: distance from each cell centre to the nearest wall edge (m); 0 inside walls
        self.clearance = np.maximum(distance_transform_edt(self.free) * resolution - resolution / 2, 0.0)

        field_path = self.waypoints
        if not self.closed and path_extension > 0:
            direction = self.waypoints[-1] - self.waypoints[-2]
            beyond = self.waypoints[-1] + direction / np.linalg.norm(direction) * path_extension
            field_path = np.vstack([self.waypoints, beyond])
        #: distance from each cell centre to the (extended) reference path (m)
        self.path_distance = polyline_distance(centres, field_path)
        self.path_points, self.path_arc = resample(self.waypoints, resolution)
        self._upper = np.array([[self.shape[1] - 1], [self.shape[0] - 1]], dtype=np.float64)

    @property
    def path_length(self) -> float:
        return float(self.path_arc[-1])

    def cell_of(self, x: float, y: float) -> int:
        """Flat index of the cell holding the point ``(x, y)`` (clipped to the grid)."""
        ix = min(max(int((x - self.origin[0]) / self.resolution), 0), self.shape[1] - 1)
        iy = min(max(int((y - self.origin[1]) / self.resolution), 0), self.shape[0] - 1)
        return iy * self.shape[1] + ix

    def grid_transform(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(A, b)`` such that ``A @ p + b`` are the grid coordinates of car-frame points ``p``.

        One matrix product a step moves the primitives' states to the car's pose.

        :param pose: the car's ``(x, y, heading)``
        """
        x, y, heading = pose
        c, s = math.cos(heading) / self.resolution, math.sin(heading) / self.resolution
        offset = np.array([[(x - self.origin[0]) / self.resolution], [(y - self.origin[1]) / self.resolution]])
        return np.array([[c, -s], [s, c]]), offset

    def flat_index(self, grid_xy: np.ndarray) -> np.ndarray:
        """Flat cell indices of grid coordinates ``(2, n)`` (points off the grid read its border)."""
        ij = np.clip(grid_xy, 0.0, self._upper).astype(np.intp)
        return ij[1] * self.shape[1] + ij[0]
