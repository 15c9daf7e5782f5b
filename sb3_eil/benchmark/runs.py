"""One benchmark run: its spec and key, the env and model it builds, and what it records.

A run is Algorithm 1 in one ``learn()`` call. The latest iterate collects the next data
(Follow-the-Leader), and the best iterate on ``D_T`` is returned (``keep_best``).
:class:`IterationRecorder`, an SB3 callback, only watches. When a collection starts, the policy
in the model is the iterate about to drive it. The recorder writes down that iterate's record
and scores it alone on fixed seeds. The last record is written when training ends, after SB3
restored the best iterate: the returned policy (``final``). docs/architecture.md says why a run
is one ``learn()`` call.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

import sb3_eil
from sb3_eil.algorithms import ALGOS
from sb3_eil.benchmark.presets import Settings, b_e_scale, merged, parts, resolve, threshold_for
from sb3_eil.common.evaluation import Episode, model_policy, run_episodes
from sb3_eil.common.intervention_algorithm import InterventionAlgorithm
from sb3_eil.common.seeds import EVALUATION_SEED
from sb3_eil.config.names import resolve_name
from sb3_eil.experts import Expert, HumanLikeExpert, human_like_gate
from sb3_eil.experts.registry import expert_view, make_env, make_expert
from sb3_eil.wrappers import InterventionWrapper
from sb3_eil.wrappers.gates import Gate, NoisyGate, ThresholdGate

#: The learner-alone figures of an evaluation (None in a record that was not evaluated).
EVAL_FIELDS = (
    "eval_episodes",
    "eval_steps",
    "collisions",
    "successes",
    "would_takeovers",
    "mean_return",
    "jerkiness",
    "proximity",
)
#: A record's fields from ``model.history``, then the recorder's own.
RECORD_FIELDS = (
    "iteration",
    "demonstration",
    "steps",
    "expert_samples",
    "total_samples",
    "takeovers",
    "intervention_rate",
    "suboptimality",
    "best_suboptimality",
    "wall_time",
    "learn_time",
    *EVAL_FIELDS,
)


@dataclass(frozen=True, eq=False)
class RunSpec:
    """What one run is: an algorithm on a task in a preset's conditions, with a seed and a budget.

    Two specs are the same run when their :attr:`key` is equal. The key also names the result file.

    :param algorithm: a key of :data:`~sb3_eil.algorithms.ALGOS`
    :param task: the env id
    :param preset: a preset of :mod:`~sb3_eil.benchmark.presets`: a base or condition, or several
        joined by ``+`` (``"neural+no_demo"``)
    :param seed: the model's seed (its training envs get ``seed + i``)
    :param n_iterations: iterations after the demonstration (``None`` with ``total_timesteps``)
    :param overrides: ``(key, value)`` pairs on top of the preset (see
        :func:`~sb3_eil.benchmark.presets.resolve`), JSON values; a mapping is accepted and
        stored as a sorted tuple
    :param eval_every: score the learner alone every this many iterations (and the initial
        weights); 0: only the returned policy
    :param eval_episodes: episodes of each evaluation, reset with ``EVALUATION_SEED + k``
    :param total_timesteps: a step budget instead of ``n_iterations`` (Fig. 6: 200 steps)
    """

    algorithm: str
    task: str
    preset: str = "paper"
    seed: int = 0
    n_iterations: int | None = 24
    overrides: tuple[tuple[str, Any], ...] = ()
    eval_every: int = 1
    eval_episodes: int = 10
    total_timesteps: int | None = None

    def __post_init__(self) -> None:
        if self.algorithm not in ALGOS:
            raise ValueError(f"unknown algorithm {self.algorithm!r}: one of {', '.join(ALGOS)}")
        parts(self.preset)  # a known base and conditions
        if (self.n_iterations is None) == (self.total_timesteps is None):
            raise ValueError("give a run exactly one budget: n_iterations or total_timesteps")
        if self.eval_every < 0 or self.eval_episodes < 1:
            raise ValueError(f"eval_every={self.eval_every} must be >= 0 and eval_episodes={self.eval_episodes} >= 1")
        pairs = list(self.overrides.items() if isinstance(self.overrides, Mapping) else self.overrides)
        keys = [str(k) for k, _ in pairs]
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise ValueError(f"override(s) {', '.join(twice)} given twice: give each key once")
        object.__setattr__(self, "overrides", tuple(sorted(zip(keys, (v for _, v in pairs), strict=True))))

    def settings(self) -> Settings:
        """The resolved settings: the preset's for this task and algorithm, then the overrides."""
        return resolve(self.task, self.algorithm, self.preset, self.overrides)

    def to_dict(self) -> dict[str, Any]:
        """The spec as JSON-able data (:meth:`from_dict` reads it back)."""
        data = asdict(self)
        data["overrides"] = [list(pair) for pair in self.overrides]
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunSpec:
        """The spec of :meth:`to_dict`'s data.

        :param data: the data
        """
        return cls(**{**data, "overrides": tuple((k, v) for k, v in data.get("overrides", ()))})

    @property
    def key(self) -> str:
        """A hash of the spec, its resolved settings and the package version.

        A finished run with this key is never rerun. Any change of setting or version makes a new key.
        """
        config = {"spec": self.to_dict(), "settings": self.settings(), "version": sb3_eil.__version__}
        text = json.dumps(config, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:20]

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RunSpec) and self.key == other.key

    def __hash__(self) -> int:
        return hash(self.key)

    def label(self) -> str:
        """A short readable name: ``eil RightTurn-v0 paper lam=0 seed 3``."""
        settings = " ".join(f"{k}={json.dumps(v, separators=(',', ':'))}" for k, v in self.overrides)
        return " ".join(p for p in (self.algorithm, self.task.split("/")[-1], self.preset, settings) if p) + (
            f" seed {self.seed}"
        )


