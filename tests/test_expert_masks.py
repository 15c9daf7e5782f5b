"""Experts under action masks: act_masked chooses among the available actions, act(obs) experts keep working."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3 import DQN

from sb3_eil.common.evaluation import collect_validation_set
from sb3_eil.experts import CallableExpert, DQNExpert, Expert, LinearExpert, masked_argmin
from sb3_eil.wrappers import InterventionWrapper

#: per-action features (3 actions, 1 feature); with theta = 1 the costs are 0, 1, 2
FEATURES = np.array([[0.0], [1.0], [2.0]], dtype=np.float32)


class FirstActionUnavailable(gym.Env):
    """Action 0 is never available (it is the cheapest for a LinearExpert with theta = 1); 3 steps."""

    observation_space = spaces.Box(0.0, 2.0, (3, 1), np.float32)
    action_space = spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return FEATURES, {}

    def step(self, action):
        self.t += 1
        return FEATURES, 0.0, False, self.t >= 3, {}

    def action_masks(self) -> np.ndarray:
        return np.array([False, True, True])


class ObsOnlyExpert(Expert):
    """A user's expert written against the old protocol: act(obs) only."""

    def act(self, obs):
        return 0


def test_masked_argmin_picks_the_cheapest_available_action_and_refuses_bad_masks():
    costs = np.array([0.0, 2.0, 1.0, 1.0])
    assert masked_argmin(costs, None) == 0
    assert masked_argmin(costs, np.array([False, True, True, True])) == 2  # the first of a tie
    assert masked_argmin(costs, np.array([False, True, False, False])) == 1
    with pytest.raises(ValueError, match="marks no action as available"):
        masked_argmin(costs, np.zeros(4, dtype=bool))
    with pytest.raises(ValueError, match=r"the action mask has shape \(3,\), the expert scores \(4,\) actions"):
        masked_argmin(costs, np.ones(3, dtype=bool))


def test_experts_that_know_their_values_act_among_the_available_actions():
    expert = LinearExpert([1.0])
    assert expert.act(FEATURES) == 0 and expert.act_masked(FEATURES, np.array([False, True, True])) == 1

    model = DQN("MlpPolicy", "CartPole-v1", policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=0)
    dqn = DQNExpert(model)
    obs = np.array([0.01, -0.2, 0.03, 0.1], dtype=np.float32)
    q = dqn.q_values(obs)
    best = int(np.argmax(q))
    assert dqn.act(obs) == dqn.act_masked(obs, None) == best
    mask = np.ones(2, dtype=bool)
    mask[best] = False
    assert dqn.act_masked(obs, mask) == 1 - best


def test_the_wrapper_and_the_validation_set_hand_the_expert_the_current_mask():
    env = InterventionWrapper(FirstActionUnavailable(), LinearExpert([1.0], default_threshold=1.5), mode="expert")
    env.reset(seed=0)
    infos = [env.step(2)[-1] for _ in range(3)]
    assert [info["expert_action"] for info in infos] == [1, 1, 1]  # not 0, the unmasked argmin
    assert all(info["executed_action"] == 1 and info["action_mask"][1] for info in infos)

    validation = collect_validation_set(FirstActionUnavailable(), LinearExpert([1.0]), n_episodes=1, seed=0)
    assert validation.expert_actions.tolist() == [1, 1, 1]
    assert validation.suboptimality(np.array([1, 1, 1])) == 0.0  # the masked learner can match it


@pytest.mark.parametrize("expert", [CallableExpert(lambda obs: 0, name="obs_only"), ObsOnlyExpert()])
def test_experts_with_act_obs_alone_keep_working_and_never_execute_a_masked_action(expert):
    assert expert.act_masked(FEATURES, np.array([False, True, True])) == 0  # the default: act(obs)
    env = InterventionWrapper(FirstActionUnavailable(), expert, mode="expert")
    env.reset(seed=0)
    # its act(obs) chooses action 0, which this env marks unavailable: refused, naming the step
    with pytest.raises(
        ValueError,
        match=r"step 0: expert .* chose action 0, which the env's action_masks\(\) marks unavailable.*act_masked",
    ):
        env.step(1)
    available = InterventionWrapper(FirstActionUnavailable(), CallableExpert(lambda obs: 2), mode="expert")
    available.reset(seed=0)
    assert available.step(1)[-1]["executed_action"] == 2
