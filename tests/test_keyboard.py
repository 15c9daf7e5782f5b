"""KeyboardExpert and its gate: held keys from KEYDOWN / KEYUP events take over and hand back; the key maps."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import sb3_eil  # noqa: F401  (registers the envs)
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION, label_episode
from sb3_eil.eil import EIL
from sb3_eil.experts.keyboard import (
    KeyboardExpert,
    key_map_for,
    meta_action_key_map,
    nearest_primitive,
    number_key_map,
    pygame,
)
from sb3_eil.wrappers import InterventionWrapper

#: The 64-primitive library's constant-steering primitives: full right, half right, straight, half left, full left.
FULL_RIGHT, HALF_RIGHT, STRAIGHT, HALF_LEFT, FULL_LEFT = 0, 16, 31, 46, 63


@pytest.fixture
def display(monkeypatch):
    """SDL's offscreen video driver (never "dummy": highway-env draws black), so events can be posted."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "offscreen")
    pygame.display.init()
    pygame.event.clear()
    yield
    pygame.display.quit()


def key(down: bool, code: int) -> pygame.event.Event:
    return pygame.event.Event(pygame.KEYDOWN if down else pygame.KEYUP, key=code, mod=0)


def feed(expert: KeyboardExpert, *events: pygame.event.Event) -> None:
    """Post events to pygame's queue and hand the expert what the queue gives back, as a window loop does."""
    for event in events:
        pygame.event.post(event)
    expert.handle_all(pygame.event.get())


def test_keydown_keyup_events_take_over_and_hand_back_and_the_labels_follow(display):
    env = gym.make("sb3_eil/Hallway-v0", max_episode_steps=8)
    expert = KeyboardExpert.for_env(env)
    wrapper = InterventionWrapper(env, expert, expert.gate(), mode="gated")
    wrapper.reset(seed=0)
    script = {
        2: [key(True, pygame.K_LEFT)],
        3: [key(True, pygame.K_LSHIFT)],  # Shift held too: full lock
        4: [key(False, pygame.K_LSHIFT)],
        5: [key(False, pygame.K_LEFT)],  # let go: the learner's action executes this very step
    }
    infos, truncated = [], False
    for step in range(8):
        feed(expert, *script.get(step, []))
        _, _, terminated, truncated, info = wrapper.step(STRAIGHT)  # the learner drives straight
        infos.append(info)
        assert not terminated
    intervened = [info["intervened"] for info in infos]
    assert truncated
    assert intervened == [False, False, True, True, True, False, False, False]
    assert [info["executed_action"] for info in infos] == [31, 31, HALF_LEFT, FULL_LEFT, HALF_LEFT, 31, 31, 31]
    assert [info["expert_cost"] for info in infos] == [None] * 8  # a person has no cost
    assert wrapper.takeovers == 1
    # EIL's labels of the pattern: the 2 learner steps before the takeover (fewer than alpha_l) BAD,
    # the 3 expert steps INTERVENTION, the learner's last segment (a truncation) GOOD
    labels = EIL(wrapper, seed=0).label_steps(np.array(intervened), failed=False)
    assert labels.tolist() == [BAD, BAD, INTERVENTION, INTERVENTION, INTERVENTION, GOOD, GOOD, GOOD]
    assert labels.tolist() == label_episode(intervened, alpha_l=15, alpha_e=0).tolist()
    env.close()


def test_the_key_pressed_last_wins_and_the_takeover_key_alone_drives_the_idle_action(display):
    expert = KeyboardExpert.for_env(gym.make("sb3_eil/RightTurn-v0"))
    assert (expert.in_control(), expert.action()) == (False, STRAIGHT)
    feed(expert, key(True, pygame.K_LEFT), key(True, pygame.K_RIGHT))
    assert (expert.in_control(), expert.action()) == (True, HALF_RIGHT)
    feed(expert, key(False, pygame.K_RIGHT))
    assert expert.action() == HALF_LEFT
    feed(expert, key(False, pygame.K_LEFT), key(True, pygame.K_SPACE))
    assert (expert.in_control(), expert.action()) == (True, STRAIGHT)
    feed(expert, key(True, pygame.K_d), key(True, pygame.K_RSHIFT))
    assert expert.action() == FULL_RIGHT
    feed(expert, key(True, pygame.K_q))  # not a control key: ignored
    assert expert.held == [pygame.K_SPACE, pygame.K_d]
    expert.release_all()  # the window lost focus: no KEYUP will come
    assert (expert.in_control(), expert.action()) == (False, STRAIGHT)


def test_the_gate_reads_no_cost_and_the_expert_has_none():
    expert = KeyboardExpert(number_key_map(2))
    assert not expert.gate().needs_cost
    assert not expert.has_cost
    assert repr(expert) == "KeyboardExpert(number keys)"