# -- building a run --------------------------------------------------------------------------------
def acting_expert(task: str, kind: str) -> Expert:
    """The expert who acts, and whose cost the gate reads.

    :param task: the env id
    :param kind: ``"default"`` or ``"human_like"``
    """
    base = make_expert(task)
    if kind == "default":
        return base
    if kind == "human_like":
        return HumanLikeExpert(base)
    raise ValueError(f"unknown expert {kind!r}: 'default' or 'human_like'")


def threshold_from_settings(task: str, expert: Expert, gate: Mapping[str, Any]) -> float:
    """The ``ThresholdGate``'s threshold of a run's gate settings.

    It is the given ``threshold``, else ``threshold_for`` of ``b_e``, else the expert's default.

    :param task: the env id (for the B_E scale)
    :param expert: the acting expert
    :param gate: the ``gate`` section of a run's settings
    """
    threshold = gate["threshold"]
    if threshold is None and gate["b_e"] is not None:
        threshold = threshold_for(task, gate["b_e"])
    if threshold is None:
        threshold = expert.default_threshold
    if threshold is None:
        raise ValueError(f"{expert!r} has no default threshold: set gate.threshold or gate.b_e")
    return float(threshold)


def build_gate(task: str, expert: Expert, gate: Mapping[str, Any], seed: int) -> Gate:
    """The gate of a run's gate settings.

    It is a ``ThresholdGate`` (:func:`threshold_from_settings`). A ``delay`` or ``min_steps`` makes
    it the human's ``human_like_gate``. Any noise wraps it in a ``NoisyGate``, seeded with ``seed``.

    :param task: the env id (for the B_E scale)
    :param expert: the acting expert
    :param gate: the ``gate`` section of a run's settings
    :param seed: seed of a ``NoisyGate``'s random stream
    """
    threshold = threshold_from_settings(task, expert, gate)
    built: Gate = ThresholdGate(threshold)
    if gate["delay"] or gate["min_steps"] > 1:
        built = human_like_gate(threshold, gate["delay"], gate["min_steps"])
    if gate["p_miss"] or gate["p_false"] or gate["jitter_b_e"]:
        jitter = gate["jitter_b_e"] * b_e_scale(task) if gate["jitter_b_e"] else 0.0
        built = NoisyGate(built, gate["p_miss"], gate["p_false"], jitter, seed=seed)
    return built


def build_env(spec: RunSpec, settings: Settings, evaluation: bool = False) -> InterventionWrapper:
    """The task wrapped with its acting expert and gate, in monitor mode (the wrapper's default).

    :param spec: the run
    :param settings: its settings
    :param evaluation: build the env the learner is scored on (``eval_env`` merged into ``env``)
    """
    expert = acting_expert(spec.task, settings["expert"])
    gate = build_gate(spec.task, expert, settings["gate"], spec.seed)
    env_kwargs = merged(settings["env"], settings["eval_env"]) if evaluation else settings["env"]
    return InterventionWrapper(
        make_env(spec.task, **env_kwargs), expert, gate, expert_obs=expert_view(spec.task), **settings["wrapper"]
    )


