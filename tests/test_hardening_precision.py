"""Issue 15, item 4: precision far from the origin (UTM-like coordinates, tested at 1e6)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from pxr import Usd, UsdGeom

from warpskin.cli import main
from warpskin.io import save_mesh
from warpskin.mesh import Mesh, load_mesh
from warpskin.smoothing import smooth_mesh

FAR = np.array([1.0e6, -2.5e5, 3.0e5])


@pytest.fixture
def far_sphere():
    ico = trimesh.creation.icosphere(2, radius=1.0)
    return Mesh(ico.vertices + FAR, ico.faces, name="far")


def _tolerance(mesh):
    return 4 * np.finfo(np.float32).eps * mesh.diagonal  # float32 of the mesh *size*


def test_mesh_centre(far_sphere):
    np.testing.assert_allclose(far_sphere.centre, FAR, atol=1e-9)
    assert far_sphere.centre.dtype == np.float64


def test_smooth_mesh_zero_iterations_is_a_no_op(far_sphere):
    out = smooth_mesh(far_sphere, iterations=0, device="cpu")
    assert np.abs(out.points - far_sphere.points).max() <= _tolerance(far_sphere)


def test_smooth_mesh_far_equals_smooth_mesh_near(far_sphere):
    near = far_sphere.with_points(far_sphere.points - FAR)
    a = smooth_mesh(far_sphere, iterations=3, method="cotan", lam=0.3, device="cpu")
    b = smooth_mesh(near, iterations=3, method="cotan", lam=0.3, device="cpu")
    assert np.abs((a.points - FAR) - b.points).max() <= _tolerance(far_sphere)


@pytest.mark.parametrize("suffix", [".off", ".ply"])
def test_cli_smooth_zero_iterations_and_offset_zero_are_no_ops(far_sphere, tmp_path, suffix):
    source = tmp_path / f"far{suffix}"
    save_mesh(far_sphere, source)
    loaded = load_mesh(source)
    tol = _tolerance(far_sphere)
    out = tmp_path / f"s{suffix}"
    assert main(["smooth", str(source), str(out), "--iterations", "0"]) == 0
    assert np.abs(load_mesh(out).points - loaded.points).max() <= tol
    out = tmp_path / f"o{suffix}"
    assert main(["offset", str(source), str(out), "--distance", "0"]) == 0
    assert np.abs(load_mesh(out).points - loaded.points).max() <= tol
    out = tmp_path / f"o1{suffix}"
    assert main(["offset", str(source), str(out), "--distance", "0.1"]) == 0
    radius = np.linalg.norm(load_mesh(out).points - FAR, axis=1)
    ico_radius = np.linalg.norm(loaded.points - FAR, axis=1)
    assert np.abs(radius - ico_radius - 0.1).max() < 0.02  # moved outwards by ~0.1, not by 0.25


def test_usd_points_relative_to_a_double_translate(far_sphere, tmp_path):
    from warpskin.usd.points import PointCacheWriter
    from warpskin.usd.stage import create_stage

    path = tmp_path / "far.usda"
    stage, root = create_stage(path, default_prim="s", fps=24.0, start=0, end=0)
    writer = PointCacheWriter(stage, root.GetPath().AppendChild("m"), far_sphere,
                              origin=far_sphere.centre)
    writer.write_frame(0, far_sphere.points, None)
    stage.GetRootLayer().Save()
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/s/m"))
    ops = mesh.GetOrderedXformOps()
    assert [op.GetOpType() for op in ops] == [UsdGeom.XformOp.TypeTranslate]
    assert ops[0].GetPrecision() == UsdGeom.XformOp.PrecisionDouble
    local = np.asarray(mesh.GetPointsAttr().Get(0), dtype=np.float64)
    assert np.abs(local).max() < 2  # relative to the centre
    world = np.asarray(mesh.ComputeLocalToWorldTransform(0)).T  # column-vector
    points = local @ world[:3, :3].T + world[:3, 3]
    assert np.abs(points - far_sphere.points).max() <= _tolerance(far_sphere)
    extent = np.asarray(mesh.GetExtentAttr().Get(0))
    assert np.abs(extent).max() < 2  # the extent is in the prim's own (relative) space


def test_bake_writes_a_far_mesh_relative_to_its_centre(far_sphere, tmp_path):
    from warpskin.deform.surface import NormalOffset
    from warpskin.scene import Scene
    from warpskin.timeline import Timeline
    from warpskin.usd import bake_scene
    from warpskin.usd.read import make_xform_cache, read_points, read_world_transform

    scene = Scene("far", timeline=Timeline(2))
    scene.add(far_sphere, deformers=[NormalOffset(0.0)])
    out = tmp_path / "far.usda"
    bake_scene(scene, out, device="cpu")
    stage = Usd.Stage.Open(str(out))
    prim = stage.GetPrimAtPath("/far/far/mesh")
    local = read_points(prim, 1)
    assert np.abs(local).max() < 2
    world = read_world_transform(make_xform_cache(1), prim)
    points = local @ world[:3, :3].T + world[:3, 3]
    # the device evaluates in float32 of the absolute position (documented): 1e6 → 1/16
    assert np.abs(points - far_sphere.points).max() <= 0.07
