"""Faces in their rooms: what each module may import, the shared names' homes, the seed streams."""

from __future__ import annotations

import ast
import runpy
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import sb3_eil
from sb3_eil import cli, config
from sb3_eil.cli import experiment
from sb3_eil.common.seeds import EVALUATION_SEED
from sb3_eil.config import names, reader
from sb3_eil.envs.figures import scene_axes

PACKAGE = Path(sb3_eil.__file__).resolve().parent
#: The faces: the command line, the zoo hook, the config reader (and its value rules).
FACES = ("sb3_eil.cli", "sb3_eil.zoo", "sb3_eil.config.reader", "sb3_eil.config.rules", "sb3_eil.benchmark")


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


def imports(module: str, *, main_guard: bool = True) -> set[str]:
    """The modules ``module`` imports (``from a import b`` counts as ``a`` and ``a.b``), anywhere in
    its code; without ``main_guard``, not under ``if __name__ == "__main__":``."""
    tree = ast.parse(MODULES[module].read_text())
    if not main_guard:
        tree.body = [s for s in tree.body if not (isinstance(s, ast.If) and "__main__" in ast.unparse(s.test))]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            found |= {node.module, *(f"{node.module}.{alias.name}" for alias in node.names)}
    return found


def inside(name: str, packages: tuple[str, ...] | str) -> bool:
    return any(name == p or name.startswith(f"{p}.") for p in ((packages,) if isinstance(packages, str) else packages))


def test_the_env_factory_and_the_name_rules_import_no_face():
    assert not {m for m in imports("sb3_eil.config.factory") if inside(m, FACES)}
    # names.py: the standard library only (the kinds' base classes are named as strings)
    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    assert {m.partition(".")[0] for m in imports("sb3_eil.config.names")} <= stdlib


@pytest.mark.slow  # a fresh interpreter
def test_the_allow_list_imports_without_the_reader():
    # the tasks import sb3_eil.config.names: the package's other names load on first access
    heavy = ("sb3_eil.config.reader", "sb3_eil.config.rules", "sb3_eil.config.factory", "yaml", "stable_baselines3")
    code = f"import sys, sb3_eil.config.names; print([m for m in {heavy!r} if m in sys.modules])"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False)
    assert (result.returncode, result.stdout.strip()) == (0, "[]"), result.stderr[-2000:]


def test_the_scene_drawing_knows_the_map_but_not_the_core():
    assert not {m for m in imports("sb3_eil.envs.figures") if inside(m, "sb3_eil")}
    assert "matplotlib.pyplot" not in imports("sb3_eil.envs.figures") | imports("sb3_eil.common.figures")
    assert "sb3_eil.envs.figures" in imports("sb3_eil.common.figures")


def test_cli_and_zoo_share_the_algorithm_table_without_importing_each_other():
    cli_modules = [m for m in MODULES if inside(m, "sb3_eil.cli")]
    parts = ["demo", "enjoy", "experiment", "export", "teleop", "train", "train_expert"]  # a new command adds a module
    assert {"sb3_eil.cli", *(f"sb3_eil.cli.{part}" for part in parts)} <= set(cli_modules)
    assert not any(inside(m, "sb3_eil.zoo") for module in cli_modules for m in imports(module))
    assert not any(inside(m, "sb3_eil.cli") for m in imports("sb3_eil.zoo"))
    assert "sb3_eil.algorithms.ALGOS" in imports("sb3_eil.zoo") & imports("sb3_eil.cli.train")


def test_the_experts_training_module_imports_no_core_and_no_face_outside_its_main_shim():
    below = {m for m in imports("sb3_eil.experts.training", main_guard=False) if inside(m, "sb3_eil")}
    assert below == {"sb3_eil.experts.dqn", "sb3_eil.experts.dqn.DQNExpert"}
    assert "sb3_eil.cli.train_expert" in imports("sb3_eil.experts.training")  # python -m sb3_eil.experts.training