def build_model(spec: RunSpec, settings: Settings, env: gym.Env) -> InterventionAlgorithm:
    """The algorithm on ``env`` with the settings' policy and keyword arguments.

    :param spec: the run
    :param settings: its settings
    :param env: the wrapped training env
    """
    kwargs = dict(settings["algorithm"])
    policy_kwargs = dict(kwargs.get("policy_kwargs") or {})
    if isinstance(policy_kwargs.get("features_extractor_class"), str):
        policy_kwargs["features_extractor_class"] = resolve_name(
            policy_kwargs["features_extractor_class"], "features_extractor_class"
        )
    if policy_kwargs:
        kwargs["policy_kwargs"] = policy_kwargs
    if settings["demonstrator"] == "default":
        kwargs["demonstrator"] = make_expert(spec.task)
    elif settings["demonstrator"] is not None:
        raise ValueError(f"unknown demonstrator {settings['demonstrator']!r}: None or 'default'")
    algorithm = ALGOS[spec.algorithm]
    if settings["policy"] is None:
        return algorithm(env, seed=spec.seed, **kwargs)
    return algorithm(settings["policy"], env, seed=spec.seed, **kwargs)


# -- what a run measures -----------------------------------------------------------------------------
def jerkiness(steering: Iterable[float]) -> float:
    """``sum_t |phi_t - phi_{t-1}|`` over an episode's executed steering angles, in rad (Table 2).

    :param steering: the steering angle of each step
    """
    return float(np.abs(np.diff(np.asarray(list(steering), dtype=np.float64))).sum())


def episode_jerkiness(episode: Episode) -> float | None:
    """The :func:`jerkiness` of an episode's ``info["steering"]``, or None where the env reports none.

    :param episode: the episode
    """
    if not episode.infos or any("steering" not in info for info in episode.infos):
        return None
    return jerkiness(info["steering"] for info in episode.infos)


def episode_proximity(episode: Episode) -> float | None:
    """The mean ``info["obstacle_distance"]`` over an episode's steps (m), or None where absent.

    :param episode: the episode
    """
    if not episode.infos or any("obstacle_distance" not in info for info in episode.infos):
        return None
    return float(np.mean([info["obstacle_distance"] for info in episode.infos]))


def _mean(values: list[float | None]) -> float | None:
    present = [v for v in values if v is not None]
    return float(np.mean(present)) if values and len(present) == len(values) else None


def learner_metrics(episodes: list[Episode]) -> dict[str, Any]:
    """The learner-alone figures of some episodes.

    They are ``collisions`` (terminations without ``is_success``), ``successes``, steps and mean
    return. Jerkiness and obstacle proximity are means over the episodes. They are None where the
    env reports no steering or no obstacles.

    :param episodes: the episodes
    """
    return {
        "eval_episodes": len(episodes),
        "eval_steps": sum(len(episode.infos) for episode in episodes),
        "collisions": sum(episode.failed for episode in episodes),
        "successes": sum(bool(episode.infos and episode.infos[-1].get("is_success", False)) for episode in episodes),
        "mean_return": float(np.mean([episode.total_reward for episode in episodes])),
        "jerkiness": _mean([episode_jerkiness(episode) for episode in episodes]),
        "proximity": _mean([episode_proximity(episode) for episode in episodes]),
    }


def evaluate_learner(model: Any, env: InterventionWrapper, n_episodes: int) -> dict[str, Any]:
    """The learner alone on ``env``, and the takeovers the gate would have made.

    :param model: the model
    :param env: the wrapped env, in monitor mode
    :param n_episodes: episodes, reset with ``EVALUATION_SEED + k``
    """
    before = env.would_takeovers
    episodes = run_episodes(env, model_policy(model), range(EVALUATION_SEED, EVALUATION_SEED + n_episodes))
    return {**learner_metrics(episodes), "would_takeovers": env.would_takeovers - before}


