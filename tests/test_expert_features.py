"""ExpertFeaturesExtractor: the DQN expert's hidden layer, frozen, under a 27-parameter linear head."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN

from sb3_eil import EIL
from sb3_eil.common.policies import LinearPolicy
from sb3_eil.experts import ExpertFeaturesExtractor, make_expert
from sb3_eil.experts.shipped import shipped_path
from sb3_eil.wrappers import InterventionWrapper

CAR_ID = "sb3_eil/CarRacingSteer-v0"
CAR_SPACE = spaces.Box(0.0, 1.0, (64,), np.float32)


def linear_policy(expert=CAR_ID) -> LinearPolicy:
    return LinearPolicy(
        CAR_SPACE,
        spaces.Discrete(3),
        lambda _: 1e-2,
        features_extractor_class=ExpertFeaturesExtractor,
        features_extractor_kwargs={"expert": expert},
    )


def observations(n: int = 16) -> th.Tensor:
    return th.as_tensor(np.random.default_rng(0).random((n, 64), dtype=np.float32))


def test_output_is_the_experts_hidden_layer():
    obs = observations()
    model = make_expert(CAR_ID).model
    first = model.q_net.q_net[0]
    expected = th.tanh(obs @ first.weight.T + first.bias)
    extractor = ExpertFeaturesExtractor(CAR_SPACE, expert=CAR_ID)
    assert extractor.features_dim == 8
    th.testing.assert_close(extractor(obs), expected)
    # the expert's output layer on these features gives back its Q-values
    th.testing.assert_close(model.q_net.q_net[-1](extractor(obs)), model.q_net(obs))


def test_a_path_or_a_model_gives_the_same_features():
    obs = observations()
    by_id = ExpertFeaturesExtractor(CAR_SPACE, expert=CAR_ID)(obs)
    th.testing.assert_close(ExpertFeaturesExtractor(CAR_SPACE, expert=str(shipped_path(CAR_ID)))(obs), by_id)
    th.testing.assert_close(ExpertFeaturesExtractor(CAR_SPACE, expert=make_expert(CAR_ID).model)(obs), by_id)


def test_linear_policy_on_top_has_the_papers_27_trainable_parameters():
    policy = linear_policy()
    trainable = [p for p in policy.parameters() if p.requires_grad]
    assert sum(p.numel() for p in trainable) == 8 * 3 + 3
    frozen = [p.detach().clone() for p in policy.features_extractor.parameters()]
    loss = policy(observations()).pow(2).mean()
    policy.optimizer.zero_grad()
    loss.backward()
    policy.optimizer.step()
    for before, after in zip(frozen, policy.features_extractor.parameters(), strict=True):
        assert after.grad is None
        th.testing.assert_close(after, before)


def test_a_learner_with_expert_features_survives_save_and_load(tmp_path):
    env = InterventionWrapper(gym.make(CAR_ID), make_expert(CAR_ID))
    policy_kwargs = {
        "features_extractor_class": ExpertFeaturesExtractor,
        "features_extractor_kwargs": {"expert": CAR_ID},
    }
    model = EIL("LinearPolicy", env, policy_kwargs=policy_kwargs, seed=0)
    assert sum(p.numel() for p in model.trainable_parameters()) == 27
    with th.no_grad():
        model.policy.q_net[0].weight.normal_()
    model.save(tmp_path / "eil")
    loaded = EIL.load(tmp_path / "eil")
    assert loaded.policy_kwargs["features_extractor_kwargs"] == {"expert": CAR_ID}
    obs = observations()
    th.testing.assert_close(loaded.policy(obs), model.policy(obs))
    env.close()


def test_bad_experts_are_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="neither a shipped expert"):
        ExpertFeaturesExtractor(CAR_SPACE, expert="sb3_eil/NoSuchEnv-v0")
    with pytest.raises(ValueError, match=r"observations of shape \(64,\)"):
        ExpertFeaturesExtractor(spaces.Box(0.0, 1.0, (4,), np.float32), expert=CAR_ID)
    linear = DQN("MlpPolicy", "CartPole-v1", policy_kwargs={"net_arch": []}, buffer_size=10)
    with pytest.raises(ValueError, match="no hidden layer"):
        ExpertFeaturesExtractor(linear.observation_space, expert=linear)
