"""The conditions a benchmark run learns in: named presets, their documentation, and the B_E scale.

A preset maps ``(task, algorithm)`` to *settings*: a plain JSON-able dict that says everything a
run builds. :func:`resolve` adds a run's overrides, and :mod:`sb3_eil.benchmark.runs` builds it.
Presets compose: ``"neural+no_demo"`` is the paper preset changed by ``neural``, then by
``no_demo``. A name made of conditions only starts from ``paper``; ``default+...`` starts from
the library's defaults. The settings:

- ``policy``: the policy alias, or ``None`` for the algorithm's default for the env;
- ``algorithm``: the algorithm's keyword arguments;
- ``expert``: ``"default"`` (``make_expert(task)``) or ``"human_like"`` (``HumanLikeExpert`` around it);
- ``demonstrator``: ``None`` (the acting expert demonstrates) or ``"default"`` (the task's default expert);
- ``gate``: :data:`GATE_DEFAULTS`, overridden;
- ``env``: ``gym.make`` keyword arguments (e.g. ``max_episode_steps``);
- ``eval_env``: ``gym.make`` keyword arguments of the env the learner is scored on, merged into ``env``;
- ``wrapper``: ``InterventionWrapper`` keyword arguments (``on_takeover``).

A ``features_extractor_class`` in ``policy_kwargs`` may be a ``"module:attr"`` name. The
default demonstrator also makes ``D_T``. Every preset is a function below. Its docstring says
what it reproduces, and the report prints it.
"""

from __future__ import annotations

import copy
import inspect
from collections.abc import Callable
from typing import Any

from sb3_eil.envs import DRIVING_ENVS