class IterationRecorder(BaseCallback):
    """Records each iterate of one ``learn()`` call (see the module docstring).

    A record holds the iterate's ``model.history`` entry and the wall time. It also holds the best
    validation suboptimality so far, which Algorithm 1 would return if stopped there. Every
    ``eval_every`` iterations, it holds the learner's figures alone too (``evaluate``).

    :param evaluate: scores the model's current policy alone (:func:`evaluate_learner`)
    :param eval_every: evaluate the initial weights and every this many iterations; 0: never
    """

    model: InterventionAlgorithm

    def __init__(self, evaluate: Callable[[], dict[str, Any]], eval_every: int) -> None:
        super().__init__()
        self.evaluate, self.eval_every = evaluate, eval_every
        self.records: list[dict[str, Any]] = []
        self.eval_time = 0.0
        self._start = 0.0
        self._seen = 0

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()
        self._seen = len(self.model.history)

    def _record(self, entry: Mapping[str, Any], evaluate: bool) -> None:
        wall = time.perf_counter() - self._start
        record = {name: entry.get(name) for name in RECORD_FIELDS}
        subs = [r["suboptimality"] for r in self.records if r["suboptimality"] is not None]
        if record["suboptimality"] is not None:
            subs.append(record["suboptimality"])
        record.update(best_suboptimality=min(subs) if subs else None, wall_time=wall, learn_time=wall - self.eval_time)
        if evaluate:
            started = time.perf_counter()
            record.update(self.evaluate())
            self.eval_time += time.perf_counter() - started
        self.records.append(record)

    def _record_new(self, evaluate: bool) -> None:
        history = self.model.history
        if not self.records and self._seen == len(history):  # the initial weights, before any data
            initial: dict[str, Any] = {"iteration": -1, "demonstration": False, "steps": 0, "takeovers": 0}
            initial.update(expert_samples=0, total_samples=0, suboptimality=self.model.validation_suboptimality())
            self._record(initial, evaluate and self.eval_every > 0)
        for entry in history[self._seen :]:
            latest = entry is history[-1]  # only the latest iterate is in the policy now
            due = self.eval_every > 0 and entry["iteration"] % self.eval_every == 0
            self._record(entry, evaluate and latest and due)
        self._seen = len(history)

    def _on_rollout_start(self) -> None:
        self._record_new(evaluate=True)

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self._record_new(evaluate=False)  # the policy is the restored best iterate now, not the last


def loaded_versions() -> dict[str, str]:
    """The versions of the libraries this process runs, read from the modules themselves.

    :func:`sb3_eil.experts.training.library_versions` reads the installed packages' metadata instead.
    """
    import stable_baselines3
    import torch

    return {
        "sb3_eil": sb3_eil.__version__,
        "torch": torch.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "gymnasium": gym.__version__,
        "numpy": np.__version__,
        "python": sys.version.split()[0],
    }


def machine() -> dict[str, Any]:
    """The machine a result was measured on: CPU count, platform, processor."""
    return {"cpu_count": os.cpu_count(), "platform": platform.platform(), "processor": platform.machine()}


@dataclass
class RunResult:
    """What :func:`run_one` returns, as JSON-able data (:meth:`to_dict`).

    :param spec: the run
    :param settings: its settings
    :param gate: the gate, as ``repr`` shows it
    :param threshold: the gate's threshold
    :param records: one record per iterate
    :param final: the returned policy's figures
    :param wall_time: seconds the run took
    :param versions: the libraries' versions
    :param machine: the machine's CPU count, platform and processor
    """

    spec: RunSpec
    settings: Settings
    gate: str
    threshold: float
    records: list[dict[str, Any]]
    final: dict[str, Any]
    wall_time: float
    versions: dict[str, str] = field(default_factory=loaded_versions)
    machine: dict[str, Any] = field(default_factory=machine)

    def to_dict(self) -> dict[str, Any]:
        return {
            "key": self.spec.key,
            "label": self.spec.label(),
            "spec": self.spec.to_dict(),
            "settings": self.settings,
            "gate": self.gate,
            "threshold": self.threshold,
            "records": self.records,
            "final": self.final,
            "wall_time": self.wall_time,
            "versions": self.versions,
            "machine": self.machine,
        }


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Build the run's env, evaluation env and model, learn, and return what was measured.

    :param spec: the run
    :return: the spec, its settings, the gate, one record per iterate (:data:`RECORD_FIELDS`; the
        initial weights are iteration -1, the demonstration 0), ``final`` (the returned policy:
        its suboptimality, samples and learner-alone figures) and the wall time, as JSON data
    """
    started = time.perf_counter()
    settings = spec.settings()
    env, eval_env = build_env(spec, settings), build_env(spec, settings, evaluation=True)
    try:
        model = build_model(spec, settings, env)
        recorder = IterationRecorder(lambda: evaluate_learner(model, eval_env, spec.eval_episodes), spec.eval_every)
        model.learn(  # the grid shows its own progress
            total_timesteps=spec.total_timesteps, n_iterations=spec.n_iterations, callback=recorder, progress_bar=False
        )
        final = {
            "suboptimality": model.validation_suboptimality(),
            "expert_samples": model.expert_samples,
            "total_samples": model.num_timesteps,
            "iterations": sum(not h["demonstration"] for h in model.history),
            **evaluate_learner(model, eval_env, spec.eval_episodes),
        }
        gate, threshold = repr(env.gate), threshold_from_settings(spec.task, env.expert, settings["gate"])
    finally:
        env.close()
        eval_env.close()
    return RunResult(spec, settings, gate, threshold, recorder.records, final, time.perf_counter() - started).to_dict()
