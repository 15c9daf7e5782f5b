"""Validation suboptimality (the paper's section 5.1) and intervention metrics.

``D_T`` is a fixed set of states visited by the expert, collected once from seeded expert
rollouts and not counted as samples. The suboptimality of a learner is
``mean over D_T of Q_E(s, pi(s)) - Q_E(s, pi_E(s))``, with ``Q_E`` the expert's cost.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_eil.experts.base import Expert
from sb3_eil.wrappers.intervention import has_wrapper_attr


@dataclass
class ValidationSet:
    """States of expert rollouts with the expert's cost of every action in each.

    :param observations: the learner's observations, shape ``(N, *obs_shape)``
    :param costs: the expert's cost of each action, shape ``(N, n_actions)``
    :param expert_actions: the expert's action in each state, shape ``(N,)``
    :param action_masks: available actions, shape ``(N, n_actions)``, or ``None``
    """

    observations: np.ndarray
    costs: np.ndarray
    expert_actions: np.ndarray
    action_masks: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.observations)

    def suboptimality(self, actions: np.ndarray) -> float:
        """``mean_i Q_E(s_i, a_i) - Q_E(s_i, pi_E(s_i))`` for the learner's ``actions``."""
        rows = np.arange(len(self))
        return float(np.mean(self.costs[rows, actions] - self.costs[rows, self.expert_actions]))


def collect_validation_set(
    env: gym.Env,
    expert: Expert,
    n_episodes: int = 3,
    seed: int = 10_000,
    expert_obs: Callable[[gym.Env], Any] | None = None,
) -> ValidationSet:
    """Roll out the expert for ``n_episodes`` seeded episodes and record ``D_T``.

    :param env: a bare env (not an ``InterventionWrapper``): the expert acts directly
    :param expert: an expert with a cost; where the env has ``action_masks()`` it acts through
        ``act_masked`` with the current state's mask
    :param n_episodes: number of episodes; episode ``k`` is reset with ``seed + k``
    :param seed: first seed
    :param expert_obs: the expert's own view of the env, where it differs from the observation
    """
    n_actions = int(env.action_space.n)  # type: ignore[attr-defined]
    has_masks = has_wrapper_attr(env, "action_masks")
    observations, costs, actions, masks = [], [], [], []
    for k in range(n_episodes):
        obs, _ = env.reset(seed=seed + k)
        done = False
        while not done:
            view = expert_obs(env) if expert_obs is not None else obs
            mask = np.asarray(env.get_wrapper_attr("action_masks")(), dtype=bool) if has_masks else None
            action = int(expert.act_masked(view, mask))
            observations.append(obs)
            costs.append(expert.costs(view, n_actions))
            actions.append(action)
            if mask is not None:
                masks.append(mask)
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
    return ValidationSet(
        np.asarray(observations),
        np.asarray(costs, dtype=np.float64),
        np.asarray(actions, dtype=np.int64),
        np.asarray(masks) if has_masks else None,
    )


def episode_infos(env: gym.Env, policy: Callable[[Any], Any], seed: int | None = None) -> list[dict[str, Any]]:
    """Run one episode with ``policy(obs) -> action`` and return the ``info`` of every step.

    :param env: the env (any Gymnasium env)
    :param policy: maps an observation to an action
    :param seed: the reset seed
    """
    obs, _ = env.reset(seed=seed)
    infos = []
    while True:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        infos.append(info)
        if terminated or truncated:
            return infos


def evaluate_interventions(model: Any, env: gym.Env, n_episodes: int = 5, seed: int = 0) -> dict[str, float]:
    """Run the learner alone (the wrapper in monitor mode) and count the takeovers it would get.

    :param model: anything with ``predict(obs, deterministic=True, action_masks=...)``
    :param env: an ``InterventionWrapper`` env; its mode is set to ``"monitor"`` for the run and
        restored afterwards
    :param n_episodes: episodes; episode ``k`` is reset with ``seed + k``
    :param seed: first seed
    :return: ``takeovers`` (would-be takeovers in all), ``takeover_rate`` (per step, of steps the
        gate would have the expert in control), ``failures`` (terminations without success),
        ``steps`` and ``mean_reward`` (per episode)
    """
    previous = env.get_wrapper_attr("mode")
    set_mode = env.get_wrapper_attr("set_mode")
    set_mode("monitor")
    has_masks = has_wrapper_attr(env, "action_masks")
    would_takeovers_before = env.get_wrapper_attr("would_takeovers")
    would_steps = failures = steps = 0
    total_reward = 0.0
    try:
        for k in range(n_episodes):
            obs, _ = env.reset(seed=seed + k)
            done = False
            while not done:
                masks = env.get_wrapper_attr("action_masks")() if has_masks else None
                action, _ = model.predict(obs, deterministic=True, action_masks=masks)
                obs, reward, terminated, truncated, info = env.step(action)
                steps += 1
                total_reward += float(reward)
                would_steps += int(info["would_intervene"])
                done = terminated or truncated
                failures += int(terminated and not info.get("is_success", False))
    finally:
        set_mode(previous)
    return {
        "takeovers": float(env.get_wrapper_attr("would_takeovers") - would_takeovers_before),
        "takeover_rate": would_steps / max(steps, 1),
        "failures": float(failures),
        "steps": float(steps),
        "mean_reward": total_reward / max(n_episodes, 1),
    }
