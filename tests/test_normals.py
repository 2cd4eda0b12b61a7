"""Vertex and face normals against a numpy float64 reference and libigl."""

import warnings

import igl
import numpy as np
import pytest
import trimesh
import warp as wp

from warpskin.errors import MeshError, MeshWarning
from warpskin.launch import cpu_thread_count, set_cpu_thread_count
from warpskin.mesh import Mesh
from warpskin.normals import (
    build_vertex_fans,
    compute_face_normals,
    compute_vertex_normals,
    launch_vertex_normals,
    vertex_fans,
    vertex_normals,
)


def reference_vertex_normals(points, faces, weighting):
    """Readable float64 reference: loop over faces, add each corner's weighted normal."""
    p = np.asarray(points, dtype=np.float64)
    total = np.zeros_like(p)
    for face in faces:
        corners = p[face]
        cross = np.cross(corners[1] - corners[0], corners[2] - corners[0])
        length = np.linalg.norm(cross)
        unit = cross / length if length > 0 else np.zeros(3)
        for c in range(3):
            if weighting == "area":
                weight_normal = cross
            elif weighting == "uniform":
                weight_normal = unit
            else:
                u = corners[(c + 1) % 3] - corners[c]
                v = corners[(c + 2) % 3] - corners[c]
                angle = np.arctan2(np.linalg.norm(np.cross(u, v)), np.dot(u, v))
                weight_normal = angle * unit
            total[face[c]] += weight_normal
    length = np.linalg.norm(total, axis=1, keepdims=True)
    return np.divide(total, length, out=np.zeros_like(total), where=length > 0)


@pytest.fixture
def bumpy(rng):
    sphere = trimesh.creation.icosphere(2, radius=1.5)
    points = sphere.vertices * (1 + 0.1 * rng.standard_normal((len(sphere.vertices), 1)))
    return Mesh(points, sphere.faces)


@pytest.mark.parametrize("weighting", ["uniform", "area", "angle"])
def test_vertex_normals_match_numpy_reference(device, bumpy, weighting):
    got = vertex_normals(bumpy, weighting=weighting, device=device)
    expected = reference_vertex_normals(bumpy.points, bumpy.faces, weighting)
    np.testing.assert_allclose(got, expected, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-6)


@pytest.mark.parametrize("weighting", ["uniform", "area", "angle"])
def test_vertex_normals_match_libigl(device, bumpy, weighting):
    kind = getattr(igl, f"PER_VERTEX_NORMALS_WEIGHTING_TYPE_{weighting.upper()}")
    expected = igl.per_vertex_normals(bumpy.points, bumpy.faces.astype(np.int64), kind)
    got = vertex_normals(bumpy, weighting=weighting, device=device)
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_weightings_differ_on_irregular_mesh(bumpy):
    area = vertex_normals(bumpy, weighting="area", device="cpu")
    angle = vertex_normals(bumpy, weighting="angle", device="cpu")
    assert np.abs(area - angle).max() > 1e-3


def test_sphere_normals_are_radial(device):
    sphere = trimesh.creation.icosphere(3, radius=2.0)
    mesh = Mesh(sphere.vertices, sphere.faces)
    normals = vertex_normals(mesh, device=device)
    radial = mesh.points / np.linalg.norm(mesh.points, axis=1, keepdims=True)
    assert np.min(np.sum(normals * radial, axis=1)) > 0.9999


def test_face_normals_match_reference(device, bumpy):
    got = compute_face_normals(bumpy, device=device).numpy()
    p = bumpy.points[bumpy.faces]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    np.testing.assert_allclose(got, cross / np.linalg.norm(cross, axis=1, keepdims=True), atol=1e-6)


