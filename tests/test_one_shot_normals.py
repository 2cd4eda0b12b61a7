"""The one-shot normals path (issue 13 item 5): a fresh Mesh's normals and orientation counts
from one kernel, and the Mesh constructor's single-pass validation."""

import warnings

import numpy as np
import pytest
import trimesh
from conftest import cancelled_normal_count

from warpskin.errors import MeshError, MeshWarning
from warpskin.mesh import Mesh
from warpskin.normals import (
    _orientation_report,
    check_orientation,
    compute_vertex_normals,
    vertex_normals,
)


def numpy_counts(points, faces):
    """Readable float64 reference of the orientation report.

    Misoriented edges: directed edges ``a → b`` (``a ≠ b``) that more than one face runs.
    Cancelled normals: vertices in a face of non-zero area whose summed face cross products
    are at most 1e-6 of the sum of their lengths.
    """
    runs = {}
    for face in np.asarray(faces).tolist():
        for c in range(3):
            a, b = face[c], face[(c + 1) % 3]
            if a != b:
                runs[(a, b)] = runs.get((a, b), 0) + 1
    p = np.asarray(points, dtype=np.float64)
    total = np.zeros_like(p)
    length = np.zeros(len(p))
    for face in np.asarray(faces):
        cross = np.cross(p[face[1]] - p[face[0]], p[face[2]] - p[face[0]])
        for vertex in set(face.tolist()):
            total[vertex] += cross
            length[vertex] += np.linalg.norm(cross)
    cancelled = (length > 0) & (np.linalg.norm(total, axis=1) <= 1e-6 * length)
    return {"misoriented_edges": sum(count > 1 for count in runs.values()),
            "cancelled_normals": int(cancelled.sum())}


def folded_pair(ratio):
    """Two faces at vertices 0 and 2 whose cross products nearly cancel: ``|Σc| / Σ|c|`` is
    ``ratio``, the cross products along (1, 1, 1) (where the L1 bound is loosest)."""
    s = (1 - ratio) / (1 + ratio)
    a, b = np.array([1.0, -1.0, 0.0]), np.array([1.0, 1.0, -2.0])
    return Mesh([[0, 0, 0], a, b, s * a], [[0, 1, 2], [0, 2, 3]])


@pytest.fixture(scope="module")
def meshes():
    rng = np.random.default_rng(13)
    sphere = trimesh.creation.icosphere(2)
    points = sphere.vertices * (1 + 0.1 * rng.standard_normal((len(sphere.vertices), 1)))
    faces = np.asarray(sphere.faces, dtype=np.int32)
    flipped = faces.copy()
    flipped[::7] = flipped[::7, ::-1]
    degenerate = np.vstack([faces, [[0, 0, 5], [7, 3, 7], [9, 9, 9]]])  # repeated corners
    fins = np.vstack([faces, faces[:3], faces[:1], faces[:1, ::-1]])  # runs repeated 2-4 times
    hub = trimesh.creation.cone(radius=1.0, height=1.0, sections=40)  # apex: 40 faces
    return {
        "bumpy": Mesh(points, faces),
        "flipped": Mesh(points, flipped),
        "double-sided": Mesh(points, np.vstack([faces, faces[:, ::-1]])),
        "degenerate": Mesh(points, degenerate),
        "fins": Mesh(points, fins),
        "hub": Mesh(hub.vertices, hub.faces),
        "hub-flipped": Mesh(hub.vertices, np.asarray(hub.faces)[:, ::-1][::-1]),
        "folded 0.5e-6": folded_pair(0.5e-6),
        "folded 1.4e-6": folded_pair(1.4e-6),
        "folded 3e-6": folded_pair(3e-6),
    }


