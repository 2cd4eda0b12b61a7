"""The USD point cache: metadata, topology once, per-frame samples, helpers, atomic writes."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PROJECT_DATA, FailAt
from pxr import Gf, Usd, UsdGeom
from scipy.spatial.transform import Rotation

from warpskin import Mesh
from warpskin.deform.influence import InfluenceSphere
from warpskin.deform.rigid import Rotate
from warpskin.errors import OutputError
from warpskin.scene import Scene
from warpskin.timeline import Timeline
from warpskin.usd import bake_scene, gf_matrix, gf_matrix_array

FRAMES = 4
FPS = 30.0


def rotation_matrix(axis, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` radians about ``axis`` (scipy, independent of warpskin)."""
    u = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(angle * u / np.linalg.norm(u)).as_matrix()


def about(pivot, axis, angle: float) -> np.ndarray:
    """(4, 4) column-vector matrix of x ↦ R (x − pivot) + pivot."""
    m = np.eye(4)
    m[:3, :3] = rotation_matrix(axis, angle)
    m[:3, 3] = np.asarray(pivot, float) - m[:3, :3] @ np.asarray(pivot, float)
    return m


def spin_reference(points: np.ndarray, t: float) -> np.ndarray:
    return points @ rotation_matrix((0, 1, 0), np.pi * t).T


def area_normals(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    corner = points[faces[:, 0]]
    cross = np.cross(points[faces[:, 1]] - corner, points[faces[:, 2]] - corner)
    normals = np.zeros_like(points)
    for corner in range(3):
        np.add.at(normals, faces[:, corner], cross)
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


@pytest.fixture
def sphere() -> Mesh:
    return Mesh.load(PROJECT_DATA / "sphere.off")


def spin_scene(mesh: Mesh, **add) -> Scene:
    scene = Scene("spin_test", timeline=Timeline(FRAMES, FPS), description="test scene",
                  up_axis="Z", meters_per_unit=0.01)
    scene.add(mesh, deformers=[Rotate(lambda t: np.pi * t, (0, 1, 0))], name="ball", **add)
    return scene


@pytest.mark.parametrize("ext", [".usda", ".usdc"])
def test_point_cache_layout_and_samples(tmp_path, sphere, ext):
    path = tmp_path / f"spin{ext}"
    colors = np.tile([0.2, 0.4, 0.6], (sphere.vertex_count, 1))
    result = bake_scene(spin_scene(sphere, display_color=colors), path, device="cpu")
    assert result.frames == FRAMES and result.vertices == sphere.vertex_count
    assert result.file_size == path.stat().st_size > 0
    magic = path.read_bytes()[:8]
    assert magic.startswith(b"#usda") if ext == ".usda" else magic == b"PXR-USDC"

    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.01)
    assert stage.GetTimeCodesPerSecond() == FPS and stage.GetFramesPerSecond() == FPS
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, FRAMES - 1)
    assert stage.GetDefaultPrim().GetPath() == "/spin_test"

    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/spin_test/ball/mesh"))
    assert mesh
    for attr in (mesh.GetFaceVertexCountsAttr(), mesh.GetFaceVertexIndicesAttr()):
        assert attr.GetNumTimeSamples() == 0
    np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get()),
                                  sphere.faces.ravel())
    assert set(np.asarray(mesh.GetFaceVertexCountsAttr().Get()).tolist()) == {3}
    for attr in (mesh.GetPointsAttr(), mesh.GetNormalsAttr(), mesh.GetExtentAttr()):
        assert attr.GetTimeSamples() == [float(f) for f in range(FRAMES)]
    assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
    for frame in range(FRAMES):
        t = frame / (FRAMES - 1)
        expected = spin_reference(sphere.points, t)
        points = np.asarray(mesh.GetPointsAttr().Get(frame), dtype=np.float64)
        np.testing.assert_allclose(points, expected, atol=1e-5)
        normals = np.asarray(mesh.GetNormalsAttr().Get(frame), dtype=np.float64)
        np.testing.assert_allclose(normals, area_normals(expected, sphere.faces), atol=1e-5)
        extent = np.asarray(mesh.GetExtentAttr().Get(frame))
        np.testing.assert_allclose(extent, [points.min(axis=0), points.max(axis=0)], atol=1e-7)
    primvar = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("displayColor")
    assert primvar.GetInterpolation() == UsdGeom.Tokens.vertex
    np.testing.assert_allclose(np.asarray(primvar.Get()), colors, atol=1e-7)
    assert stage.GetDefaultPrim().GetDocumentation() == "test scene"


