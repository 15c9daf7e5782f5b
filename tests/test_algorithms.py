"""EIL, HG-DAgger, DAgger and BC: behaviour on the counter-example and a lane-keeping task,
SB3 integration (save/load, buffers, TensorBoard, VecEnv, callbacks) and bad input."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from scripted import CONTRACT_SCALARS, LANE_THETA_E, LANE_THRESHOLD, CounterEnv, LaneEnv
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_eil import BC, EIL, DAgger, HGDAgger
from sb3_eil.common.evaluation import evaluate_interventions
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION, label_episode
from sb3_eil.common.policies import ActionFeaturePolicy, MlpPolicy
from sb3_eil.envs.counter_example import LEFT, RIGHT, S0, S1, counter_example_expert
from sb3_eil.experts import CallableExpert, LinearExpert
from sb3_eil.wrappers import InterventionWrapper, ThresholdGate

COUNTER = "sb3_eil/CounterExample-v0"
G, B, I = int(GOOD), int(BAD), int(INTERVENTION)


def tabular(q_s0: tuple[float, float], q_s1: tuple[float, float]) -> list[float]:
    """Weights of the tabular ActionFeaturePolicy on the counter-example: theta[2 s + a] = Q(s, a)."""
    return [*q_s0, *q_s1, 0.0, 0.0, 0.0, 0.0]


TRAP = tabular((-1.0, 0.0), (0.0, 0.0))  # prefers Left at s0: straight into s1


def lane_env():
    return InterventionWrapper(LaneEnv(), LinearExpert(LANE_THETA_E, default_threshold=LANE_THRESHOLD))


# -- the counter-example (Appendix B) ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("policy", "l_b", "l_c"),
    [((LEFT, LEFT), 2, 0), ((LEFT, RIGHT), 2, 1), ((RIGHT, LEFT), 0, 0), ((RIGHT, RIGHT), 0, 0)],
)
def test_counter_example_policies_have_the_appendix_losses(policy, l_b, l_c):
    env = InterventionWrapper(gym.make(COUNTER), counter_example_expert(), mode="gated")
    env.reset(seed=0)
    intervened, misclassified, done = [], 0, False
    while not done:
        state = env.unwrapped.state
        proposal = policy[state] if state in (S0, S1) else LEFT
        _, _, terminated, truncated, info = env.step(proposal)
        intervened.append(info["intervened"])
        misclassified += int(info["intervened"] and proposal != info["expert_action"])
        done = terminated or truncated
    labels = label_episode(intervened, alpha_l=1, alpha_e=1)
    assert int(np.count_nonzero(labels & BAD)) == l_b
    assert misclassified == l_c


@pytest.mark.parametrize("seed", range(4))
def test_eil_stops_being_intervened_on_and_hg_dagger_does_not(seed):
    eil = EIL(COUNTER, alpha_l=1, alpha_e=1, n_demo_episodes=0, initial_parameters=TRAP, seed=seed)
    eil.learn(n_iterations=8)
    interventions = [h["takeovers"] for h in eil.history]
    assert interventions[0] == 1  # started in the trap
    assert interventions[1:] == [0] * 7  # free of interventions from the second iteration on, and stays so
    assert eil.predict(gym.make(COUNTER).reset()[0])[0] == RIGHT

    hg = HGDAgger(COUNTER, n_demo_episodes=0, initial_parameters=TRAP, seed=seed)
    hg.learn(n_iterations=8)
    assert [h["takeovers"] for h in hg.history] == [1] * 8
    # it did learn the recovery: Left at s1
    s1 = np.zeros((2, 8), dtype=np.float32)
    s1[[0, 1], [2 * S1, 2 * S1 + 1]] = 1
    assert hg.predict(s1)[0] == LEFT


def test_counter_example_labels_in_the_buffer():
    model = EIL(COUNTER, alpha_l=1, alpha_e=1, n_demo_episodes=0, initial_parameters=TRAP, seed=0)
    model.learn(n_iterations=1)
    buffer = model.replay_buffer
    # s0 (learner Left, BAD) -> s1 (expert Left, BAD | INTERVENTION) -> s3 (learner, GOOD)
    assert buffer.array("labels").tolist() == [B, B | I, G]
    assert buffer.array("actions").tolist()[:2] == [LEFT, LEFT]
    assert buffer.array("expert_actions").tolist()[:2] == [RIGHT, LEFT]
    assert buffer.array("learner_actions").tolist()[0] == LEFT
    assert model.expert_samples == 1 and model.num_timesteps == 3
    assert model.history[0]["takeovers"] == 1
    (episode,) = model.closed_episodes
    assert episode.labels.tolist() == [B, B | I, G] and not episode.failed
    assert [info["state"] for info in episode.infos] == [S0, S1, 3]


def test_learn_without_arguments_runs_24_iterations_after_one_demonstration():
    model = EIL(COUNTER, alpha_l=1, alpha_e=1, seed=0).learn()
    assert len(model.history) == 25 and model.history[0]["demonstration"]
    assert [h["iteration"] for h in model.history] == list(range(25))  # 0 is the demonstration
    # the demonstration (s0 R, s2) is expert data only
    assert model.replay_buffer.array("labels")[:2].tolist() == [I, I]


# -- a lane-keeping task: fewer expert samples than DAgger and BC ---------------------------------


def samples_to_no_override(cls, seed, **kwargs):
    """Expert samples spent until the learner alone gets no would-be takeover and no failure."""
    model = cls(
        lane_env(),
        n_demo_episodes=0,
        validation_set=None,
        keep_best=False,
        seed=seed,
        initial_parameters=[0.0, 0.0, 0.0],
        **kwargs,
    )
    for _ in range(10):
        model.learn(n_iterations=1, reset_num_timesteps=False)
        result = evaluate_interventions(model, lane_env(), n_episodes=3, seed=100)
        if result["takeovers"] == 0 and result["failures"] == 0:
            return model.expert_samples
    return np.inf


@pytest.mark.parametrize("seed", [0, 1])
def test_eil_needs_fewer_expert_samples_than_dagger_and_bc(seed):
    eil = samples_to_no_override(EIL, seed, alpha_l=3)
    dagger = samples_to_no_override(DAgger, seed)
    bc = samples_to_no_override(BC, seed)
    assert eil < np.inf
    assert eil < dagger and eil < bc


def test_lam_zero_learns_from_implicit_feedback_only():
    model = EIL(COUNTER, alpha_l=1, alpha_e=1, lam=0.0, n_demo_episodes=0, initial_parameters=TRAP, seed=0)
    model.learn(n_iterations=6, log_interval=0)  # no dump: the last iteration's values stay readable
    # the converged refit of the first takeover's labels leaves the trap: (s0, L) is BAD
    assert [h["takeovers"] for h in model.history] == [1, 0, 0, 0, 0, 0]
    logged = model.logger.name_to_value
    assert logged["train/loss"] == logged["train/loss_bounds"]  # lam = 0: l_C has no weight...
    assert logged["train/loss_classification"] > 0.5  # ...and is not fitted: (s1, L) is still ranked last
    q = model.policy.q_net[0].weight.data.view(-1)
    assert q[2 * S0 + RIGHT] < q[2 * S0 + LEFT]  # out of the trap from the GOOD / BAD labels alone
    assert q[2 * S1 + RIGHT] < q[2 * S1 + LEFT]


# -- what each algorithm keeps -------------------------------------------------------------------


class RecordModes(BaseCallback):
    """Each env's wrapper mode at every step."""

    def _on_training_start(self) -> None:
        self.modes: list[list[str]] = []

    def _on_step(self) -> bool:
        self.modes.append(self.training_env.get_attr("mode"))
        return True


