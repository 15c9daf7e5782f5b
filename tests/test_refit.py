"""The refits: the exact LP (``refit="exact"``) on optima solved by hand, the default (L-BFGS on
the smoothed hinges of a linear head, epochs otherwise) against the LP, their settings and logs."""

import numpy as np
import pytest
import torch as th
from hypothesis import given, settings
from hypothesis import strategies as st
from scripted import LANE_THETA_E, LANE_THRESHOLD, LaneEnv

from sb3_eil import EIL
from sb3_eil.common.exact import solve
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION
from sb3_eil.envs.driving import BAD_THETA
from sb3_eil.experts import LinearExpert
from sb3_eil.wrappers import InterventionWrapper

G, B, I = int(GOOD), int(BAD), int(INTERVENTION)
EYE = np.eye(3, dtype=np.float32)  # tabular features: Q(s, a) = theta_a


class MaskedLaneEnv(LaneEnv):
    """The lane task with sb3-contrib's masks: steering right (2) is unavailable on odd steps."""

    def action_masks(self) -> np.ndarray:
        return np.array([True, True, self.t % 2 == 0])


def lane_model(env_class: type = LaneEnv, **kwargs) -> EIL:
    """EIL with the paper's linear class on the tests' lane task (3 actions, 3 features), no validation."""
    env = InterventionWrapper(env_class(), LinearExpert(LANE_THETA_E, default_threshold=LANE_THRESHOLD))
    return EIL("ActionFeaturePolicy", env, validation_set=None, seed=0, device="cpu", **kwargs)


def weights(model: EIL) -> np.ndarray:
    return th.nn.utils.parameters_to_vector(model.trainable_parameters()).detach().double().numpy()


def exact_loss(model: EIL) -> float:
    """Eq. (14) at the model's weights, in float64 on its hinges."""
    return model._hinges(None, model.replay_buffer.label_counts()).value(weights(model))


def add_rows(model: EIL, observations, actions, expert_actions, labels, masks=None) -> None:
    n = len(labels)
    observations = np.broadcast_to(np.asarray(observations, dtype=np.float32), (n, 3, 3))
    model.replay_buffer.add_episode(observations, actions, actions, expert_actions, labels, 0, masks)


def test_exact_refit_reaches_a_hand_solved_optimum_and_its_weights():
    # two expert rows of one state disagree (a_E = 0, then 1): l_C = 1/2 [(t0 - t1 + 1)+ + (t0 - t2 + 1)+
    # + (t1 - t0 + 1)+ + (t1 - t2 + 1)+] >= 1 (the first and third terms sum to >= 2), 1 exactly where
    # |t0 - t1| <= 1 and t2 >= max(t0, t1) + 1; of those the least L1 norm is (0, 0, 1)
    model = lane_model(refit="exact", initial_parameters=[3.0, -2.0, 0.5])
    add_rows(model, EYE, [0, 1], [0, 1], [I, I])
    model.train(model.gradient_steps)
    np.testing.assert_allclose(weights(model), [0.0, 0.0, 1.0], atol=1e-7)
    assert model.exact_optimum().value == pytest.approx(1.0, abs=1e-9)
    assert model.evaluate_loss().loss.item() == pytest.approx(1.0, abs=1e-6)


def test_a_degenerate_optimum_gives_the_same_weights_on_every_run():
    # GOOD on action 0 (t0 <= -1) and the expert's 1 at the same state (t1 <= t0 - 1, t1 <= t2 - 1):
    # zero loss on a whole region; its point of least L1 norm is (-1, -2, 0)
    rows = ([0, 1, 1], [0, 1, 1], [G, I, I])
    solutions = []
    for seed, order in ((0, [0, 1, 2]), (1, [2, 0, 1]), (2, [1, 2, 0])):
        rng = np.random.default_rng(seed)
        model = lane_model(refit="exact", initial_parameters=rng.normal(size=3) * 5)
        add_rows(model, EYE, *(np.asarray(column)[order] for column in rows))
        model.train(model.gradient_steps)
        assert model.exact_optimum().value == 0.0
        solutions.append(weights(model))
    np.testing.assert_allclose(solutions[0], [-1.0, -2.0, 0.0], atol=1e-7)
    assert all(np.array_equal(solutions[0], s) for s in solutions[1:])


