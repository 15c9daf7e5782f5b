"""Gates: step by step, whether the expert takes (or keeps) control.

The wrapper calls a gate once a step (:meth:`Gate.__call__`). ``ThresholdGate`` is the paper's
simulated expert (section 5.1). The gates around it model an imperfect human.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable

import numpy as np


class Gate:
    """Base gate. Subclasses implement :meth:`__call__`; stateful ones also :meth:`reset`."""

    @property
    def needs_cost(self) -> bool:
        """Whether the gate reads the expert's cost, checked when the wrapper is built.

        A subclass that reads none sets ``needs_cost = False``.
        """
        return True

    def reset(self, seed: int | None = None) -> None:
        """Start of an episode.

        :param seed: re-seeds any randomness of the gate (None: keep the stream)
        """

    def __call__(self, in_control: bool, cost: float | None) -> bool:
        """Whether the expert is in control for this step.

        :param in_control: whether the expert was in control before this step
        :param cost: the expert's cost of the learner's proposed action (None when it has none)
        """
        raise NotImplementedError


class ThresholdGate(Gate):
    """Take over when the learner's action costs more than ``threshold``; hand back at ``release``.

    Not in control, it takes over iff ``cost > threshold``. In control, it hands back iff
    ``cost <= release``, and the learner's action executes this very step.

    :param threshold: the expert's ``B_E``
    :param release: hand-back level (default ``threshold``); must not exceed ``threshold``
    """

    def __init__(self, threshold: float, release: float | None = None) -> None:
        for name, value in (("threshold", threshold), ("release", release)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, numbers.Real)):
                raise TypeError(f"{name} must be a number (inf: never take over, -inf: always), got {value!r}")
            if value is not None and math.isnan(value):
                raise ValueError(
                    f"{name}={value}: a gate compares costs with it, and every comparison with NaN is false (the "
                    "expert would never take over, or never hand back); give a number, or inf for never"
                )
        self.threshold = float(threshold)
        self.release = self.threshold if release is None else float(release)
        if self.release > self.threshold:
            raise ValueError(
                f"release={self.release} is above threshold={self.threshold}: the expert would hand "
                "back control while the cost is still above its takeover level; use release <= threshold"
            )

    def __call__(self, in_control: bool, cost: float | None) -> bool:
        if cost is None:
            raise ValueError("ThresholdGate needs the expert's cost, got None")
        return cost > (self.release if in_control else self.threshold)

    def __repr__(self) -> str:
        return f"ThresholdGate(threshold={self.threshold}, release={self.release})"


class GateWrapper(Gate):
    """A gate that modifies another gate's decisions.

    :param gate: the inner gate
    """

    def __init__(self, gate: Gate) -> None:
        self.gate = gate

    @property
    def needs_cost(self) -> bool:
        return self.gate.needs_cost

    def reset(self, seed: int | None = None) -> None:
        self.gate.reset(seed)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.gate!r})"


class DelayedGate(GateWrapper):
    """Reaction delay: the takeover happens ``delay`` steps after the inner gate fires.

    The hand-back is not delayed (letting go takes no reaction).

    :param gate: the gate whose takeovers are delayed
    :param delay: steps between the inner gate firing and the takeover
    """

    def __init__(self, gate: Gate, delay: int) -> None:
        super().__init__(gate)
        if delay < 0:
            raise ValueError(f"delay={delay} is negative: pass a number of steps >= 0")
        self.delay = int(delay)
        self._countdown: int | None = None

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._countdown = None

    def __call__(self, in_control: bool, cost: float | None) -> bool:
        if in_control:
            return self.gate(True, cost)
        if self._countdown is not None:
            self._countdown -= 1
        elif self.gate(False, cost):
            self._countdown = self.delay
        if self._countdown == 0:
            self._countdown = None
            return True
        return False


class MinTakeoverGate(GateWrapper):
    """A takeover lasts at least ``min_steps`` steps before the inner gate may hand back.

    :param gate: the gate deciding takeovers and, after ``min_steps``, hand-backs
    :param min_steps: minimum expert steps per takeover
    """

    def __init__(self, gate: Gate, min_steps: int) -> None:
        super().__init__(gate)
        if min_steps < 1:
            raise ValueError(f"min_steps={min_steps} must be >= 1")
        self.min_steps = int(min_steps)
        self._held = 0

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._held = 0

    def __call__(self, in_control: bool, cost: float | None) -> bool:
        keep = self._held < self.min_steps if in_control else False
        control = keep or self.gate(in_control, cost)
        self._held = self._held + 1 if (control and in_control) else int(control)
        return control


class NoisyGate(GateWrapper):
    """An inattentive human: takeovers missed or fired at random, threshold jittered per episode.

    :param gate: the gate to perturb
    :param p_miss: probability that a takeover the inner gate fires is missed (on that step)
    :param p_false: probability of a takeover the inner gate would not fire (on each step)
    :param threshold_jitter: std of a per-episode offset added to the threshold (applied by
        shifting the cost the inner gate sees)
    :param seed: seed of the gate's random stream (re-seeded by the env's ``reset(seed=...)``)
    """

    def __init__(
        self,
        gate: Gate,
        p_miss: float = 0.0,
        p_false: float = 0.0,
        threshold_jitter: float = 0.0,
        seed: int | None = None,
    ) -> None:
        super().__init__(gate)
        for name, p in (("p_miss", p_miss), ("p_false", p_false)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name}={p} is not a probability in [0, 1]")
        if threshold_jitter < 0:
            raise ValueError(f"threshold_jitter={threshold_jitter} must be >= 0 (a standard deviation)")
        self.p_miss, self.p_false, self.threshold_jitter = p_miss, p_false, threshold_jitter
        self.rng = np.random.default_rng(seed)
        self.offset = 0.0

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.offset = float(self.rng.normal(0.0, self.threshold_jitter)) if self.threshold_jitter else 0.0

    def __call__(self, in_control: bool, cost: float | None) -> bool:
        control = self.gate(in_control, None if cost is None else cost - self.offset)
        if in_control:
            return control
        flip = self.rng.random() < (self.p_miss if control else self.p_false)
        return control != flip


class HumanGate(Gate):
    """A person decides: the expert is in control while ``pressed()`` is true (a held key, a pedal).

    It is the hook for a keyboard or joystick expert, and reads no cost.

    :param pressed: returns whether the human currently holds control
    """

    needs_cost = False

    def __init__(self, pressed: Callable[[], bool]) -> None:
        self.pressed = pressed

    def __call__(self, in_control: bool, cost: float | None) -> bool:
        return bool(self.pressed())