def test_each_algorithm_sets_its_wrapper_mode_and_keeps_its_rows():
    env = InterventionWrapper(gym.make(COUNTER), counter_example_expert())
    assert env.mode == "monitor"  # the default: evaluation scores the learner alone
    for cls, mode in ((BC, "expert"), (DAgger, "label"), (HGDAgger, "gated"), (EIL, "gated")):
        model = cls(env, n_demo_episodes=0, initial_parameters=TRAP, seed=0)
        record = RecordModes()
        model.learn(n_iterations=1, callback=record)
        assert {m for modes in record.modes for m in modes} == {mode}
        assert env.mode == "monitor"  # restored when learn() returns
        labels = model.replay_buffer.array("labels").tolist()
        if cls in (BC, DAgger):  # every visited state labelled by the expert
            assert labels == [I] * model.num_timesteps
        elif cls is HGDAgger:  # the expert's steps only
            assert labels == [I]
        else:
            assert len(labels) == 3


def test_dagger_beta_schedule():
    model = DAgger(COUNTER, p=0.5, n_demo_episodes=0, seed=0)
    assert [model.beta(i) for i in (1, 2, 3)] == [1.0, 0.5, 0.25]
    model.learn(n_iterations=2)
    assert model.get_env().get_attr("beta") == [0.5]  # set for the second iteration
    custom = DAgger(COUNTER, beta_schedule=lambda i: 0.0, n_demo_episodes=0)
    assert custom.beta(1) == 0.0
    with pytest.raises(ValueError, match=r"beta=2 is outside \[0, 1\]"):
        DAgger(COUNTER, beta_schedule=lambda i: 2).beta(1)


