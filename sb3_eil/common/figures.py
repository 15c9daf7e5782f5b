"""The learner's trajectories as figures, over the driving scene where the env has one.

:func:`label_figure` draws closed episodes coloured by label (the paper's Fig. 3).
:func:`rollout_figure` draws rollouts of the policy alone (Fig. 7). The scene comes from the task
(:mod:`sb3_eil.envs.figures`). The figures are matplotlib ``Figure`` objects, with no pyplot
state. The callbacks of :mod:`sb3_eil.common.callbacks` record them for TensorBoard.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from sb3_eil.common.evaluation import model_policy, run_episodes
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION
from sb3_eil.envs.figures import scene_axes

#: How a step's label bits are drawn, checked in this order (a step can be BAD and INTERVENTION:
#: the first ``alpha_e`` expert steps of a takeover). Steps labelled 0 are not trained on
#: (HG-DAgger discards the learner's steps).
LABEL_STYLES: tuple[tuple[str, int | np.uint8, str], ...] = (
    ("BAD + INTERVENTION", BAD | INTERVENTION, "tab:purple"),
    ("BAD", BAD, "tab:red"),
    ("INTERVENTION", INTERVENTION, "tab:orange"),
    ("GOOD", GOOD, "tab:green"),
    ("not used", 0, "tab:gray"),
)


def label_style(label: int) -> tuple[str, str]:
    """The legend name and colour of a step's label bits (see :data:`LABEL_STYLES`).

    :param label: the step's label bits
    """
    for name, bits, colour in LABEL_STYLES[:-1]:
        if (label & bits) == bits:
            return name, colour
    name, _, colour = LABEL_STYLES[-1]
    return name, colour


def label_figure(episodes: Sequence[Any], title: str, config: dict[str, Any] | None = None) -> Figure:
    """The paths of closed episodes coloured by label (Fig. 3).

    The segment from ``s_t`` to ``s_{t+1}`` has step ``t``'s colour. The first step is not drawn:
    the step infos do not hold the reset pose. A cross marks an episode that ended in a failure.

    :param episodes: :class:`~sb3_eil.common.episodes.ClosedEpisode` objects with ``pose`` infos
    :param title: the figure title
    :param config: the env's ``config``, to draw the scene
    """
    figure, ax = scene_axes(title, config)
    seen: dict[str, str] = {}
    for episode in episodes:
        poses = np.array([info["pose"][:2] for info in episode.infos], dtype=float)
        styles = [label_style(int(label)) for label in episode.labels[1:]]
        segments = np.stack([poses[:-1], poses[1:]], axis=1)
        ax.add_collection(LineCollection(list(segments), colors=[colour for _, colour in styles], linewidths=2.5))
        seen.update(styles)
        if episode.failed:
            ax.plot(*poses[-1], marker="x", color="black", markersize=8)
    if config is None or "free" not in config:
        ax.autoscale_view()
    handles = [Line2D([], [], color=colour, linewidth=2.5, label=name) for name, colour in seen.items()]
    if any(episode.failed for episode in episodes):
        handles.append(Line2D([], [], color="black", marker="x", linestyle="none", label="failure"))
    ax.legend(handles=handles, loc="best", fontsize="small")
    return figure


@dataclasses.dataclass
class Rollout:
    """One episode of the learner alone: its poses from the reset, its would-be takeovers, its end.

    :param poses: ``(T + 1, 2)`` positions
    :param would_intervene: ``(T,)`` whether the expert would have been in control at each step
    :param failed: the episode terminated without success
    """

    poses: np.ndarray
    would_intervene: np.ndarray
    failed: bool


def rollout_poses(model: Any, env: gym.Env, n_episodes: int, seed: int) -> list[Rollout]:
    """Run ``model`` alone for ``n_episodes`` seeded episodes and record where it drove.

    :param model: anything with ``predict(obs, deterministic=True, action_masks=...)``
    :param env: an env whose infos carry ``pose`` (an ``InterventionWrapper`` in monitor mode
        also tells where the expert would have taken over)
    :param n_episodes: episodes; episode ``k`` is reset with ``seed + k``
    :param seed: first seed
    """
    return [
        Rollout(
            np.asarray([e.reset_info["pose"][:2]] + [info["pose"][:2] for info in e.infos], dtype=float),
            np.asarray([bool(info.get("would_intervene", False)) for info in e.infos], dtype=bool),
            e.failed,
        )
        for e in run_episodes(env, model_policy(model), range(seed, seed + n_episodes))
    ]


def rollout_figure(rollouts: Sequence[Rollout], title: str, config: dict[str, Any] | None = None) -> Figure:
    """The learner's paths (Fig. 7), orange where the expert would have taken over.

    :param rollouts: from :func:`rollout_poses`
    :param title: the figure title
    :param config: the env's ``config``, to draw the scene
    """
    figure, ax = scene_axes(title, config)
    for rollout in rollouts:
        segments = np.stack([rollout.poses[:-1], rollout.poses[1:]], axis=1)
        colours = np.where(rollout.would_intervene, "tab:orange", "tab:blue")
        ax.add_collection(LineCollection(list(segments), colors=list(colours), linewidths=2.0))
        ax.plot(*rollout.poses[0], marker="o", color="tab:blue", markersize=4)
        end = ("x", "black") if rollout.failed else ("*", "tab:green")
        ax.plot(*rollout.poses[-1], marker=end[0], color=end[1], markersize=9)
    if config is None or "free" not in config:
        ax.autoscale_view()
    handles = [
        Line2D([], [], color="tab:blue", linewidth=2, label="learner"),
        Line2D([], [], color="tab:orange", linewidth=2, label="expert would take over"),
        Line2D([], [], color="tab:green", marker="*", linestyle="none", label="success / time limit"),
        Line2D([], [], color="black", marker="x", linestyle="none", label="failure"),
    ]
    ax.legend(handles=handles, loc="best", fontsize="small")
    return figure
