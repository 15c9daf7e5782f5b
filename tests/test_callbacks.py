"""TensorBoard figures (Figs. 3 and 7) and the evaluation of the learner alone."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import example, given
from hypothesis import strategies as st
from stable_baselines3.common.env_util import make_vec_env
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import sb3_eil.common.callbacks as callbacks
from sb3_eil import EIL, HGDAgger
from sb3_eil.common.callbacks import (
    TIE_BREAK_MAX_STEPS,
    InterventionEvalCallback,
    PolicyRolloutCallback,
    TrajectoryFigureCallback,
    squash,
    takeover_objective,
)
from sb3_eil.common.figures import LABEL_STYLES, label_style
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION
from sb3_eil.experts import CallableExpert, make_expert
from sb3_eil.wrappers import InterventionWrapper

HALLWAY = "sb3_eil/Hallway-v0"
COUNTER = "sb3_eil/CounterExample-v0"


class MaskedChoice(gym.Env):
    """Three actions with features 0, 1, 2; action 0 is never available. Episodes of 4 steps;
    reward 1 per step on an available action. The expert's costs are 5, 1, 2 (threshold 3): it
    would take over from action 0 only."""

    metadata = {"action_features": True}
    observation_space = spaces.Box(0.0, 2.0, (3, 1), np.float32)
    action_space = spaces.Discrete(3)
    features = np.array([[0.0], [1.0], [2.0]], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.features, {}

    def step(self, action):
        self.t += 1
        return self.features, float(action != 0), False, self.t >= 4, {}

    def action_masks(self) -> np.ndarray:
        return np.array([False, True, True])


def masked_choice() -> InterventionWrapper:
    costs = [5.0, 1.0, 2.0]
    expert = CallableExpert(lambda obs: 1, lambda obs, a: costs[int(a)], default_threshold=3.0, n_actions=3)
    return InterventionWrapper(MaskedChoice(), expert)


def evaluate_untrained(theta: float, objective: str = "reward") -> InterventionEvalCallback:
    """One evaluation (2 episodes) of a learner with ``Q(s, a) = theta * a``, before any refit."""
    evaluation = InterventionEvalCallback(
        make_vec_env(masked_choice, n_envs=1), n_eval_episodes=2, eval_freq=1, objective=objective, verbose=0
    )
    model = EIL(masked_choice(), seed=0, n_demo_episodes=0, initial_parameters=[theta], validation_set=None)
    model.learn(total_timesteps=1, callback=evaluation)
    return evaluation


def events(folder: str) -> EventAccumulator:
    accumulator = EventAccumulator(folder, size_guidance={"images": 0, "scalars": 0})
    accumulator.Reload()
    return accumulator


def test_each_label_combination_has_its_own_legend_entry_and_colour():
    assert label_style(GOOD)[0] == "GOOD"
    assert label_style(BAD)[0] == "BAD"
    assert label_style(INTERVENTION)[0] == "INTERVENTION"
    assert label_style(BAD | INTERVENTION)[0] == "BAD + INTERVENTION"  # the first alpha_e expert steps
    assert label_style(0)[0] == "not used"  # e.g. HG-DAgger's discarded learner steps
    colours = [colour for _, _, colour in LABEL_STYLES]
    assert len(set(colours)) == len(colours)


def test_label_and_rollout_figures_are_written_by_the_iteration_dumps(tmp_path):
    model = EIL(HALLWAY, seed=0, gradient_steps=5, tensorboard_log=str(tmp_path))
    model.learn(n_iterations=3, callback=[TrajectoryFigureCallback(), PolicyRolloutCallback(every=2, n_episodes=1)])
    run = events(model.logger.dir)
    labels = run.Images("trajectory/labels")
    policy = run.Images("trajectory/policy")
    # one episode per iteration: the demonstration and 3 iterations each give a label figure
    assert len(labels) == 4
    assert [image.step for image in labels] == [h["total_samples"] for h in model.history]
    # rollouts after the 2nd and 4th collections, and one of the returned policy
    assert len(policy) == 3 and policy[-1].step == model.num_timesteps
    assert all(image.encoded_image_string.startswith(b"\x89PNG") for image in labels + policy)
    assert labels[0].width > 0 and labels[0].height > 0


def test_policy_rollouts_are_drawn_under_the_zoo_whose_envs_have_monitor_under_the_wrapper(tmp_path):
    from sb3_eil import zoo

    argv = ["train", "--algo", "eil", "--env", HALLWAY, "-n", "1", "-f", str(tmp_path / "logs")]
    argv += ["-tb", str(tmp_path / "tb"), "--seed", "0", "--eval-freq", "-1"]
    zoo.main([*argv, "-params", "gradient_steps:1", "n_demo_episodes:0"])
    (run,) = (tmp_path / "tb" / "sb3_eil-Hallway-v0").iterdir()
    (figure,) = events(str(run)).Images("trajectory/policy")  # the returned policy's rollouts
    assert figure.step == 1 and figure.encoded_image_string.startswith(b"\x89PNG")


def test_hg_dagger_figure_draws_its_unused_learner_steps(tmp_path, monkeypatch):
    drawn = []
    original = callbacks.label_figure

    def record(episodes, *args):
        drawn.append(episodes)
        return original(episodes, *args)

    monkeypatch.setattr(callbacks, "label_figure", record)
    model = HGDAgger(HALLWAY, seed=0, gradient_steps=5, n_demo_episodes=0, tensorboard_log=str(tmp_path))
    model.learn(n_iterations=2, callback=TrajectoryFigureCallback())
    labels = np.concatenate([episode.labels for episodes in drawn for episode in episodes])
    assert set(np.unique(labels)) <= {0, int(INTERVENTION)}
    assert "trajectory/labels" in events(model.logger.dir).Tags()["images"]


def test_no_figure_for_envs_without_pose_and_nothing_drawn_without_tensorboard(tmp_path, monkeypatch):
    model = EIL(COUNTER, seed=0, gradient_steps=5, tensorboard_log=str(tmp_path))
    model.learn(n_iterations=2, callback=[TrajectoryFigureCallback(), PolicyRolloutCallback(every=1)])
    assert events(model.logger.dir).Tags()["images"] == []

    def fail(*args, **kwargs):
        raise AssertionError("drew a figure with no TensorBoard output")

    monkeypatch.setattr(callbacks, "label_figure", fail)
    monkeypatch.setattr(callbacks, "rollout_figure", fail)
    EIL(HALLWAY, seed=0, gradient_steps=5, verbose=1).learn(
        n_iterations=1, callback=[TrajectoryFigureCallback(), PolicyRolloutCallback(every=1)]
    )


def test_eval_callback_runs_the_learner_alone_and_counts_would_be_takeovers(tmp_path):
    # a learner that has seen nothing: the expert would take over; the eval env is built gated on purpose
    eval_env = make_vec_env(lambda: InterventionWrapper(gym.make(HALLWAY), make_expert(HALLWAY)), n_envs=1, seed=5)
    evaluation = InterventionEvalCallback(
        eval_env, n_eval_episodes=2, eval_freq=10, objective="takeover_rate", log_path=str(tmp_path), verbose=0
    )
    model = EIL(HALLWAY, seed=0, n_demo_episodes=0, gradient_steps=1, tensorboard_log=str(tmp_path))
    model.learn(total_timesteps=10, callback=evaluation)

    wrapper = eval_env.envs[0]
    assert wrapper.get_wrapper_attr("mode") == "monitor"
    counters = wrapper.get_wrapper_attr("counters")()
    assert counters["expert_samples"] == 0  # the learner alone drove
    assert counters["would_takeovers"] > 0
    assert 0 < evaluation.last_takeover_rate <= 1
    # the objective: minus the takeover rate, to within the cost tie-break
    assert evaluation.last_mean_reward == takeover_objective(
        evaluation.last_takeover_rate, evaluation.last_mean_expert_cost
    )
    assert evaluation.last_mean_reward == pytest.approx(-evaluation.last_takeover_rate, abs=1e-10)
    assert scalars_mean_cost_is_logged(model, evaluation)

    scalars = events(model.logger.dir)
    assert scalars.Scalars("eval/takeover_rate")[0].value == pytest.approx(evaluation.last_takeover_rate)
    assert scalars.Scalars("eval/would_takeovers")[0].value == pytest.approx(counters["would_takeovers"] / 2)
    assert np.load(tmp_path / "evaluations.npz")["takeover_rates"].tolist() == pytest.approx(
        [evaluation.last_takeover_rate]
    )


def test_reward_objective_is_sb3s_and_takeover_objective_needs_the_wrapper():
    bare = make_vec_env(lambda: gym.make(HALLWAY), n_envs=1)
    evaluation = InterventionEvalCallback(bare, n_eval_episodes=1, eval_freq=5, verbose=0)
    model = EIL(HALLWAY, seed=0, n_demo_episodes=0, gradient_steps=1)
    model.learn(total_timesteps=5, callback=evaluation)
    assert evaluation.last_takeover_rate is None and np.isfinite(evaluation.last_mean_reward)

    with pytest.raises(ValueError, match="needs an eval env wrapped in InterventionWrapper"):
        model.learn(total_timesteps=5, callback=InterventionEvalCallback(bare, eval_freq=5, objective="takeover_rate"))
    with pytest.raises(ValueError, match="objective='speed' is unknown"):
        InterventionEvalCallback(bare, objective="speed")


def scalars_mean_cost_is_logged(model, evaluation: InterventionEvalCallback) -> bool:
    (logged,) = events(model.logger.dir).Scalars("eval/mean_expert_cost")
    return logged.value == pytest.approx(evaluation.last_mean_expert_cost)


def test_eval_callback_scores_the_learner_over_the_available_actions():
    # Q = a: unmasked, the greedy action would be 0 (never available: 0 reward, the expert would
    # take over at every step); masked it is 1
    evaluation = evaluate_untrained(theta=1.0)
    assert evaluation.last_mean_reward == 4.0  # 2 episodes of 4 steps, each on an available action
    assert evaluation.last_takeover_rate == 0.0
    assert evaluation.last_mean_expert_cost == 1.0


def test_takeover_objective_orders_equal_takeover_rates_by_the_learners_cost():
    # two evaluations at 0 takeovers: the learner's actions cost the expert 1 (Q = a picks 1) or 2 (Q = -a picks 2)
    cheap, dear = evaluate_untrained(1.0, "takeover_rate"), evaluate_untrained(-1.0, "takeover_rate")
    assert cheap.last_takeover_rate == dear.last_takeover_rate == 0.0
    assert (cheap.last_mean_expert_cost, dear.last_mean_expert_cost) == (1.0, 2.0)
    assert cheap.last_mean_reward == takeover_objective(0.0, 1.0) == -5e-11 * 0.75
    assert dear.last_mean_reward == takeover_objective(0.0, 2.0)
    assert 0.0 > cheap.last_mean_reward > dear.last_mean_reward >= -1e-10


def test_takeover_objective_without_a_cost_is_minus_the_rate_and_squash_is_increasing_onto_0_1():
    assert takeover_objective(0.25, None) == -0.25
    values = [squash(c) for c in (-np.inf, -1e12, -30.0, -1.0, 0.0, 1.0, 30.0, 1e12, np.inf)]
    assert values[0] == 0.0 and values[4] == 0.5 and values[-1] == 1.0
    assert values == sorted(set(values))  # strictly increasing
    assert squash(np.nan) == 1.0  # an unknown cost counts as the worst


steps = st.integers(1, TIE_BREAK_MAX_STEPS)
costs = st.floats(allow_nan=False) | st.sampled_from([-np.inf, np.inf])


@given(n=steps, m=steps, a=st.floats(0, 1), b=st.floats(0, 1), cost_a=costs, cost_b=costs)
# the closest rates (1/(n m) apart), the lower one with the worst cost and the higher the best
@example(n=TIE_BREAK_MAX_STEPS, m=TIE_BREAK_MAX_STEPS - 1, a=1e-5, b=1 / 99_999, cost_a=np.inf, cost_b=-np.inf)
@example(n=TIE_BREAK_MAX_STEPS, m=TIE_BREAK_MAX_STEPS - 1, a=0.99999, b=99_998 / 99_999, cost_a=-np.inf, cost_b=np.inf)
def test_takeover_objective_never_reverses_a_takeover_rate_difference(n, m, a, b, cost_a, cost_b):
    # takeover rates i/n and j/m of evaluations of n and m steps, as the callback computes them
    rate_a, rate_b = round(a * n) / n, round(b * m) / m
    value_a, value_b = takeover_objective(rate_a, cost_a), takeover_objective(rate_b, cost_b)
    assert -1.0 <= value_a <= 0.0
    if rate_a < rate_b:
        assert value_a > value_b
    elif rate_a > rate_b:
        assert value_a < value_b
