"""Import costs what it uses: registering the envs, the wrapper and the gates need no torch, no task."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import sb3_eil
from sb3_eil.envs.highway import kinematics_observation
from sb3_eil.experts import LinearExpert, make_expert, register_expert, registry

PACKAGE = Path(sb3_eil.__file__).resolve().parent
#: What a light import must not load: OpenCV, highway-env, Box2D (CarRacing), scipy, torch.
HEAVY = ("cv2", "highway_env", "Box2D", "scipy", "torch")
#: The task modules and the DQN experts, imported only when one is made.
LAZY = (
    "sb3_eil.envs.car_racing",
    "sb3_eil.envs.counter_example",
    "sb3_eil.envs.driving",
    "sb3_eil.envs.highway",
    "sb3_eil.experts.dqn",
    "sb3_eil.experts.shipped",
    "sb3_eil.eil",
)
SB3_EIL_IDS = [
    "sb3_eil/CarRacingSteer-v0",
    "sb3_eil/CounterExample-v0",
    "sb3_eil/Hallway-v0",
    "sb3_eil/HallwayHard-v0",
    "sb3_eil/HighwayKinematics-v0",
    "sb3_eil/HighwayPixels-v0",
    "sb3_eil/RightTurn-v0",
    "sb3_eil/Track-v0",
]


def loaded_after(code: str) -> dict[str, object]:
    """Which of :data:`HEAVY` and :data:`LAZY` a fresh interpreter has loaded after running ``code``,
    and the ``result`` that ``code`` sets."""
    report = "import json, sys; print(json.dumps({'loaded': sorted(set(sys.modules) & set(sys.argv[1:])), 'result': result}))"
    command = [sys.executable, "-c", f"{code}\n{report}", *HEAVY, *LAZY]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 0, result.stderr[-2000:]
    return json.loads(result.stdout.splitlines()[-1])


@pytest.mark.slow  # a fresh interpreter
def test_import_sb3_eil_wrappers_loads_no_torch_opencv_scipy_box2d_or_highway_env():
    out = loaded_after("import sb3_eil.wrappers\nresult = sb3_eil.wrappers.InterventionWrapper.__module__")
    assert out == {"loaded": [], "result": "sb3_eil.wrappers.intervention"}


@pytest.mark.slow  # a fresh interpreter
def test_import_sb3_eil_registers_every_id_and_imports_no_task():
    out = loaded_after(
        "import gymnasium as gym, sb3_eil\nresult = sorted(i for i in gym.registry if i.startswith('sb3_eil/'))"
    )
    assert out == {"loaded": [], "result": SB3_EIL_IDS}


@pytest.mark.slow  # a fresh interpreter
def test_making_an_expert_imports_its_factorys_module_only():
    out = loaded_after(
        "from sb3_eil.experts import make_expert\nresult = type(make_expert('sb3_eil/CounterExample-v0')).__name__"
    )
    assert out == {"loaded": ["sb3_eil.envs.counter_example"], "result": "CallableExpert"}


def test_the_lazy_names_are_the_modules_objects():
    from sb3_eil.bc import BC
    from sb3_eil.dagger import DAgger
    from sb3_eil.eil import EIL
    from sb3_eil.experts.dqn import DQNExpert
    from sb3_eil.experts.features import ExpertFeaturesExtractor
    from sb3_eil.hg_dagger import HGDAgger

    assert (sb3_eil.BC, sb3_eil.DAgger, sb3_eil.EIL, sb3_eil.HGDAgger) == (BC, DAgger, EIL, HGDAgger)
    assert (sb3_eil.experts.DQNExpert, sb3_eil.experts.ExpertFeaturesExtractor) == (DQNExpert, ExpertFeaturesExtractor)
    assert sb3_eil.__all__ == ["BC", "EIL", "DAgger", "HGDAgger", "__version__"]
    assert set(sb3_eil.__all__) <= set(dir(sb3_eil)) and set(sb3_eil.experts.__all__) <= set(dir(sb3_eil.experts))
    assert sb3_eil.__version__ == "0.2.0"
    with pytest.raises(AttributeError, match="module 'sb3_eil' has no attribute 'Eil'"):
        sb3_eil.Eil  # noqa: B018


def test_one_table_holds_every_default_expert_and_view():
    assert registry.known_experts() == sorted(["highway-fast-v0", *SB3_EIL_IDS])
    assert registry.expert_view("sb3_eil/HighwayPixels-v0") is kinematics_observation
    assert registry.expert_view("highway-fast-v0") is kinematics_observation
    assert registry.expert_view("sb3_eil/HighwayKinematics-v0") is None
    assert registry.expert_view("CartPole-v1") is None


def test_register_expert_adds_a_named_factory_to_the_table(monkeypatch):
    monkeypatch.setattr(registry, "_EXPERTS", dict(registry._EXPERTS))
    register_expert(
        "CartPole-v1", "sb3_eil.envs.driving:default_expert", expert_obs="sb3_eil.envs.driving:action_features"
    )
    expert = make_expert("CartPole-v1")
    assert isinstance(expert, LinearExpert) and expert.default_threshold == 0.0
    assert registry.expert_view("CartPole-v1").__name__ == "action_features"
    assert registry.make_env("CartPole-v1").spec.id == "CartPole-v1"
    assert "CartPole-v1" in registry.known_experts() and "CartPole-v1" in gym.registry


def _module_level_calls(path: Path) -> set[str]:
    """The names of the functions ``path`` calls at module level (outside functions and classes)."""
    calls = set()
    for statement in ast.parse(path.read_text()).body:
        if isinstance(statement, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            continue
        for node in ast.walk(statement):
            if isinstance(node, ast.Call):
                func = node.func
                calls.add(func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", ""))
    return calls


def test_only_the_envs_package_registers_and_nothing_registers_an_expert_on_import():
    registering = {
        str(path.relative_to(PACKAGE))
        for path in PACKAGE.rglob("*.py")
        if _module_level_calls(path) & {"register", "register_expert"}
    }
    assert registering == {"envs/__init__.py"}


@pytest.mark.slow  # a fresh interpreter
@pytest.mark.parametrize(
    "argv",
    [["--help"], ["train", "--help"], ["enjoy", "--help"], ["train"], ["nothing"], ["demo", "--iterations", "0"]],
)
def test_the_command_line_parses_and_refuses_without_torch_sb3_or_pygame(argv):
    code = (
        "from sb3_eil import cli\ntry:\n    cli.main(" + repr(argv) + ")\nexcept SystemExit as exit:\n"
        "    result = [exit.code, sorted({'torch', 'stable_baselines3', 'pygame'} & set(sys.modules))]"
    )
    out = loaded_after(f"import sys\n{code}")
    assert out == {"loaded": [], "result": [0 if "--help" in argv else 2, []]}


def run_in(folder: Path, command: list[str], pythonpath: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": pythonpath}
    return subprocess.run(command, cwd=folder, env=env, capture_output=True, text=True, timeout=120, check=False)


@pytest.mark.slow  # fresh interpreters
def test_the_command_imports_no_module_from_the_working_folder_unless_asked(tmp_path):
    marker = tmp_path / "marker"
    (tmp_path / "mymod.py").write_text(f"open({str(marker)!r}, 'w').write('imported')\nclass Thing: pass\n")
    (tmp_path / "conf.yml").write_text("sb3_eil/Hallway-v0:\n  callback:\n    - mymod:Thing\n")
    train = ["train", "--env", "sb3_eil/Hallway-v0", "-conf", "conf.yml", "--verbose", "0", "--no-progress"]
    here = str(PACKAGE.parent)  # sb3_eil's own folder, as an installed package would be on the path
    for command in ([sys.executable, "-m", "sb3_eil", *train], [sys.executable, "-m", "sb3_eil.cli", *train]):
        result = run_in(tmp_path, command, here)
        assert result.returncode == 2 and not marker.exists()
        assert "cannot import module 'mymod'" in result.stderr and "PYTHONPATH=. imports from it" in result.stderr
    result = run_in(tmp_path, [sys.executable, "-m", "sb3_eil", *train], os.pathsep.join([here, "."]))
    assert result.returncode == 2 and marker.read_text() == "imported"  # asked for: imported, then its kind refused
    assert "callback 'mymod:Thing' is the class mymod.Thing, not an SB3 callback" in result.stderr