def test_isolated_vertex_gets_zero_normal_and_warning(device):
    points = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5], [6, 6, 6]]
    mesh = Mesh(points, [[0, 1, 2]])
    with pytest.warns(MeshWarning, match="2 isolated"):
        normals = compute_vertex_normals(mesh, device=device).numpy()
    assert np.isfinite(normals).all()
    np.testing.assert_array_equal(normals[3:], 0.0)
    np.testing.assert_allclose(normals[:3], [[0, 0, 1]] * 3, atol=1e-7)


def test_degenerate_face_gives_no_nan(device):
    mesh = Mesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]])
    for weighting in ("uniform", "area", "angle"):
        normals = vertex_normals(mesh, weighting=weighting, device=device)
        np.testing.assert_array_equal(normals, 0.0)


def test_out_buffer_is_reused_and_inner_call_matches(device, bumpy):
    out = wp.zeros(bumpy.vertex_count, dtype=wp.vec3, device=device)
    result = compute_vertex_normals(bumpy, weighting="angle", device=device, out=out)
    assert result is out
    device_mesh = bumpy.to_device(device)
    moved = wp.array((bumpy.points * 2.0).astype(np.float32), dtype=wp.vec3, device=device)
    inner = wp.empty_like(moved)
    assert launch_vertex_normals(device_mesh, moved, inner, weighting="angle") is inner
    # scaling does not change normals
    np.testing.assert_allclose(inner.numpy(), out.numpy(), atol=1e-6)


def test_points_override_and_device_mesh_input(device, bumpy, rng):
    moved = bumpy.points + 0.05 * rng.standard_normal(bumpy.points.shape)
    from_mesh = vertex_normals(bumpy, moved, device=device)
    from_device_mesh = compute_vertex_normals(bumpy.to_device(device), moved).numpy()
    np.testing.assert_array_equal(from_mesh, from_device_mesh)
    np.testing.assert_allclose(from_mesh, reference_vertex_normals(moved, bumpy.faces, "area"),
                               atol=1e-5)


def test_bad_input_raises(bumpy):
    with pytest.raises(MeshError, match="unknown normal weighting 'mean'"):
        vertex_normals(bumpy, weighting="mean")
    with pytest.raises(MeshError, match="points must have shape"):
        vertex_normals(bumpy, np.zeros((3, 3)))
    with pytest.raises(MeshError, match="out must be"):
        compute_vertex_normals(bumpy, out=wp.zeros(2, dtype=wp.vec3, device="cpu"), device="cpu")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        vertex_normals(bumpy, device="cpu")  # a clean mesh warns nothing


def test_split_cpu_launch_is_bit_identical():
    from warpskin.launch import (
        SPLIT_THRESHOLD,
        cpu_thread_count,
        set_cpu_thread_count,
        single_threaded,
    )

    sphere = trimesh.creation.icosphere(6, radius=1.0)  # 40962 vertices: above the split size
    mesh = Mesh(sphere.vertices, sphere.faces)
    assert mesh.vertex_count > SPLIT_THRESHOLD
    before = cpu_thread_count()
    try:
        set_cpu_thread_count(2)  # split even on a one-core machine
        first = vertex_normals(mesh, weighting="angle", device="cpu")
        split = vertex_normals(mesh, weighting="angle", device="cpu")
        with single_threaded():
            single = vertex_normals(mesh, weighting="angle", device="cpu")
    finally:
        set_cpu_thread_count(before)
    np.testing.assert_array_equal(split, single)
    np.testing.assert_array_equal(first, single)


def decoded_fans(fans):
    """Readable decoder: the ``(i, j, k)`` faces of each vertex's fan encoding."""
    offsets, corners = fans.offsets.numpy(), fans.corners.numpy()
    faces = []
    for i in range(offsets.shape[0] - 1):
        previous = None
        for corner in corners[offsets[i]:offsets[i + 1]]:
            if corner < 0:
                previous = -corner - 1
            else:
                assert previous is not None, f"vertex {i}: a face before any fan start"
                faces.append((i, int(previous), int(corner)))
                previous = corner
    return sorted(faces)


