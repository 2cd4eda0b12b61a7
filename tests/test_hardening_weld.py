"""Issue 15, item 5: unwelded input (every face with its own vertices)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from warpskin.cli import main
from warpskin.curvature import compute_curvature
from warpskin.errors import MeshError, MeshWarning
from warpskin.mesh import Mesh, load_mesh, parse_off
from warpskin.smoothing import smooth_mesh

NX, NY = 16, 20  # 320 quads on a bumpy grid


def _grid_height(x, y):
    return 0.1 * np.sin(3 * x) * np.cos(2 * y)


def _unwelded_quads_off() -> str:
    """320 separate quads: 1280 vertices at 17 × 21 = 357 positions."""
    lines, quads = [], []
    for i in range(NX):
        for j in range(NY):
            base = len(lines)
            for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)):
                x, y = (i + di) / NX, (j + dj) / NY
                lines.append(f"{x!r} {y!r} {float(_grid_height(x, y))!r}")
            quads.append(f"4 {base} {base + 1} {base + 2} {base + 3}")
    return f"OFF\n{len(lines)} {len(quads)} 0\n" + "\n".join(lines + quads) + "\n"


@pytest.fixture
def soup_path(tmp_path):
    path = tmp_path / "quads.off"
    path.write_text(_unwelded_quads_off())
    return path


def test_load_warns_with_the_count(soup_path):
    with pytest.warns(MeshWarning, match=r"923 coincident vertex\(es\).*357 distinct positions"):
        mesh = load_mesh(soup_path)
    assert mesh.vertex_count == 1280 and mesh.coincident_vertex_count() == 923


def test_weld_merges_in_first_appearance_order(soup_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        mesh = load_mesh(soup_path)
    welded = mesh.weld()
    assert welded.vertex_count == 357 and welded.face_count == mesh.face_count
    assert welded.coincident_vertex_count() == 0
    # every face corner is at the same place as before (numpy reference: positions of corners)
    np.testing.assert_array_equal(welded.points[welded.faces], mesh.points[mesh.faces])
    np.testing.assert_array_equal(welded.polygon_of_face, mesh.polygon_of_face)
    first = np.unique(mesh.points, axis=0, return_index=True)[1]
    np.testing.assert_array_equal(welded.points, mesh.points[np.sort(first)])
    assert welded.topology.face_component_count == 1 and mesh.topology.face_component_count == 320


def test_weld_tolerance():
    mesh = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1e-9, 0, 0], [1, 1, 0]],
                [[0, 1, 2], [3, 4, 2]])
    assert mesh.weld().vertex_count == 5
    assert mesh.weld(tolerance=1e-6).vertex_count == 4
    with pytest.raises(MeshError, match="tolerance"):
        mesh.weld(tolerance=-1)


def test_smoothing_and_curvature_warn_on_unwelded_meshes(soup_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        mesh = load_mesh(soup_path)
    with pytest.warns(MeshWarning, match=r"923 of 1280 vertices are coincident.*smoothing"):
        smoothed = smooth_mesh(mesh, iterations=50, device="cpu")
    # what the warning is about: each quad collapses towards its own centre
    corners = smoothed.points[mesh.faces[mesh.polygon_of_face == 0]]
    assert np.ptp(corners, axis=(0, 1)).max() < 1e-3
    with pytest.warns(MeshWarning, match="curvature"):
        compute_curvature(mesh, device="cpu")
    with warnings.catch_warnings():
        warnings.simplefilter("error", MeshWarning)
        smooth_mesh(mesh.weld(), iterations=1, device="cpu")  # welded: silent


def test_cli_weld(soup_path, tmp_path, capsys):
    out = tmp_path / "smooth.off"
    assert main(["smooth", str(soup_path), str(out), "--weld", "--iterations", "3"]) == 0
    printed = capsys.readouterr()
    assert "welded 923 coincident vertices" in printed.out
    smoothed = load_mesh(out)
    assert smoothed.vertex_count == 357
    # the welded grid smoothed: quads stay attached (no collapse) and the surface is flattened
    assert np.ptp(smoothed.points[:, 0]) > 0.9
    assert main(["offset", str(soup_path), str(tmp_path / "o.off"), "--distance", "0.01",
                 "--weld"]) == 0
    assert load_mesh(tmp_path / "o.off").vertex_count == 357
    capsys.readouterr()
    assert main(["info", str(soup_path), "--weld", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["vertices"] == 357 and summary["coincident_vertices"] == 0
    assert main(["info", str(soup_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["coincident_vertices"] == 923


def test_parse_off_of_the_soup_counts():
    mesh = parse_off(_unwelded_quads_off())
    assert mesh.face_count == 640 and np.bincount(mesh.polygon_of_face).tolist() == [2] * 320


def test_cli_bake_weld_welds_the_meshes_a_scene_reads(soup_path, tmp_path, capsys):
    scene = tmp_path / "soup_scene.py"
    scene.write_text(
        '"""Unwelded quads."""\n'
        "from warpskin.deform.surface import Smooth\n"
        "from warpskin.mesh import Mesh\n"
        "from warpskin.scene import Scene\n"
        "from warpskin.timeline import Timeline\n\n\n"
        "def build_scene():\n"
        '    scene = Scene("soup", timeline=Timeline(2))\n'
        f"    scene.add(Mesh.load({str(soup_path)!r}), deformers=[Smooth(0.5)])\n"
        "    return scene\n"
    )
    out = tmp_path / "soup.usda"
    assert main(["bake", str(scene), "-o", str(out), "--weld", "--no-progress"]) == 0
    assert "357 vertices" in capsys.readouterr().out
    assert main(["bake", str(scene), "-o", str(out), "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "1280 vertices" in captured.out and "coincident" in captured.err
