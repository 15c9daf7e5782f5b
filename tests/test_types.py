"""What the type checker asked for: the errors that narrow a value where the wrong kind is possible,
and CI's order (ruff, then mypy with the package's settings, then the README's test command)."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from sb3_eil.common.checks import check_budget
from sb3_eil.common.evaluation import collect_validation_set
from sb3_eil.envs.driving import PrimitiveDrivingEnv
from sb3_eil.experts import CallableExpert, LinearExpert
from sb3_eil.experts.training import env_config
from sb3_eil.wrappers import GateWrapper, HumanGate, InterventionWrapper, ThresholdGate

ROOT = Path(__file__).resolve().parents[1]


class BoxActionsWithMasks(gym.Wrapper):
    """Pendulum's continuous actions, with an ``action_masks()`` that only discrete spaces have."""

    def action_masks(self) -> np.ndarray:
        return np.ones(3, dtype=bool)


def test_a_validation_set_needs_discrete_actions():
    with pytest.raises(TypeError, match=r"collect_validation_set needs a Discrete action space, got Box\("):
        collect_validation_set(gym.make("Pendulum-v1"), LinearExpert([1.0]), n_episodes=1)


def test_action_masks_need_discrete_actions():
    env = InterventionWrapper(BoxActionsWithMasks(gym.make("Pendulum-v1")), CallableExpert(lambda obs: [0.0]))
    env.reset(seed=0)
    with pytest.raises(TypeError, match=r"an env with action_masks\(\) needs a Discrete action space, got Box\("):
        env.step(np.zeros(1, dtype=np.float32))


def test_an_expert_record_needs_the_envs_spec():
    with pytest.raises(ValueError, match=r"the env has no spec to record: make it with gym.make\(env_id\)"):
        env_config(PrimitiveDrivingEnv())


def test_a_fraction_is_refused_as_a_budget_by_name():
    with pytest.raises(TypeError, match=r"total_timesteps=Fraction\(3, 1\) is not a whole number of env steps"):
        check_budget(Fraction(3), None)


def test_needs_cost_is_read_from_the_class_the_instance_or_the_wrapped_gate():
    class CostFree(ThresholdGate):
        needs_cost = False

    assert [ThresholdGate(0.0).needs_cost, HumanGate(lambda: True).needs_cost, CostFree(0.0).needs_cost] == [
        True,
        False,
        False,
    ]
    assert [GateWrapper(ThresholdGate(0.0)).needs_cost, GateWrapper(HumanGate(lambda: True)).needs_cost] == [
        True,
        False,
    ]


def test_ci_checks_types_with_sb3s_settings_before_the_readmes_test_command():
    commands = [line for line in (ROOT / ".ci/run").read_text().splitlines() if line and not line.startswith("#")]
    start = commands.index("ruff check .")  # then the Ray step (tests/test_packaging.py checks it)
    assert commands[start : start + 4] == [
        "ruff check .",
        "mypy sb3_eil",
        "python tools/sentence_length.py sb3_eil --max-mean 15",
        "python -m pytest -q",
    ]
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    mypy = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mypy"]
    assert {key: mypy[key] for key in ("ignore_missing_imports", "follow_imports", "show_error_codes")} == {
        "ignore_missing_imports": True,
        "follow_imports": "silent",
        "show_error_codes": True,
    }
    assert (mypy["warn_unused_ignores"], mypy["enable_error_code"]) == (True, ["ignore-without-code"])
    assert mypy["cache_dir"] == ".venv/.mypy_cache"
