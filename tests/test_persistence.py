"""Save and load lose nothing: policies alone, models with their optimizer and first weights,
the aggregated data, and the envs a loaded model accepts."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_eil import EIL, DAgger
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION
from sb3_eil.common.policies import ActionFeaturePolicy, CnnPolicy, LinearPolicy, MlpPolicy, MultiInputPolicy
from sb3_eil.experts import CallableExpert
from sb3_eil.experts.features import ExpertFeaturesExtractor
from sb3_eil.wrappers import InterventionWrapper, ThresholdGate

RIGHT_TURN = "sb3_eil/RightTurn-v0"
G, B, I = int(GOOD), int(BAD), int(INTERVENTION)


def constant(_: float) -> float:
    return 1e-3


POLICIES = {
    "MlpPolicy": (MlpPolicy, spaces.Box(-1, 1, (4,)), {"net_arch": [8]}),
    "CnnPolicy": (
        CnnPolicy,
        spaces.Box(0, 255, (1, 36, 36), np.uint8),
        {"features_extractor_kwargs": {"features_dim": 16}},
    ),
    "MultiInputPolicy": (
        MultiInputPolicy,
        spaces.Dict({"a": spaces.Box(-1, 1, (3,)), "b": spaces.Box(-1, 1, (2,))}),
        {"optimizer_class": th.optim.SGD, "optimizer_kwargs": {"momentum": 0.5}},
    ),
    "ActionFeaturePolicy": (ActionFeaturePolicy, spaces.Box(-1, 1, (3, 5)), {"net_arch": [4]}),
    # the paper's CarRacing learner: a linear head on the shipped expert's hidden layer
    "LinearPolicy+ExpertFeaturesExtractor": (
        LinearPolicy,
        spaces.Box(0.0, 1.0, (64,), np.float32),
        {
            "features_extractor_class": ExpertFeaturesExtractor,
            "features_extractor_kwargs": {"expert": "sb3_eil/CarRacingSteer-v0"},
        },
    ),
}


@pytest.mark.parametrize("name", POLICIES)
def test_every_policy_alias_round_trips_on_its_own(name, tmp_path):
    cls, observation_space, kwargs = POLICIES[name]
    th.manual_seed(0)
    policy = cls(observation_space, spaces.Discrete(3), constant, **kwargs)
    policy.save(tmp_path / "policy.pt")
    loaded = cls.load(tmp_path / "policy.pt")
    assert type(loaded.features_extractor) is type(policy.features_extractor)
    assert type(loaded.optimizer) is type(policy.optimizer)
    assert loaded.optimizer_kwargs == policy.optimizer_kwargs and loaded.net_arch == policy.net_arch
    state, loaded_state = policy.state_dict(), loaded.state_dict()
    assert state.keys() == loaded_state.keys()
    assert all(th.equal(state[key], loaded_state[key]) for key in state)
    observations = (
        np.stack([observation_space.sample() for _ in range(5)])
        if not isinstance(observation_space, spaces.Dict)
        else None
    )
    if observations is not None:
        assert np.array_equal(policy.predict(observations)[0], loaded.predict(observations)[0])


def optimizer_states_equal(a: th.optim.Optimizer, b: th.optim.Optimizer) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    if sa["param_groups"] != sb["param_groups"] or sa["state"].keys() != sb["state"].keys():
        return False
    return all(th.equal(sa["state"][k][name], sb["state"][k][name]) for k in sa["state"] for name in sa["state"][k])


def parameters(model) -> list[th.Tensor]:
    return [p.detach().clone() for p in model.policy.parameters()]


@pytest.mark.parametrize("cls", [EIL, DAgger])
@pytest.mark.parametrize("reinit", [False, True])
def test_save_and_load_keep_everything_a_refit_needs(cls, reinit, tmp_path):
    model = cls(RIGHT_TURN, keep_best=False, reinit=reinit, seed=0)
    model.learn(n_iterations=2)
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "data")
    loaded = cls.load(tmp_path / "model", env=RIGHT_TURN)
    loaded.load_replay_buffer(tmp_path / "data.pkl")

    assert all(th.equal(a, b) for a, b in zip(parameters(model), parameters(loaded), strict=True))
    assert optimizer_states_equal(model.policy.optimizer, loaded.policy.optimizer)
    assert th.equal(model._first_weights, loaded._first_weights)
    assert not th.equal(model._first_weights, th.nn.utils.parameters_to_vector(model.policy.parameters()))
    assert (loaded.n_refits, loaded.expert_samples, loaded.history) == (
        model.n_refits,
        model.expert_samples,
        model.history,
    )
    if cls is DAgger:
        assert loaded.beta(loaded.n_refits + 1) == model.beta(model.n_refits + 1) == 0.125
    # the same refit from the same RNG state gives the same weights
    for m in (model, loaded):
        np.random.seed(7)
        th.manual_seed(7)
        m.train(gradient_steps=5, batch_size=32)
    assert all(th.equal(a, b) for a, b in zip(parameters(model), parameters(loaded), strict=True))


def test_load_and_set_env_accept_what_the_constructor_accepts(tmp_path):
    model = EIL(RIGHT_TURN, seed=0)
    model.save(tmp_path / "model")
    # an env id, or a bare env, with a default expert is wrapped the same way
    for env in (RIGHT_TURN, gym.make(RIGHT_TURN)):
        loaded = EIL.load(tmp_path / "model", env=env)
        assert loaded.env.env_is_wrapped(InterventionWrapper) == [True]
        model.set_env(env)
        assert model.env.get_attr("mode") == ["monitor"]
    model.learn(n_iterations=1)
    # anything else is refused, naming the fix
    with pytest.raises(ValueError, match="no InterventionWrapper and no known default expert.*wrap it yourself"):
        model.set_env(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="no InterventionWrapper and no known default expert"):
        EIL.load(tmp_path / "model", env=gym.make("CartPole-v1"))


def test_gated_algorithm_refuses_a_wrapper_without_gate():
    env = InterventionWrapper(gym.make(RIGHT_TURN), CallableExpert(lambda obs: 0))  # no cost, no gate
    with pytest.raises(ValueError, match=r"mode='gated' needs a gate.*HumanGate"):
        EIL(env)
    DAgger(env)  # label mode needs no gate


def test_learn_after_loading_without_env_says_to_pass_one(tmp_path):
    EIL(RIGHT_TURN, seed=0).save(tmp_path / "model")
    loaded = EIL.load(tmp_path / "model")
    with pytest.raises(ValueError, match=r"no env to learn on.*EIL.load\(path, env=env\).*set_env"):
        loaded.learn()


def test_a_loaded_buffer_never_writes_into_the_saving_models_data_dir(tmp_path):
    saver = EIL(RIGHT_TURN, data_dir=str(tmp_path / "saver"), seed=0)
    saver.learn(n_iterations=1)
    saver.save_replay_buffer(tmp_path / "data")
    files = sorted((tmp_path / "saver").iterdir())
    other = EIL(RIGHT_TURN, seed=1)
    other.load_replay_buffer(tmp_path / "data.pkl")
    other.learn(n_iterations=1)
    assert sorted((tmp_path / "saver").iterdir()) == files
    # a model with a data_dir of its own writes its new episodes there
    third = EIL(RIGHT_TURN, data_dir=str(tmp_path / "third"), seed=2)
    third.load_replay_buffer(tmp_path / "data.pkl")
    third.learn(n_iterations=1)
    assert sorted((tmp_path / "saver").iterdir()) == files
    assert len(list((tmp_path / "third").glob("chunk_*.npz"))) >= 1


def test_evaluate_policy_on_the_training_env_scores_the_learner_alone():
    bare = gym.make(RIGHT_TURN)
    model = EIL(RIGHT_TURN, gradient_steps=0, seed=0)  # no refit: the expert would rescue it
    model.learn(n_iterations=1)

    def score(env) -> list[float]:
        env.seed(3)
        rewards, _ = evaluate_policy(model, env, n_eval_episodes=3, return_episode_rewards=True)
        return rewards

    alone = score(DummyVecEnv([lambda: bare]))
    assert score(model.get_env()) == pytest.approx(alone, abs=1e-6)  # SB3's Monitor rounds returns
    assert model.get_env().get_attr("mode") == ["monitor"]
    # in gated mode the expert's rescues would be scored (the learner crashes alone)
    model.get_env().env_method("set_mode", "gated")
    rescued = score(model.get_env())
    assert min(alone) < 0 and rescued != pytest.approx(alone, abs=1e-6)


def test_mode_is_restored_when_learn_raises():
    class Crash(BaseCallback):
        def _on_step(self) -> bool:
            raise RuntimeError("crash")

    model = EIL(RIGHT_TURN, seed=0)
    with pytest.raises(RuntimeError, match="crash"):
        model.learn(n_iterations=1, callback=Crash())
    assert model.get_env().get_attr("mode") == ["monitor"]


def test_cartpole_expert_rescue_is_not_scored():
    def act(obs):
        return int(obs[2] + 0.5 * obs[3] > 0)

    expert = CallableExpert(act, lambda obs, a: abs(obs[2]) * (a != act(obs)))
    env = InterventionWrapper(gym.make("CartPole-v1"), expert, ThresholdGate(0.05))
    model = EIL("MlpPolicy", env, n_demo_episodes=0, validation_set=None, seed=0)
    model.get_env().seed(0)
    with_env, _ = evaluate_policy(model, model.get_env(), n_eval_episodes=3)
    bare = DummyVecEnv([lambda: gym.make("CartPole-v1")])
    bare.seed(0)
    alone, _ = evaluate_policy(model, bare, n_eval_episodes=3)
    assert with_env == alone


def test_initial_parameters_are_copied_never_trained_in_place():
    start = np.full(5, 0.5, dtype=np.float32)
    EIL("sb3_eil/RightTurn-v0", initial_parameters=start, seed=0).learn(n_iterations=1)
    assert start.tolist() == [0.5] * 5  # a second model given the same array starts from it too


FIXTURES = Path(__file__).parent / "fixtures"
#: what the fixture's buffer holds (tests/fixtures/README.md): a demonstration, then two iterations
SAVED_LABELS = [I, I, B, B | I, G, B, B | I, G]
SAVED_ITERATIONS = [0, 0, 1, 1, 1, 2, 2, 2]
SAVED_WEIGHTS = [-0.90954566, -0.08608324, -0.01937688, 0.04862915, -0.08608324, 0.08608324, -0.04847796, 0.0]


def test_a_zip_and_buffer_saved_by_sb3_eil_0_2_0_load_predict_and_learn_on():
    model = EIL.load(FIXTURES / "eil_counter_example_0.2.0.zip", env="sb3_eil/CounterExample-v0", device="cpu")
    model.load_replay_buffer(FIXTURES / "eil_counter_example_0.2.0_buffer.pkl")
    weights = th.nn.utils.parameters_to_vector(model.policy.parameters()).tolist()
    assert weights == pytest.approx(SAVED_WEIGHTS, abs=1e-7)
    buffer = model.replay_buffer
    assert buffer.array("labels").tolist() == SAVED_LABELS
    assert buffer.array("iterations").tolist() == SAVED_ITERATIONS
    assert buffer.array("expert_actions").tolist() == [1, 0, 1, 0, 0, 1, 0, 0]
    assert buffer.label_counts() == {"good": 2, "bad": 4, "intervention": 4}
    assert model.predict(buffer.array("observations"))[0].tolist() == [0] * 8
    assert (model.n_refits, model.expert_samples, len(model.history)) == (3, 4, 3)
    model.learn(n_iterations=1)
    assert model.n_refits == 4 and buffer.size() > 8
    assert model.replay_buffer.array("labels")[:8].tolist() == SAVED_LABELS


def test_the_module_paths_saved_files_and_docs_name_import_the_same_objects():
    from sb3_eil.common import base, buffers, episodes, intervention_algorithm, sb3_adapter, sb3_base

    assert base.InterventionAlgorithm is intervention_algorithm.InterventionAlgorithm
    assert sb3_base.SB3Base is sb3_adapter.SB3Adapter
    for name in ("ClosedEpisode", "EpisodePart", "IterationStats", "Labeler", "OpenEpisode", "obs_at", "stack_obs"):
        assert getattr(buffers, name) is getattr(episodes, name)