def test_one_shot_report_matches_the_references_and_the_star_kernel(meshes):
    counts = {}
    for name, mesh in meshes.items():
        fresh = Mesh(mesh.points, mesh.faces)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MeshWarning)
            one_shot = vertex_normals(fresh, device="cpu")  # the fused kernel's report, cached
        report = fresh.cached("orientation_report", None)
        expected = numpy_counts(mesh.points, mesh.faces)
        assert report == expected, name
        assert _orientation_report(mesh) == expected, name  # the star kernel (other points)
        assert expected["misoriented_edges"] == len(mesh.topology.misoriented_edges), name
        assert expected["cancelled_normals"] == cancelled_normal_count(mesh), name
        cached = compute_vertex_normals(mesh.to_device("cpu")).numpy()
        np.testing.assert_array_equal(one_shot, cached, err_msg=name)  # same bits
        counts[name] = expected
    assert counts["bumpy"] == {"misoriented_edges": 0, "cancelled_normals": 0}
    assert counts["flipped"]["misoriented_edges"] > 0
    assert counts["double-sided"]["cancelled_normals"] == meshes["bumpy"].vertex_count
    # the 9 edges of faces 0-2 run twice (face 0's three times, counted once), and face 0
    # reversed runs its 3 edges the way its neighbours do
    assert counts["fins"]["misoriented_edges"] == 9 + 3
    assert counts["hub-flipped"]["misoriented_edges"] == 0
    assert counts["folded 0.5e-6"]["cancelled_normals"] == 2  # vertices 0 and 2
    assert counts["folded 1.4e-6"]["cancelled_normals"] == 0  # past the bound's shortcut
    assert counts["folded 3e-6"]["cancelled_normals"] == 0


def test_one_shot_path_warns_once_per_call_and_other_points_use_the_star_kernel(meshes):
    flipped = meshes["flipped"]
    for points in (None, flipped.points * 2.0):
        fresh = Mesh(flipped.points, flipped.faces)
        with warnings.catch_warnings(record=True) as record:
            warnings.simplefilter("always")
            compute_vertex_normals(fresh, points, device="cpu")
        messages = [str(w.message) for w in record if issubclass(w.category, MeshWarning)]
        assert len(messages) == 1 and "not consistently oriented" in messages[0]
        assert record[0].filename == __file__  # points at the caller
        assert "topology" not in fresh._topology_cache
        with pytest.warns(MeshWarning, match="130 edge"):
            assert check_orientation(fresh) == numpy_counts(flipped.points, flipped.faces)
    double = meshes["double-sided"]
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        vertex_normals(Mesh(double.points, double.faces), device="cpu")
    assert f"{double.vertex_count} vertex(es) whose face normals cancel" in " ".join(
        str(w.message) for w in record)


@pytest.mark.parametrize("points, faces, pattern", [
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, np.inf]], [[0, 1, 2]],
     r"vertex 3 has a non-finite coordinate: \[0.0, 0.0, inf\]"),
    ([[0, 0, 0], [np.nan, 0, 0], [0, 1, 0], [0, 0, -np.inf]], [[0, 1, 2]],
     r"vertex 1 has a non-finite"),
    ([[0, 0, 0], [1, 0, 0], [0, -1e39, 0], [3.4e38, 0, 0]], [[0, 1, 2]],
     r"vertex 2 has a coordinate beyond float32's range"),
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.array([[0, 1, 2], [2, 1, -1]], np.int32),
     r"face 1 has vertex index out of range \[0, 3\): \[2, 1, -1\]"),
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.array([[0, 1, 2], [0, 1, 2], [3, 1, 0]], np.int64),
     r"face 2 has vertex index out of range"),
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.array([[0, 1, 2], [0, 1, np.nan]]),
     r"face indices must be integers"),
])
def test_single_pass_validation_names_the_first_bad_row(points, faces, pattern):
    with pytest.raises(MeshError, match=pattern):
        Mesh(points, faces)


def test_validated_arrays_are_owned_copies():
    points = np.asfortranarray(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]))
    faces = np.array([[0, 1, 2]], dtype=np.int32)
    mesh = Mesh(points, faces)
    points[0, 0] = 5.0
    faces[0, 0] = 1
    assert mesh.get_vertex(0).tolist() == [0, 0, 0] and mesh.get_face(0) == (0, 1, 2)
    assert mesh.points.flags.c_contiguous and mesh.faces.dtype == np.int32
    assert Mesh([[3.4e38, -3.4e38, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]).vertex_count == 3