def test_the_primitive_map_picks_the_constant_steering_primitives():
    env = gym.make("sb3_eil/Hallway-v0").unwrapped
    key_map = key_map_for(env)
    held = {pygame.K_LEFT: HALF_LEFT, pygame.K_a: HALF_LEFT, pygame.K_UP: STRAIGHT, pygame.K_RIGHT: HALF_RIGHT}
    assert {k: key_map.action_of([k]) for k in held} == held
    assert [key_map.action_of([k], strong=True) for k in (pygame.K_LEFT, pygame.K_UP, pygame.K_d)] == [
        FULL_LEFT,
        STRAIGHT,
        FULL_RIGHT,
    ]
    assert np.allclose(env.library.controls[[FULL_RIGHT, HALF_RIGHT, STRAIGHT, HALF_LEFT, FULL_LEFT]].std(axis=1), 0)
    assert key_map.stick is not None
    assert [key_map.stick(x, 0.0) for x in (-1.0, -0.5, 0.0, 0.5, 1.0)] == [63, 46, 31, 16, 0]
    assert nearest_primitive(env.library.controls, 0.34) == FULL_LEFT
    assert key_map.legend() == [
        "left/a: left (shift: full left)",
        "up/w: straight",
        "right/d: right (shift: full right)",
        "space (hold): take over, straight",
    ]


def test_the_stick_steers_with_strength_and_no_joystick_is_fine(display):
    pygame.joystick.init()
    expert = KeyboardExpert.for_env(gym.make("sb3_eil/Hallway-v0"))
    assert not expert.in_control()  # whether or not a gamepad is connected: nothing is held
    feed(expert, pygame.event.Event(pygame.JOYAXISMOTION, axis=0, value=-0.5, instance_id=0, joy=0))
    assert (expert.in_control(), expert.action()) == (True, HALF_LEFT)
    feed(expert, pygame.event.Event(pygame.JOYAXISMOTION, axis=0, value=0.1, instance_id=0, joy=0))
    assert not expert.in_control()  # in the deadzone
    feed(expert, pygame.event.Event(pygame.JOYBUTTONDOWN, button=0, instance_id=0, joy=0))
    assert (expert.in_control(), expert.action()) == (True, STRAIGHT)
    feed(expert, pygame.event.Event(pygame.JOYBUTTONUP, button=0, instance_id=0, joy=0))
    assert not expert.in_control()


class SteerEnv(gym.Env):
    """CarRacing's action space, nothing else: what SteeringActions wraps."""

    action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
    observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)


def test_car_racing_steer_gets_its_steering_actions():
    from sb3_eil.envs.car_racing import SteeringActions

    key_map = key_map_for(SteeringActions(SteerEnv()))
    assert [key_map.action_of([k]) for k in (pygame.K_LEFT, pygame.K_UP, pygame.K_RIGHT)] == [0, 1, 2]
    assert key_map.idle_action == 1
    assert key_map.stick is not None and [key_map.stick(x, 0.0) for x in (-0.9, 0.3, 0.8)] == [0, 1, 2]


def test_highway_meta_actions_in_highway_envs_own_layout(display):
    env = gym.make("highway_env:highway-fast-v0", config={"action": {"type": "DiscreteMetaAction"}})
    key_map = key_map_for(env)
    keys = (pygame.K_UP, pygame.K_DOWN, pygame.K_RIGHT, pygame.K_LEFT)
    assert [key_map.action_of([k]) for k in keys] == [0, 2, 3, 4]  # LANE_LEFT, LANE_RIGHT, FASTER, SLOWER
    assert (key_map.idle_action, key_map.stick(0.0, -0.9), key_map.stick(0.9, 0.2)) == (1, 0, 3)
    assert key_map.stick(0.1, 0.2) is None
    expert = KeyboardExpert(key_map)
    feed(expert, key(True, pygame.K_UP))
    mask = np.array([False, True, True, True, True])  # no lane to the left
    assert expert.act_masked(None, mask) == 1  # an unavailable action: the idle one
    assert expert.act_masked(None, np.array([False, False, True, False, False])) == 2  # else the first available
    env.close()


def test_meta_actions_without_idle_are_refused():
    with pytest.raises(ValueError, match="no IDLE"):
        meta_action_key_map({"FASTER": 0, "SLOWER": 1})


def test_number_keys_choose_the_actions_of_any_discrete_env(display):
    expert = KeyboardExpert.for_env(gym.make("CartPole-v1"))
    assert expert.key_map.legend()[:2] == ["0/[0]: action 0", "1/[1]: action 1"]
    feed(expert, key(True, pygame.K_1))
    assert (expert.in_control(), expert.action()) == (True, 1)
    feed(expert, key(False, pygame.K_1), key(True, pygame.K_KP0))
    assert (expert.in_control(), expert.action()) == (True, 0)
    with pytest.raises(ValueError, match="at most 10 actions, the env has 11"):
        number_key_map(11)
    with pytest.raises(ValueError, match="no key map for the action space Box"):
        key_map_for(SteerEnv())