def test_constraint_generation_finds_the_one_programs_optimum():
    model = lane_model()
    rng = np.random.default_rng(3)
    n = 300
    add_rows(model, rng.random((n, 3, 3)), rng.integers(0, 3, n), rng.integers(0, 3, n), rng.choice([G, B, I], n))
    hinges = model._hinges(None, model.replay_buffer.label_counts())
    whole = solve(hinges, 3)
    generated = solve(hinges, 3, start=np.array([5.0, -5.0, 5.0]), near=0.1)
    assert generated.rounds > 1  # the first part missed hinges active at its optimum
    assert generated.value == pytest.approx(whole.value, rel=1e-9)
    np.testing.assert_allclose(generated.theta, whole.theta, atol=1e-7)
    assert hinges.value(whole.theta) == pytest.approx(whole.value, rel=1e-9)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    lam=st.sampled_from([0.0, 0.3, 1.0]),
    bound=st.sampled_from([-0.5, 0.0, 1.0]),
    margin=st.sampled_from([0.0, 0.5, 1.0]),
    ranking_reduction=st.sampled_from(["sum", "mean"]),
    loss_mean=st.sampled_from(["per_set", "pooled"]),
)
def test_the_hinges_are_the_loss(seed, lam, bound, margin, ranking_reduction, loss_mean):
    kwargs = dict(lam=lam, bound=bound, margin=margin, ranking_reduction=ranking_reduction, loss_mean=loss_mean)
    model = lane_model(MaskedLaneEnv, **kwargs)
    rng = np.random.default_rng(seed)
    n = 40
    masks = rng.random((n, 3)) < 0.8
    expert = rng.integers(0, 3, n)
    masks[np.arange(n), expert] = True  # the expert's action is available
    labels = rng.choice([G, B, I, B | I], n)
    add_rows(model, rng.normal(size=(n, 3, 3)), rng.integers(0, 3, n), expert, labels, masks)
    theta = rng.normal(size=3) * 3
    th.nn.utils.vector_to_parameters(th.tensor(theta, dtype=th.float32), model.trainable_parameters())
    expected = model.evaluate_loss().loss.item()
    assert exact_loss(model) == pytest.approx(expected, rel=1e-5, abs=1e-5)


def driving_model(**kwargs) -> EIL:
    return EIL("sb3_eil/RightTurn-v0", initial_parameters=list(BAD_THETA), validation_set=None, seed=0, **kwargs)


@pytest.mark.parametrize(
    "collect",
    [
        {},  # the default refit's own run: separable data, the optimum 0
        {"refit": "minibatch", "gradient_steps": 100},  # 100 Adam steps: rows an optimum above 0
    ],
    ids=["default run", "adam run"],
)
def test_the_default_refit_reaches_the_lps_value_on_a_driving_buffer(collect):
    model = driving_model(**collect)
    model.learn(n_iterations=6)
    model.refit, model.gradient_steps = "auto", 1000
    model.train(model.gradient_steps)  # the default refit, warm-started
    optimum = model.exact_optimum().value
    assert exact_loss(model) - optimum <= max(1e-3 * optimum, 1e-6)
    assert model.evaluate_loss().loss.item() == pytest.approx(exact_loss(model), rel=1e-4, abs=1e-5)


def test_the_default_refit_is_lbfgs_on_a_linear_head_and_epochs_otherwise():
    assert lane_model().refit_method == "lbfgs"
    assert lane_model(classification_loss="cross_entropy").refit_method == "epochs"
    assert lane_model(policy_kwargs={"net_arch": [8]}).refit_method == "epochs"
    assert lane_model(refit="minibatch").refit_method == "minibatch"


