"""Discrete Gaussian and mean curvature against a numpy float64 reference and analytic truths."""

import numpy as np
import pytest
import trimesh
from conftest import PROJECT_DATA, shared_mesh

from warpskin.curvature import compute_curvature, curvature_statistics
from warpskin.mesh import Mesh, load_mesh


def _angle(p, a, b):
    u, v = a - p, b - p
    return np.arctan2(np.linalg.norm(np.cross(u, v)), np.dot(u, v))


def _cot(p, a, b):
    u, v = a - p, b - p
    return np.dot(u, v) / np.linalg.norm(np.cross(u, v))


def reference_curvature(points, faces, boundary):
    """Meyer et al. 2003 per vertex, looping over faces in float64."""
    p = np.asarray(points, dtype=np.float64)
    v = len(p)
    angle_sum = np.zeros(v)
    area = np.zeros(v)
    laplace = np.zeros((v, 3))
    normal = np.zeros((v, 3))
    for face in faces:
        for c in range(3):
            i, a, b = face[c], face[(c + 1) % 3], face[(c + 2) % 3]
            pi, pa, pb = p[i], p[a], p[b]
            angle_i, angle_a, angle_b = _angle(pi, pa, pb), _angle(pa, pb, pi), _angle(pb, pi, pa)
            tri = 0.5 * np.linalg.norm(np.cross(pa - pi, pb - pi))
            if angle_i > np.pi / 2:
                area[i] += tri / 2
            elif angle_a > np.pi / 2 or angle_b > np.pi / 2:
                area[i] += tri / 4
            else:
                area[i] += (np.sum((pb - pi) ** 2) / np.tan(angle_a)
                            + np.sum((pa - pi) ** 2) / np.tan(angle_b)) / 8
            angle_sum[i] += angle_i
            laplace[i] += _cot(pb, pi, pa) * (pi - pa) + _cot(pa, pb, pi) * (pi - pb)
            normal[i] += np.cross(pa - pi, pb - pi)
    defect = np.where(boundary, np.pi, 2 * np.pi) - angle_sum
    n = normal / np.linalg.norm(normal, axis=1, keepdims=True)
    mean = np.sum(laplace * n, axis=1) / (4 * area)
    return defect / area, mean, area, defect


@pytest.fixture
def bumpy(rng):
    sphere = trimesh.creation.icosphere(2, radius=1.5)
    points = sphere.vertices * (1 + 0.05 * rng.standard_normal((len(sphere.vertices), 1)))
    return Mesh(points, sphere.faces)


def grid_mesh(n=6, bump=0.0):
    """An n×n vertex grid in the xy plane, triangulated, with an optional z bump."""
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    z = bump * np.sin(np.pi * x) * np.sin(np.pi * y)
    points = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    faces = []
    for r in range(n - 1):
        for c in range(n - 1):
            a, b, d, e = r * n + c, r * n + c + 1, (r + 1) * n + c, (r + 1) * n + c + 1
            faces += [[a, b, e], [a, e, d]]
    return Mesh(points, faces)


def grid_boundary(n):
    """Boundary flags of :func:`grid_mesh`: vertex ``r·n + c`` with r or c equal to 0 or n − 1."""
    r, c = np.divmod(np.arange(n * n), n)
    return (r == 0) | (r == n - 1) | (c == 0) | (c == n - 1)


def test_curvature_matches_numpy_reference(device, bumpy):
    got = compute_curvature(bumpy, device=device)
    no_boundary = np.zeros(bumpy.vertex_count, dtype=bool)  # an icosphere is closed
    k, h, area, defect = reference_curvature(bumpy.points, bumpy.faces, no_boundary)
    np.testing.assert_array_equal(got.boundary, no_boundary)
    np.testing.assert_allclose(got.area, area, rtol=1e-5)
    np.testing.assert_allclose(got.angle_defect, defect, atol=1e-5)
    np.testing.assert_allclose(got.gaussian * area, k * area, atol=1e-5)
    np.testing.assert_allclose(got.mean, h, rtol=1e-4, atol=1e-4)


