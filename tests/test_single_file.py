"""examples/eil_single_file.py is Algorithm 1 as ``sb3_eil.EIL`` runs it: on the counter-example it
collects the same rows, returns the same weights and reaches the same final loss."""

import importlib.util
import runpy
import sys
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np
import pytest

from sb3_eil import EIL
from sb3_eil.envs.counter_example import CounterExampleEnv

PATH = Path(__file__).resolve().parents[1] / "examples" / "eil_single_file.py"
_spec = importlib.util.spec_from_file_location("eil_single_file", PATH)
single = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = single  # dataclasses look their module up there
_spec.loader.exec_module(single)


def eil_for(args) -> EIL:
    """``EIL`` with the example's settings: its refit is ``refit="minibatch"``'s, Adam (fused)
    warm-started across refits, with ``batch_size=256`` (more than the rows, so every gradient
    step is the exact loss); ``keep_best=True`` on 3 validation episodes is EIL's default."""
    return EIL(
        args.env_id,
        refit="minibatch",
        alpha_l=args.alpha_l,
        alpha_e=args.alpha_e,
        lam=args.lam,
        bound=args.bound,
        margin=args.margin,
        learning_rate=args.learning_rate,
        gradient_steps=args.gradient_steps,
        n_demo_episodes=args.n_demo_episodes,
        initial_parameters=list(args.initial_theta),
        validation_set=args.n_validation_episodes,
        validation_seed=args.validation_seed,
        seed=args.seed,
    )


def observation(state: int) -> np.ndarray:
    env = CounterExampleEnv()
    env.reset()
    env.state = state
    return env.observation()


# settings -> takeovers per iteration (the demonstration, when there is one, first)
CASES = {
    # one demonstration shows (s0, R): the first refit already leaves the trap, the loss reaches 0
    "defaults": ({}, [0] * 9),
    # the appendix's setting: taken over twice, then never again
    "no demonstration": ({"n_demo_episodes": 0}, [1, 1, 0, 0, 0, 0, 0, 0]),
    # five steps a refit do not leave the trap: a final loss far from 0 to compare
    "short refits": ({"gradient_steps": 5}, [0, 1, 1, 1, 1, 1, 1, 1, 1]),
    # every weight of the loss and of the labels, changed
    "other weights": (
        {"lam": 0.5, "bound": 0.5, "margin": 0.5, "alpha_e": 0, "learning_rate": 0.05, "gradient_steps": 7, "seed": 3},
        [0, 1, 0, 0, 0, 0, 0, 0, 0],
    ),
    "implicit feedback only": ({"lam": 0.0, "n_demo_episodes": 0, "gradient_steps": 10}, [1] * 8),
}


@pytest.mark.parametrize(("settings", "takeovers"), CASES.values(), ids=CASES.keys())
def test_single_file_matches_eil_on_the_counter_example(settings, takeovers):
    args = single.Args(**settings)
    result = single.train(args)
    model = eil_for(args).learn(n_iterations=args.n_iterations)
    buffer = model.replay_buffer
    assert buffer.size() < model.batch_size  # full-batch refits
    # the same rows in the same order (Algorithm 1's aggregated data)
    assert buffer.array("labels").tolist() == [int(label) for label in result.data["labels"]]
    assert buffer.array("actions").tolist() == result.data["actions"]
    assert buffer.array("expert_actions").tolist() == result.data["expert_actions"]
    np.testing.assert_array_equal(buffer.array("observations"), np.stack(result.data["obs"]))
    assert [h["takeovers"] for h in result.history] == [h["takeovers"] for h in model.history] == takeovers
    assert [h["expert_samples"] for h in result.history] == [h["expert_samples"] for h in model.history]
    # the counter-example's expert cost is state-based: suboptimality 0 everywhere, so both keep
    # the last iterate (ties go to the later one) and keep_best changes nothing
    assert [h["suboptimality"] for h in result.history] == [h["suboptimality"] for h in model.history]
    assert {h["suboptimality"] for h in model.history} == {0.0}
    # the same weights, greedy policy and final loss
    np.testing.assert_allclose(result.theta.numpy(), model.policy.q_net[0].weight.detach().numpy().ravel(), atol=1e-6)
    states = np.stack([observation(s) for s in range(4)])
    assert single.greedy(result.theta, states).tolist() == model.predict(states)[0].tolist()
    assert result.loss == pytest.approx(model.evaluate_loss().loss.item(), abs=1e-6)
    assert result.loss == result.history[-1]["loss"]  # the last iterate is returned


def test_short_refits_stay_in_the_trap_with_a_loss_far_from_zero():
    result = single.train(single.Args(gradient_steps=5))
    assert result.loss == pytest.approx(1.477660, abs=1e-6)
    assert single.greedy(result.theta, observation(0)) == 0  # still Left at s0: the trap


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"n_iterations": 0, "n_demo_episodes": 0}, "nothing to learn from: give n_iterations >= 1"),
        ({"n_validation_episodes": 0}, "give n_validation_episodes >= 1"),
    ],
)
def test_nothing_to_fit_or_to_validate_on_is_refused(settings, message):
    with pytest.raises(ValueError, match=message):
        single.train(single.Args(**settings))


def test_command_line_sets_every_field_with_its_docstring_as_help(capsys):
    assert single.parse_args([]) == single.Args()
    args = single.parse_args(["--lam", "0.5", "--alpha-l", "3", "--initial-theta", "1", "2", "--env-id", "x"])
    assert asdict(args) == asdict(single.Args()) | {
        "lam": 0.5,
        "alpha_l": 3,
        "initial_theta": (1.0, 2.0),
        "env_id": "x",
    }
    with pytest.raises(SystemExit):
        single.parse_args(["--help"])
    usage = " ".join(capsys.readouterr().out.split())
    assert all(f"--{field.name.replace('_', '-')} " in usage for field in fields(single.Args))
    assert "--alpha-l ALPHA_L learner steps before a takeover labelled BAD (the paper: 15, its MPC horizon)" in usage
    assert "(default: 10000)" in usage


def test_runs_as_a_script(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", [str(PATH), "--n-iterations", "1", "--n-demo-episodes", "0"])
    runpy.run_path(str(PATH), run_name="__main__")
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == (
        "iteration  1: expert samples   1, takeovers 1, loss 0.7972 (l_B 0.7938, l_C 0.0034), suboptimality 0.000"
    )
    assert lines[1].startswith("returned theta [") and lines[1].endswith("loss 0.797216")
