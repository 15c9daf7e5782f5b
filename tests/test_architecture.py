"""The import graph's layers point one way (docs/architecture.md):

    foundation  ->  core (sb3_eil.common)  ->  algorithms  ->  faces (CLI, zoo, config, root)

A module imports only modules of its own layer or of the layers before it. Lazy imports inside
functions count too; imports only for type checking, or under a ``__main__`` guard, do not.

Inside the foundation, a fresh interpreter checks what an import loads:

    tasks (sb3_eil.envs.*)  ->  gates  ->  experts  ->  the wrapper

A task loads no expert and no gate, and an expert loads no wrapper but the gates. No module
outside the command line imports it, except an entry point run as ``python -m``.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "sb3_eil"
LAYERS = {"foundation": 0, "core": 1, "algorithms": 2, "faces": 3}
ALGORITHMS = ("sb3_eil.eil", "sb3_eil.hg_dagger", "sb3_eil.dagger", "sb3_eil.bc", "sb3_eil.algorithms")
FOUNDATION = (
    "sb3_eil.envs",
    "sb3_eil.experts",
    "sb3_eil.wrappers",
    "sb3_eil.config.names",
    "sb3_eil.config.factory",
    "sb3_eil.lazy",
    "sb3_eil.safe_load",
)


def inside(module: str, *packages: str) -> bool:
    """Whether ``module`` is one of ``packages`` or in one of them."""
    return any(module == p or module.startswith(p + ".") for p in packages)


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer(module: str) -> str:
    if inside(module, *FOUNDATION):
        return "foundation"
    if inside(module, "sb3_eil.common"):
        return "core"
    if inside(module, *ALGORITHMS):
        return "algorithms"
    return "faces"  # the package root, cli, zoo, config, benchmark, ...


def not_imported(node: ast.AST, parents: dict[ast.AST, ast.AST]) -> bool:
    """Under ``if TYPE_CHECKING:`` (types only) or ``if __name__ == "__main__":`` (an entry point
    run as a script, never imported)."""
    while node in parents:
        node = parents[node]
        if isinstance(node, ast.If):
            test = ast.unparse(node.test)
            if "TYPE_CHECKING" in test or test == "__name__ == '__main__'":
                return True
    return False


def imports(path: Path) -> set[str]:
    """The sb3_eil modules a file imports (absolute or relative, at any depth)."""
    tree = ast.parse(path.read_text())
    parents = {child: parent for parent in ast.walk(tree) for child in ast.iter_child_nodes(parent)}
    package = module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if not_imported(node, parents):
            continue
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join([*base, *([node.module] if node.module else [])])
            else:
                name = node.module or ""
            found.add(name)
            found |= {
                f"{name}.{alias.name}"
                for alias in node.names
                if (PACKAGE.parent / f"{name}.{alias.name}".replace(".", "/")).exists()
            }
    return {name for name in found if name == "sb3_eil" or name.startswith("sb3_eil.")}


EDGES = sorted(
    (module_name(path), target)
    for path in PACKAGE.rglob("*.py")
    for target in imports(path)
    if module_name(path) != target
)


def test_the_layers_point_one_way():
    upward = [
        f"{source} ({layer(source)}) imports {target} ({layer(target)})"
        for source, target in EDGES
        if LAYERS[layer(target)] > LAYERS[layer(source)]
    ]
    assert upward == []


@pytest.mark.parametrize(("module", "expected"), [("sb3_eil.common.base", "core"), ("sb3_eil", "faces")])
def test_layers_are_assigned(module, expected):
    assert layer(module) == expected


def test_no_module_imports_another_modules_private_name():
    private = []
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("sb3_eil"):
                private += [
                    f"{module_name(path)}: from {node.module} import {a.name}"
                    for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")
                ]
    assert private == []


MODULES = sorted(module_name(path) for path in PACKAGE.rglob("*.py"))
#: The task modules (``sb3_eil.envs`` itself only registers their ids).
TASKS = [m for m in MODULES if inside(m, "sb3_eil.envs") and m != "sb3_eil.envs"]
EXPERTS = [m for m in MODULES if inside(m, "sb3_eil.experts")]
#: Entry points run as ``python -m``: they may import the command line.
ENTRY_POINTS = [m for m in MODULES if m.endswith(".__main__")]
BELOW_THE_CLI = [m for m in MODULES if not inside(m, "sb3_eil.cli") and m not in ENTRY_POINTS]


def loaded_by(*modules: str) -> set[str]:
    """The sb3_eil modules a fresh interpreter holds after importing ``modules``.

    A module whose optional dependency is not installed is left out.
    """
    code = (
        "import importlib, json, sys\n"
        "for name in sys.argv[1:]:\n"
        "    try:\n"
        "        importlib.import_module(name)\n"
        "    except ModuleNotFoundError as error:\n"
        "        if (error.name or '').partition('.')[0] == 'sb3_eil':\n"
        "            raise\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.partition('.')[0] == 'sb3_eil')))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code, *modules], capture_output=True, text=True, timeout=120, check=False
    )
    assert result.returncode == 0, result.stderr[-2000:]
    return set(json.loads(result.stdout.splitlines()[-1]))


@pytest.mark.slow  # a fresh interpreter
@pytest.mark.parametrize("module", ["sb3_eil.envs", *TASKS])
def test_a_task_loads_no_expert_and_no_gate(module):
    assert {m for m in loaded_by(module) if inside(m, "sb3_eil.experts", "sb3_eil.wrappers")} == set()


@pytest.mark.slow  # a fresh interpreter
@pytest.mark.parametrize("module", EXPERTS)
def test_an_expert_loads_no_wrapper_but_the_gates(module):
    wrappers = {m for m in loaded_by(module) if inside(m, "sb3_eil.wrappers")}
    assert wrappers <= {"sb3_eil.wrappers", "sb3_eil.wrappers.gates"}


@pytest.mark.slow  # a fresh interpreter
def test_the_gates_load_no_task_no_expert_and_no_wrapper():
    loaded = loaded_by("sb3_eil.wrappers.gates")
    assert {m for m in loaded if m in TASKS or inside(m, "sb3_eil.experts")} == set()
    assert {m for m in loaded if inside(m, "sb3_eil.wrappers")} == {"sb3_eil.wrappers", "sb3_eil.wrappers.gates"}


def test_no_module_below_the_command_line_imports_it():
    assert [
        f"{source} imports {target}"
        for source, target in EDGES
        if source in BELOW_THE_CLI and inside(target, "sb3_eil.cli")
    ] == []


@pytest.mark.slow  # a fresh interpreter
def test_importing_every_module_below_the_command_line_loads_none_of_it():
    assert {m for m in loaded_by(*BELOW_THE_CLI) if inside(m, "sb3_eil.cli")} == set()


def test_no_module_is_over_600_lines():
    lengths = {str(path.relative_to(PACKAGE)): len(path.read_text().splitlines()) for path in PACKAGE.rglob("*.py")}
    assert {path: n for path, n in lengths.items() if n > 600} == {}