# -- SB3 behaviour -------------------------------------------------------------------------------


def test_constructor_forms_and_default_policy():
    assert isinstance(EIL(COUNTER).policy, ActionFeaturePolicy)
    env = InterventionWrapper(gym.make(COUNTER), counter_example_expert())
    assert isinstance(EIL(env).policy, ActionFeaturePolicy)
    assert isinstance(EIL(env=env).policy, ActionFeaturePolicy)
    assert isinstance(EIL("MlpPolicy", env).policy, MlpPolicy)
    wrapped_counter = InterventionWrapper(
        CounterEnv(), CallableExpert(lambda o: 0, lambda o, a: 0.0), ThresholdGate(1.0)
    )
    assert isinstance(EIL(wrapped_counter).policy, MlpPolicy)
    # a bare env with a known default expert is wrapped with it
    assert EIL(gym.make(COUNTER)).get_env().env_is_wrapped(InterventionWrapper) == [True]


def test_save_load_predictions_identical(tmp_path):
    model = EIL(lane_env(), alpha_l=3, n_demo_episodes=1, validation_set=None, seed=0)
    model.learn(n_iterations=2)
    model.save(tmp_path / "eil")
    loaded = EIL.load(tmp_path / "eil", env=lane_env())
    obs = np.random.default_rng(0).uniform(0, 2, size=(50, 3, 3)).astype(np.float32)
    assert np.array_equal(model.predict(obs)[0], loaded.predict(obs)[0])
    assert loaded.alpha_l == 3 and loaded.n_refits == 3 and loaded.history == model.history
    assert loaded.expert_samples == model.expert_samples
    # and it keeps learning
    loaded.learn(n_iterations=1, reset_num_timesteps=False)
    assert loaded.n_refits == 4


def test_replay_buffer_round_trip(tmp_path):
    model = EIL(lane_env(), alpha_l=3, validation_set=None, seed=0)
    model.learn(n_iterations=2)
    model.save_replay_buffer(tmp_path / "data")
    other = EIL(lane_env(), validation_set=None, seed=1)
    other.load_replay_buffer(tmp_path / "data.pkl")
    for name in other.replay_buffer.fields:
        assert np.array_equal(other.replay_buffer.array(name), model.replay_buffer.array(name))
    assert other.replay_buffer.size() == model.replay_buffer.size() == model.num_timesteps
    # the aggregated data can be refitted on
    other.train(gradient_steps=5, batch_size=16)


def test_buffer_memory_is_the_arrays_size():
    model = EIL(lane_env(), alpha_l=3, validation_set=None, seed=0)
    model.learn(n_iterations=3)
    buffer = model.replay_buffer
    n = buffer.size()
    row = 3 * 3 * 4 + 3 * 8 + 1 + 4  # obs float32, three int64 actions, label, iteration (no masks)
    assert buffer.nbytes() == n * row