def star_corner_faces(faces):
    """Each face rotated to start at each of its distinct corners (first occurrence)."""
    rotated = []
    for face in np.asarray(faces).tolist():
        for vertex in dict.fromkeys(face):
            c = face.index(vertex)
            rotated.append((vertex, face[(c + 1) % 3], face[(c + 2) % 3]))
    return sorted(rotated)


@pytest.fixture
def awkward():
    """Open strip, a bowtie (two fans at vertex 4), a degenerate face, an isolated vertex."""
    points = [[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0], [1, 1, 0.3], [2, 1, 0],
              [0, 2, 0.2], [1, 2, 0], [2, 2, 0.1], [1.5, 1.5, 1.0], [9, 9, 9]]
    faces = [[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4],  # strip around vertex 4
             [4, 7, 6], [4, 8, 7],  # a second fan at 4 that shares no edge with the first
             [4, 9, 8], [9, 9, 5]]  # and a degenerate face (repeated corner)
    return Mesh(points, faces)


def test_fans_encode_every_star_face_once(device, awkward, bumpy):
    for mesh in (awkward, bumpy):
        fans = build_vertex_fans(mesh.to_device(device))
        assert decoded_fans(fans) == star_corner_faces(mesh.faces)
    offsets = build_vertex_fans(awkward.to_device(device)).offsets.numpy()
    assert offsets[5] - offsets[4] == 6 + 2  # vertex 4: two open fans, each started at its end


def test_closed_manifold_fans_take_one_start_per_vertex(device, bumpy):
    fans = build_vertex_fans(bumpy.to_device(device))
    corners = fans.corners.numpy()
    offsets = fans.offsets.numpy()
    assert np.count_nonzero(corners < 0) == bumpy.vertex_count
    np.testing.assert_array_equal(corners[offsets[:-1]] < 0, True)  # each starts its fan
    assert corners.shape[0] == 3 * bumpy.face_count + bumpy.vertex_count


@pytest.mark.parametrize("weighting", ["uniform", "area", "angle"])
def test_open_and_non_manifold_normals_match_reference(device, awkward, weighting):
    with pytest.warns(MeshWarning, match="1 isolated"):
        got = vertex_normals(awkward, weighting=weighting, device=device)
    expected = reference_vertex_normals(awkward.points, awkward.faces, weighting)
    np.testing.assert_allclose(got, expected, atol=1e-6)
    np.testing.assert_array_equal(got[10], 0.0)


def test_fans_are_cached_per_device_mesh_and_frames_allocate_nothing(bumpy, monkeypatch):
    import gc
    import weakref

    device_mesh = bumpy.to_device("cpu")
    out = wp.empty(bumpy.vertex_count, dtype=wp.vec3, device="cpu")
    launch_vertex_normals(device_mesh, device_mesh.points, out)  # builds the fans once
    fans = vertex_fans(device_mesh)
    assert vertex_fans(device_mesh) is fans
    allocations = []
    original = wp.array._init_new
    monkeypatch.setattr(wp.array, "_init_new",
                        lambda self, *a, **k: allocations.append(1) or original(self, *a, **k))
    for weighting in ("uniform", "area", "angle"):
        launch_vertex_normals(device_mesh, device_mesh.points, out, weighting=weighting)
    monkeypatch.undo()
    assert allocations == []
    np.testing.assert_allclose(out.numpy(), reference_vertex_normals(bumpy.points, bumpy.faces,
                                                                      "angle"), atol=1e-5)
    other = Mesh(bumpy.points, bumpy.faces).to_device("cpu")  # a new device mesh, new fans
    assert vertex_fans(other) is not fans
    alive = weakref.ref(vertex_fans(other))
    del other
    gc.collect()
    assert alive() is None  # freed with its device mesh


