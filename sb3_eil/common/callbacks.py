"""Callbacks: evaluation of the learner alone, and TensorBoard figures of its trajectories.

- :class:`InterventionEvalCallback`: SB3's ``EvalCallback`` that also counts would-be takeovers;
- :class:`TrajectoryFigureCallback`: per iteration, the learner's paths coloured by label (Fig. 3);
- :class:`PolicyRolloutCallback`: every few iterations, rollouts of the policy alone (Fig. 7).

:mod:`sb3_eil.common.figures` builds the figures over the task's scene. They are recorded as SB3
``Figure`` values for TensorBoard only, and written by the logger's next dump. The loop dumps
once per iteration. Nothing is drawn when the logger has no TensorBoard output.
"""

from __future__ import annotations

import copy
import math
import os
import warnings
from collections.abc import Callable
from typing import Any, cast

import gymnasium as gym
import numpy as np
from sb3_contrib.common.maskable.evaluation import evaluate_policy
from sb3_contrib.common.maskable.utils import is_masking_supported
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.logger import Figure, Logger, TensorBoardOutputFormat
from stable_baselines3.common.vec_env import VecEnv, sync_envs_normalization

from sb3_eil.common.checks import check_choice
from sb3_eil.common.env_util import rebuild_env
from sb3_eil.common.figures import label_figure, rollout_figure, rollout_poses
from sb3_eil.common.seeds import FIGURE_SEED
from sb3_eil.wrappers.intervention import InterventionWrapper

#: What an evaluation may optimise: the mean return, or minus the would-be takeover rate.
OBJECTIVES = ("reward", "takeover_rate")
#: Evaluations of up to this many steps each are ordered by their takeover rates first, always
#: (see :func:`takeover_objective`).
TIE_BREAK_MAX_STEPS = 100_000
#: The weight of the cost tie-break: two takeover rates ``a/n != b/m`` of evaluations of ``n`` and
#: ``m <= TIE_BREAK_MAX_STEPS`` steps differ by at least ``1/(n m) >= 1/TIE_BREAK_MAX_STEPS**2``;
#: half of that keeps a margin far above float rounding.
TIE_BREAK_WEIGHT = 0.5 / TIE_BREAK_MAX_STEPS**2
#: Figures go to TensorBoard only.
FIGURE_EXCLUDE = ("stdout", "log", "json", "csv")


def has_tensorboard(logger: Logger) -> bool:
    """Whether ``logger`` writes TensorBoard events.

    :param logger: an SB3 logger
    """
    return any(isinstance(output, TensorBoardOutputFormat) for output in logger.output_formats)


def _env_config(env: VecEnv | gym.Env) -> dict[str, Any] | None:
    try:
        config = env.get_attr("config", [0])[0] if isinstance(env, VecEnv) else env.get_wrapper_attr("config")
    except AttributeError:
        return None
    return config if isinstance(config, dict) else None


class TrajectoryFigureCallback(BaseCallback):
    """Per iteration, the episodes it closed as paths coloured by label (the paper's Fig. 3).

    It draws for envs whose step infos carry ``pose`` (``x, y, heading``), as the driving tasks do.
    The figure is logged as ``tag``, to TensorBoard only, with the iteration's logs.

    :param every: draw every this many iterations (the demonstration counts as one)
    :param max_episodes: draw at most this many of the iteration's episodes (the last ones)
    :param tag: the TensorBoard tag
    :param verbose: verbosity
    """

    def __init__(self, every: int = 1, max_episodes: int = 8, tag: str = "trajectory/labels", verbose: int = 0):
        super().__init__(verbose)
        if every < 1 or max_episodes < 1:
            raise ValueError(f"every={every} and max_episodes={max_episodes} must be >= 1")
        self.every = every
        self.max_episodes = max_episodes
        self.tag = tag
        self._rollouts = 0

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self._rollouts += 1
        if self._rollouts % self.every or not has_tensorboard(self.logger):
            return
        episodes = [e for e in getattr(self.model, "closed_episodes", []) if len(e.infos) > 1 and "pose" in e.infos[0]][
            -self.max_episodes :
        ]
        if not episodes:
            return
        iteration = len(getattr(self.model, "history", []))  # an intervention algorithm's, as closed_episodes
        title = f"iteration {iteration}" + (" (demonstration)" if iteration == 0 else "") + ": labels"
        figure = label_figure(episodes, title, _env_config(self.training_env))
        self.logger.record(self.tag, Figure(figure, close=True), exclude=FIGURE_EXCLUDE)


