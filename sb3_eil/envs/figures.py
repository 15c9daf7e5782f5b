"""The driving tasks' scene for figures: free space, obstacles and reference path, from an env's ``config``.

It draws with matplotlib's object API: no pyplot state, so headless and thread-safe. It reads
the driving tasks' geometry keys: ``free`` and ``obstacles`` (rectangles ``x0, y0, x1, y1``) and
``path``. A config without ``free`` (another env's) gets plain axes.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

#: The colour of what is not free space (walls, obstacles).
WALL = "0.55"


def draw_scene(ax: Axes, config: dict[str, Any]) -> None:
    """Draw a driving task's free space, obstacles and reference path (its ``config``) on ``ax``.

    :param ax: a matplotlib axes
    :param config: the env's ``config``; drawn only if it has the driving tasks' ``free`` key
    """
    if "free" not in config:
        return
    ax.set_facecolor(WALL)
    for x0, y0, x1, y1 in config["free"]:
        ax.add_patch(_rectangle(x0, y0, x1, y1, "white"))
    for x0, y0, x1, y1 in config.get("obstacles", []):
        ax.add_patch(_rectangle(x0, y0, x1, y1, WALL))
    path = np.asarray(config.get("path", []), dtype=float)
    if len(path):
        ax.plot(path[:, 0], path[:, 1], linestyle="--", color="0.35", linewidth=0.8, label="reference path")


def _rectangle(x0: float, y0: float, x1: float, y1: float, colour: str) -> Rectangle:
    return Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=colour, edgecolor="none", zorder=0)


def scene_axes(title: str, config: dict[str, Any] | None) -> tuple[Figure, Axes]:
    """A figure with one axes in metres, sized to the driving scene and with the scene drawn.

    A ``config`` without a scene gets 6 x 4.5 inches, for the caller to autoscale.

    :param title: the axes' title
    :param config: the env's ``config`` (or ``None``)
    """
    size = (6.0, 4.5)
    free = np.asarray(config.get("free", []), dtype=float) if config else np.empty((0, 4))
    if len(free):
        width, height = free[:, 2].max() - free[:, 0].min(), free[:, 3].max() - free[:, 1].min()
        size = (8.0, float(np.clip(8.0 * height / width + 1.2, 2.5, 8.0)))
    figure = Figure(figsize=size, dpi=100)
    ax = figure.add_subplot()
    if config:
        draw_scene(ax, config)
    if len(free):
        ax.set_xlim(free[:, 0].min() - 0.3, free[:, 2].max() + 0.3)
        ax.set_ylim(free[:, 1].min() - 0.3, free[:, 3].max() + 0.3)
    ax.set_aspect("equal", adjustable="box" if len(free) else "datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    figure.tight_layout()
    return figure, ax
