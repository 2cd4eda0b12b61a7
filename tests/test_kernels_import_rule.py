"""``kernels/`` imports only ``warp`` and its siblings, and is imported as ``warpskin.kernels``."""

import ast
import sys
from pathlib import Path

from conftest import ROOT

KERNELS = ROOT / "kernels"


def _imports(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, 0
        elif isinstance(node, ast.ImportFrom):
            yield node.lineno, node.module or "", node.level


def test_kernels_import_only_warp_and_siblings():
    offenders = []
    for path in sorted(KERNELS.glob("*.py")):
        for line, module, level in _imports(path):
            top = module.split(".")[0]
            allowed = level == 1 or top in {"warp", "__future__", "typing"}
            if not allowed:
                offenders.append(f"{path.name}:{line} imports {'.' * level}{module}")
    assert not offenders, "kernels/ may import only warp and its siblings:\n" + "\n".join(offenders)


def test_host_code_never_imports_top_level_kernels():
    offenders = []
    for path in sorted((ROOT / "warpskin").rglob("*.py")):
        for line, module, level in _imports(path):
            if level == 0 and module.split(".")[0] == "kernels":
                offenders.append(f"{path.relative_to(ROOT)}:{line}")
    assert not offenders, "use 'warpskin.kernels', never 'kernels':\n" + "\n".join(offenders)


def test_kernels_package_maps_to_kernels_folder():
    import warpskin.kernels

    # resolve(): on machines where the package is not installed, warpskin/kernels may be a link
    assert Path(warpskin.kernels.__file__).resolve().is_relative_to(KERNELS.resolve())
    assert "kernels" not in sys.modules or sys.modules["kernels"] is not warpskin.kernels