def fresh_monitor_env(training_env: VecEnv) -> gym.Env:
    """A new copy of the training env with its expert, in monitor mode (:func:`~sb3_eil.common.env_util.rebuild_env`).

    :param training_env: the model's VecEnv of ``InterventionWrapper`` envs
    :raises ValueError: when it cannot be rebuilt (no spec, or a wrapper that cannot be)
    """
    expert, gate, expert_obs = (training_env.get_attr(name, [0])[0] for name in ("expert", "gate", "expert_obs"))
    env = rebuild_env(training_env)
    return InterventionWrapper(env, expert, copy.deepcopy(gate), mode="monitor", expert_obs=expert_obs)


class PolicyRolloutCallback(BaseCallback):
    """Every few iterations, rollouts of the current policy alone (the paper's Fig. 7).

    The policy drives a fresh copy of the env in monitor mode, so nothing is learned or counted as
    a sample. The figure shows where it went and where the expert would have taken over. One more
    figure shows the returned policy at the end of ``learn()``.

    :param every: draw every this many iterations (the demonstration counts as one)
    :param n_episodes: rollouts per figure, seeded ``seed, seed + 1, ...``
    :param seed: seed of the first rollout (the same episodes every time)
    :param env_factory: builds the env to roll out on (default: a copy of the training env
        rebuilt from its spec, with its expert and gate, in monitor mode)
    :param tag: the TensorBoard tag
    :param verbose: verbosity
    """

    def __init__(
        self,
        every: int = 5,
        n_episodes: int = 3,
        seed: int = FIGURE_SEED,
        env_factory: Callable[[], gym.Env] | None = None,
        tag: str = "trajectory/policy",
        verbose: int = 0,
    ):
        super().__init__(verbose)
        if every < 1 or n_episodes < 1:
            raise ValueError(f"every={every} and n_episodes={n_episodes} must be >= 1")
        self.every = every
        self.n_episodes = n_episodes
        self.seed = seed
        self.env_factory = env_factory
        self.tag = tag
        self._rollouts = 0
        self._env: gym.Env | None = None

    def _init_callback(self) -> None:
        if not has_tensorboard(self.logger):
            return
        try:
            self._env = self.env_factory() if self.env_factory is not None else fresh_monitor_env(self.training_env)
        except (AttributeError, TypeError, ValueError, gym.error.Error) as error:
            warnings.warn(f"PolicyRolloutCallback draws nothing: cannot build an env to roll out on ({error})")
            return
        _, info = self._env.reset(seed=self.seed)
        if "pose" not in info:
            self._env.close()
            self._env = None

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self._rollouts += 1
        if self._rollouts % self.every == 0:
            self._draw(f"after {self.model.num_timesteps} steps")

    def _on_training_end(self) -> None:
        if self._draw(f"returned policy, after {self.model.num_timesteps} steps"):
            self.logger.record("time/total_timesteps", self.model.num_timesteps, exclude="tensorboard")
            self.logger.dump(self.model.num_timesteps)
        if self._env is not None:
            self._env.close()
            self._env = None

    def _draw(self, title: str) -> bool:
        if self._env is None:
            return False
        rollouts = rollout_poses(self.model, self._env, self.n_episodes, self.seed)
        figure = rollout_figure(rollouts, f"policy rollouts, {title}", _env_config(self._env))
        self.logger.record(self.tag, Figure(figure, close=True), exclude=FIGURE_EXCLUDE)
        return True


