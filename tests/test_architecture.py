"""The import graph's layers point one way (docs/architecture.md):

    tasks, experts, gates  ->  core (sb3_eil.common)  ->  algorithms  ->  faces (CLI, zoo, config, root)

A module imports only modules of its own layer or of the layers before it (lazy imports inside
functions count too; imports only for type checking, or under a script's ``__main__`` guard, do not).
"""

from __future__ import annotations

import ast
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


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer(module: str) -> str:
    def within(prefixes: tuple[str, ...]) -> bool:
        return any(module == p or module.startswith(p + ".") for p in prefixes)

    if within(FOUNDATION):
        return "foundation"
    if within(("sb3_eil.common",)):
        return "core"
    if within(ALGORITHMS):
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
