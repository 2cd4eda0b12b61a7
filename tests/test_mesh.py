"""The Mesh container: get/set access, validation, cached derived data, device upload."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import PROJECT_DATA

from warpskin import Mesh, MeshError, MeshWarning
from warpskin.mesh import MeshIndexError, load_mesh

SQUARE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=float)
TWO = np.array([[0, 1, 2], [0, 2, 3]])


def test_counts_and_get_set():
    mesh = Mesh(SQUARE, TWO)
    assert (mesh.vertex_count, mesh.face_count) == (4, 2)
    assert mesh.get_vertex(2).tolist() == [1, 1, 0]
    assert mesh.get_vertex(-1).tolist() == [0, 1, 0]  # Python-style negative index
    mesh.set_vertex(2, (2, 3, 4))
    assert mesh.get_vertex(2).tolist() == [2, 3, 4]
    assert mesh.points[2].tolist() == [2, 3, 4]
    assert mesh.get_face(1) == (0, 2, 3)
    mesh.set_face(1, (3, 2, 1))
    assert mesh.get_face(1) == (3, 2, 1)
    assert mesh.faces.tolist() == [[0, 1, 2], [3, 2, 1]]


def test_get_vertex_returns_a_copy():
    mesh = Mesh(SQUARE, TWO)
    value = mesh.get_vertex(0)
    value[:] = 9
    assert mesh.get_vertex(0).tolist() == [0, 0, 0]


def test_views_are_read_only():
    mesh = Mesh(SQUARE, TWO)
    with pytest.raises(ValueError):
        mesh.points[0, 0] = 5
    with pytest.raises(ValueError):
        mesh.faces[0, 0] = 1


def test_inputs_are_copied():
    points, faces = SQUARE.copy(), TWO.copy()
    mesh = Mesh(points, faces)
    points[0] = 7
    faces[0] = 3
    assert mesh.get_vertex(0).tolist() == [0, 0, 0] and mesh.get_face(0) == (0, 1, 2)


@pytest.mark.parametrize("call, pattern", [
    (lambda m: m.get_vertex(4), r"vertex index 4 out of range for 4 vertices"),
    (lambda m: m.set_vertex(-5, (0, 0, 0)), r"vertex index -5 out of range"),
    (lambda m: m.get_face(2), r"face index 2 out of range for 2 faces"),
    (lambda m: m.set_face(9, (0, 1, 2)), r"face index 9 out of range"),
])
def test_index_errors(call, pattern):
    with pytest.raises(MeshIndexError, match=pattern) as info:
        call(Mesh(SQUARE, TWO))
    assert isinstance(info.value, IndexError) and isinstance(info.value, MeshError)


@pytest.mark.parametrize("value", [(1, 2), (1, 2, np.nan), (0, np.inf, 0), "abc", ((1, 2, 3),)])
def test_set_vertex_rejects_bad_values(value):
    mesh = Mesh(SQUARE, TWO)
    with pytest.raises(MeshError, match=r"vertex 1: expected 3 finite coordinates"):
        mesh.set_vertex(1, value)
    assert mesh.get_vertex(1).tolist() == [1, 0, 0]


@pytest.mark.parametrize("value, pattern", [
    ((0, 1), r"expected 3 integer"), ((0.0, 1.0, 2.0), r"expected 3 integer"),
    ((True, False, True), r"expected 3 integer"), ((0, 1, 4), r"out of range \[0, 4\)"),
    ((0, -1, 2), r"out of range"),
])
def test_set_face_rejects_bad_values(value, pattern):
    mesh = Mesh(SQUARE, TWO)
    with pytest.raises(MeshError, match=pattern):
        mesh.set_face(0, value)
    assert mesh.get_face(0) == (0, 1, 2)


@pytest.mark.parametrize("points, faces, pattern", [
    (np.zeros((0, 3)), TWO, r"empty mesh: no vertices"),
    (SQUARE, np.zeros((0, 3), dtype=int), r"empty mesh: no faces"),
    (SQUARE[:, :2], TWO, r"points must have shape \(V, 3\)"),
    ([[0, 0, "x"]] * 4, TWO, r"points must be a \(V, 3\) array of numbers"),
    (np.where(np.arange(12).reshape(4, 3) == 4, np.nan, SQUARE), TWO,
     r"vertex 1 has a non-finite coordinate"),
    (SQUARE, TWO[:, :2], r"faces must have shape \(F, 3\)"),
    (SQUARE, TWO + 0.5, r"face indices must be integers"),
    (SQUARE, TWO.astype(bool), r"face indices must be integers, got dtype bool"),
    (SQUARE, [[0, 1, 2], [0, 2, 4]], r"face 1 has vertex index out of range \[0, 4\): \[0, 2, 4\]"),
    (SQUARE, [[0, 1, 2], [-1, 2, 3]], r"face 1 has vertex index out of range"),
    (SQUARE, np.array([[0, 1, 2], [0, 1, 2**40]]), r"face 1 has vertex index out of range"),
    (SQUARE, np.array([[0, 1, 2], [0, 1, 2**64 - 1]], dtype=np.uint64), r"face 1 .* out of range"),
])
def test_constructor_validation(points, faces, pattern):
    with pytest.raises(MeshError, match=pattern):
        Mesh(points, faces, source="x.off")


def test_float_faces_with_integer_values_are_accepted():
    assert Mesh(SQUARE, TWO.astype(float)).faces.dtype == np.int32


@pytest.mark.parametrize("colors, pattern", [
    (np.ones((3, 3)), r"shape \(4, 3\) or \(4, 4\)"),
    (np.ones((4, 2)), r"shape"),
    (np.full((4, 3), 2.0), r"vertex 0: colour .* outside \[0, 1\]"),
    (np.where(np.eye(4, 3) > 0, np.nan, 0.5), r"vertex 0: colour"),
])
def test_colour_validation(colors, pattern):
    with pytest.raises(MeshError, match=pattern):
        Mesh(SQUARE, TWO, vertex_colors=colors)


def test_topology_cached_and_invalidated_by_set_face():
    mesh = Mesh(SQUARE, TWO)
    topology = mesh.topology
    assert mesh.topology is topology
    assert topology.edge_count == 5
    mesh.set_vertex(0, (0, 0, 1))  # geometry only: adjacency stays
    assert mesh.topology is topology
    mesh.set_face(1, (1, 2, 3))  # now edges are 01 02 12 13 23 and 12 has two faces
    assert mesh.topology is not topology
    assert mesh.topology.edges.tolist() == [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]]
    assert topology.faces.tolist() == TWO.tolist()  # the old adjacency kept its own faces


def test_geometry_cache_invalidated_by_set_vertex_and_set_face():
    mesh = Mesh(SQUARE, TWO)
    calls = []
    assert mesh.cached("area", lambda: calls.append(1) or 1.0) == 1.0
    mesh.cached("area", lambda: calls.append(1) or 1.0)
    assert len(calls) == 1
    mesh.set_vertex(0, (0, 0, 0.5))
    mesh.cached("area", lambda: calls.append(1) or 2.0)
    assert len(calls) == 2
    mesh.set_face(0, (0, 1, 3))
    mesh.cached("area", lambda: calls.append(1) or 3.0)
    assert len(calls) == 3


def test_to_device_uploads_once(device):
    mesh = load_mesh(PROJECT_DATA / "pig.off")
    on_device = mesh.to_device(device)
    assert mesh.to_device(device) is on_device
    assert on_device.vertex_count == 468 and on_device.face_count == 891
    assert np.allclose(on_device.points.numpy(), mesh.points.astype(np.float32))
    assert np.array_equal(on_device.faces.numpy(), mesh.faces)
    topology = mesh.topology
    assert np.array_equal(on_device.star_offsets.numpy(), topology.star_offsets)
    assert np.array_equal(on_device.star_faces.numpy(), topology.star_faces)
    assert np.array_equal(on_device.ring_offsets.numpy(), topology.ring_offsets)
    assert np.array_equal(on_device.ring_vertices.numpy(), topology.ring_vertices)
    mesh.set_vertex(0, (1, 2, 3))
    moved = mesh.to_device(device)
    assert moved is not on_device
    assert np.allclose(moved.points.numpy()[0], [1, 2, 3])


def test_with_points_and_copy():
    mesh = Mesh(SQUARE, TWO, vertex_colors=np.full((4, 3), 0.5), name="sq")
    topology = mesh.topology
    moved = mesh.with_points(SQUARE * 2)
    assert moved.topology is topology  # same faces, same adjacency
    assert np.array_equal(moved.points, SQUARE * 2) and moved.name == "sq"
    with pytest.raises(MeshError, match=r"expected points of shape \(4, 3\)"):
        mesh.with_points(SQUARE[:3])
    twin = mesh.copy()
    twin.set_vertex(0, (5, 5, 5))
    twin.set_face(0, (3, 2, 1))
    assert mesh.get_vertex(0).tolist() == [0, 0, 0] and mesh.get_face(0) == (0, 1, 2)


def test_bounds_diagonal_and_check():
    mesh = Mesh(SQUARE * [2, 1, 1], TWO)
    assert mesh.bounds.tolist() == [[0, 0, 0], [2, 1, 0]]
    assert np.isclose(mesh.diagonal, np.sqrt(5))
    assert mesh.check() == {"degenerate_faces": 0, "unreferenced_vertices": 0}
    flat = Mesh(np.vstack([SQUARE, [[0.5, 0, 0]]]), [[0, 1, 2], [0, 4, 1]])  # collinear face
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        counts = flat.check()
    assert counts == {"degenerate_faces": 1, "unreferenced_vertices": 1}
    assert sorted(str(w.message) for w in caught if w.category is MeshWarning) == [
        "1 degenerate face(s) (repeated vertex or zero area)",
        "1 unreferenced vertex(es) (used by no face)"]