def squash(value: float) -> float:
    """An increasing map of the real line onto ``(0, 1)``: ``+-inf`` to 1 and 0, NaN to 1.

    Its tails are algebraic rather than logistic, so that large costs (a DQN's ``-Q`` of tens) stay apart.

    :param value: the value
    """
    if math.isnan(value):
        return 1.0
    ratio = value / (1.0 + abs(value)) if math.isfinite(value) else math.copysign(1.0, value)
    return 0.5 * (1.0 + ratio)


def takeover_objective(takeover_rate: float, mean_cost: float | None) -> float:
    """The ``"takeover_rate"`` objective: minus the takeover rate, then minus the cost.

    It is ``-(1 - w) * takeover_rate - w * squash(mean_cost)``, with ``w =`` :data:`TIE_BREAK_WEIGHT`.
    Once the learner is good, the takeover rates are often all 0. The expert's mean cost of the
    learner's actions then orders them: lower is better. A difference of takeover rates is never
    reversed between evaluations of up to :data:`TIE_BREAK_MAX_STEPS` steps each. The value stays
    in ``[-1, 0]``, within ``w`` (5e-11) of minus the takeover rate.

    :param takeover_rate: the share of evaluation steps in which the expert would have been in
        control, in ``[0, 1]``
    :param mean_cost: the expert's mean cost of the learner's actions (``None`` when the expert
        has no cost: then the value is minus the takeover rate)
    """
    if mean_cost is None:
        return -takeover_rate
    return -(1.0 - TIE_BREAK_WEIGHT) * takeover_rate - TIE_BREAK_WEIGHT * squash(mean_cost)


class InterventionEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` for the learner alone, counting the takeovers it would get.

    The eval env's ``InterventionWrapper`` is put in monitor mode: the learner always acts, and the
    gate still runs. Where the eval env has ``action_masks()``, the learner acts greedily over the
    available actions (sb3-contrib's maskable ``evaluate_policy``). Each evaluation logs
    ``eval/mean_reward`` and ``eval/mean_ep_length``. It also logs ``eval/takeover_rate``: the
    share of steps in which the expert would have been in control. ``eval/would_takeovers`` counts
    would-be takeover events per episode. ``eval/mean_expert_cost`` is the expert's mean cost of
    the learner's actions, when it has a cost. ``evaluations.npz`` gains ``takeover_rates``.

    :param eval_env: the eval env (or VecEnv) of ``InterventionWrapper`` envs
    :param objective: what ``last_mean_reward`` (which the best model and Optuna follow) is:
        ``"reward"`` (the mean return, as SB3) or ``"takeover_rate"`` (minus the takeover rate,
        ties broken by the expert's mean cost: :func:`takeover_objective`)
    :param kwargs: :class:`~stable_baselines3.common.callbacks.EvalCallback`'s arguments
    """

    def __init__(self, eval_env: gym.Env | VecEnv, *args: Any, objective: str = "reward", **kwargs: Any):
        check_choice(objective, "objective", OBJECTIVES)
        super().__init__(eval_env, *args, **kwargs)
        self.objective = objective
        self.last_takeover_rate: float | None = None
        self.last_mean_expert_cost: float | None = None
        self.evaluations_takeover_rates: list[float] = []
        self._monitored = False
        self._steps = self._would_steps = self._would_takeovers = self._cost_steps = 0
        self._cost_sum = 0.0
        self._previous = np.zeros(self.eval_env.num_envs, dtype=bool)

    def _init_callback(self) -> None:
        super()._init_callback()
        self._monitored = all(self.eval_env.env_is_wrapped(InterventionWrapper))
        if self._monitored:
            self.eval_env.env_method("set_mode", "monitor")
        elif self.objective == "takeover_rate":
            raise ValueError(
                "objective='takeover_rate' needs an eval env wrapped in InterventionWrapper "
                "(rl-zoo: env_wrapper: sb3_eil.wrappers.intervention_wrapper)"
            )

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        i, info = locals_["i"], locals_["info"]
        would = bool(info.get("would_intervene", False))
        self._steps += 1
        self._would_steps += would
        if info.get("expert_cost") is not None:
            self._cost_sum += float(info["expert_cost"])
            self._cost_steps += 1
        self._would_takeovers += int(would and not self._previous[i])
        self._previous[i] = would and not locals_["done"]

    def _on_step(self) -> bool:
        if self.eval_freq <= 0 or self.n_calls % self.eval_freq != 0:
            return True
        if self.model.get_vec_normalize_env() is not None:
            sync_envs_normalization(self.training_env, self.eval_env)
        self._is_success_buffer = []
        self._steps = self._would_steps = self._would_takeovers = self._cost_steps = 0
        self._cost_sum = 0.0
        self._previous[:] = False
        evaluation = evaluate_policy(
            self.model,  # type: ignore[arg-type]  # typed MaskablePPO: only its predict(action_masks=) is used
            self.eval_env,
            n_eval_episodes=self.n_eval_episodes,
            render=self.render,
            deterministic=self.deterministic,
            return_episode_rewards=True,
            warn=self.warn,
            callback=self._log_success_callback,
            use_masking=is_masking_supported(self.eval_env),
        )
        # return_episode_rewards=True: the per-episode lists (sb3-contrib's return type is both forms' union)
        episode_rewards, episode_lengths = cast("tuple[list[float], list[int]]", evaluation)
        mean_reward, mean_length = float(np.mean(episode_rewards)), float(np.mean(episode_lengths))
        self.last_takeover_rate = self._would_steps / max(self._steps, 1) if self._monitored else None
        self.last_mean_expert_cost = self._cost_sum / self._cost_steps if self._monitored and self._cost_steps else None
        if self.objective == "reward":
            self.last_mean_reward = mean_reward
        else:
            self.last_mean_reward = takeover_objective(
                float(self.last_takeover_rate or 0.0), self.last_mean_expert_cost
            )
        self._save_evaluation(episode_rewards, episode_lengths)

        self.logger.record("eval/mean_reward", mean_reward)
        self.logger.record("eval/mean_ep_length", mean_length)
        if self._is_success_buffer:
            self.logger.record("eval/success_rate", float(np.mean(self._is_success_buffer)))
        if self.last_takeover_rate is not None:
            self.logger.record("eval/takeover_rate", self.last_takeover_rate)
            self.logger.record("eval/would_takeovers", self._would_takeovers / max(len(episode_rewards), 1))
        if self.last_mean_expert_cost is not None:
            self.logger.record("eval/mean_expert_cost", self.last_mean_expert_cost)
        if self.verbose >= 1:
            rate = "" if self.last_takeover_rate is None else f", takeover rate={self.last_takeover_rate:.1%}"
            print(f"Eval num_timesteps={self.num_timesteps}, episode_reward={mean_reward:.2f}{rate}")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(self.num_timesteps)

        continue_training = True
        if self.last_mean_reward > self.best_mean_reward:
            if self.verbose >= 1:
                print(f"New best {self.objective}!")
            if self.best_model_save_path is not None:
                self.model.save(os.path.join(self.best_model_save_path, "best_model"))
            self.best_mean_reward = self.last_mean_reward
            if self.callback_on_new_best is not None:
                continue_training = self.callback_on_new_best.on_step()
        if self.callback is not None:
            continue_training = continue_training and self._on_event()
        return continue_training

    def _save_evaluation(self, episode_rewards: Any, episode_lengths: Any) -> None:
        if self.log_path is None:
            return
        self.evaluations_timesteps.append(self.num_timesteps)
        self.evaluations_results.append(episode_rewards)
        self.evaluations_length.append(episode_lengths)
        extra: dict[str, Any] = {}
        if self._is_success_buffer:
            self.evaluations_successes.append(self._is_success_buffer)
            extra["successes"] = self.evaluations_successes
        if self.last_takeover_rate is not None:
            self.evaluations_takeover_rates.append(self.last_takeover_rate)
            extra["takeover_rates"] = self.evaluations_takeover_rates
        np.savez(
            self.log_path,
            timesteps=self.evaluations_timesteps,
            results=self.evaluations_results,
            ep_lengths=self.evaluations_length,
            **extra,
        )