def test_tensorboard_scalars(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    model = EIL(COUNTER, alpha_l=1, alpha_e=1, tensorboard_log=str(tmp_path), seed=0)
    model.learn(n_iterations=2)
    run = next(tmp_path.iterdir())
    tags = set(EventAccumulator(str(run)).Reload().Tags()["scalars"])
    assert CONTRACT_SCALARS - {"eval/takeover_rate"} <= tags  # no monitor-mode eval env here
    events = EventAccumulator(str(run)).Reload().Scalars("rollout/expert_samples")
    assert [e.value for e in events] == [h["expert_samples"] for h in model.history]


def test_two_env_vec_env_with_step_iterations():
    venv = make_vec_env(lane_env, n_envs=2, seed=0)
    model = EIL(venv, alpha_l=3, train_freq=(20, "step"), validation_set=None, n_demo_episodes=0, seed=0)
    model.learn(n_iterations=6)
    assert model.num_timesteps == 6 * 20 * 2
    buffer = model.replay_buffer
    # episodes of 40 steps: six iterations of 20 vectorised steps close three episodes per env
    assert buffer.size() == model.num_timesteps
    assert model.expert_samples == sum(buffer.array("labels") & INTERVENTION > 0)


def test_online_refits_once_after_every_step_and_scores_once_per_episode(monkeypatch):
    model = EIL(
        lane_env(),
        alpha_l=3,
        online=True,
        refit="minibatch",
        gradient_steps=2,
        validation_set=None,
        n_demo_episodes=0,
        seed=0,
    )
    sizes, exact = [], []
    train = model.train
    monkeypatch.setattr(model, "train", lambda *a, **k: (sizes.append(model.replay_buffer.size()), train(*a, **k)))
    evaluate = model.evaluate_loss
    monkeypatch.setattr(model, "evaluate_loss", lambda *a, **k: (exact.append(1), evaluate(*a, **k))[1])
    model.learn(total_timesteps=80)
    assert model.num_timesteps == 80
    # one refit of 2 gradient steps per env step (none while no row is settled yet)
    assert model.n_refits == len(sizes) == 80
    assert model._n_updates == 2 * sum(size > 0 for size in sizes)
    assert len(model.history) == 2 and len(exact) == 2  # the exact objective once per episode (iteration)
    # settled rows were aggregated while the episode ran; it closed at step 40
    assert sizes[0] == 0 and 0 < sizes[20] < 20 and sizes[40] == 40 and sizes == sorted(sizes)
    assert model.replay_buffer.size() == 80


def lane_vec_env(lengths):
    expert = LinearExpert(LANE_THETA_E, default_threshold=LANE_THRESHOLD)
    return DummyVecEnv([lambda n=n: InterventionWrapper(LaneEnv(n), expert) for n in lengths])


def test_demonstration_runs_only_the_first_envs_in_expert_mode():
    record = RecordModes()
    model = EIL(lane_vec_env([40, 25, 25, 25]), alpha_l=3, validation_set=None, seed=0)
    model.learn(total_timesteps=2000, callback=record)
    demo = model.history[0]
    assert demo["demonstration"] and demo["steps"] == 4 * 40  # until env 0's expert episode closed
    assert all(modes == ["expert", "gated", "gated", "gated"] for modes in record.modes[:40])
    assert all(modes == ["gated"] * 4 for modes in record.modes[40:])
    # the demonstration counts toward the budget, and learning went on after it
    assert model.num_timesteps == 2000 and len(model.history) > 2
    assert not any(h["demonstration"] for h in model.history[1:])
    # the other envs' steps were ordinary data: GOOD / BAD labels besides the expert's
    assert np.count_nonzero(model.replay_buffer.array("labels") & GOOD) > 0


def test_several_demonstrations_and_a_budget_that_ends_during_one():
    record = RecordModes()
    model = EIL(lane_vec_env([40, 30]), alpha_l=3, validation_set=None, n_demo_episodes=3, seed=0)
    model.learn(total_timesteps=20, callback=record)
    # both envs start a demonstration; the first to close one (env 1, at 30) starts the third
    assert [m[1] for m in record.modes] == ["expert"] * 60
    assert [m[0] for m in record.modes] == ["expert"] * 40 + ["gated"] * 20
    # the budget ended during the demonstration: it stopped after it
    assert len(model.history) == 1 and model.history[0]["demonstration"]
    assert model.num_timesteps == 2 * 60 and model.expert_samples >= 40 + 60  # plus env 0's takeovers


def test_aggregate_false_fits_the_newest_iteration_only():
    model = EIL(lane_env(), alpha_l=3, aggregate=False, validation_set=None, n_demo_episodes=0, seed=0)
    model.learn(n_iterations=3, log_interval=0)  # no dump: the last iteration's values stay readable
    buffer, logged = model.replay_buffer, model.logger.name_to_value
    newest = buffer.label_counts(2)  # the rows collected before the last refit
    assert newest == {"good": 40, "bad": 0, "intervention": 0} != buffer.label_counts(None)
    assert [logged[f"train/n_{label}"] for label in ("good", "bad", "intervention")] == [40, 0, 0]
    assert logged["train/loss"] == pytest.approx(model.evaluate_loss(2).loss.item())
    assert buffer.size() == 120  # everything is kept


def test_total_timesteps_budget_callback_and_progress_bar():
    class StopAt(BaseCallback):
        def _on_step(self) -> bool:
            return self.num_timesteps < 25

    model = EIL(lane_env(), validation_set=None, n_demo_episodes=0, seed=0)
    model.learn(total_timesteps=1000, callback=StopAt(), progress_bar=True)
    assert model.num_timesteps == 25
    model = EIL(lane_env(), validation_set=None, n_demo_episodes=0, seed=0).learn(total_timesteps=100)
    assert model.num_timesteps == 100


def test_keep_best_restores_the_best_iterate():
    model = EIL(lane_env(), alpha_l=3, validation_set=None, seed=0)
    assert model.validation_suboptimality() is None
    from sb3_eil.common.evaluation import collect_validation_set

    validation = collect_validation_set(LaneEnv(), LinearExpert(LANE_THETA_E), n_episodes=2, seed=5)
    model = EIL(lane_env(), alpha_l=3, validation_set=validation, seed=0, initial_parameters=[0, 0, 0])
    model.learn(n_iterations=4)
    best = min(h["suboptimality"] for h in model.history)
    assert model.validation_suboptimality() == pytest.approx(best)
    assert all(h["suboptimality"] is not None for h in model.history)


def test_unsettled_open_episode_is_kept_when_learning_restarts():
    model = EIL(lane_env(), alpha_l=3, validation_set=None, n_demo_episodes=0, seed=0)
    model.learn(total_timesteps=10)
    episode = model.episodes[0]  # still open: the budget aggregated its settled rows
    assert len(episode.actions) == 10
    assert 0 < model.replay_buffer.size() == episode.written == model.settled_steps(np.array(episode.intervened)) < 10
    model.learn(total_timesteps=5)  # reset_num_timesteps=True resets the env: keep what was collected
    assert model.replay_buffer.size() == 10 + model.episodes[0].written


# -- bad input -------------------------------------------------------------------------------------


def test_continuous_actions_are_refused():
    env = InterventionWrapper(gym.make("Pendulum-v1"), CallableExpert(lambda o: np.zeros(1, np.float32)), mode="expert")
    with pytest.raises(ValueError, match=r"EIL needs a discrete action space \(Discrete\(n\)\).*motion primitives"):
        EIL(env)


def test_env_without_wrapper_or_expert_is_refused():
    with pytest.raises(
        ValueError,
        match=r"'CartPole-v1' has no InterventionWrapper and no known default expert.*InterventionWrapper\(env",
    ):
        EIL("CartPole-v1")
    with pytest.raises(ValueError, match="no InterventionWrapper"):
        EIL(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="VecEnv's envs have no InterventionWrapper"):
        EIL(make_vec_env("CartPole-v1", n_envs=1))


def test_action_feature_policy_needs_feature_matrices():
    env = InterventionWrapper(CounterEnv(), CallableExpert(lambda o: 0, lambda o, a: 0.0), ThresholdGate(1.0))
    with pytest.raises(
        ValueError, match=r"ActionFeaturePolicy needs observations of shape \(n_actions, d\) = \(3, d\)"
    ):
        EIL("ActionFeaturePolicy", env)


def test_unknown_hyperparameters_are_named_with_suggestions():
    with pytest.raises(
        TypeError, match=r"unknown hyperparameter\(s\) for EIL: 'alpha' \(did you mean 'alpha_l' or 'alpha_e'\?\)"
    ):
        EIL(COUNTER, alpha=3)
    with pytest.raises(TypeError, match="'buffer_size'"):
        HGDAgger(COUNTER, buffer_size=10)


def test_other_bad_settings():
    with pytest.raises(ValueError, match="alpha_l must be an integer >= 0 .*got -1"):
        EIL(COUNTER, alpha_l=-1)
    with pytest.raises(ValueError, match="lam must be a finite number >= 0, got -1"):
        EIL(COUNTER, lam=-1)
    with pytest.raises(ValueError, match="classification_loss='svm' is unknown"):
        EIL(COUNTER, classification_loss="svm")
    with pytest.raises(ValueError, match="initial_parameters has 2 values, the policy has 8 trainable parameters"):
        EIL(COUNTER, initial_parameters=[1, 2])
    with pytest.raises(ValueError, match="got an env twice"):
        EIL(COUNTER, env=COUNTER)


def test_cross_entropy_classification_learns_the_recovery():
    model = HGDAgger(COUNTER, classification_loss="cross_entropy", n_demo_episodes=0, initial_parameters=TRAP, seed=0)
    model.learn(n_iterations=3)
    q = model.policy.q_net[0].weight.data.view(-1)
    assert q[2 * S1 + LEFT] < q[2 * S1 + RIGHT]
    assert th.isfinite(q).all()


def test_data_dir_keeps_every_episode_through_ctrl_c_the_one_in_progress_too(tmp_path):
    class CtrlC(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps == 100:
                raise KeyboardInterrupt  # Ctrl-C mid-episode
            return True

    model = EIL(lane_env(), alpha_l=3, validation_set=None, data_dir=str(tmp_path / "data"), seed=0)
    with pytest.raises(KeyboardInterrupt):
        model.learn(n_iterations=5, callback=CtrlC())
    # the demonstration and one learner episode closed (40 steps each), the one in progress is
    # kept as truncated: its 19 steps stored (the 20th was cut before it was)
    files = sorted((tmp_path / "data").glob("chunk_*.npz"))
    assert [f.name for f in files] == ["chunk_00000000.npz", "chunk_00000001.npz", "chunk_00000002.npz"]
    with np.load(files[-1]) as cut:
        assert bool(cut["closed"]) and cut["truncated"][-1] and len(cut["labels"]) == 19
    resumed = EIL(lane_env(), alpha_l=3, validation_set=None, data_dir=str(tmp_path / "data"), seed=0)
    assert resumed.replay_buffer.size() == model.replay_buffer.size() == 99
    for name in model.replay_buffer.fields:
        assert np.array_equal(resumed.replay_buffer.array(name), model.replay_buffer.array(name))
    resumed.learn(n_iterations=1)
    assert not resumed.history[0]["demonstration"]  # fitted on the resumed data instead
    assert resumed.replay_buffer.size() == 139 and len(list((tmp_path / "data").glob("chunk_*.npz"))) == 4


@pytest.mark.parametrize(("as_dict", "policy_cls"), [(False, "CnnPolicy"), (True, "MultiInputPolicy")])
def test_image_and_dict_observations(as_dict, policy_cls):
    from scripted import TinyImageEnv

    from sb3_eil.common.policies import CnnPolicy, MultiInputPolicy

    expert = CallableExpert(lambda obs: 1, lambda obs, a: float(a != 1), default_threshold=0.5, n_actions=2)
    model = EIL(
        InterventionWrapper(TinyImageEnv(as_dict), expert), alpha_l=1, validation_set=None, gradient_steps=3, seed=0
    )
    assert isinstance(model.policy, {"CnnPolicy": CnnPolicy, "MultiInputPolicy": MultiInputPolicy}[policy_cls])
    model.learn(n_iterations=2)
    assert model.replay_buffer.size() == 15
    if as_dict:
        assert model.replay_buffer.array("obs:image").shape == (15, 1, 36, 36)  # SB3's VecTransposeImage


def test_epochs_and_reinit():
    model = EIL(
        lane_env(),
        alpha_l=3,
        refit="minibatch",
        n_epochs=2,
        batch_size=16,
        validation_set=None,
        n_demo_episodes=0,
        seed=0,
    )
    model.learn(n_iterations=1)
    assert model._n_updates == 2 * 3  # two passes over 40 rows in batches of 16
    start = [0.5, 0.5, 0.5]
    model = EIL(lane_env(), reinit=True, gradient_steps=0, initial_parameters=start, validation_set=None, seed=0)
    model.learn(n_iterations=2)
    assert model.policy.q_net[0].weight.data.view(-1).tolist() == start


def test_load_without_env_predicts(tmp_path):
    model = EIL(COUNTER, alpha_l=1, alpha_e=1, seed=0).learn(n_iterations=2)
    model.save(tmp_path / "m")
    loaded = EIL.load(tmp_path / "m")
    obs = gym.make(COUNTER).reset(seed=0)[0]
    assert loaded.predict(obs)[0] == model.predict(obs)[0]