def test_placement_goes_on_the_prim_not_the_points(tmp_path, sphere):
    placement = about((1.0, 2.0, 3.0), (0.0, 0.0, 1.0), 0.5)
    placement[:3, 3] += (4.0, 0.0, 0.0)
    path = tmp_path / "placed.usda"
    bake_scene(spin_scene(sphere, transform=placement), path, device="cpu")
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/spin_test/ball/mesh"))
    np.testing.assert_allclose(np.asarray(mesh.GetPointsAttr().Get(0)), sphere.points, atol=1e-6)
    world = UsdGeom.Xformable(mesh).ComputeLocalToWorldTransform(Usd.TimeCode(0))
    p = sphere.points[7]
    moved = np.array(world.Transform(Gf.Vec3d(*p.tolist())))
    np.testing.assert_allclose(moved, placement[:3, :3] @ p + placement[:3, 3], atol=1e-9)


def test_matrix_conversion_transposes_once():
    m = about((0.3, -0.2, 0.5), (1.0, 2.0, 0.5), 1.1)
    gm = gf_matrix(m)
    p = np.array([0.7, -1.3, 2.0])
    np.testing.assert_allclose(np.array(gm.Transform(Gf.Vec3d(*p))), m[:3, :3] @ p + m[:3, 3],
                               atol=1e-12)
    np.testing.assert_allclose(np.array(gm.ExtractTranslation()), m[:3, 3], atol=1e-12)
    array = gf_matrix_array(np.stack([m, np.eye(4)]))
    assert array[0] == gm and array[1] == Gf.Matrix4d(1.0)


def test_influence_sphere_helper_is_time_sampled(tmp_path, sphere):
    def center(t):
        return (0.0, 0.5 * t, 0.0)

    def radius(t):
        return 0.2 + 0.1 * t

    scene = Scene("helpers", timeline=Timeline(FRAMES, FPS))
    sphere_deformer = InfluenceSphere(center, radius, lambda t: 0.5 * t, (1, 0, 0), name="head")
    scene.add(sphere, deformers=[sphere_deformer], name="ball")
    path = tmp_path / "helpers.usda"
    bake_scene(scene, path, device="cpu")
    stage = Usd.Stage.Open(str(path))
    helper = UsdGeom.Sphere(stage.GetPrimAtPath("/helpers/ball/helpers/head"))
    assert helper
    assert UsdGeom.Imageable(helper).ComputePurpose() == UsdGeom.Tokens.guide
    for frame in range(FRAMES):
        t = frame / (FRAMES - 1)
        assert helper.GetRadiusAttr().Get(frame) == pytest.approx(radius(t))
        local = helper.GetLocalTransformation(Usd.TimeCode(frame))
        np.testing.assert_allclose(np.array(local.ExtractTranslation()), center(t), atol=1e-12)
        np.testing.assert_allclose(np.asarray(helper.GetExtentAttr().Get(frame)),
                                   [[-radius(t)] * 3, [radius(t)] * 3], atol=1e-6)


def boundary_edge_count(faces: np.ndarray) -> int:
    """Edges used by exactly one triangle, counted with plain numpy."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return int(np.count_nonzero(counts == 1))


def test_open_meshes_are_double_sided_closed_ones_are_not(tmp_path, sphere):
    pig = Mesh.load(PROJECT_DATA / "pig.off")
    strip = Mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float),
                 np.array([[0, 1, 2], [2, 1, 3]]))
    assert boundary_edge_count(pig.faces) == 55 and boundary_edge_count(strip.faces) == 4
    assert boundary_edge_count(sphere.faces) == 0
    scene = Scene("sides", timeline=Timeline(2, FPS))
    for mesh, name in ((pig, "pig"), (strip, "strip"), (sphere, "ball")):
        scene.add(mesh, deformers=[Rotate(lambda t: t, (0, 1, 0))], name=name)
    path = tmp_path / "sides.usda"
    bake_scene(scene, path, device="cpu")
    stage = Usd.Stage.Open(str(path))
    sided = {name: UsdGeom.Mesh(stage.GetPrimAtPath(f"/sides/{name}/mesh")).GetDoubleSidedAttr()
             for name in ("pig", "strip", "ball")}
    assert all(attr.HasAuthoredValue() for attr in sided.values())
    assert {name: attr.Get() for name, attr in sided.items()} == {
        "pig": True, "strip": True, "ball": False}


def test_interrupted_bake_keeps_the_good_file_and_leaves_no_temp(tmp_path, sphere):
    path = tmp_path / "good.usdc"
    bake_scene(spin_scene(sphere), path, device="cpu")
    good = path.read_bytes()
    scene = Scene("broken", timeline=Timeline(FRAMES, FPS))
    scene.add(sphere, deformers=[FailAt(2, "interrupted")])
    with pytest.raises(RuntimeError, match="interrupted"):
        bake_scene(scene, path, device="cpu")
    assert path.read_bytes() == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.usdc"]


def test_output_errors(tmp_path, sphere):
    with pytest.raises(OutputError, match="must end in .usda, .usdc or .usd"):
        bake_scene(spin_scene(sphere), tmp_path / "out.obj", device="cpu")
    with pytest.raises(OutputError, match="does not exist"):
        bake_scene(spin_scene(sphere), tmp_path / "missing" / "out.usda", device="cpu")
