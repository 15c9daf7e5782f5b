"""Options beyond the paper's defaults: a demonstrator, the learner's rejected proposals as BAD
rows, feature columns left out of the learner's view."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from scripted import CounterEnv

from sb3_eil import EIL
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION
from sb3_eil.common.policies import ActionFeaturePolicy
from sb3_eil.experts import CallableExpert
from sb3_eil.wrappers import InterventionWrapper, ThresholdGate

G, B, I = int(GOOD), int(BAD), int(INTERVENTION)
#: the scripted expert's cost of any other action than 1, step by step: the gate (threshold 2,
#: release 1) takes over at steps 2 and 5 and 8 (see tests/test_wrapper.py)
COSTS = [0.0, 2.0, 3.0, 1.5, 0.5, 2.5, 0.0, 0.0, 3.0, 0.0]


def scripted_env(length: int = 10) -> InterventionWrapper:
    expert = CallableExpert(lambda o: 1, lambda o, a: COSTS[int(o[0])] * (a != 1), n_actions=3, name="scripted")
    return InterventionWrapper(CounterEnv(length), expert, ThresholdGate(2.0, release=1.0))


def learner_proposing_0():
    """An EIL whose greedy action is 0 everywhere (tabular weights over a one-feature observation)."""
    return dict(policy_kwargs={"net_arch": []}, validation_set=None, n_demo_episodes=0, gradient_steps=0, seed=0)


def test_rejected_proposals_are_bad_rows_with_the_learners_action():
    model = EIL("MlpPolicy", scripted_env(), alpha_l=1, label_rejected=True, **learner_proposing_0())
    with th.no_grad():
        model.policy.q_net[0].weight.zero_()
        model.policy.q_net[0].bias.copy_(th.tensor([-1.0, 0.0, 0.0]))  # action 0 is the cheapest
    model.learn(n_iterations=1)
    buffer = model.replay_buffer
    labels, actions, observations = buffer.array("labels"), buffer.array("actions"), buffer.array("observations")
    # the episode's own 10 rows (intervened at 2-3, 5, 8), then one BAD row per takeover (2, 5, 8)
    assert labels[:10].tolist() == [G, B, I, I, B, I, G, B, I, G]
    assert labels[10:].tolist() == [B, B, B]
    assert observations[10:, 0].tolist() == [2.0, 5.0, 8.0] and actions[10:].tolist() == [0, 0, 0]
    assert buffer.label_counts() == {"good": 3, "bad": 6, "intervention": 4}


def test_without_the_option_there_are_no_rejected_rows():
    model = EIL("MlpPolicy", scripted_env(), alpha_l=1, **learner_proposing_0())
    with th.no_grad():
        model.policy.q_net[0].bias.copy_(th.tensor([-1.0, 0.0, 0.0]))
    model.learn(n_iterations=1)
    assert model.replay_buffer.size() == 10


def test_a_demonstrator_gives_the_demonstration():
    env = scripted_env()
    steady = CallableExpert(lambda o: 2, lambda o, a: float(a != 2), n_actions=3, name="steady")
    model = EIL("MlpPolicy", env, demonstrator=steady, validation_set=None, gradient_steps=1, seed=0)
    model.learn(n_iterations=1)
    buffer = model.replay_buffer
    demo = buffer.array("iterations") == 0
    assert buffer.array("actions")[demo].tolist() == [2] * 10  # the demonstrator's actions
    assert buffer.array("expert_actions")[demo].tolist() == [2] * 10
    assert env.demonstrator is None  # the acting expert is back after the demonstration
    assert set(buffer.array("expert_actions")[~demo].tolist()) == {1}  # the env's own expert after it
    assert "demonstrator" in model._excluded_save_params()  # experts stay out of the zip


def test_a_demonstrator_is_the_reference_of_the_validation_set():
    from sb3_eil.envs.driving import EXPERT_THETA
    from sb3_eil.experts import LinearExpert

    reference = LinearExpert(np.array(EXPERT_THETA) * [1, 5, 1, 1, 1])  # another cost than the env's expert
    model = EIL("sb3_eil/RightTurn-v0", demonstrator=reference, validation_set=1, seed=0)
    model.learn(n_iterations=0)
    validation = model._validation
    assert validation is not None
    assert np.allclose(validation.costs, [reference.costs(obs, 64) for obs in validation.observations])
    assert validation.expert_actions.tolist() == validation.costs.argmin(axis=1).tolist()


def test_feature_columns_leave_a_column_out_of_the_learners_view():
    space = spaces.Box(-1, 1, (3, 5))
    policy = ActionFeaturePolicy(
        space, spaces.Discrete(3), lambda _: 1e-3, features_extractor_kwargs={"columns": [0, 1, 2, 3]}
    )
    assert policy.features_extractor.features_dim == 4 and policy.q_net[0].weight.shape == (1, 4)
    obs = th.as_tensor(space.sample()).unsqueeze(0)
    changed = obs.clone()
    changed[..., 4] += 10.0  # the bias column
    assert th.equal(policy(obs), policy(changed))
    with pytest.raises(ValueError, match=r"columns=\[5\] must be a non-empty list of feature columns in \[0, 5\)"):
        ActionFeaturePolicy(space, spaces.Discrete(3), lambda _: 1e-3, features_extractor_kwargs={"columns": [5]})


def test_eil_on_right_turn_without_the_bias_feature():
    model = EIL("sb3_eil/RightTurn-v0", policy_kwargs={"features_extractor_kwargs": {"columns": [0, 1, 2, 3]}}, seed=0)
    model.learn(n_iterations=1)
    assert model.policy.q_net[0].weight.shape == (1, 4)
    assert np.isfinite(model.history[-1]["suboptimality"])


def test_unknown_loss_options_are_refused():
    with pytest.raises(ValueError, match="ranking_reduction='max' is unknown: use one of 'sum', 'mean'"):
        EIL("sb3_eil/RightTurn-v0", ranking_reduction="max")
    with pytest.raises(ValueError, match="loss_mean='median' is unknown: use one of 'per_set', 'pooled'"):
        EIL("sb3_eil/RightTurn-v0", loss_mean="median")