def test_no_module_uses_another_modules_private_names():
    used = []
    for module in MODULES:
        tree = ast.parse(MODULES[module].read_text())
        aliases = {}  # local name -> an sb3_eil module imported under it
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and inside(node.module, "sb3_eil"):
                used += [f"{module}: {node.module}.{a.name}" for a in node.names if a.name.startswith("_")]
                aliases |= {a.asname or a.name: f"{node.module}.{a.name}" for a in node.names}
            elif isinstance(node, ast.Import):
                aliases |= {a.asname: a.name for a in node.names if a.asname and inside(a.name, "sb3_eil")}
        private = (
            node
            for node in ast.walk(tree)
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
        )
        used += [
            f"{module}: {aliases[n.value.id]}.{n.attr}"
            for n in private
            if n.attr.startswith("_") and not n.attr.startswith("__")
        ]
    assert used == []


def test_the_config_packages_names_are_its_modules_objects():
    # docs and user code name sb3_eil.config.register_factory / FACTORIES / ConfigError
    for name in ("ConfigError", "FACTORIES", "KINDS", "NESTED", "register_factory", "import_object", "resolve_name"):
        assert getattr(config, name) is getattr(names, name), name
    for name in ("CONFIG_DIR", "load_yaml", "parse_yaml", "prepare", "read_entry", "valid_keys", "wrapper_chain"):
        assert getattr(config, name) is getattr(reader, name), name
    assert set(config.__all__) <= set(dir(config))


# run in this process, where the CLI has imported the module already (a fresh `python -m` warns not)
@pytest.mark.filterwarnings("ignore:'sb3_eil.experts.training' found in sys.modules:RuntimeWarning")
def test_python_m_sb3_eil_experts_training_still_runs_the_train_expert_command(monkeypatch, capsys):
    # the command_without_cli of the shipped experts' metadata
    monkeypatch.setattr(sys, "argv", ["training", "--help"])
    with pytest.raises(SystemExit) as exit_info:
        runpy.run_module("sb3_eil.experts.training", run_name="__main__")
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: sb3-eil train-expert [-h] --env ENV") and "--eval-seed EVAL_SEED" in out
    assert "episode i is seeded eval_seed + i (default: 1000)" in " ".join(out.split())


def test_train_evaluates_and_summarises_on_the_evaluation_seeds(tmp_path, monkeypatch, capsys):
    seeds = {"make_vec_env": [], "summary": []}
    make_vec_env, evaluate = experiment.make_vec_env, experiment.evaluate_interventions

    def record_make_vec_env(*args, seed, **kwargs):
        seeds["make_vec_env"].append(seed)
        return make_vec_env(*args, seed=seed, **kwargs)

    def record_evaluate(model, env, n_episodes, seed):
        seeds["summary"].append((n_episodes, seed))
        return evaluate(model, env, n_episodes, seed=seed)

    monkeypatch.setattr(experiment, "make_vec_env", record_make_vec_env)
    monkeypatch.setattr(experiment, "evaluate_interventions", record_evaluate)
    flags = ["-n", "4", "--seed", "3", "--eval-freq", "2", "--eval-episodes", "2", "--no-progress", "--verbose", "0"]
    cli.main(
        ["train", "--env", "sb3_eil/CounterExample-v0", "-f", str(tmp_path), *flags, "-params", "gradient_steps:1"]
    )
    # training envs from the model's seed; the evaluations' env and the summary's episodes from 1003
    assert seeds == {"make_vec_env": [3, 3 + EVALUATION_SEED], "summary": [(2, 3 + EVALUATION_SEED)]}
    assert "the learner alone:     2 episodes" in capsys.readouterr().out


def test_scene_axes_fit_the_driving_map_and_leave_other_envs_to_autoscale():
    config = gym.make("sb3_eil/Hallway-v0").unwrapped.config
    figure, ax = scene_axes("hallway", config)
    free = config["free"]
    x0, x1 = min(r[0] for r in free) - 0.3, max(r[2] for r in free) + 0.3
    y0, y1 = min(r[1] for r in free) - 0.3, max(r[3] for r in free) + 0.3
    assert ax.get_xlim() == pytest.approx((x0, x1)) and ax.get_ylim() == pytest.approx((y0, y1))
    assert len(ax.patches) == len(free) + len(config["obstacles"]) and ax.get_title() == "hallway"
    assert [line.get_label() for line in ax.get_lines()] == ["reference path"]
    figure, ax = scene_axes("no scene", None)
    assert tuple(figure.get_size_inches()) == (6.0, 4.5) and not ax.patches and not ax.get_lines()
