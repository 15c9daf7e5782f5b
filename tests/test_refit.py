"""The refit option: full-batch L-BFGS (``refit="lbfgs"``) against the default minibatch Adam
refit, its validation, and its save/load round-trip."""

import numpy as np
import pytest
import torch as th
from scripted import LANE_THETA_E, LANE_THRESHOLD, LaneEnv

from sb3_eil import EIL
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION
from sb3_eil.experts import LinearExpert
from sb3_eil.wrappers import InterventionWrapper

G, B, I = int(GOOD), int(BAD), int(INTERVENTION)


def lane_model(**kwargs) -> EIL:
    """EIL with the paper's linear class on the tests' lane task (3 actions, 3 features), no validation."""
    env = InterventionWrapper(LaneEnv(), LinearExpert(LANE_THETA_E, default_threshold=LANE_THRESHOLD))
    return EIL("ActionFeaturePolicy", env, validation_set=None, seed=0, device="cpu", **kwargs)


def add_rows(model: EIL, n: int, seed: int) -> None:
    """``n`` random labelled rows: features in [0, 1), random actions, GOOD / BAD / INTERVENTION."""
    rng = np.random.default_rng(seed)
    observations = rng.random((n, 3, 3), dtype=np.float32)
    actions, learner, expert = (rng.integers(0, 3, n) for _ in range(3))
    labels = rng.choice([G, B, I], size=n)
    model.replay_buffer.add_episode(observations, actions, learner, expert, labels, iteration=0)


def penalised_loss(model: EIL) -> float:
    """The objective a refit minimises: eq. (14) on all rows plus the L2 term."""
    penalty = model.l2 * sum(float((p.detach() ** 2).sum()) for p in model.trainable_parameters())
    return model.evaluate_loss().loss.item() + penalty


@pytest.mark.parametrize("l2", [0.0, 1e-2])
def test_lbfgs_refit_reaches_at_most_the_minibatch_loss(l2):
    losses = {}
    for refit in ("minibatch", "lbfgs"):
        model = lane_model(refit=refit, l2=l2)
        th.manual_seed(0)
        np.random.seed(0)
        for refit_number in range(3):  # refits between episodes: rows added, then a warm-started refit
            add_rows(model, 200, seed=refit_number)
            model.train(model.gradient_steps, model.batch_size)
        losses[refit] = penalised_loss(model)
    assert losses["lbfgs"] <= losses["minibatch"]


def test_lbfgs_refit_reaches_the_optimum_of_a_separable_case():
    # tabular: f(s, a) = e_a, so Q(s, a) = theta_a; every row says the expert's action 0 is best.
    # The loss, sum over a' != 0 of max(0, theta_0 - theta_a' + 1), is 2 at theta = 0 and 0 exactly
    # where theta_0 <= theta_a' - 1 for both a'
    model = lane_model(refit="lbfgs", initial_parameters=[0.0, 0.0, 0.0])
    n = 4
    model.replay_buffer.add_episode(np.tile(np.eye(3, dtype=np.float32), (n, 1, 1)), *np.zeros((3, n)), [I] * n, 0)
    assert model.evaluate_loss().loss.item() == 2.0
    model.train(model.gradient_steps)
    theta = th.nn.utils.parameters_to_vector(model.policy.parameters())
    # one iteration: the gradient (2, -1, -1), a first trial step of 1 / |g|_1 = 1/4 along -g
    # (loss 0.5, slope unchanged), extrapolated to its bound, 10 times that: loss 0, gradient 0
    assert th.equal(theta, th.tensor([-5.0, 2.5, 2.5]))
    assert model.evaluate_loss().loss.item() == 0.0 and model._n_updates == 1
    # at the optimum the (sub)gradient is 0: a further refit changes nothing
    model.train(model.gradient_steps)
    assert th.equal(th.nn.utils.parameters_to_vector(model.policy.parameters()), theta)


def test_an_lbfgs_refit_with_no_rows_changes_nothing():
    model = lane_model(refit="lbfgs")
    before = th.nn.utils.parameters_to_vector(model.policy.parameters()).clone()
    model.train(model.gradient_steps)
    assert th.equal(th.nn.utils.parameters_to_vector(model.policy.parameters()), before)
    assert model.n_refits == 1 and model._n_updates == 0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"refit": "newton"}, r"refit='newton' is unknown: use one of 'minibatch', 'lbfgs'"),
        ({"refit": "lbfgs", "n_epochs": 2}, r"n_epochs=2 counts passes of minibatches.*leave n_epochs unset"),
        ({"refit": "lbfgs", "gradient_steps": -1}, r"gradient_steps=-1: with refit='lbfgs'.*>= 1"),
        (
            {"refit": "lbfgs", "policy_kwargs": {"net_arch": [8]}},
            r"refit='lbfgs' is for heads linear.*net_arch=\[8\].*use refit='minibatch'",
        ),
    ],
)
def test_bad_refit_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        lane_model(**kwargs)


def test_lbfgs_accepts_a_linear_head_on_a_parameter_free_extractor():
    env = InterventionWrapper(LaneEnv(), LinearExpert(LANE_THETA_E, default_threshold=LANE_THRESHOLD))
    model = EIL("MlpPolicy", env, refit="lbfgs", policy_kwargs={"net_arch": []}, validation_set=None, seed=0)
    assert model.policy.linear_head and model.refit == "lbfgs"


def test_an_lbfgs_model_round_trips_and_refits_as_the_saved_one(tmp_path):
    model = lane_model(refit="lbfgs", n_demo_episodes=1)
    model.learn(n_iterations=1)
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "data")
    loaded = EIL.load(tmp_path / "model", env=model.get_env())
    loaded.load_replay_buffer(tmp_path / "data.pkl")
    assert loaded.refit == "lbfgs"
    add_rows(model, 50, seed=1)
    add_rows(loaded, 50, seed=1)
    for m in (model, loaded):
        m.train(m.gradient_steps)  # full batch, no random draws: the same weights without reseeding
    weights = [th.nn.utils.parameters_to_vector(m.policy.parameters()) for m in (model, loaded)]
    assert th.equal(*weights)
    assert model.evaluate_loss().loss.item() == loaded.evaluate_loss().loss.item()