def test_refits_are_logged_with_their_time_and_evaluations_or_epochs():
    model = lane_model(n_demo_episodes=1)
    model.learn(n_iterations=1, log_interval=0)
    logged = model.logger.name_to_value
    assert logged["train/refit_time"] > 0 and logged["train/refit_evaluations"] >= 1
    model = lane_model(n_demo_episodes=1, policy_kwargs={"net_arch": [8]})
    model.learn(n_iterations=1, log_interval=0)
    logged = model.logger.name_to_value
    assert logged["train/refit_epochs"] >= 3 and "train/refit_evaluations" not in logged


def test_an_epoch_refit_keeps_its_best_pass_and_its_cap():
    model = lane_model(policy_kwargs={"net_arch": [8]}, gradient_steps=30, batch_size=16, learning_rate=0.5)
    rng = np.random.default_rng(0)
    n = 80
    add_rows(model, rng.random((n, 3, 3)), rng.integers(0, 3, n), rng.integers(0, 3, n), rng.choice([G, B, I], n))
    before = model.evaluate_loss().loss.item()
    model.train(model.gradient_steps, model.batch_size)
    assert model._n_updates <= 30  # the cap: steps, all passes together
    assert model.evaluate_loss().loss.item() <= before  # never worse than the start: the best pass is kept
    assert model.policy.optimizer.param_groups[0]["lr"] == 0.5  # the rate the plateau cut is restored


@pytest.mark.parametrize("refit", ["auto", "lbfgs", "epochs", "exact", "minibatch"])
def test_no_gradient_steps_is_no_refit_and_no_rows_change_nothing(refit):
    kwargs = {"policy_kwargs": {"net_arch": [8]}} if refit == "epochs" else {}
    model = lane_model(refit=refit, gradient_steps=0, **kwargs)
    before = weights(model)
    add_rows(model, EYE, [0, 1], [0, 1], [I, I])
    model.train(model.gradient_steps)
    assert np.array_equal(weights(model), before) and model.n_refits == 1 and model._n_updates == 0
    empty = lane_model(refit=refit, **kwargs)
    start = weights(empty)
    empty.train(empty.gradient_steps)
    assert np.array_equal(weights(empty), start)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"refit": "newton"}, r"refit='newton' is unknown: use one of 'auto', 'lbfgs', 'epochs', 'minibatch', 'exact'"),
        ({"refit": "lbfgs", "n_epochs": 2}, r"n_epochs=2 fixes the passes of refit='minibatch'.*leave n_epochs unset"),
        ({"gradient_steps": -1}, r"gradient_steps=-1: with refit='auto'.*is for refit='minibatch'"),
        ({"refit_tolerance": 0}, r"refit_tolerance=0 must be a number in \(0, 1\)"),
        (
            {"refit": "lbfgs", "policy_kwargs": {"net_arch": [8]}},
            r"refit='lbfgs' is for heads linear.*net_arch=\[8\].*use refit='epochs'",
        ),
        ({"refit": "exact", "l2": 0.1}, r"l2=0.1 makes it a quadratic one: use l2=0"),
        ({"refit": "exact", "classification_loss": "cross_entropy"}, r"classification_loss='cross_entropy' is not one"),
    ],
)
def test_bad_refit_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        lane_model(**kwargs)


def test_an_lbfgs_model_round_trips_and_refits_as_the_saved_one(tmp_path):
    model = lane_model(n_demo_episodes=1, l2=1e-3)
    model.learn(n_iterations=1)
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "data")
    loaded = EIL.load(tmp_path / "model", env=model.get_env())
    loaded.load_replay_buffer(tmp_path / "data.pkl")
    assert (loaded.refit, loaded.refit_method) == ("auto", "lbfgs")
    rng = np.random.default_rng(1)
    rows = (rng.random((50, 3, 3)), rng.integers(0, 3, 50), rng.integers(0, 3, 50), rng.choice([G, B, I], 50))
    for m in (model, loaded):
        add_rows(m, *rows)
        m.train(m.gradient_steps)  # no random draws: the same weights without reseeding
    assert np.array_equal(weights(model), weights(loaded))