#: The tasks whose default expert is a shipped DQN: the paper's section 5.3 learner (a linear
#: head on the expert's hidden features) applies to them.
DQN_TASKS = ("sb3_eil/CarRacingSteer-v0", "sb3_eil/HighwayKinematics-v0")
COUNTER_EXAMPLE = "sb3_eil/CounterExample-v0"
#: The counter-example's trap (docs/counter_example.md): ``Q(s0, L) = -1 < Q(s0, R) = 0``, so the
#: learner walks into ``s1``, where the expert takes over.
TRAP = [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
#: Features of the driving tasks (``sb3_eil.envs.driving.FEATURE_NAMES``): a vector of initial
#: weights over all of them is restricted to the columns a learner sees (the bias ablation).
N_DRIVING_FEATURES = 5
#: The human-like expert's reaction delay and minimum takeover, in steps of 0.2 s: the gate of
#: docs/experts.md's measurements (``human_like_gate(0.0, 2, 5)`` rescues every bad learner on RightTurn).
HUMAN_DELAY, HUMAN_MIN_STEPS = 2, 5

#: The gate of every run unless a preset or an override says otherwise: the expert's own threshold.
#: ``threshold`` (``None``: the expert's default) or ``b_e`` (:func:`threshold_for`) set the
#: ``ThresholdGate``. ``delay`` adds a ``DelayedGate`` and ``min_steps`` a ``MinTakeoverGate``.
#: ``p_miss``, ``p_false`` and ``jitter_b_e`` (a per-episode std on the B_E scale) add a ``NoisyGate``.
GATE_DEFAULTS: dict[str, Any] = {
    "threshold": None,
    "b_e": None,
    "delay": 0,
    "min_steps": 1,
    "p_miss": 0.0,
    "p_false": 0.0,
    "jitter_b_e": 0.0,
}

Settings = dict[str, Any]


def _base() -> Settings:
    return {
        "policy": None,
        "algorithm": {},
        "expert": "default",
        "demonstrator": None,
        "gate": dict(GATE_DEFAULTS),
        "env": {},
        "eval_env": {},
        "wrapper": {},
    }


def default(task: str, algorithm: str) -> Settings:
    """The library's defaults, the reference point of every other preset.

    The run uses the task's default expert and threshold gate, and the env as registered. The
    algorithm keeps its defaults: random initial weights from the seed, one expert demonstration,
    the converged refit and ``keep_best``.
    """
    return _base()


def paper(task: str, algorithm: str) -> Settings:
    """The paper's section 5.1 conditions.

    On the driving tasks, "all algorithms are initialized with the same set of (very bad)
    parameters" and "given one full example trajectory". These are ``BAD_THETA`` of
    ``sb3_eil.envs.driving`` (weights that drive into walls) and ``n_demo_episodes=1``. Each
    iteration is one short episode "at roughly the same location". The driving tasks' defaults do
    this already: 70 steps at most, and a start offset of up to 0.2 m and 0.1 rad. On CarRacing and
    highway (section 5.3) the learner is a linear head on the DQN expert's hidden features: 27
    parameters on CarRacing. It starts as the library initialises it, since the paper gives no
    weights there. On the counter-example (Appendix B) both algorithms start in the trap with no
    demonstration. EIL uses ``alpha_l = alpha_e = 1`` there.
    """
    settings = _base()
    if task in DRIVING_ENVS:
        from sb3_eil.envs.driving import BAD_THETA

        settings["algorithm"] = {"initial_parameters": [float(w) for w in BAD_THETA], "n_demo_episodes": 1}
    elif task in DQN_TASKS:
        settings["policy"] = "LinearPolicy"
        settings["algorithm"] = {"policy_kwargs": _expert_features(task)}
    elif task == COUNTER_EXAMPLE:
        alphas = {"alpha_l": 1, "alpha_e": 1} if algorithm == "eil" else {}
        settings["algorithm"] = {"initial_parameters": list(TRAP), "n_demo_episodes": 0, **alphas}
    else:
        known = sorted([*DRIVING_ENVS, *DQN_TASKS, COUNTER_EXAMPLE])
        raise ValueError(f"the paper preset has no conditions for {task!r}: it covers {', '.join(known)}")
    return settings


def _expert_features(task: str) -> dict[str, Any]:
    """Policy keywords of a head on the DQN expert's hidden features (section 5.3's learner)."""
    return {
        "features_extractor_class": "sb3_eil.experts.features:ExpertFeaturesExtractor",
        "features_extractor_kwargs": {"expert": task},
    }


def human_like(settings: Settings, task: str, algorithm: str) -> Settings:
    """The regime of the paper's Table 2: a human expert on the real car.

    The acting expert is ``HumanLikeExpert`` around the task's default expert. It judges by the
    default expert's cost. Once in control, it steers at full lock toward the path: a human's jerky
    recovery. Its takeovers come ``HUMAN_DELAY`` steps late (``DelayedGate``) and last at least
    ``HUMAN_MIN_STEPS`` steps (``MinTakeoverGate``). The demonstration and ``D_T`` stay the
    consistent default expert's (``demonstrator=``). So every algorithm gets the same example, and
    suboptimality is scored against a cost whose argmin is the reference action. Driving tasks only.
    """
    if task not in DRIVING_ENVS:
        raise ValueError(f"the human_like preset needs a driving task ({', '.join(DRIVING_ENVS)}), got {task!r}")
    settings["expert"] = "human_like"
    settings["demonstrator"] = "default"
    settings["gate"].update(delay=HUMAN_DELAY, min_steps=HUMAN_MIN_STEPS)
    return settings


def neural(settings: Settings, task: str, algorithm: str) -> Settings:
    """A non-linear cost.

    Where the cost is linear in its weights, the expert's labels at the takeover states fix it
    everywhere. An MLP can fit them there and differ elsewhere. That is where the theory expects
    implicit feedback to count. On the driving tasks, one MLP ([32, 32], no biases) reads each
    action's features ``f(s, a)`` (``ActionFeaturePolicy``). It starts from the seed, since the
    paper's bad weights are a linear cost's. On CarRacing and highway, an MLP ([32]) reads the DQN
    expert's hidden features (``MlpPolicy``). The default refit then runs epochs until the loss
    stops improving.
    """
    algorithm_kwargs = settings["algorithm"]
    if task in DRIVING_ENVS:
        settings["policy"] = "ActionFeaturePolicy"
        algorithm_kwargs.pop("initial_parameters", None)
        algorithm_kwargs["policy_kwargs"] = {**algorithm_kwargs.get("policy_kwargs", {}), "net_arch": [32, 32]}
    elif task in DQN_TASKS:
        settings["policy"] = "MlpPolicy"
        algorithm_kwargs["policy_kwargs"] = {**_expert_features(task), "net_arch": [32]}
    else:
        raise ValueError(f"the neural condition has no network for {task!r}: a driving task or {', '.join(DQN_TASKS)}")
    return settings


def estop(settings: Settings, task: str, algorithm: str) -> Settings:
    """The expert only stops (Corollary 1; the e-stop of intervention learning on real robots).

    A takeover ends the episode at once, with no corrective action (``on_takeover="stop"``). A stop
    is one expert sample, the one bit the expert gave. The step it rejected is the episode's last
    learner step, and the last ``alpha_l`` of them are BAD. The demonstration stays: it is the only
    expert action any learner sees. So HG-DAgger, which keeps expert actions only, learns from it
    alone. EIL and HG-DAgger only: DAgger and BC label with expert actions, which a stop does not give.
    """
    if algorithm not in ("eil", "hg_dagger"):
        raise ValueError(f"the estop condition gives no expert action to label with: {algorithm!r} needs one")
    settings["wrapper"]["on_takeover"] = "stop"
    return settings


def no_demo(settings: Settings, task: str, algorithm: str) -> Settings:
    """The expert only corrects: random initial weights from the seed and no demonstration.

    It shows what each learner takes from interventions alone. Against the same runs with the
    demonstration, it shows what the demonstration is worth. The paper's very bad weights are
    dropped: from them the gate fires at the first step, and the expert drives the whole episode.
    """
    settings["algorithm"].pop("initial_parameters", None)
    settings["algorithm"]["n_demo_episodes"] = 0
    return settings


#: ``unseen``: the evaluation env's start offsets (m, rad) and, where a task has obstacles, their shift (m)
UNSEEN_START = {"sb3_eil/RightTurn-v0": (0.45, 0.3), "sb3_eil/HallwayHard-v0": (0.8, 0.3)}
UNSEEN_OBSTACLE_SHIFT = (2.0, 0.3)


def unseen(settings: Settings, task: str, algorithm: str) -> Settings:
    """Generalisation: the learner is scored on states its training never drew from.

    The evaluation env starts up to 0.45 m sideways (HallwayHard: 0.8 m) and 0.3 rad off the path.
    Training starts within 0.2 m and 0.1 rad. On HallwayHard the obstacle also moves each episode,
    by up to 2 m along the corridor and 0.3 m across. Training, the demonstration and ``D_T`` stay
    the paper preset's (``eval_env``). RightTurn and HallwayHard only.
    """
    if task not in UNSEEN_START:
        raise ValueError(f"the unseen condition has a wider start for {', '.join(UNSEEN_START)}, not {task!r}")
    lateral, heading = UNSEEN_START[task]
    config: dict[str, Any] = {"start_lateral_noise": lateral, "start_heading_noise": heading}
    if task == "sb3_eil/HallwayHard-v0":
        config["obstacle_shift"] = list(UNSEEN_OBSTACLE_SHIFT)
    settings["eval_env"] = merged(settings["eval_env"], {"config": config})
    return settings


#: the presets a run starts from: ``(task, algorithm) -> settings``
BASES: dict[str, Callable[[str, str], Settings]] = {"default": default, "paper": paper}
#: the conditions that change a base's settings: ``(settings, task, algorithm) -> settings``
CONDITIONS: dict[str, Callable[[Settings, str, str], Settings]] = {
    "human_like": human_like,
    "neural": neural,
    "estop": estop,
    "no_demo": no_demo,
    "unseen": unseen,
}
#: every single name a preset is made of
PRESETS: tuple[str, ...] = (*BASES, *CONDITIONS)


def parts(preset: str) -> list[str]:
    """The base and conditions of a preset (``"neural+no_demo"`` -> paper, neural, no_demo).

    :param preset: a preset name
    """
    names = preset.split("+") if isinstance(preset, str) else [preset]
    unknown = [name for name in names if name not in PRESETS]
    if unknown or any(name in BASES for name in names[1:]) or len(set(names)) < len(names):
        raise ValueError(
            f"unknown preset {preset!r}: a base ({', '.join(BASES)}) or a condition ({', '.join(CONDITIONS)}), "
            "then conditions joined by '+', each once (e.g. 'neural+no_demo')"
        )
    return names if names[0] in BASES else ["paper", *names]


def describe(name: str) -> str:
    """The documentation of a base or condition: its docstring, as one paragraph.

    :param name: a name of :data:`PRESETS`
    """
    function = BASES.get(name) or CONDITIONS[name]
    return " ".join((inspect.getdoc(function) or "").split())


def resolve(task: str, algorithm: str, preset: str, overrides: tuple[tuple[str, Any], ...] = ()) -> Settings:
    """The settings of a run: the preset's for ``(task, algorithm)``, then the overrides.

    An override's key is a section (``policy``, ``expert``, ``demonstrator``) or a ``gate.``,
    ``env.``, ``eval_env.`` or ``wrapper.`` key. Any other key is an algorithm keyword argument. A
    dict value is merged into a dict setting, so the preset's other keys stay. Initial weights over
    the driving tasks' 5 features are cut to the feature columns the learner sees.

    :param task: the env id
    :param algorithm: a key of :data:`~sb3_eil.algorithms.ALGOS`
    :param preset: a base or condition of :data:`PRESETS`, or several joined by ``+`` (:func:`parts`)
    :param overrides: ``(key, value)`` pairs
    """
    base, *conditions = parts(preset)
    settings = BASES[base](task, algorithm)
    for condition in conditions:
        settings = CONDITIONS[condition](settings, task, algorithm)
    for key, value in overrides:
        section, _, name = key.partition(".")
        if name and section in ("gate", "env", "eval_env", "wrapper"):
            if section == "gate" and name not in GATE_DEFAULTS:
                raise ValueError(f"unknown gate setting {name!r}: one of {', '.join(GATE_DEFAULTS)}")
            settings[section][name] = merged(settings[section].get(name), value)
        elif key in ("policy", "expert", "demonstrator"):
            settings[key] = value
        else:
            settings["algorithm"][key] = merged(settings["algorithm"].get(key), value)
    algorithm_kwargs = settings["algorithm"]
    columns = algorithm_kwargs.get("policy_kwargs", {}).get("features_extractor_kwargs", {}).get("columns")
    initial = algorithm_kwargs.get("initial_parameters")
    if columns is not None and isinstance(initial, list) and len(initial) == N_DRIVING_FEATURES:
        algorithm_kwargs["initial_parameters"] = [initial[c] for c in columns]
    return settings


def merged(old: Any, new: Any) -> Any:
    """``new`` over ``old``: dicts merged key by key, anything else replaced by a copy.

    :param old: the value there
    :param new: the value that wins
    """
    if isinstance(old, dict) and isinstance(new, dict):
        result = copy.deepcopy(old)
        for key, value in new.items():
            result[key] = merged(result.get(key), value)
        return result
    return copy.deepcopy(new)


# -- the B_E scale of Fig. 6 --------------------------------------------------------------------------
def threshold_for(task: str, b_e: float) -> float:
    """The ``ThresholdGate`` threshold of ``B_E = b_e`` on the paper's -1..1 scale (Fig. 6).

    The paper's ``B_E`` is a threshold on ``Q_E(s, a) = theta_E . f(s, a)`` itself. The driving
    tasks' expert is that function class: four features in [0, 1] and a unity bias, with a default
    threshold of 0. So ``B_E`` is the threshold as it is. On RightTurn the expert's own action costs
    -0.99 .. -0.33 (its 5% and 95% quantiles on ``D_T``). So ``B_E = -1`` takes over almost always
    ("aggressive", like BC), and ``B_E = 0`` is the default. At ``B_E = 1``, only actions that
    violate the boundary on about a third of their horizon exceed it ("passive").

    :param task: a motion-primitive driving task (whose expert's cost is on the paper's scale)
    :param b_e: in ``[-1, 1]``
    """
    if not -1.0 <= b_e <= 1.0:
        raise ValueError(f"b_e={b_e} is outside the paper's scale [-1, 1] (-1 aggressive, +1 passive)")
    if task not in DRIVING_ENVS:
        raise ValueError(
            f"{task!r}: B_E is on the scale of the driving tasks' linear expert (theta_E . f); set gate.threshold"
        )
    return float(b_e)


def b_e_scale(task: str) -> float:
    """Cost units per unit of B_E: converts ``jitter_b_e`` to a standard deviation of the cost.

    :param task: a motion-primitive driving task
    """
    threshold_for(task, 0.0)  # the same tasks only
    return 1.0