@pytest.mark.parametrize("weighting", ["uniform", "area", "angle"])
def test_one_and_two_cpu_threads_are_bit_identical(rng, weighting):
    sphere = trimesh.creation.icosphere(6, radius=1.0)  # 40962 vertices: launches are split
    points = sphere.vertices * (1 + 0.05 * rng.standard_normal((len(sphere.vertices), 1)))
    mesh = Mesh(points, sphere.faces)
    before = cpu_thread_count()
    try:
        set_cpu_thread_count(1)
        one = vertex_normals(mesh, weighting=weighting, device="cpu")
        fans_one = build_vertex_fans(mesh.to_device("cpu")).corners.numpy()
        set_cpu_thread_count(2)
        two = vertex_normals(mesh, weighting=weighting, device="cpu")
        fans_two = build_vertex_fans(mesh.to_device("cpu")).corners.numpy()
    finally:
        set_cpu_thread_count(before)
    np.testing.assert_array_equal(one, two)
    np.testing.assert_array_equal(fans_one, fans_two)
    # the Python reference over all 81,920 faces takes 3-11 s: check every 97th vertex (in
    # both threads' halves) against the reference over the faces of those vertices
    sample = np.arange(0, len(points), 97)
    star = np.isin(sphere.faces, sample).any(axis=1)
    expected = reference_vertex_normals(points, sphere.faces[star], weighting)[sample]
    np.testing.assert_allclose(two[sample], expected, atol=1e-5)


@pytest.mark.parametrize("weighting", ["uniform", "area", "angle"])
def test_one_shot_path_builds_only_the_star_and_matches_the_device_mesh_path(
        device, awkward, bumpy, weighting):
    from warpskin.topology import build_vertex_star

    for mesh in (bumpy, awkward):
        fresh = Mesh(mesh.points, mesh.faces)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MeshWarning)  # awkward: isolated vertex, winding
            one_shot = vertex_normals(fresh, weighting=weighting, device=device)
            assert "topology" not in fresh._topology_cache  # no edges, no 1-ring built
            cached = compute_vertex_normals(mesh.to_device(device), weighting=weighting).numpy()
        np.testing.assert_array_equal(one_shot, cached)  # same fans, same kernel: same bits
        np.testing.assert_allclose(
            one_shot, reference_vertex_normals(mesh.points, mesh.faces, weighting), atol=1e-5)
        offsets, star_offsets, star_faces = build_vertex_star(mesh.faces, mesh.vertex_count,
                                                              device=device)
        np.testing.assert_array_equal(offsets, mesh.topology.star_offsets)
        np.testing.assert_array_equal(star_offsets.numpy(), mesh.topology.star_offsets)
        np.testing.assert_array_equal(star_faces.numpy(), mesh.topology.star_faces)
    with pytest.warns(MeshWarning, match="1 isolated"):
        vertex_normals(Mesh(awkward.points, awkward.faces), device=device)


def test_orientation_report_kernel_matches_the_numpy_counts(awkward, bumpy, rng):
    from conftest import cancelled_normal_count

    from warpskin.normals import _orientation_report
    from warpskin.topology import misoriented_edges

    faces = bumpy.faces.copy()
    flipped = faces.copy()
    flipped[::7] = flipped[::7, ::-1]  # every 7th face wound the other way
    double_sided = np.vstack([faces, faces[:, ::-1]])
    duplicated = np.vstack([faces, faces[:5]])
    meshes = [awkward, bumpy, Mesh(bumpy.points, flipped), Mesh(bumpy.points, double_sided),
              Mesh(bumpy.points, duplicated)]
    for mesh in meshes:
        report = _orientation_report(mesh)
        assert report == {
            "misoriented_edges": misoriented_edges(mesh.faces, mesh.vertex_count).shape[0],
            "cancelled_normals": cancelled_normal_count(mesh),
        }
    assert _orientation_report(meshes[2])["misoriented_edges"] > 0
    assert _orientation_report(meshes[3])["cancelled_normals"] == bumpy.vertex_count
