"""gym-hil interop: an env that reports its interventions in ``info`` (InterventionWrapper.from_info),
and our wrapper's info read as theirs (``is_intervention``, ``teleop_action``)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv

import sb3_eil  # noqa: F401  (registers the driving ids)
from sb3_eil import EIL
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION
from sb3_eil.envs.driving import default_expert
from sb3_eil.wrappers import InterventionWrapper

LEFT, STAY, RIGHT = 0, 1, 2


class HilLineEnv(gym.Env):
    """A gym-hil-style env: a car on a line, a human inside who takes over in bad states.

    ``x`` starts at 0; the goal is ``x = goal`` (terminated, ``succeed``). The human takes over
    when ``x <= -2`` and steers right until ``x >= 0``; the executed action is ``teleop_action``
    every step (as gym-hil writes it), ``is_intervention`` whether it was the human's. Truncated
    after ``length`` steps. ``continuous`` reports the human's action as a float in [-1, 1].
    """

    def __init__(self, length: int = 8, goal: int = 4, continuous: bool = False) -> None:
        self.observation_space = spaces.Box(-10.0, 10.0, shape=(1,), dtype=np.float32)
        self.action_space = spaces.Discrete(3)
        self.length, self.goal, self.continuous = length, goal, continuous
        self.x = self.t = 0
        self.human = False

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.t = 0
        self.human = False
        return np.array([self.x], dtype=np.float32), {}

    def step(self, action):
        self.human = self.x <= -2 or (self.human and self.x < 0)
        executed = RIGHT if self.human else int(action)
        self.x += executed - 1
        self.t += 1
        success = self.x >= self.goal
        teleop = float(executed - 1) if self.continuous else executed
        info = {"is_intervention": self.human, "teleop_action": teleop, "succeed": success}
        return np.array([self.x], dtype=np.float32), 0.0, success, self.t >= self.length and not success, info


def rollout(env: gym.Env, actions: list[int]) -> list[dict]:
    env.reset(seed=0)
    return [env.step(a)[4] for a in actions]


def test_from_info_reads_the_gate_and_the_expert_action_from_the_envs_report():
    env = InterventionWrapper.from_info(HilLineEnv(), mode="gated")
    infos = rollout(env, [LEFT] * 8)  # x: -1 -2 | -1 0 | -1 -2 | -1 0
    assert [i["intervened"] for i in infos] == [False, False, True, True, False, False, True, True]
    assert [i["takeover"] for i in infos] == [False, False, True, False, False, False, True, False]
    assert [i["expert_sample"] for i in infos] == [i["intervened"] for i in infos]
    assert [i["expert_action"] for i in infos] == [0, 0, 2, 2, 0, 0, 2, 2]
    assert [i["executed_action"] for i in infos] == [0, 0, 2, 2, 0, 0, 2, 2]
    assert [i["learner_action"] for i in infos] == [0] * 8
    assert [i["is_success"] for i in infos] == [False] * 8  # from "succeed"
    assert not any(i["label_pending"] for i in infos) and all(i["expert_cost"] is None for i in infos)
    assert env.counters() == {"total_steps": 8, "expert_samples": 4, "takeovers": 2, "would_takeovers": 0}


def test_monitor_mode_reports_the_same_steps_and_counts_would_be_takeovers():
    env = InterventionWrapper.from_info(HilLineEnv())
    infos = rollout(env, [LEFT] * 8)
    assert [i["intervened"] for i in infos] == [False, False, True, True, False, False, True, True]
    assert env.counters()["would_takeovers"] == 2 and env.counters()["takeovers"] == 0


def test_next_success_and_own_is_success_are_read():
    class NextSuccess(HilLineEnv):
        def step(self, action):
            obs, reward, terminated, truncated, info = super().step(action)
            info["next.success"] = info.pop("succeed")
            return obs, reward, terminated, truncated, info

    infos = rollout(InterventionWrapper.from_info(NextSuccess(goal=2)), [RIGHT, RIGHT])
    assert [i["is_success"] for i in infos] == [False, True]


def test_a_continuous_teleop_action_needs_to_discrete():
    env = InterventionWrapper.from_info(HilLineEnv(continuous=True), mode="gated")
    with pytest.raises(ValueError, match=r"step 2: info\['teleop_action'\] = 1.0 is not an action .* to_discrete="):
        rollout(env, [LEFT] * 3)
    env = InterventionWrapper.from_info(HilLineEnv(continuous=True), to_discrete=lambda u: round(u) + 1, mode="gated")
    assert [i["expert_action"] for i in rollout(env, [LEFT] * 4)] == [0, 0, 2, 2]
    assert env.unwrapped.x == 0


def test_bad_envs_and_modes_are_refused_by_name():
    class Continuous(HilLineEnv):
        def __init__(self):
            super().__init__()
            self.action_space = spaces.Box(-1.0, 1.0, (1,))

    with pytest.raises(TypeError, match="needs a Discrete action space.*discretise"):
        InterventionWrapper.from_info(Continuous())

    class Silent(HilLineEnv):
        def step(self, action):
            obs, reward, terminated, truncated, info = super().step(action)
            del info["is_intervention"]
            return obs, reward, terminated, truncated, info

    with pytest.raises(KeyError, match="step 0: the env's info has no 'is_intervention'"):
        rollout(InterventionWrapper.from_info(Silent()), [LEFT])
    for mode in ("expert", "label"):
        with pytest.raises(ValueError, match="n_demo_episodes=0"):
            InterventionWrapper.from_info(HilLineEnv(), mode=mode)


def test_label_failures_is_off_unless_the_env_reports_truncation_and_is_readable_through_a_vec_env():
    assert InterventionWrapper.from_info(HilLineEnv()).label_failures is False
    vec = DummyVecEnv([lambda: InterventionWrapper.from_info(HilLineEnv(), label_failures=True)])
    assert vec.get_attr("label_failures") == [True]
    ours = InterventionWrapper(gym.make("sb3_eil/Hallway-v0"), default_expert())
    assert ours.label_failures is None  # the algorithm's own setting holds


def test_eil_trains_on_a_reporting_env_with_no_expert_object():
    th.manual_seed(0)
    env = InterventionWrapper.from_info(HilLineEnv(length=12))
    model = EIL("MlpPolicy", env, n_demo_episodes=0, alpha_l=1, gradient_steps=200, learning_rate=3e-2, seed=0)
    # the learner's first greedy action is LEFT from every state: its first episode is the known pattern
    with th.no_grad():
        model.policy.q_net[-1].bias.add_(th.tensor([0.0, 3.0, 6.0]))
    model.learn(n_iterations=1)
    first = model.closed_episodes[0]
    assert [i["intervened"] for i in first.infos] == [False, False, True, True] * 3
    n = np.uint8
    assert first.labels.tolist() == [n(GOOD), n(BAD), n(INTERVENTION), n(INTERVENTION)] * 3
    assert model.expert_samples == 6
    assert model.replay_buffer.size() == 12
    model.learn(n_iterations=4, reset_num_timesteps=False)
    # learned from the takeovers: at -1 (BAD to go left) and -2 (the human goes right), not left
    actions, _ = model.predict(np.array([[-1.0], [-2.0]], dtype=np.float32), deterministic=True)
    assert LEFT not in actions.tolist()


def test_eils_default_demonstration_is_refused_with_the_fix_when_the_model_is_built():
    with pytest.raises(ValueError, match="n_demo_episodes=0"):
        EIL("MlpPolicy", InterventionWrapper.from_info(HilLineEnv()), seed=0)


class FailingLineEnv(HilLineEnv):
    """Terminates without success at ``x = -1`` (before the human's threshold): a failure, or a
    time-out reported as a termination, as loops of that ecosystem may do."""

    def step(self, action):
        obs, reward, _, truncated, info = super().step(action)
        return obs, reward, self.x <= -1, truncated, info


@pytest.mark.parametrize(("env_label_failures", "bad_rows"), [(False, 0), (True, 1)])
def test_the_loop_reads_the_envs_label_failures(env_label_failures, bad_rows):
    env = InterventionWrapper.from_info(FailingLineEnv(), label_failures=env_label_failures)
    model = EIL("MlpPolicy", env, n_demo_episodes=0, alpha_l=1, seed=0)  # label_failures=True, its default
    with th.no_grad():  # greedy LEFT: one step to x = -1, terminated without success
        model.policy.q_net[-1].bias.add_(th.tensor([0.0, 3.0, 6.0]))
    model.learn(n_iterations=1)
    labels = model.closed_episodes[0].labels.tolist()
    assert labels == [BAD if bad_rows else GOOD]


def test_our_info_reads_as_gym_hils_keys_and_from_info_reads_it_back():
    inner = InterventionWrapper(gym.make("sb3_eil/RightTurn-v0"), default_expert(), mode="gated")
    outer = InterventionWrapper.from_info(inner, mode="gated")
    outer.reset(seed=0)
    straight = outer.unwrapped.nearest_primitive(0.0)
    infos = []
    for t in range(30):
        # straight ahead, then the hardest right for a while: the expert takes over and hands back
        *_, terminated, truncated, info = outer.step(0 if 5 <= t < 8 else straight)
        infos.append(dict(info))
        if terminated or truncated:
            break
    assert any(i["is_intervention"] for i in infos) and not all(i["is_intervention"] for i in infos)
    assert all(i["is_intervention"] == i["intervened"] for i in infos)
    assert all(i["teleop_action"] == i["executed_action"] for i in infos)
    assert outer.counters()["takeovers"] == inner.counters()["takeovers"] > 0
    assert outer.counters()["expert_samples"] == inner.counters()["expert_samples"]
