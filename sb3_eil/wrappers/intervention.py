"""``InterventionWrapper``: gives any Gymnasium env an expert who may take over."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, ClassVar, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_eil.envs.projection import project_to_primitive
from sb3_eil.experts.base import Expert
from sb3_eil.experts.continuous import ContinuousExpert
from sb3_eil.wrappers.checks import (
    as_action,
    check_control,
    check_cost,
    check_discrete,
    check_expert_choice,
    check_gate,
    check_mask,
    check_observation,
    n_discrete_actions,
)
from sb3_eil.wrappers.gates import Gate, ThresholdGate

MODES = ("gated", "label", "expert", "monitor")
#: what a takeover does: the expert corrects (drives), or stops the episode (an e-stop)
ON_TAKEOVER = ("correct", "stop")
#: what a continuous expert's env offers (the motion-primitive driving envs do), besides ``info["pose"]``
CONTINUOUS_ENV = ("override_steering", "nearest_primitive", "hold_distances", "primitive_paths")


def check_probability(value: float, name: str) -> float:
    """Validate a probability (``beta``)."""
    if not 0.0 <= float(value) <= 1.0:
        raise ValueError(f"{name}={value} is outside [0, 1]: it is a probability")
    return float(value)


class InterventionWrapper(gym.Wrapper):
    """An env whose steps an expert may take over.

    ``step(learner_action)`` executes the learner's action or the expert's, by mode:

    - ``"gated"`` (EIL, HG-DAgger): the gate decides, step by step, who acts;
    - ``"label"`` (DAgger): the learner acts, and the expert labels every step. The expert's
      action executes instead with probability ``beta``;
    - ``"expert"`` (BC): the expert always acts;
    - ``"monitor"`` (the default: evaluation): the learner always acts. The gate still runs, and
      ``would_takeovers`` counts the takeovers it would make.

    So a wrapped env handed to SB3's ``evaluate_policy`` or ``EvalCallback`` scores the learner
    alone. Each algorithm switches its training env to its own mode while ``learn()`` runs.

    Every step's ``info`` says who acted and why: ``intervened``, ``expert_sample``,
    ``takeover``, ``would_intervene``, ``learner_action``, ``expert_action``,
    ``executed_action``, ``expert_cost`` and, with action masks, ``action_mask``. It also has
    gym-hil's names, ``is_intervention`` and ``teleop_action``. docs/wrapper.md defines each key.

    **Continuous controls** (a :class:`~sb3_eil.experts.continuous.ContinuousExpert`; the paper's
    section 5.1): in control, such an expert's steering is executed through the env's
    ``override_steering``. The steps it drove are projected onto the nearest primitive when its
    takeover ends, every ``project_every`` steps, and at the episode's end. Until then their
    labels are provisional: ``info["label_pending"]`` is true. The step that settles them has
    ``info["relabel"] = (n, actions)`` for the last ``n`` steps.

    :param env: the env to wrap
    :param expert: the expert (see :class:`sb3_eil.experts.Expert`)
    :param gate: decides takeovers in gated and monitor modes; default
        ``ThresholdGate(expert.default_threshold)`` when the expert has a cost and a threshold
    :param mode: one of ``"monitor"`` (default), ``"gated"``, ``"label"``, ``"expert"`` (settable later,
        also through ``VecEnv.env_method("set_mode", mode)``)
    :param expert_obs: ``env -> observation`` for the expert, where it differs from the
        learner's (a pixel learner and a state-based expert); called before each step
    :param beta: label mode's probability of executing the expert's action
    :param project_every: a continuous expert's longest segment (steps) before it is projected;
        default (and at most) the primitives' horizon
    :param on_takeover: what a takeover in gated mode does: ``"correct"`` (the expert drives, the
        default) or ``"stop"`` (an e-stop: the episode ends at once, the learner's rejected action
        unexecuted, with no corrective action; see :meth:`step`)
    """

    #: whether an episode that terminates without success may be labelled a failure (the
    #: algorithms' ``label_failures``): ``None`` leaves it to the algorithm; :meth:`from_info`
    #: sets ``False`` unless the env reports truncation apart from termination
    label_failures: bool | None = None

    def __init__(
        self,
        env: gym.Env,
        expert: Expert,
        gate: Gate | None = None,
        mode: str = "monitor",
        expert_obs: Callable[[gym.Env], Any] | None = None,
        beta: float = 0.0,
        project_every: int | None = None,
        on_takeover: str = "correct",
    ) -> None:
        super().__init__(env)
        if on_takeover not in ON_TAKEOVER:
            raise ValueError(f"on_takeover={on_takeover!r} is unknown: use one of {', '.join(map(repr, ON_TAKEOVER))}")
        if on_takeover == "stop" and isinstance(expert, ContinuousExpert):
            raise ValueError("on_takeover='stop' gives no corrective control: a continuous expert has nothing to do")
        self.on_takeover = on_takeover
        check_discrete(env.action_space, "InterventionWrapper")
        if not isinstance(expert, Expert):
            raise TypeError(
                f"expert must be an sb3_eil.experts.Expert, got {type(expert).__name__}; "
                "wrap functions with CallableExpert(act_fn, cost_fn) or a model with PolicyExpert(model)"
            )
        self.expert = expert
        if gate is None and expert.has_cost and expert.default_threshold is not None:
            gate = ThresholdGate(expert.default_threshold)
        if gate is not None and gate.needs_cost and not expert.has_cost:
            raise ValueError(
                f"{gate!r} needs the expert's cost, but {expert!r} has none: give the expert a cost "
                "(CallableExpert(act_fn, cost_fn)) or use a gate that reads none (HumanGate)"
            )
        self.gate = gate
        self.expert_obs = expert_obs
        self.demonstrator: Expert | None = None
        self.project_every = project_every
        self._check_continuous(expert)
        # a continuous expert's open segment: the primitives' paths from its start, the positions visited
        self._segment_paths: np.ndarray | None = None
        self._segment: list[np.ndarray] = []
        self._segment_controls: list[float] = []
        self._mode = "monitor"
        self.set_mode(mode)
        self.beta = check_probability(beta, "beta")
        self._rng = np.random.default_rng()
        self._has_masks = has_wrapper_attr(env, "action_masks")
        self._obs: Any = None
        self._in_control = False
        self.total_steps = 0
        self.expert_samples = 0
        self.takeovers = 0
        self.would_takeovers = 0

    #: An env that reports interventions in its step ``info`` itself (as gym-hil and HIL-SERL do),
    #: as an intervention env with no expert object: ``InterventionWrapper.from_info(env, ...)``
    #: builds a :class:`ReportedInterventionWrapper` (its arguments and behaviour are that class's).
    from_info: ClassVar[type[ReportedInterventionWrapper]]

    # -- settings the algorithms switch -------------------------------------------------------
    @property
    def mode(self) -> str:
        return self._mode

    @mode.setter
    def mode(self, mode: str) -> None:
        self.set_mode(mode)

    def set_mode(self, mode: str) -> None:
        """Switch mode (``"gated"``, ``"label"``, ``"expert"`` or ``"monitor"``)."""
        self.check_mode(mode)
        if mode != self._mode:
            self._in_control = False
        self._mode = mode

    def check_mode(self, mode: str) -> None:
        """Raise unless this wrapper can run in ``mode`` (gated mode needs a gate)."""
        if mode not in MODES:
            raise ValueError(f"mode={mode!r} is unknown: use one of {', '.join(map(repr, MODES))}")
        # monitor mode without a gate counts nothing: a cost-less expert (BC, DAgger) still wraps
        if mode == "label" and isinstance(self.expert, ContinuousExpert):
            raise ValueError(
                f"mode='label' needs the expert's label of states it does not drive, but {self.expert!r} has "
                "continuous controls, labelled only by projecting the states it visits: use gated or expert mode "
                "(EIL, HG-DAgger, BC), or a discrete expert for DAgger"
            )
        if mode == "gated" and self.gate is None:
            hint = "ThresholdGate(threshold)" if self.expert.has_cost else "HumanGate(pressed)"
            raise ValueError(
                f"mode={mode!r} needs a gate and none could be derived from {self.expert!r}: "
                f"pass gate={hint} to InterventionWrapper"
            )

    def set_demonstrator(self, demonstrator: Expert | None) -> None:
        """Let ``demonstrator`` act instead of the expert in expert mode (``None``: the expert again).

        The algorithms set it for their demonstration. So every algorithm gets the same example
        trajectory, even when the acting expert is another (a jerky, human-like one).

        :param demonstrator: the expert who acts in expert mode, or ``None``
        """
        if demonstrator is not None:
            self._check_continuous(demonstrator)
        self.demonstrator = demonstrator

    def set_beta(self, beta: float) -> None:
        """Set label mode's probability of executing the expert's action.

        :param beta: a probability
        """
        self.beta = check_probability(beta, "beta")

    def counters(self) -> dict[str, int]:
        """Steps, expert samples, takeovers and would-be takeovers since construction."""
        return {
            "total_steps": self.total_steps,
            "expert_samples": self.expert_samples,
            "takeovers": self.takeovers,
            "would_takeovers": self.would_takeovers,
        }

    # -- gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        check_observation(obs, self.total_steps, "reset", self.observation_space)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if self.gate is not None:
            self.gate.reset(seed)
        self.expert.reset()
        self._in_control = False
        self._segment, self._segment_controls = [], []
        self._obs = obs
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._obs is None:
            raise RuntimeError("InterventionWrapper.step() called before reset()")
        learner_action = as_action(action, self.action_space)
        step = self.total_steps
        mask = self._action_mask(step)
        view = self.expert_obs(self.env) if self.expert_obs is not None else self._obs
        acting = self._acting_expert()
        control = (
            check_control(acting.act_continuous(view), step, acting) if isinstance(acting, ContinuousExpert) else None
        )
        expert_action = self._expert_action(acting, view, mask, control)
        cost = check_cost(self.expert.cost(view, learner_action), step, self.expert) if self.expert.has_cost else None

        was_in_control = self._in_control
        if self._mode in ("gated", "monitor") and self.gate is not None:
            self._in_control = check_gate(self.gate(was_in_control, cost), step, self.gate)
        if self._in_control and self._mode == "gated" and self.on_takeover == "stop":
            return self._stop(learner_action, expert_action, cost, mask)
        intervened = {
            "gated": self._in_control,
            "monitor": False,
            "label": bool(self._rng.random() < self.beta),
            "expert": True,
        }[self._mode]
        steering = control if intervened else None
        if steering is not None:
            if not self._segment:  # a segment starts here: the primitives' predictions from this pose
                self._segment_paths = self.env.get_wrapper_attr("primitive_paths")()
            self.env.get_wrapper_attr("override_steering")(steering)
            self._segment_controls.append(steering)

        executed = expert_action if intervened else learner_action
        obs, reward, terminated, truncated, info = self.env.step(executed)
        check_observation(obs, step + 1, "step", self.observation_space)
        self._obs = obs
        relabel = self._project(steering is not None, info, bool(terminated or truncated), expert_action, step)
        if relabel is not None:
            expert_action = int(relabel[1][-1])  # this step's own label is settled too
            executed = expert_action if intervened else learner_action
        if control is not None:
            info["expert_control"] = steering
        started = self._in_control and not was_in_control
        self._record(
            info,
            intervened=intervened,
            expert_sample=intervened or self._mode == "label",
            takeover=started and self._mode == "gated",
            would=self._in_control if self._mode == "monitor" else intervened,
            would_takeover=started and self._mode == "monitor",
            learner_action=learner_action,
            expert_action=expert_action,
            executed=executed,
            teleop_action=executed,
            cost=cost,
            mask=mask,
            pending=bool(self._segment),
            relabel=relabel,
        )
        return obs, reward, terminated, truncated, info

    def _stop(
        self, learner_action: Any, expert_action: Any, cost: float | None, mask: np.ndarray | None
    ) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """An e-stop: nothing is executed and the episode ends as a failure, with ``info["stopped"]``.

        The step is the learner's rejected proposal, and ``intervened`` is false: no expert action
        ran. It counts as one expert sample, the one bit of feedback the expert gave. Its last
        ``alpha_l`` learner steps, this one included, are BAD.
        """
        self._in_control = False
        info: dict[str, Any] = {"stopped": True, "is_success": False}
        self._record(
            info,
            intervened=False,
            expert_sample=True,
            takeover=True,
            would=True,
            would_takeover=False,
            learner_action=learner_action,
            expert_action=expert_action,
            executed=learner_action,
            teleop_action=learner_action,
            cost=cost,
            mask=mask,
        )
        return self._obs, 0.0, True, False, info

    def _record(
        self,
        info: dict[str, Any],
        *,
        intervened: bool,
        expert_sample: bool,
        takeover: bool,
        would: bool,
        would_takeover: bool,
        learner_action: Any,
        expert_action: Any,
        executed: Any,
        teleop_action: Any,
        cost: float | None,
        mask: np.ndarray | None,
        pending: bool = False,
        relabel: tuple[int, np.ndarray] | None = None,
    ) -> None:
        """Count the step and write the info contract (the class docstring's keys) into ``info``."""
        self.total_steps += 1
        self.expert_samples += int(expert_sample)
        self.takeovers += int(takeover)
        self.would_takeovers += int(would_takeover)
        info.update(
            intervened=intervened,
            expert_sample=expert_sample,
            takeover=takeover,
            would_intervene=would,
            learner_action=learner_action,
            expert_action=expert_action,
            executed_action=executed,
            expert_cost=cost,
            is_intervention=intervened,  # gym-hil's and HIL-SERL's names
            teleop_action=teleop_action,
            label_pending=pending,
        )
        if relabel is not None:
            info["relabel"] = relabel
        if mask is not None:
            info["action_mask"] = mask

    def _project(
        self, drove: bool, info: dict[str, Any], done: bool, own_label: int, step: int
    ) -> tuple[int, np.ndarray] | None:
        """Extend a continuous expert's open segment by this step if it drove; project it when it ends.

        A segment ends when the expert hands back, after ``project_every`` steps, or with the episode.

        :return: ``(n, actions)`` for the last ``n`` steps (this one included: on a hand-back it is
            the learner's, keeping ``own_label``), or ``None`` while the segment stays open
        """
        if drove:
            if "pose" not in info:
                raise ValueError(
                    f"step {step}: a continuous expert drove, but the env's info has no 'pose' to project the "
                    "states it visited: the env must report info['pose'] = (x, y, heading), as the driving envs do"
                )
            self._segment.append(np.asarray(info["pose"], dtype=np.float64)[:2])
        if not self._segment or (drove and len(self._segment) < (self.project_every or 0) and not done):
            return None
        assert self._segment_paths is not None  # set when the segment started
        k = len(self._segment)
        visited = np.vstack([self._segment_paths[0, :1], *self._segment])
        # a tie (a segment too short to tell the primitives' later controls apart) goes toward
        # holding the expert's mean steering
        hold = self.env.get_wrapper_attr("hold_distances")(float(np.mean(self._segment_controls)))
        labels = np.full(k, project_to_primitive(visited, self._segment_paths[:, : k + 1], hold), dtype=np.int64)
        if not drove:  # the learner's hand-back step: its own label is final already
            labels = np.append(labels, np.int64(own_label))
        self._segment, self._segment_controls = [], []
        return len(labels), labels

    # -- helpers --------------------------------------------------------------------------------
    def _action_mask(self, step: int) -> np.ndarray | None:
        """The env's ``action_masks()`` of the current state, checked (``None`` without masks)."""
        if not self._has_masks:
            return None
        raw_mask = np.asarray(self.env.get_wrapper_attr("action_masks")(), dtype=bool)
        return check_mask(raw_mask, n_discrete_actions(self.action_space, "an env with action_masks()"), step)

    def _acting_expert(self) -> Expert:
        # in expert mode a demonstrator, when set, gives the action (the demonstration)
        return self.demonstrator if self.demonstrator is not None and self._mode == "expert" else self.expert

    def _expert_action(self, expert: Expert, view: Any, mask: np.ndarray | None, control: float | None) -> Any:
        """The expert's discrete action: a continuous expert's is the primitive nearest its control."""
        if control is not None:
            raw = self.env.get_wrapper_attr("nearest_primitive")(control)
        else:
            raw = expert.act_masked(view, mask)  # act(view) for experts that ignore masks
        return check_expert_choice(raw, self.action_space, mask, self.total_steps, expert)

    def _check_continuous(self, expert: Expert) -> None:
        """A continuous expert needs an env that executes and projects its controls.

        ``project_every`` defaults to the primitives' horizon, and may not exceed it.
        """
        if not isinstance(expert, ContinuousExpert):
            return
        missing = [name for name in CONTINUOUS_ENV if not has_wrapper_attr(self.env, name)]
        if missing:
            raise TypeError(
                f"{expert!r} has continuous controls, but the env has no {', '.join(missing)}: it must execute "
                "a steering override and predict its primitives (the motion-primitive driving envs do)"
            )
        horizon = int(self.env.get_wrapper_attr("primitive_paths")().shape[1]) - 1
        if self.project_every is None:
            self.project_every = horizon
        elif not 1 <= int(self.project_every) <= horizon:
            raise ValueError(
                f"project_every={self.project_every} must be in [1, {horizon}]: a segment is projected onto "
                f"primitives predicted {horizon} steps ahead"
            )


class ReportedExpert(Expert):
    """The teleoperator of an env that reports its interventions in ``info``.

    It acts inside the env, so it has no action to give on demand, and no cost.

    :param intervention_key: the info key its interventions are read from
    """

    def __init__(self, intervention_key: str) -> None:
        super().__init__(None)
        self.intervention_key = intervention_key

    def act(self, obs: Any) -> Any:
        raise NotImplementedError(
            f"{self!r} acts inside the env (its actions are read from info after each step): it cannot be asked "
            "for an action; use an Expert object where one must act on demand"
        )

    def __repr__(self) -> str:
        return f"ReportedExpert({self.intervention_key!r})"


class ReportedInterventionWrapper(InterventionWrapper):
    """An env that reports interventions in its step ``info`` (gym-hil, HIL-SERL), with no expert object.

    The env's info is the gate and the expert; :meth:`InterventionWrapper.from_info` builds one.
    After each ``env.step(learner_action)``, ``info[intervention_key]`` says whether the human's
    action ran instead. ``info[action_key]`` is that action, the step's expert label. The first
    of ``success_keys`` present becomes ``info["is_success"]``, unless the env writes it.

    It runs in gated and monitor mode only, for EIL and HG-DAgger with ``n_demo_episodes=0``:
    nobody can be made to demonstrate an episode or label every step. The human cannot be kept
    out, so monitor mode reports the same steps. docs/wrapper.md gives the info it writes.

    :param env: the env; its action space must be ``Discrete`` (the learner's actions)
    :param intervention_key: the info key of the intervention flag
    :param action_key: the info key of the executed (human's) action
    :param success_keys: info keys of success, mapped to ``is_success``
    :param to_discrete: ``teleop_action -> action`` for a teleoperator whose actions are not
        the env's discrete ones (continuous steering: e.g. ``env.unwrapped.nearest_primitive``
        on the driving envs); required for a continuous ``teleop_action``
    :param label_failures: let the algorithms label a termination without success a failure
        (the last ``alpha_l`` learner steps BAD); only right when the env reports a time limit
        as truncation, never as termination (gym-hil's and HIL-SERL's loops may not)
    :param mode: the starting mode, ``"monitor"`` or ``"gated"``
    """

    def __init__(
        self,
        env: gym.Env,
        intervention_key: str = "is_intervention",
        action_key: str = "teleop_action",
        success_keys: Sequence[str] = ("succeed", "next.success"),
        to_discrete: Callable[[Any], int] | None = None,
        label_failures: bool = False,
        mode: str = "monitor",
    ) -> None:
        if not isinstance(env.action_space, spaces.Discrete):
            raise TypeError(
                f"InterventionWrapper.from_info needs a Discrete action space (the learner ranks actions), got "
                f"{env.action_space}: discretise a continuous env's actions first (an ActionWrapper from an index "
                "to a control) and pass to_discrete= for its teleop_action"
            )
        self.intervention_key, self.action_key = intervention_key, action_key
        self.success_keys = (success_keys,) if isinstance(success_keys, str) else tuple(success_keys)
        self.to_discrete = to_discrete
        self.label_failures = bool(label_failures)
        super().__init__(env, ReportedExpert(intervention_key), mode=mode)

    def check_mode(self, mode: str) -> None:
        """Raise unless ``mode`` is ``"gated"`` or ``"monitor"`` (the env's human decides, or nobody)."""
        super().check_mode("monitor" if mode == "gated" else mode)  # the env's report is the gate
        if mode in ("label", "expert"):
            raise ValueError(
                f"mode={mode!r}: {self.expert!r} acts inside the env only when it chooses to, so it can neither "
                "demonstrate an episode nor label every step: learn with EIL or HG-DAgger and n_demo_episodes=0, "
                "or wrap the env with an Expert object (InterventionWrapper(env, expert)) for DAgger and BC"
            )

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._obs is None:
            raise RuntimeError("InterventionWrapper.step() called before reset()")
        learner_action = as_action(action, self.action_space)
        step = self.total_steps
        mask = self._action_mask(step)
        obs, reward, terminated, truncated, info = self.env.step(learner_action)
        check_observation(obs, step + 1, "step", self.observation_space)
        self._obs = obs
        if self.intervention_key not in info:
            raise KeyError(
                f"step {step}: the env's info has no {self.intervention_key!r}: an env wrapped with from_info must "
                f"report on every step whether the human intervened (info keys: {sorted(info)}); name its key "
                "with intervention_key="
            )
        intervened = bool(info[self.intervention_key])
        executed = self._teleop_action(info, step) if intervened else learner_action
        started = intervened and not self._in_control
        self._in_control = intervened
        if "is_success" not in info:
            found = [key for key in self.success_keys if key in info]
            if found:
                info["is_success"] = bool(info[found[0]])
        self._record(
            info,
            intervened=intervened,
            expert_sample=intervened,
            takeover=started and self._mode == "gated",
            would=intervened,
            would_takeover=started and self._mode == "monitor",
            learner_action=learner_action,
            expert_action=executed,
            executed=executed,
            teleop_action=info.get(self.action_key, executed),
            cost=None,
            mask=mask,
        )
        return obs, reward, terminated, truncated, info

    def _teleop_action(self, info: dict[str, Any], step: int) -> int:
        """The human's executed action as one of the env's discrete actions."""
        if self.action_key not in info:
            raise KeyError(
                f"step {step}: the env reports an intervention but its info has no {self.action_key!r}, the "
                "executed action: name its key with action_key="
            )
        raw = info[self.action_key]
        action = as_action(raw if self.to_discrete is None else self.to_discrete(raw), self.action_space)
        if not self.action_space.contains(action):
            fix = (
                f"to_discrete returned {action!r}: make it return an action of {self.action_space}"
                if self.to_discrete is not None
                else "a continuous teleop_action needs to_discrete= (teleop_action -> action), e.g. "
                "env.unwrapped.nearest_primitive on the driving envs"
            )
            raise ValueError(
                f"step {step}: info[{self.action_key!r}] = {raw!r} is not an action of {self.action_space}: {fix}"
            )
        return int(action)


# set here, the subclass being defined after its base: from_info has the constructor's one signature
InterventionWrapper.from_info = ReportedInterventionWrapper


def has_wrapper_attr(env: gym.Env, name: str) -> bool:
    """Whether ``env`` or one of the envs it wraps has attribute ``name``."""
    try:
        env.get_wrapper_attr(name)
    except AttributeError:
        return False
    return True
