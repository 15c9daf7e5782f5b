"""Continuous expert controls (the paper's section 5.1): the driving env executes a steering
override; the wrapper projects each segment a continuous expert drove and relabels its steps."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import sb3_eil  # noqa: F401  (registers the driving ids)
from sb3_eil import EIL
from sb3_eil.envs.driving import default_expert, driving_view
from sb3_eil.envs.primitives import bicycle_step
from sb3_eil.envs.projection import project_to_primitive
from sb3_eil.experts.continuous import ContinuousExpert, PurePursuitExpert
from sb3_eil.wrappers import HumanGate, InterventionWrapper
from tests.scripted import CounterEnv


def test_the_env_executes_a_steering_override_for_one_step():
    env = gym.make("sb3_eil/Hallway-v0")
    driving = env.unwrapped
    env.reset(seed=0)
    pose = driving.pose.copy()
    driving.override_steering(0.1)
    _, _, _, _, info = env.step(0)  # the hardest right is not what executes
    cfg = driving.config
    expected = bicycle_step(pose, 0.1, cfg["speed"], cfg["wheelbase"], cfg["dt"])
    np.testing.assert_allclose(info["pose"][:2], expected[:2])
    assert info["pose"][2] == pytest.approx(expected[2])
    assert info["steering"] == 0.1 and info["steering_override"]
    _, _, _, _, info = env.step(0)  # one step only: the primitive's first control again
    assert info["steering"] == driving.library.controls[0, 0] and not info["steering_override"]
    driving.override_steering(2.0)
    assert env.step(0)[4]["steering"] == cfg["max_steering"]  # clipped, as the car's steering is
    with pytest.raises(ValueError, match="steering=nan is not a finite angle"):
        driving.override_steering(math.nan)


def scripted_takeover(pressed_steps: set[int], max_steps: int, project_every: int) -> tuple[gym.Env, list[dict]]:
    """The learner drives straight; the pure pursuit expert holds control on ``pressed_steps``."""
    env = gym.make("sb3_eil/Hallway-v0", config={"max_steps": max_steps})
    clock = iter(range(10_000))
    gate = HumanGate(lambda: next(clock) in pressed_steps)
    wrapped = InterventionWrapper(
        env, PurePursuitExpert.for_env(env), gate, mode="gated", expert_obs=driving_view, project_every=project_every
    )
    wrapped.reset(seed=3)
    straight = wrapped.unwrapped.nearest_primitive(0.0)
    infos, done = [], False
    while not done:
        *_, terminated, truncated, info = wrapped.step(straight)
        infos.append(info)
        done = terminated or truncated
    return wrapped, infos


def projection_of(infos: list[dict], wrapped: gym.Env, first: int, last: int) -> int:
    """The primitive nearest the positions visited on steps ``first..last`` (from the pose before ``first``)."""
    start = infos[first - 1]["pose"]
    visited = np.array([start[:2], *(infos[t]["pose"][:2] for t in range(first, last + 1))])
    hold = wrapped.unwrapped.hold_distances(np.mean([infos[t]["expert_control"] for t in range(first, last + 1)]))
    return project_to_primitive(visited, wrapped.unwrapped.primitive_paths(start)[:, : len(visited)], hold)


def test_a_takeover_is_projected_every_h_steps_and_at_the_hand_back():
    wrapped, infos = scripted_takeover(set(range(3, 10)), max_steps=12, project_every=4)
    assert [i["intervened"] for i in infos] == [False] * 3 + [True] * 7 + [False] * 2
    assert [i["label_pending"] for i in infos] == [False] * 3 + [True] * 3 + [False] + [True] * 3 + [False] * 2
    assert [t for t, i in enumerate(infos) if "relabel" in i] == [6, 10]
    first, second = projection_of(infos, wrapped, 3, 6), projection_of(infos, wrapped, 7, 9)
    n, actions = infos[6]["relabel"]
    assert n == 4 and actions.tolist() == [first] * 4
    own = infos[10]["expert_action"]  # the hand-back step is the learner's: its label stays its own
    n, actions = infos[10]["relabel"]
    assert n == 4 and actions.tolist() == [second] * 3 + [own]
    # the projecting step carries its settled label; the steps it drove executed the expert's steering
    assert infos[6]["expert_action"] == infos[6]["executed_action"] == first
    assert all(i["steering_override"] and i["expert_control"] == i["steering"] for i in infos[3:10])
    assert not any(i["steering_override"] for i in infos[:3] + infos[10:])
    # the pure pursuit of the hallway's straight path drives nearly straight: a near-straight primitive
    controls = wrapped.unwrapped.library.controls
    assert np.abs(controls[[first, second]]).max() <= 0.17


def test_an_open_segment_is_projected_on_the_episodes_last_step():
    _, infos = scripted_takeover(set(range(2, 100)), max_steps=9, project_every=3)
    assert [t for t, i in enumerate(infos) if "relabel" in i] == [4, 7, 8]
    assert [infos[t]["relabel"][0] for t in (4, 7, 8)] == [3, 3, 1]
    assert not infos[-1]["label_pending"]


def test_expert_mode_projects_every_horizon_until_the_crash():
    env = gym.make("sb3_eil/RightTurn-v0")
    wrapped = InterventionWrapper(env, PurePursuitExpert.for_env(env), mode="expert", expert_obs=driving_view)
    assert wrapped.project_every == 15  # the primitives' horizon
    wrapped.reset(seed=0)
    infos, done = [], False
    while not done:
        *_, terminated, truncated, info = wrapped.step(0)
        infos.append(info)
        done = terminated or truncated
    # pure pursuit cuts the corner's wall tip (the reference path does): a termination at step 25
    assert terminated and infos[-1]["collision"] and len(infos) == 25
    assert [(t, i["relabel"][0]) for t, i in enumerate(infos) if "relabel" in i] == [(14, 15), (24, 10)]


def test_continuous_experts_are_refused_where_they_cannot_drive():
    hallway = gym.make("sb3_eil/Hallway-v0")
    expert = PurePursuitExpert.for_env(hallway)
    with pytest.raises(TypeError, match="has no override_steering, nearest_primitive, hold_distances, primitive_paths"):
        InterventionWrapper(CounterEnv(), expert, HumanGate(lambda: True))
    with pytest.raises(ValueError, match=r"project_every=16 must be in \[1, 15\]"):
        InterventionWrapper(hallway, expert, HumanGate(lambda: True), project_every=16)
    with pytest.raises(ValueError, match="mode='label' needs the expert's label"):
        InterventionWrapper(hallway, expert, HumanGate(lambda: True), mode="label")
    with pytest.raises(ValueError, match="has no discrete action without the primitive library"):
        ContinuousExpert().act(None)
    with pytest.raises(ValueError, match="expert_obs=sb3_eil.envs.driving.driving_view"):
        expert.act_continuous(np.zeros((64, 5)))


def test_the_pure_pursuit_drives_the_hallway_and_judges_with_its_base():
    env = gym.make("sb3_eil/Hallway-v0")
    expert = PurePursuitExpert.for_env(env, base=default_expert())
    assert expert.has_cost and expert.default_threshold == 0.0
    assert not PurePursuitExpert.for_env(env).has_cost
    wrapped = InterventionWrapper(env, expert, mode="expert", expert_obs=driving_view)
    wrapped.reset(seed=1)
    done = False
    while not done:
        *_, terminated, truncated, info = wrapped.step(0)
        done = terminated or truncated
    assert info["is_success"]
    view = driving_view(env)
    assert expert.cost(view, 5) == default_expert().cost(view["features"], 5)


def test_eil_learns_from_a_continuous_expert_with_its_projected_labels():
    th.manual_seed(0)
    env = gym.make("sb3_eil/Hallway-v0", config={"max_steps": 20})
    expert = PurePursuitExpert.for_env(env, base=default_expert())
    wrapped = InterventionWrapper(env, expert, expert_obs=driving_view)
    model = EIL(wrapped, validation_set=None, n_demo_episodes=0, seed=0)  # random weights: taken over
    model.learn(n_iterations=1)
    episode = model.closed_episodes[-1]
    assert any(i["intervened"] for i in episode.infos)
    # the protocol replayed: each step's label, overwritten by every relabel that covers it
    labels = [i["expert_action"] for i in episode.infos]
    for t, info in enumerate(episode.infos):
        if "relabel" in info:
            n, actions = info["relabel"]
            labels[t + 1 - n : t + 1] = actions.tolist()
    assert not any(i["label_pending"] for i in episode.infos[-1:])
    np.testing.assert_array_equal(model.replay_buffer.array("expert_actions")[-len(labels) :], labels)


def test_the_yaml_factory_passes_project_every():
    from sb3_eil.wrappers import intervention_wrapper

    env = gym.make("sb3_eil/Hallway-v0")
    wrapped = intervention_wrapper(
        env, PurePursuitExpert.for_env(env), gate=HumanGate(lambda: True), expert_obs=driving_view, project_every=3
    )
    assert wrapped.project_every == 3


class FixedControl(ContinuousExpert):
    """Steers with one given value, whatever it is."""

    def __init__(self, control: object) -> None:
        super().__init__()
        self.control = control

    def act_continuous(self, obs: object) -> object:
        return self.control


@pytest.mark.parametrize("control", [math.nan, math.inf, "left", True, None])
def test_a_control_that_is_no_finite_angle_is_refused_naming_the_step(control):
    env = InterventionWrapper(gym.make("sb3_eil/Hallway-v0"), FixedControl(control), mode="expert")
    env.reset(seed=0)
    with pytest.raises(
        ValueError, match=r"step 0: expert .* returned control .*: act_continuous\(obs\) must return a finite"
    ):
        env.step(0)


def test_a_one_element_control_array_is_its_angle():
    env = InterventionWrapper(gym.make("sb3_eil/Hallway-v0"), FixedControl(np.array([0.1])), mode="expert")
    env.reset(seed=0)
    assert env.step(0)[4]["expert_control"] == 0.1
