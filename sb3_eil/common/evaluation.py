"""Seeded episodes, the validation suboptimality of the paper's section 5.1, and intervention metrics.

:func:`run_episodes` is the package's one episode runner, for a policy or an expert. It hands
the policy the env's action masks where it has them (sb3-contrib's ``action_masks()``).

``D_T`` is a fixed set of states from seeded expert rollouts, not counted as samples. A
learner's suboptimality is ``mean over D_T of Q_E(s, pi(s)) - Q_E(s, pi_E(s))``, with ``Q_E``
the expert's cost.
"""

from __future__ import annotations

import pickle
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from sb3_contrib.common.maskable.utils import get_action_masks, is_masking_supported
from stable_baselines3.common.vec_env import VecEnv

from sb3_eil.common.env_util import rebuild_env
from sb3_eil.common.seeds import VALIDATION_SEED
from sb3_eil.experts.base import Expert
from sb3_eil.wrappers.checks import check_expert_choice, n_discrete_actions

#: ``(obs, action_mask or None) -> action``
Policy = Callable[[Any, np.ndarray | None], Any]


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
        """``mean_i Q_E(s_i, a_i) - Q_E(s_i, pi_E(s_i))`` for the learner's ``actions``.

        :param actions: the learner's action in each state, shape ``(N,)``
        """
        rows = np.arange(len(self))
        return float(np.mean(self.costs[rows, actions] - self.costs[rows, self.expert_actions]))


@dataclass
class Episode:
    """One episode: each step's observation (the one acted on), mask, action, reward and info.

    :param reset_info: the ``info`` of the reset
    :param observations: the observation of each step
    :param masks: the action mask of each step (empty when the env has none)
    :param actions: the action of each step
    :param rewards: the reward of each step
    :param infos: the ``info`` of each step
    :param terminated: the episode terminated (rather than being truncated)
    """

    reset_info: dict[str, Any]
    observations: list[Any] = field(default_factory=list)
    masks: list[np.ndarray] = field(default_factory=list)
    actions: list[Any] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    infos: list[dict[str, Any]] = field(default_factory=list)
    terminated: bool = False

    @property
    def total_reward(self) -> float:
        """The sum of the rewards."""
        return float(sum(self.rewards))

    @property
    def failed(self) -> bool:
        """Terminated without ``info["is_success"]`` (the loop's failure)."""
        return self.terminated and not self.infos[-1].get("is_success", False)


def run_episodes(env: gym.Env, policy: Policy, seeds: Iterable[int | None]) -> list[Episode]:
    """Run ``policy`` for one episode per seed, handing it the env's action mask in each state.

    :param env: any Gymnasium env (reset with each seed in turn)
    :param policy: ``(obs, action_mask) -> action``; the mask is ``None`` when the env has no
        ``action_masks()``
    :param seeds: one episode per seed (``None``: an unseeded reset)
    :return: the episodes, in the order of the seeds
    """
    masked = is_masking_supported(env)
    episodes = []
    for seed in seeds:
        obs, info = env.reset(seed=None if seed is None else int(seed))
        episode = Episode(info)
        done = False
        while not done:
            mask = np.asarray(get_action_masks(env), dtype=bool) if masked else None
            action = policy(obs, mask)
            episode.observations.append(obs)
            if mask is not None:
                episode.masks.append(mask)
            obs, reward, terminated, truncated, info = env.step(action)
            episode.actions.append(action)
            episode.rewards.append(float(reward))
            episode.infos.append(info)
            episode.terminated = bool(terminated)
            done = terminated or truncated
        episodes.append(episode)
    return episodes


def model_policy(model: Any) -> Policy:
    """A model's greedy action, as a :data:`Policy`.

    :param model: anything with ``predict(obs, deterministic=True, action_masks=...)``
    """
    return lambda obs, mask: model.predict(obs, deterministic=True, action_masks=mask)[0]


def collect_validation_set(
    env: gym.Env,
    expert: Expert,
    n_episodes: int = 3,
    seed: int = VALIDATION_SEED,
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
    n_actions = n_discrete_actions(env.action_space, "collect_validation_set")
    costs: list[np.ndarray] = []

    def act(obs: Any, mask: np.ndarray | None) -> int:
        view = expert_obs(env) if expert_obs is not None else obs
        costs.append(expert.costs(view, n_actions))
        where = f"collecting the validation set (its step {len(costs) - 1})"
        return int(check_expert_choice(expert.act_masked(view, mask), env.action_space, mask, where, expert))

    episodes = run_episodes(env, act, range(seed, seed + n_episodes))
    masks = [mask for episode in episodes for mask in episode.masks]
    return ValidationSet(
        np.asarray([obs for episode in episodes for obs in episode.observations]),
        np.asarray(costs, dtype=np.float64),
        np.asarray([action for episode in episodes for action in episode.actions], dtype=np.int64),
        np.asarray(masks) if masks else None,
    )


def validation_set_of(
    env: VecEnv, n_episodes: Any, seed: int = VALIDATION_SEED, reference: Expert | None = None
) -> ValidationSet | None:
    """``D_T`` for a model's training env: seeded expert episodes on a copy rebuilt from its spec.

    The copy's steps are not counted as samples. There is no ``D_T`` when the expert has no
    cost. There is none either, with a warning, when the expert cannot be read or the env cannot
    be rebuilt.

    :param env: the VecEnv of ``InterventionWrapper`` envs
    :param n_episodes: expert episodes (an int > 0; anything else: no validation set)
    :param seed: seed of the first episode
    :param reference: the expert whose rollouts and cost make ``D_T`` (default: the env's), e.g.
        the task's default expert when the acting expert's action is not the argmin of its cost
    :return: the validation set, or ``None``
    """
    if not isinstance(n_episodes, int) or n_episodes <= 0:
        return None
    try:
        expert, expert_obs = (env.get_attr(name, indices=[0])[0] for name in ("expert", "expert_obs"))
    except (AttributeError, TypeError, pickle.PicklingError) as error:  # a subprocess env's expert may not pickle
        warnings.warn(f"no validation set: cannot read the env's expert ({error}); pass validation_set=...")
        return None
    expert = reference if reference is not None else expert
    if not expert.has_cost:
        return None
    try:
        fresh = rebuild_env(env)
    except ValueError as error:
        warnings.warn(f"no validation set: {error}; pass validation_set=...")
        return None
    try:
        return collect_validation_set(fresh, expert, n_episodes, seed, expert_obs)
    finally:
        fresh.close()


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
    would_takeovers_before = env.get_wrapper_attr("would_takeovers")
    try:
        episodes = run_episodes(env, model_policy(model), range(seed, seed + n_episodes))
    finally:
        set_mode(previous)
    steps = sum(len(episode.infos) for episode in episodes)
    would_steps = sum(info["would_intervene"] for episode in episodes for info in episode.infos)
    return {
        "takeovers": float(env.get_wrapper_attr("would_takeovers") - would_takeovers_before),
        "takeover_rate": would_steps / max(steps, 1),
        "failures": float(sum(episode.failed for episode in episodes)),
        "steps": float(steps),
        "mean_reward": sum(episode.total_reward for episode in episodes) / max(n_episodes, 1),
    }