def test_curvature_with_obtuse_triangles_and_boundary(device):
    mesh = grid_mesh(5, bump=0.3)
    # stretch x so that many triangles become obtuse
    mesh = mesh.with_points(mesh.points * [3.0, 0.5, 1.0])
    got = compute_curvature(mesh, device=device)
    boundary = grid_boundary(5)
    k, h, area, defect = reference_curvature(mesh.points, mesh.faces, boundary)
    np.testing.assert_array_equal(got.boundary, boundary)
    np.testing.assert_allclose(got.area, area, rtol=1e-5)
    np.testing.assert_allclose(got.angle_defect, defect, atol=1e-5)
    np.testing.assert_allclose(got.mean, h, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("radius", [0.5, 2.0])
def test_sphere_curvature_is_one_over_r_squared(device, radius):
    sphere = trimesh.creation.icosphere(3, radius=radius)
    got = compute_curvature(Mesh(sphere.vertices, sphere.faces), device=device)
    np.testing.assert_allclose(got.gaussian, 1 / radius**2, rtol=6e-3)
    np.testing.assert_allclose(got.mean, 1 / radius, rtol=3e-3)
    assert not got.boundary.any()


def test_torus_curvature_matches_analytic(device):
    big, small = 1.0, 0.35
    torus = trimesh.creation.torus(big, small, major_sections=96, minor_sections=48)
    mesh = Mesh(torus.vertices, torus.faces)
    got = compute_curvature(mesh, device=device)
    p = mesh.points
    rho = np.hypot(p[:, 0], p[:, 1])  # distance to the torus axis (z)
    cos_v = (rho - big) / small
    expected_k = cos_v / (small * (big + small * cos_v))
    expected_h = (big + 2 * small * cos_v) / (2 * small * (big + small * cos_v))
    assert np.abs(got.gaussian - expected_k).max() < 0.02 * np.abs(expected_k).max()
    assert np.abs(got.mean - expected_h).max() < 0.02 * np.abs(expected_h).max()


@pytest.mark.parametrize(
    "path, chi",
    [
        (PROJECT_DATA / "sphere.off", 2),
        (PROJECT_DATA / "3torus.off", -4),
        (PROJECT_DATA / "cube_quad.off", 2),
        (PROJECT_DATA / "pig.off", -5),  # open: boundary vertices count π − Σθ
        ("double-torus-example.off", -2),
    ],
)
def test_gauss_bonnet(device, path, chi):
    if isinstance(path, str):
        path = shared_mesh(path)
    mesh = load_mesh(path, check=False)
    assert mesh.topology.euler_characteristic == chi
    got = compute_curvature(mesh, device=device)
    assert got.total_gaussian == pytest.approx(2 * np.pi * chi, abs=1e-6 * mesh.vertex_count + 1e-5)


def test_flat_grid_has_zero_interior_curvature_and_boundary_flags(device):
    mesh = grid_mesh(6)
    got = compute_curvature(mesh, device=device)
    boundary = grid_boundary(6)
    assert boundary.sum() == 20
    np.testing.assert_array_equal(got.boundary, boundary)
    np.testing.assert_allclose(got.gaussian[~boundary], 0.0, atol=1e-4)
    np.testing.assert_allclose(got.mean[~boundary], 0.0, atol=1e-4)
    # a square's boundary turns by π/2 at each corner and 0 along the sides: total 2π χ = 2π
    corners = [0, 5, 30, 35]
    np.testing.assert_allclose(got.angle_defect[corners], np.pi / 2, atol=1e-6)
    assert got.total_gaussian == pytest.approx(2 * np.pi, abs=1e-5)


def test_cube_curvature_sits_at_corners(device):
    box = trimesh.creation.box((2.0, 2.0, 2.0))
    box = box.subdivide().subdivide()
    mesh = Mesh(box.vertices, box.faces)
    got = compute_curvature(mesh, device=device)
    at_corner = np.all(np.isclose(np.abs(mesh.points), 1.0), axis=1)
    assert at_corner.sum() == 8
    np.testing.assert_allclose(got.angle_defect[at_corner], np.pi / 2, atol=1e-6)
    np.testing.assert_allclose(got.angle_defect[~at_corner], 0.0, atol=1e-5)


def test_isolated_vertex_gets_zeros(device):
    mesh = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [3, 3, 3]], [[0, 1, 2]])
    got = compute_curvature(mesh, device=device)
    assert got.gaussian[3] == 0 and got.mean[3] == 0 and got.area[3] == 0
    assert np.isfinite(got.gaussian).all() and np.isfinite(got.mean).all()


def test_statistics_keys(device):
    sphere = trimesh.creation.icosphere(2, radius=1.0)
    mesh = Mesh(sphere.vertices, sphere.faces)
    stats = curvature_statistics(compute_curvature(mesh, device=device))
    assert set(stats) >= {"gaussian_curvature", "mean_curvature", "total_gaussian_curvature"}
    g = stats["gaussian_curvature"]
    assert g["min"] <= g["mean"] <= g["max"]
    assert stats["total_gaussian_curvature"] == pytest.approx(4 * np.pi, abs=1e-4)
    assert stats["mean_curvature"]["mean"] == pytest.approx(1.0, rel=0.01)


def test_split_cpu_launch_is_bit_identical(rng):
    from warpskin.launch import (
        SPLIT_THRESHOLD,
        cpu_thread_count,
        set_cpu_thread_count,
        single_threaded,
    )

    sphere = trimesh.creation.icosphere(6, radius=1.0)  # 40962 vertices: above the split size
    points = sphere.vertices * (1 + 0.01 * rng.standard_normal((len(sphere.vertices), 1)))
    mesh = Mesh(points, sphere.faces)
    assert mesh.vertex_count > SPLIT_THRESHOLD
    before = cpu_thread_count()
    try:
        set_cpu_thread_count(2)
        compute_curvature(mesh, device="cpu")  # loads the kernel: later launches are split
        split = compute_curvature(mesh, device="cpu")
        with single_threaded():
            single = compute_curvature(mesh, device="cpu")
    finally:
        set_cpu_thread_count(before)
    for name in ("gaussian", "mean", "area", "angle_defect"):
        np.testing.assert_array_equal(getattr(split, name), getattr(single, name))
    assert np.ptp(split.mean) > 0.01  # a bumpy surface: the values differ between vertices
