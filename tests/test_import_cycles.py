"""The package's modules import each other without a circle: each module imports, at import time
(module level), only modules that never import it back, directly or through others.

Imports inside functions (lazy, for speed or optional dependencies) are not edges; those
under ``if TYPE_CHECKING:`` neither.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "warpskin"


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _resolve(module: str, node: ast.ImportFrom) -> list[str]:
    """The package modules an ``import from`` names (the module, or its imported submodules)."""
    package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
    if node.level:
        base = package.split(".")[: len(package.split(".")) - node.level + 1]
        target = ".".join(base + ([node.module] if node.module else []))
    else:
        target = node.module or ""
    names = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in MODULES]
    return names or [target]


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def module_level_imports(module: str) -> set[str]:
    """Package modules ``module`` imports when it is imported (statements outside functions)."""
    tree = ast.parse(MODULES[module].read_text())
    found: set[str] = set()

    def visit(statements):
        for node in statements:
            if isinstance(node, ast.Import):
                found.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                found.update(_resolve(module, node))
            elif isinstance(node, ast.If) and not _is_type_checking(node):
                visit(node.body)
                visit(node.orelse)
            elif isinstance(node, (ast.Try, ast.With)):
                visit(node.body)
                for handler in getattr(node, "handlers", []):
                    visit(handler.body)
                visit(getattr(node, "orelse", []))
                visit(getattr(node, "finalbody", []))
            elif isinstance(node, ast.ClassDef):
                visit(node.body)

    visit(tree.body)
    edges = set()
    for name in found:  # "warpskin.usd.bake" also imports its packages "warpskin", "warpskin.usd"
        while name and name not in MODULES:
            name = name.rpartition(".")[0]
        if name and name != module:
            edges.add(name)
    return edges


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node):
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_module_level_imports_have_no_cycle():
    graph = {}
    for module in MODULES:
        # a package's __init__ importing its own submodules is not a circle of concern
        graph[module] = {m for m in module_level_imports(module)
                         if not (MODULES[module].name == "__init__.py"
                                 and m.startswith(module + "."))
                         and not m.startswith(module + ".") and not module.startswith(m + ".")}
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle)


@pytest.mark.parametrize("module", ["warpskin.character", "warpskin.importers", "warpskin.heat",
                                    "warpskin.weights", "warpskin.io", "warpskin.mesh",
                                    "warpskin.usd.bake", "warpskin.usd.crowd"])
def test_each_module_imports_first_in_a_fresh_interpreter(module):
    """Imported first (nothing of the package loaded yet), every module imports cleanly."""
    done = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
