"""Enclosed volume, surface area and mean radius."""

import numpy as np
import pytest
import trimesh
import warp as wp

from warpskin.errors import MeshError
from warpskin.measures import enclosed_volume, mean_radius, surface_area
from warpskin.mesh import Mesh


def box_mesh(extents):
    box = trimesh.creation.box(extents)
    return Mesh(box.vertices, box.faces)


def test_box_volume_and_area():
    mesh = box_mesh((1.0, 2.0, 3.0))
    assert enclosed_volume(mesh) == pytest.approx(6.0, abs=1e-12)
    assert surface_area(mesh) == pytest.approx(2 * (2 + 3 + 6), abs=1e-12)


def test_volume_is_translation_invariant_and_flips_with_orientation():
    mesh = box_mesh((1.0, 1.0, 1.0))
    moved = mesh.points + [10.0, -4.0, 2.5]
    assert enclosed_volume(mesh, moved) == pytest.approx(1.0, abs=1e-9)
    flipped = Mesh(mesh.points, mesh.faces[:, ::-1])
    assert enclosed_volume(flipped) == pytest.approx(-1.0, abs=1e-12)


def test_matches_trimesh_on_a_real_mesh(rng):
    sphere = trimesh.creation.icosphere(3, radius=1.3)
    points = sphere.vertices * (1 + 0.05 * rng.random((len(sphere.vertices), 1)))
    tm = trimesh.Trimesh(points, sphere.faces, process=False)
    mesh = Mesh(points, sphere.faces)
    assert enclosed_volume(mesh) == pytest.approx(tm.volume, rel=1e-12)
    assert surface_area(mesh) == pytest.approx(tm.area, rel=1e-12)


def test_sphere_measures_converge_to_analytic():
    r = 2.0
    sphere = trimesh.creation.icosphere(4, radius=r)
    mesh = Mesh(sphere.vertices, sphere.faces)
    assert mean_radius(mesh) == pytest.approx(r, rel=1e-12)
    # an inscribed polyhedron: slightly smaller than the sphere
    assert 0.99 * 4 / 3 * np.pi * r**3 < enclosed_volume(mesh) < 4 / 3 * np.pi * r**3
    assert 0.99 * 4 * np.pi * r**2 < surface_area(mesh) < 4 * np.pi * r**2


def test_mean_radius_ignores_isolated_vertices():
    mesh = box_mesh((2.0, 2.0, 2.0))
    points = np.vstack([mesh.points, [[100.0, 0, 0]]])
    with_extra = Mesh(points, mesh.faces)
    assert mean_radius(with_extra) == pytest.approx(np.sqrt(3.0), rel=1e-12)


def test_accepts_warp_points_and_rejects_bad_shapes():
    mesh = box_mesh((1.0, 1.0, 1.0))
    points = wp.array((mesh.points * 2).astype(np.float32), dtype=wp.vec3, device="cpu")
    assert enclosed_volume(mesh, points) == pytest.approx(8.0, rel=1e-6)
    with pytest.raises(MeshError, match="points must have shape"):
        surface_area(mesh, np.zeros((3, 3)))
