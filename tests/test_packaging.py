"""What ships: the zoo configs as package data (read with the safe loader, merge keys included)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import yaml

import sb3_eil
from sb3_eil.algorithms import ALGOS
from sb3_eil.config import CONFIG_DIR, ConfigError, load_yaml, prepare

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted(path.name for path in CONFIG_DIR.glob("*.yml"))


def test_the_configs_live_in_the_package_and_the_source_trees_folder_links_to_them():
    assert Path(sb3_eil.__file__).parent / "zoo_configs" == CONFIG_DIR
    assert SHIPPED == ["bc.yml", "dagger.yml", "dqn_experts.yml", "eil.yml", "hg_dagger.yml"]
    link = ROOT / "zoo_configs"  # as rl-baselines3-zoo keeps hyperparams -> rl_zoo3/hyperparams
    assert link.is_symlink() and link.resolve() == CONFIG_DIR.resolve()


def test_a_wheel_holds_the_configs(tmp_path):
    pytest.importorskip("setuptools")
    source = tmp_path / "source"  # a copy: the build writes build/ and egg-info next to its sources
    shutil.copytree(ROOT / "sb3_eil", source / "sb3_eil", ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    command = [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", str(source)]
    result = subprocess.run([*command, "-w", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    (wheel,) = tmp_path.glob("sb3_eil-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {f"sb3_eil/zoo_configs/{name}" for name in SHIPPED} <= names


def test_the_safe_loader_resolves_anchors_and_merge_keys(tmp_path):
    path = tmp_path / "merged.yml"
    path.write_text("a: &base\n  n_timesteps: 10\n  lam: 1.0\n  env_wrapper: [w]\nb:\n  <<: *base\n  n_timesteps: 20\n")
    assert load_yaml(path) == {
        "a": {"n_timesteps": 10, "lam": 1.0, "env_wrapper": ["w"]},
        "b": {"n_timesteps": 20, "lam": 1.0, "env_wrapper": ["w"]},
    }
    path.write_text("b:\n  <<: *nowhere\n")
    with pytest.raises(ConfigError, match=r"merged.yml:2:7: the config file does not parse: .*undefined alias"):
        load_yaml(path)


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_config_loads(name):
    content = load_yaml(CONFIG_DIR / name)
    assert content == yaml.safe_load((CONFIG_DIR / name).read_text())  # what rl_zoo3's reader gets too
    algo = name.removesuffix(".yml")
    for env_id, entry in content.items():
        assert entry["n_timesteps"] > 0, (name, env_id)
        if algo in ALGOS:
            prepare(dict(entry), ALGOS[algo], f"{name} [{env_id}]")


@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_repeated_entries_are_merged_from_one(algo):
    content = load_yaml(CONFIG_DIR / f"{algo}.yml")
    hallway = content["sb3_eil/Hallway-v0"]
    assert content["sb3_eil/RightTurn-v0"] == {**hallway, "n_timesteps": 1600}
    assert content["sb3_eil/Track-v0"] == {**hallway, "n_timesteps": 2600}
    assert content["highway-fast-v0"] == content["sb3_eil/HighwayKinematics-v0"]
    assert content["sb3_eil/HighwayKinematics-v0"]["env_wrapper"] == [
        {
            "sb3_eil.wrappers.intervention_wrapper": {
                "expert": "sb3_eil.experts:make_expert",
                "expert_kwargs": {"env_id": "sb3_eil/HighwayKinematics-v0"},
            }
        }
    ]


def test_ci_installs_ray_in_a_step_of_its_own_and_runs_the_ray_test_there():
    script = ROOT / ".ci" / "run"
    assert subprocess.run(["bash", "-n", str(script)], capture_output=True).returncode == 0  # it parses
    lines = [line.strip() for line in script.read_text().splitlines() if line.strip() and not line.startswith("#")]
    suite = lines.index("python -m pytest -q")  # the README's test command, without ray
    install = next(i for i, line in enumerate(lines) if line.startswith("pip install") and ".[ray]" in line)
    test_id = "tests/test_benchmark.py::test_the_same_grid_runs_on_a_ray_cluster"
    run = next(i for i, line in enumerate(lines) if line.startswith("python -m pytest") and test_id in line)
    assert suite < install < run
    assert any(line == 'python -c "import ray"' for line in lines[install:run])  # a skip cannot pass the step
    assert f"def {test_id.rpartition('::')[2]}(" in (ROOT / test_id.partition("::")[0]).read_text()
