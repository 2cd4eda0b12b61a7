"""Issue 15, item 3: orientation, cancelling normals and non-manifold vertices."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import trimesh

from warpskin.cli import main
from warpskin.curvature import compute_curvature, curvature_statistics
from warpskin.deform.surface import NormalOffset
from warpskin.errors import MeshWarning
from warpskin.io import save_mesh
from warpskin.mesh import Mesh
from warpskin.normals import compute_vertex_normals


@pytest.fixture
def ico():
    sphere = trimesh.creation.icosphere(1)
    return Mesh(sphere.vertices, sphere.faces, name="ico")


def _flipped(mesh, count=1):
    faces = mesh.faces.copy()
    faces[:count] = faces[:count, ::-1]
    return Mesh(mesh.points, faces)


def _bowtie():
    # two triangle fans (two triangles each) sharing only vertex 0
    points = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [-1, 0, 0], [-1, -1, 0], [0, -1, 0]]
    faces = [[0, 1, 2], [0, 2, 3], [0, 4, 5], [0, 5, 6]]
    return Mesh(points, faces)


def test_orientation_reference(ico):
    # numpy reference: a directed edge used twice means two faces disagree on orientation
    def directed_repeats(faces):
        pairs = [(f[k], f[(k + 1) % 3]) for f in faces.tolist() for k in range(3)]
        return len(pairs) - len(set(pairs))

    assert directed_repeats(ico.faces) == 0 and ico.topology.is_consistently_oriented
    bad = _flipped(ico, 3)
    assert directed_repeats(bad.faces) == bad.topology.misoriented_edges.shape[0] > 0
    assert not bad.topology.is_consistently_oriented


def test_non_manifold_vertex_counted():
    topo = _bowtie().topology
    assert topo.nonmanifold_edges.shape[0] == 0  # every edge has one or two faces
    assert topo.vertex_fan_counts.tolist() == [2, 1, 1, 1, 1, 1, 1]
    assert np.flatnonzero(topo.nonmanifold_vertices).tolist() == [0]
    assert not topo.is_manifold


def test_manifold_meshes_stay_manifold(ico):
    assert ico.topology.is_manifold and ico.topology.vertex_fan_counts.tolist() == [1] * 42
    strip = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], [[0, 1, 2], [1, 3, 2]])
    assert strip.topology.is_manifold  # an open boundary is manifold


def _messages(record):
    return " | ".join(str(w.message) for w in record if issubclass(w.category, MeshWarning))


def test_normals_offset_curvature_warn_on_inconsistent_orientation(ico):
    bad = _flipped(ico, 2)
    for run in (lambda: compute_vertex_normals(bad, device="cpu"),
                lambda: NormalOffset(0.1).deform(bad, device="cpu"),
                lambda: compute_curvature(bad, device="cpu")):
        with warnings.catch_warnings(record=True) as record:
            warnings.simplefilter("always")
            run()
        assert "not consistently oriented" in _messages(record)
    with warnings.catch_warnings():
        warnings.simplefilter("error", MeshWarning)
        compute_vertex_normals(ico, device="cpu")  # a good mesh: silent


def test_double_sided_mesh_warns_that_normals_cancel():
    quad = Mesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    faces = np.vstack([quad.faces, quad.faces[:, ::-1]])
    double = Mesh(quad.points, faces)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        compute_vertex_normals(double, device="cpu")
    assert "4 vertex(es) whose face normals cancel" in _messages(record)


def test_info_reports_orientation_and_manifold_vertices(ico, tmp_path, capsys):
    save_mesh(_flipped(ico, 1), tmp_path / "flip.off")
    save_mesh(_bowtie(), tmp_path / "bowtie.off")
    assert main(["info", str(tmp_path / "flip.off"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["oriented"] is False and summary["manifold"] is True
    assert main(["info", str(tmp_path / "bowtie.off"), "--json", "--curvature"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["manifold"] is False and summary["nonmanifold_vertices"] == 1
    assert "meaningless" in summary["total_gaussian_curvature_note"]
    assert main(["info", str(tmp_path / "bowtie.off")]) == 0
    assert "oriented" in capsys.readouterr().out


def test_curvature_statistics_of_a_manifold_mesh_have_no_note(ico):
    stats = curvature_statistics(compute_curvature(ico, device="cpu"))
    assert "total_gaussian_curvature_note" not in stats
    assert abs(stats["total_gaussian_curvature"] - 4 * np.pi) < 1e-3
