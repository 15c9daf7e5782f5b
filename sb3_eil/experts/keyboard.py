"""A person at the keyboard (or a gamepad) as the expert: :class:`KeyboardExpert`, its key maps and its gate.

Holding the takeover key (Space) or a steering key takes control. The action is that of the key
pressed last among those held, or the map's idle action. Releasing every key hands control
back, and the learner's action executes that very step. :meth:`KeyboardExpert.gate` is the
:class:`~sb3_eil.wrappers.HumanGate` that reads it. Held keys are tracked from ``KEYDOWN`` /
``KEYUP`` events, not ``pygame.key.get_pressed()``. So the events a program posts (a test, a
replay) drive it as a keyboard does.

Key maps (:func:`key_map_for` picks one for an env):

- the motion-primitive tasks (:func:`primitive_key_map`): left / straight / right, Shift for full
  lock;
- ``sb3_eil/CarRacingSteer-v0`` (:func:`steering_key_map`): its steering actions;
- highway-env's meta-actions (:func:`meta_action_key_map`), in highway-env's own layout;
- any other ``Discrete(n)`` env, ``n <= 10`` (:func:`number_key_map`): the number keys.

A connected gamepad works too. Its first button is the takeover key, and its left stick steers.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_eil.envs.projection import nearest_primitive  # a key steers to the primitive the wrapper labels it with
from sb3_eil.experts.base import Expert
from sb3_eil.wrappers.gates import HumanGate

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # no banner on every sb3-eil teleop start
import pygame  # after the banner setting

#: Keys that take control without choosing an action (the map's idle action).
TAKEOVER_KEYS = (pygame.K_SPACE,)
#: Keys that select a binding's strong action while held.
SHIFT_KEYS = (pygame.K_LSHIFT, pygame.K_RSHIFT)
#: Stick deflection below which a gamepad's stick counts as centred.
DEADZONE = 0.25

#: A gamepad's stick ``(x, y)`` in ``[-1, 1]`` (right and down positive) -> an action, or None when centred.
Stick = Callable[[float, float], int | None]


@dataclass(frozen=True)
class Binding:
    """Keys that choose one action while held.

    :param keys: the pygame key codes (any of them)
    :param label: what the action does, shown on screen
    :param action: the action chosen
    :param strong_action: the action chosen while Shift is held too (None: ``action``)
    :param strong_label: what the strong action does
    """

    keys: tuple[int, ...]
    label: str
    action: int
    strong_action: int | None = None
    strong_label: str = ""

    def describe(self) -> str:
        """``"left/a: left (shift: hard left)"``: the keys and what they do."""
        keys = "/".join(pygame.key.name(key) for key in self.keys)
        strong = f" (shift: {self.strong_label})" if self.strong_action is not None else ""
        return f"{keys}: {self.label}{strong}"


@dataclass(frozen=True)
class KeyMap:
    """What each key does for one env.

    :param name: the map's name, shown on screen
    :param bindings: the action keys
    :param idle_action: the action while only the takeover key is held
    :param idle_label: what the idle action does
    :param stick: a gamepad's stick to an action (None: the stick is not used)
    :param takeover_keys: keys that take control with the idle action
    """

    name: str
    bindings: tuple[Binding, ...]
    idle_action: int
    idle_label: str
    stick: Stick | None = None
    takeover_keys: tuple[int, ...] = TAKEOVER_KEYS

    def legend(self) -> list[str]:
        """The lines shown on screen: each binding, then the takeover key."""
        takeover = "/".join(pygame.key.name(key) for key in self.takeover_keys)
        return [*(b.describe() for b in self.bindings), f"{takeover} (hold): take over, {self.idle_label}"]

    def action_of(self, held: Sequence[int], strong: bool = False) -> int | None:
        """The action of the binding key pressed last among ``held`` (oldest first), or None.

        :param held: the keys held, in the order they were pressed
        :param strong: Shift is held: a binding's strong action where it has one
        """
        for key in reversed(held):
            for binding in self.bindings:
                if key in binding.keys:
                    return binding.strong_action if strong and binding.strong_action is not None else binding.action
        return None

    def is_control_key(self, key: int) -> bool:
        """Whether holding ``key`` takes control (a binding's key or a takeover key)."""
        return key in self.takeover_keys or any(key in b.keys for b in self.bindings)


def primitive_key_map(controls: np.ndarray, max_steering: float, strength: float = 0.5) -> KeyMap:
    """Left / straight / right for a motion-primitive library, Shift for full lock.

    Each key chooses the primitive nearest to holding ``strength`` of full lock. The gamepad's
    stick steers in proportion to its deflection.

    :param controls: the library's steering sequences, shape ``(n_primitives, H)`` (index 0 the
        hardest right turn, as :func:`sb3_eil.envs.primitives.build_library` sorts them)
    :param max_steering: full lock (rad)
    :param strength: the fraction of full lock of a plain arrow key, in ``(0, 1]``
    """
    if not 0.0 < strength <= 1.0:
        raise ValueError(f"strength={strength} must be a fraction of full lock in (0, 1]")

    def steer(fraction: float) -> int:
        return nearest_primitive(controls, fraction * max_steering)

    straight = steer(0.0)
    bindings = (
        Binding((pygame.K_LEFT, pygame.K_a), "left", steer(strength), steer(1.0), "full left"),
        Binding((pygame.K_UP, pygame.K_w), "straight", straight),
        Binding((pygame.K_RIGHT, pygame.K_d), "right", steer(-strength), steer(-1.0), "full right"),
    )
    return KeyMap("motion primitives", bindings, straight, "straight", stick=lambda x, y: steer(-x))


def steering_key_map(steering: Sequence[float]) -> KeyMap:
    """Left / straight / right for discrete steering values (``sb3_eil/CarRacingSteer-v0``: -1 is left).

    :param steering: the steering value of each action
    """
    values = np.asarray(steering, dtype=np.float64)
    left, straight, right = int(np.argmin(values)), int(np.argmin(np.abs(values))), int(np.argmax(values))
    bindings = (
        Binding((pygame.K_LEFT, pygame.K_a), "left", left),
        Binding((pygame.K_UP, pygame.K_w), "straight", straight),
        Binding((pygame.K_RIGHT, pygame.K_d), "right", right),
    )
    return KeyMap("steering", bindings, straight, "straight", stick=lambda x, y: int(np.argmin(np.abs(values - x))))


#: highway-env's keyboard layout (its ``EventHandler``): the road runs left to right on screen.
META_ACTION_KEYS = {
    "LANE_LEFT": (pygame.K_UP, "lane left"),
    "LANE_RIGHT": (pygame.K_DOWN, "lane right"),
    "FASTER": (pygame.K_RIGHT, "faster"),
    "SLOWER": (pygame.K_LEFT, "slower"),
}


def meta_action_key_map(actions_indexes: dict[str, int]) -> KeyMap:
    """highway-env's meta-actions in its own layout: up / down change lane, right / left speed up / slow down.

    The stick: its larger deflection past one half chooses (up: lane left, right: faster).

    :param actions_indexes: meta-action name -> action (``DiscreteMetaAction.actions_indexes``)
    """
    if "IDLE" not in actions_indexes:
        raise ValueError(f"the meta-actions {sorted(actions_indexes)} have no IDLE: cannot build the key map")
    bindings = tuple(
        Binding((key,), label, actions_indexes[name])
        for name, (key, label) in META_ACTION_KEYS.items()
        if name in actions_indexes
    )

    def stick(x: float, y: float) -> int | None:
        if max(abs(x), abs(y)) < 0.5:
            return None
        name = ("FASTER" if x > 0 else "SLOWER") if abs(x) > abs(y) else ("LANE_RIGHT" if y > 0 else "LANE_LEFT")
        return actions_indexes.get(name)

    return KeyMap("highway-env meta-actions", bindings, actions_indexes["IDLE"], "idle", stick=stick)


#: The number keys, top row and keypad, for actions 0-9.
NUMBER_KEYS = tuple((getattr(pygame, f"K_{i}"), getattr(pygame, f"K_KP{i}")) for i in range(10))


def number_key_map(n_actions: int, idle_action: int = 0) -> KeyMap:
    """Number key ``i`` chooses action ``i`` of a ``Discrete(n_actions)`` env, ``n_actions <= 10``.

    :param n_actions: the number of actions
    :param idle_action: the action while only the takeover key is held
    """
    if not 1 <= n_actions <= len(NUMBER_KEYS):
        raise ValueError(
            f"number keys choose among at most {len(NUMBER_KEYS)} actions, the env has {n_actions}: "
            "build a KeyMap with a Binding per action you need"
        )
    if not 0 <= idle_action < n_actions:
        raise ValueError(f"idle_action={idle_action} is not an action of Discrete({n_actions})")
    bindings = tuple(Binding(NUMBER_KEYS[i], f"action {i}", i) for i in range(n_actions))
    return KeyMap("number keys", bindings, idle_action, f"action {idle_action}")


def key_map_for(env: gym.Env) -> KeyMap:
    """The key map of an env: the driving tasks', CarRacingSteer's, highway-env's, or the number keys.

    :param env: the env (possibly wrapped)
    """
    from sb3_eil.envs.driving import PrimitiveDrivingEnv

    base = env.unwrapped
    if isinstance(base, PrimitiveDrivingEnv):
        return primitive_key_map(base.library.controls, base.library.max_steering)
    layer: Any = env
    while isinstance(layer, gym.Wrapper):
        if type(layer).__name__ == "SteeringActions":  # by name: its module imports OpenCV
            return steering_key_map(layer.get_wrapper_attr("steering"))
        layer = layer.env
    indexes = getattr(getattr(base, "action_type", None), "actions_indexes", None)
    if isinstance(indexes, dict):
        return meta_action_key_map(indexes)
    if isinstance(env.action_space, spaces.Discrete):
        return number_key_map(int(env.action_space.n))
    raise ValueError(f"no key map for the action space {env.action_space}: pass a KeyMap to KeyboardExpert")


class KeyboardExpert(Expert):
    """A person at the keyboard or a gamepad: in control while a control key is held (no cost).

    Feed it the window's events with :meth:`handle`. The wrapper then asks :meth:`act` for the
    action, and the gate (:meth:`gate`) whether the person holds control.

    :param key_map: what the keys do (:func:`key_map_for` gives the one of an env)
    :param deadzone: stick deflection below which a gamepad's stick is centred
    """

    def __init__(self, key_map: KeyMap, deadzone: float = DEADZONE) -> None:
        super().__init__(None)
        self.key_map = key_map
        self.deadzone = float(deadzone)
        #: the control keys held, in the order they were pressed
        self.held: list[int] = []
        self._shift: set[int] = set()
        self._stick = [0.0, 0.0]
        self._buttons: set[int] = set()
        self._joysticks: dict[int, Any] = {}  # pygame closes a joystick whose object is dropped

    @classmethod
    def for_env(cls, env: gym.Env, deadzone: float = DEADZONE) -> KeyboardExpert:
        """The expert with the env's key map (:func:`key_map_for`).

        :param env: the env (possibly wrapped)
        :param deadzone: stick deflection below which a gamepad's stick is centred
        """
        return cls(key_map_for(env), deadzone)

    def handle(self, event: Any) -> bool:
        """Track held keys, buttons and the stick from one pygame event; True when the event was a control.

        :param event: a pygame event (others are ignored)
        """
        if event.type in (pygame.KEYDOWN, pygame.KEYUP):
            return self._key(event.key, event.type == pygame.KEYDOWN)
        if event.type == pygame.JOYDEVICEADDED:
            joystick = pygame.joystick.Joystick(event.device_index)
            self._joysticks[joystick.get_instance_id()] = joystick
        elif event.type == pygame.JOYDEVICEREMOVED:
            self._joysticks.pop(event.instance_id, None)
            self._stick, self._buttons = [0.0, 0.0], set()
        elif event.type == pygame.JOYAXISMOTION and event.axis in (0, 1):
            self._stick[event.axis] = float(event.value)
        elif event.type in (pygame.JOYBUTTONDOWN, pygame.JOYBUTTONUP):
            (self._buttons.add if event.type == pygame.JOYBUTTONDOWN else self._buttons.discard)(event.button)
        else:
            return False
        return True

    def handle_all(self, events: Iterable[Any]) -> None:
        """:meth:`handle` each event, in order.

        :param events: pygame events
        """
        for event in events:
            self.handle(event)

    def _key(self, key: int, down: bool) -> bool:
        if key in SHIFT_KEYS:
            (self._shift.add if down else self._shift.discard)(key)
            return True
        if not self.key_map.is_control_key(key):
            return False
        if key in self.held:
            self.held.remove(key)
        if down:
            self.held.append(key)
        return True

    def release_all(self) -> None:
        """Forget every held key and button (the window lost focus: their KEYUP will not come)."""
        self.held.clear()
        self._shift.clear()
        self._buttons.clear()
        self._stick = [0.0, 0.0]

    def _stick_action(self) -> int | None:
        if self.key_map.stick is None or max(abs(v) for v in self._stick) < self.deadzone:
            return None
        return self.key_map.stick(*self._stick)

    def in_control(self) -> bool:
        """Whether the person holds control: a control key, the gamepad's first button or its stick."""
        return bool(self.held) or 0 in self._buttons or self._stick_action() is not None

    def action(self) -> int:
        """The chosen action: the key pressed last, else the stick, else the idle action."""
        chosen = self.key_map.action_of(self.held, strong=bool(self._shift))
        if chosen is None:
            chosen = self._stick_action()
        return self.key_map.idle_action if chosen is None else chosen

    def act(self, obs: Any) -> int:
        return self.action()

    def act_masked(self, obs: Any, action_mask: np.ndarray | None) -> int:
        """:meth:`action`; an unavailable one is replaced by the idle action (or the first available)."""
        chosen = self.action()
        if action_mask is None or action_mask[chosen]:
            return chosen
        mask = np.asarray(action_mask, dtype=bool)
        return self.key_map.idle_action if mask[self.key_map.idle_action] else int(np.flatnonzero(mask)[0])

    def gate(self) -> HumanGate:
        """The gate of this expert: in control while :meth:`in_control` (reads no cost)."""
        return HumanGate(self.in_control)

    def __repr__(self) -> str:
        return f"KeyboardExpert({self.key_map.name})"
