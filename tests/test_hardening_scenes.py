"""Issue 15, item 6: scene files fail like the rest of the CLI (one line, file:line, exit 2)."""

from __future__ import annotations

import textwrap

import pytest

from warpskin.cli import main
from warpskin.errors import SceneError
from warpskin.scenes import load_scene

HEADER = '''"""A scene."""
import sys
import trimesh
from warpskin.deform.surface import Wave
from warpskin.mesh import Mesh
from warpskin.scene import Scene
from warpskin.timeline import Timeline


def ball():
    ico = trimesh.creation.icosphere(1)
    return Mesh(ico.vertices, ico.faces, name="ball")
'''

SCENES = {
    # name: (body after HEADER, unused, what the message must say); "# here" marks the line
    "build_raises": ('''
def build_scene():
    scene = Scene("s", timeline=Timeline(2))
    raise ValueError("no mesh today")  # here
''', None, "build_scene failed: ValueError: no mesh today"),
    "callback_raises": ('''
def amplitude(t):
    return 0.1 / (t - t)  # here


def build_scene():
    scene = Scene("s", timeline=Timeline(3))
    scene.add(ball(), deformers=[Wave(amplitude=amplitude)])
    return scene
''', None, "ZeroDivisionError"),
    "exits_in_build": ('''
def build_scene():
    sys.exit(3)  # here
''', None, "sys.exit(3)"),
    "exits_on_import": ('''
sys.exit(0)  # here
''', None, "sys.exit(0)"),
    "import_raises": ('''
import no_such_module_here  # here
''', None, "ModuleNotFoundError"),
}


def _write(tmp_path, name):
    body, _, text = SCENES[name]
    path = tmp_path / f"{name}.py"
    source = HEADER + textwrap.dedent(body)
    path.write_text(source)
    line = next(n for n, row in enumerate(source.splitlines(), 1) if row.endswith("# here"))
    return path, line, text


@pytest.mark.parametrize("name", sorted(SCENES))
def test_cli_one_line_with_file_and_line(tmp_path, capsys, name):
    path, line, text = _write(tmp_path, name)
    out = tmp_path / "x.usda"
    code = main(["bake", str(path), "-o", str(out), "--no-progress"])
    captured = capsys.readouterr()
    lines = [x for x in captured.err.splitlines() if x.strip()]
    assert code == 2, captured.err
    assert len(lines) == 1 and lines[0].startswith("warpskin: error: ")
    assert f"{path}:{line}:" in lines[0] and text in lines[0]
    assert "Traceback" not in captured.err and not out.exists()


def test_load_scene_raises_scene_error_with_the_line(tmp_path):
    path, line, _ = _write(tmp_path, "build_raises")
    with pytest.raises(SceneError, match=rf"{path.name}:{line}: build_scene failed"):
        load_scene(str(path))
    path, line, _ = _write(tmp_path, "exits_in_build")
    with pytest.raises(SceneError, match=r"called sys.exit\(3\)"):
        load_scene(str(path))
