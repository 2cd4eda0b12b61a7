"""The package's modules import each other without a circle: no module imports, directly or
through others, a module that imports it back.

Every import counts, module level and inside functions (a lazy import still ties the two
modules together); a package importing its own submodules does not. The circles still there
are listed in KNOWN_CIRCLES with what breaking them takes; no new one may appear.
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


def module_imports(module: str) -> set[str]:
    """Package modules ``module`` imports anywhere (module level or inside functions)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(MODULES[module].read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            found.update(_resolve(module, node))
    edges = set()
    for name in found:  # "warpskin.usd.bake" is that module; a missing name: its package
        while name and name not in MODULES:
            name = name.rpartition(".")[0]
        if name and name != module and not name.startswith(module + ".") and not \
                module.startswith(name + "."):
            edges.add(name)
    return edges


def circles(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found = []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(frozenset(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


#: Circles not broken yet, each with what breaking it takes (none left).
KNOWN_CIRCLES: set[frozenset[str]] = set()


def test_no_import_circle_but_the_known_ones():
    graph = {module: module_imports(module) for module in MODULES}
    found = set(circles(graph))
    new = [sorted(c) for c in found if not any(c <= known for known in KNOWN_CIRCLES)]
    assert not new, f"new import circles: {new}"
    gone = [sorted(k) for k in KNOWN_CIRCLES if not any(c & k for c in found)]
    assert not gone, f"broken circles still listed in KNOWN_CIRCLES: {gone}"


def test_the_circle_finder_finds_a_circle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert circles(graph) == [frozenset({"a", "b", "c"})]


@pytest.mark.parametrize("module", ["warpskin.importers.gltf", "warpskin.heat", "warpskin.mesh",
                                    "warpskin.usd.crowd", "warpskin.batch.engine"])
def test_each_module_imports_first_in_a_fresh_interpreter(module):
    """Imported first (nothing of the package loaded yet), every module imports cleanly."""
    done = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
