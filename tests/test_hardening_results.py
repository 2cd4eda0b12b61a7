"""Issue 15, item 2: non-finite (or diverged) results never reach a file."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest
import trimesh
import warp as wp
from warpskin.kernels.finite import find_non_finite_points_kernel

from warpskin.cli import main
from warpskin.deform.base import Deformer
from warpskin.deform.surface import Smooth, Wave
from warpskin.errors import SceneError
from warpskin.io import save_mesh
from warpskin.mesh import Mesh, load_mesh
from warpskin.scene import Scene
from warpskin.smoothing import SmoothingError, smooth_mesh
from warpskin.timeline import Timeline
from warpskin.usd import bake_scene
from warpskin.usd.bake import first_non_finite


@pytest.fixture
def sphere():
    ico = trimesh.creation.icosphere(1, radius=1.0)
    return Mesh(ico.vertices, ico.faces, name="ball")


def test_finite_kernel_finds_the_first_bad_vertex(device):
    for bad in ([], [0], [7], [999], [5, 400]):
        points = np.ones((1000, 3), np.float32)
        for i, k in zip(bad, range(len(bad))):
            points[i, k % 3] = [np.nan, np.inf, -np.inf][k % 3]
        array = wp.array(points, dtype=wp.vec3, device=device)
        expected = min(bad) if bad else -1  # numpy reference
        assert first_non_finite(array) == expected
    # enough runs for a CPU launch split over threads: the same answer
    points = np.ones((600_000, 3), np.float32)
    points[[300_001, 599_999], [2, 0]] = np.nan
    assert first_non_finite(wp.array(points, dtype=wp.vec3, device=device)) == 300_001
    # the kernel's blocks: each reports its own first bad index or -1
    points = np.zeros((10, 3), np.float32)
    points[[3, 4, 9], 1] = np.nan
    flags = wp.zeros(4, dtype=wp.int32, device=device)
    wp.launch(find_non_finite_points_kernel, dim=4, inputs=[0, wp.array(points, dtype=wp.vec3,
              device=device), 3], outputs=[flags], device=device)
    assert flags.numpy().tolist() == [-1, 3, -1, 9]


class _NaNAfter(Deformer):
    """Writes NaN into vertex 2 from frame 3 on (a broken user deformer)."""

    name = "broken"

    def apply(self, points_in, points_out, time):
        values = points_in.numpy().copy()
        if time.frame >= 3:
            values[2, 0] = np.nan
        points_out.assign(values)


def test_bake_refuses_a_diverging_smooth(sphere, tmp_path):
    scene = Scene("diverge", timeline=Timeline(3))
    scene.add(sphere, deformers=[Wave(amplitude=0.01), Smooth(1.9, iterations=400)])
    out = tmp_path / "d.usda"
    with pytest.warns(Warning):
        with pytest.raises(SceneError, match=r"frame 0: object 'ball': deformer 1 \(smooth\) "
                           r"produced non-finite points"):
            bake_scene(scene, out, device="cpu")
    assert not out.exists() and not list(tmp_path.iterdir())


def test_bake_names_the_frame(sphere, tmp_path):
    scene = Scene("late", timeline=Timeline(6))
    scene.add(sphere, deformers=[_NaNAfter()])
    with pytest.raises(SceneError, match=r"frame 3: object 'ball': deformer 0 \(broken\) "
                       r"produced non-finite points \(vertex 2"):
        bake_scene(scene, tmp_path / "late.usdc", device="cpu")
    assert not list(tmp_path.iterdir())


def test_cli_bake_one_line_exit_2(tmp_path, capsys):
    scene = tmp_path / "diverge.py"
    scene.write_text(textwrap.dedent('''
        """Diverging smoothing."""
        import trimesh
        from warpskin.deform.surface import Smooth
        from warpskin.mesh import Mesh
        from warpskin.scene import Scene
        from warpskin.timeline import Timeline

        def build_scene():
            ico = trimesh.creation.icosphere(1)
            scene = Scene("diverge", timeline=Timeline(2))
            scene.add(Mesh(ico.vertices, ico.faces, name="ball"),
                      deformers=[Smooth(1.9, iterations=400)])
            return scene
    '''))
    out = tmp_path / "d.usda"
    assert main(["bake", str(scene), "-o", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if "error" in line]
    assert len(errors) == 1 and "frame 0" in errors[0] and "smooth" in errors[0]
    assert not out.exists()


def test_smooth_mesh_blames_the_result(sphere):
    with pytest.warns(Warning):
        with pytest.raises(SmoothingError, match="smoothing diverged") as info:
            smooth_mesh(sphere, lam=1.9, iterations=400, device="cpu")
    assert "non-finite" in str(info.value) and "input" not in str(info.value)


def smooth_icosphere(tmp_path, iterations: int):
    """``warpskin smooth`` of an icosphere (input.off → out.off) at λ = 1.9: (exit code, out)."""
    ico = trimesh.creation.icosphere(1)
    source = tmp_path / "input.off"
    save_mesh(Mesh(ico.vertices, ico.faces), source)
    out = tmp_path / "out.off"
    code = main(["smooth", str(source), str(out), "--lambda", "1.9", "--iterations",
                 str(iterations)])
    return code, out


def test_cli_smooth_diverging_blames_the_result(tmp_path, capsys):
    code, out = smooth_icosphere(tmp_path, 400)
    assert code == 2
    err = capsys.readouterr().err
    assert "smoothing diverged" in err and "input.off: vertex" not in err
    assert not out.exists()


def test_cli_smooth_grown_result_reports_no_volume(tmp_path, capsys):
    code, out = smooth_icosphere(tmp_path, 40)
    assert code == 0
    captured = capsys.readouterr()
    smoothed = load_mesh(out)
    assert np.isfinite(smoothed.points).all() and smoothed.diagonal > 100  # it did grow
    assert "%" not in captured.out and "diverged" in captured.out
    assert "diverged" in captured.err
