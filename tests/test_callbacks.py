"""TensorBoard figures (Figs. 3 and 7) and the evaluation of the learner alone."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import sb3_eil.common.callbacks as callbacks
from sb3_eil import EIL, HGDAgger
from sb3_eil.common.callbacks import (
    LABEL_STYLES,
    InterventionEvalCallback,
    PolicyRolloutCallback,
    TrajectoryFigureCallback,
    label_style,
)
from sb3_eil.common.labeling import BAD, GOOD, INTERVENTION
from sb3_eil.experts import make_expert
from sb3_eil.wrappers import InterventionWrapper

HALLWAY = "sb3_eil/Hallway-v0"
COUNTER = "sb3_eil/CounterExample-v0"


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
    assert evaluation.last_mean_reward == -evaluation.last_takeover_rate  # the objective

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
