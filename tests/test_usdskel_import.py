"""UsdSkel import: warpskin's own rigs read back and bake to the same points; a hand-written
rig (bind ≠ rest, geomBindTransform, rigid influences, the mesh's own joint order, quads,
time codes at 30 per second from 10) bakes as OpenUSD's own skinning plays it."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt

from warpskin.character import CharacterError
from warpskin.importers import load_character
from warpskin.scenes import load_scene
from warpskin.usd import bake_scene, baked_points

FRAMES = 6


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_a_rig_warpskin_wrote_reads_back_and_bakes_the_same_points(tmp_path, method, device):
    scene = load_scene("skeleton_auto_weights", method=method, frames=FRAMES)
    (obj,) = scene.objects
    rig = tmp_path / "rig.usdc"
    bake_scene(scene, rig, device="cpu", format="both")
    original = baked_points(rig, f"/{scene.name}/{obj.name}/baked").astype(np.float64)

    character = load_character(rig)
    skeleton = obj.skinning.skeleton
    assert character.skeleton.names == skeleton.names
    np.testing.assert_allclose(character.skeleton.bind_world, skeleton.bind_world, atol=1e-12)
    np.testing.assert_allclose(character.skeleton.rest_local, skeleton.rest_local, atol=1e-12)
    (binding,) = character.meshes
    assert binding.name == obj.name and binding.method == method
    np.testing.assert_allclose(binding.transform, obj.transform, atol=1e-12)
    np.testing.assert_allclose(binding.mesh.points, obj.mesh.points, atol=1e-6)
    np.testing.assert_array_equal(binding.mesh.faces, obj.mesh.faces)
    np.testing.assert_allclose(binding.weights.dense(skeleton.joint_count),
                               obj.skinning.weights.dense(skeleton.joint_count), atol=1e-6)
    (clip,) = character.clips
    assert clip.name == "animation" and clip.frame_rate == 24.0
    assert clip.duration == pytest.approx((FRAMES - 1) / 24.0)

    again = character.scene(fps=24.0)  # the file's method, frames 0 .. 5
    assert again.timeline.frame_count == FRAMES
    out = tmp_path / "again.usdc"
    bake_scene(again, out, device=device, format="points")  # Warp's kernels, CPU and CUDA
    points = baked_points(out, f"/{again.name}/{obj.name}/mesh").astype(np.float64)
    size = obj.mesh.diagonal
    assert np.abs(original - original[0]).max() > 0.05 * size  # the pose really changes
    error = np.abs(points - original).max()
    assert error <= 1e-6 * size, f"{error / size:.2e} of the mesh size"


def gf(m: np.ndarray) -> Gf.Matrix4d:
    """Column-vector (4, 4) → USD's row-vector Gf.Matrix4d."""
    return Gf.Matrix4d(np.asarray(m, float).T.tolist())


def trs(t=(0, 0, 0), axis=(0, 0, 1), degrees=0.0, s=1.0) -> np.ndarray:
    r = Gf.Rotation(Gf.Vec3d(*axis), degrees).GetQuat()
    m = np.eye(4)
    m[:3, :3] = np.array(Gf.Matrix3d(r)).T * s
    m[:3, 3] = t
    return m


def strip(rings: int = 5) -> tuple[np.ndarray, list[int], list[int]]:
    """A quad strip along +y from 0 to 2 (rings × 2 points), as USD counts and indices."""
    points = np.array([[x, 2.0 * r / (rings - 1), 0.1 * r] for r in range(rings)
                       for x in (-0.2, 0.2)])
    indices = []
    for r in range(rings - 1):
        a = 2 * r
        indices += [a, a + 1, a + 3, a + 2]
    return points, [4] * (rings - 1), indices


def write_hand_rig(path, *, weights=None, indices=None, second_skeleton=False) -> None:
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(30.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    root = UsdSkel.Root.Define(stage, "/World/Hand")
    root.AddTransformOp().Set(gf(trs((1.0, 0.0, 0.0))))
    skel = UsdSkel.Skeleton.Define(stage, "/World/Hand/Skel")
    skel.AddTransformOp().Set(gf(trs(axis=(0, 1, 0), degrees=30.0)))
    joints = ["a", "a/b", "a/b/c"]
    skel.CreateJointsAttr(Vt.TokenArray(joints))
    rest = [trs(), trs((0, 0.7, 0), degrees=10.0), trs((0, 0.6, 0), s=1.5)]
    fk = [rest[0], rest[0] @ rest[1], rest[0] @ rest[1] @ rest[2]]
    bind = [fk[0], trs((0, 0.7, 0), degrees=25.0), trs((0, 1.3, 0), degrees=-5.0)]  # ≠ rest
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([gf(m) for m in rest]))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([gf(m) for m in bind]))
    anim = UsdSkel.Animation.Define(stage, "/World/Hand/Wave")
    anim.CreateJointsAttr(Vt.TokenArray(["a/b/c", "a"]))  # another order; a/b stays at rest
    for k in range(4):
        code = 10.0 + k
        anim.CreateTranslationsAttr().Set(
            Vt.Vec3fArray([Gf.Vec3f(0, 0.6, 0.05 * k), Gf.Vec3f(0.1 * k, 0, 0)]), code)
        anim.CreateRotationsAttr().Set(Vt.QuatfArray([
            Gf.Quatf(Gf.Rotation(Gf.Vec3d(1, 0, 0), 15.0 * k).GetQuat()),
            Gf.Quatf(Gf.Rotation(Gf.Vec3d(0, 0, 1), -20.0 * k).GetQuat())]), code)
        anim.CreateScalesAttr().Set(Vt.Vec3hArray([Gf.Vec3h(1.5, 1.5, 1.5 + 0.25 * k),
                                                   Gf.Vec3h(1, 1, 1)]), code)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets(
        [anim.GetPath()])

    points, counts, faces = strip()
    body = UsdGeom.Mesh.Define(stage, "/World/Hand/Body")
    body.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)))
    body.CreateFaceVertexCountsAttr(counts)
    body.CreateFaceVertexIndicesAttr(faces)
    api = UsdSkel.BindingAPI.Apply(body.GetPrim())
    api.CreateSkeletonRel().SetTargets([skel.GetPath()])
    api.CreateJointsAttr(Vt.TokenArray(["a/b/c", "a/b", "a"]))  # the mesh's own order
    heights = points[:, 1] / 2.0
    w = np.stack([heights, 1.0 - heights], axis=1) if weights is None else weights
    idx = np.tile([0, 2], (len(points), 1)) if indices is None else indices
    api.CreateJointIndicesPrimvar(False, 2).Set(Vt.IntArray(idx.ravel().tolist()))
    api.CreateJointWeightsPrimvar(False, 2).Set(Vt.FloatArray(w.ravel().tolist()))
    api.CreateGeomBindTransformAttr(gf(trs((0, 0.1, 0.2), axis=(0, 0, 1), degrees=5.0)))
    api.CreateSkinningMethodAttr(UsdSkel.Tokens.dualQuaternion)

    ring = UsdGeom.Mesh.Define(stage, "/World/Hand/Ring")  # rigid: constant interpolation
    ring.CreatePointsAttr(Vt.Vec3fArray([(0, 1.0, 0.3), (0.1, 1.0, 0.3), (0, 1.1, 0.3)]))
    ring.CreateFaceVertexCountsAttr([3])
    ring.CreateFaceVertexIndicesAttr([0, 1, 2])
    api = UsdSkel.BindingAPI.Apply(ring.GetPrim())
    api.CreateSkeletonRel().SetTargets([skel.GetPath()])
    api.CreateJointIndicesPrimvar(True, 1).Set(Vt.IntArray([1]))
    api.CreateJointWeightsPrimvar(True, 1).Set(Vt.FloatArray([1.0]))
    if second_skeleton:
        other = UsdSkel.Root.Define(stage, "/World/Other")
        extra = UsdSkel.Skeleton.Define(stage, other.GetPath().AppendChild("Skel"))
        extra.CreateJointsAttr(Vt.TokenArray(["z"]))
        extra.CreateBindTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1)]))
        stage.DefinePrim(other.GetPath().AppendChild("Holder"))
        mesh = UsdGeom.Mesh.Define(stage, other.GetPath().AppendChild("M"))
        mesh.CreatePointsAttr(Vt.Vec3fArray([(0, 0, 0), (1, 0, 0), (0, 1, 0)]))
        mesh.CreateFaceVertexCountsAttr([3])
        mesh.CreateFaceVertexIndicesAttr([0, 1, 2])
        api = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
        api.CreateSkeletonRel().SetTargets([extra.GetPath()])
        api.CreateJointIndicesPrimvar(True, 1).Set(Vt.IntArray([0]))
        api.CreateJointWeightsPrimvar(True, 1).Set(Vt.FloatArray([1.0]))
    stage.GetRootLayer().Save()


def usd_skinned(path, mesh_path: str, code: float) -> np.ndarray:
    """Points OpenUSD's own skinning gives ``mesh_path`` at ``code`` (skeleton space)."""
    stage = Usd.Stage.Open(str(path))
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath("/World/Hand"))
    cache.Populate(root, Usd.PrimDefaultPredicate)
    query = cache.GetSkinningQuery(stage.GetPrimAtPath(mesh_path))
    skel_query = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath("/World/Hand/Skel")))
    points = UsdGeom.Mesh(stage.GetPrimAtPath(mesh_path)).GetPointsAttr().Get()
    assert query.ComputeSkinnedPoints(skel_query.ComputeSkinningTransforms(code), points, code)
    return np.asarray(points, dtype=np.float64)


def test_a_hand_written_rig_bakes_as_openusd_skins_it(tmp_path, device):
    path = tmp_path / "hand.usda"
    write_hand_rig(path)
    character = load_character(path)
    assert character.name == "World" and character.up_axis == "Z"
    assert character.meters_per_unit == pytest.approx(0.01)
    skeleton = character.skeleton
    assert skeleton.names == ("a", "b", "c") and skeleton.explicit_bind
    assert [b.name for b in character.meshes] == ["Body", "Ring"]
    assert [b.method for b in character.meshes] == ["dqs", "lbs"]
    placement = trs((1.0, 0.0, 0.0)) @ trs(axis=(0, 1, 0), degrees=30.0)
    for binding in character.meshes:
        np.testing.assert_allclose(binding.transform, placement, atol=1e-12)
    body, ring = character.meshes
    assert body.mesh.face_count == 8  # 4 quads as triangle fans
    np.testing.assert_array_equal(ring.weights.joint_indices, [[1]] * 3)  # rigid on "b"
    heights = strip()[0][:, 1] / 2.0
    np.testing.assert_allclose(body.weights.dense(3)[:, [2, 0]],
                               np.stack([heights, 1 - heights], axis=1), atol=1e-7)
    (clip,) = character.clips
    assert (clip.name, clip.frame_rate, clip.start) == ("Wave", 30.0, pytest.approx(10 / 30))
    assert clip.duration == pytest.approx(3 / 30)
    assert character.info() == {"joints": 3, "max_influences": 2,
                                "clips": [{"name": "Wave", "duration": clip.duration}],
                                "blend_shapes": []}

    scene = character.scene()
    assert scene.timeline.frame_count == 4 and scene.timeline.fps == 30.0
    out = tmp_path / "hand_baked.usdc"
    bake_scene(scene, out, device=device, format="points")
    for binding, prim in ((body, "Body"), (ring, "Ring")):
        ours = baked_points(out, f"/{scene.name}/{binding.name}/mesh").astype(np.float64)
        size = binding.mesh.diagonal
        moved = 0.0
        for frame in range(4):
            theirs = usd_skinned(path, f"/World/Hand/{prim}", 10.0 + frame)
            error = np.abs(ours[frame] - theirs).max()
            assert error <= 1e-5 * size, f"{prim} frame {frame}: {error / size:.2e}"
            moved = max(moved, np.abs(theirs - ours[0]).max())
        assert moved > 0.05 * size


def test_weights_are_normalized_and_bad_influences_named(tmp_path):
    points = strip()[0]
    path = tmp_path / "unnormalized.usda"
    write_hand_rig(path, weights=np.tile([2.0, 6.0], (len(points), 1)))
    body = load_character(path).meshes[0]
    np.testing.assert_allclose(body.weights.joint_weights, [[0.75, 0.25]] * len(points))
    np.testing.assert_array_equal(body.weights.joint_indices, [[0, 2]] * len(points))

    zero = np.tile([0.5, 0.5], (len(points), 1))
    zero[3] = 0.0
    write_hand_rig(path, weights=zero)
    with pytest.raises(CharacterError, match="/World/Hand/Body: vertex 3 has joint weights "
                                             "summing to 0"):
        load_character(path)
    bad = np.tile([0, 2], (len(points), 1))
    bad[4, 1] = 7
    write_hand_rig(path, indices=bad)
    with pytest.raises(CharacterError, match=r"vertex 4 joint index 7 out of range \[0, 3\)"):
        load_character(path)
    negative = np.tile([0.5, 0.5], (len(points), 1))
    negative[2, 0] = -0.1
    write_hand_rig(path, weights=negative)
    with pytest.raises(CharacterError, match="vertex 2 has a negative or non-finite"):
        load_character(path)


def test_several_skeletons_need_a_choice(tmp_path):
    path = tmp_path / "two.usda"
    write_hand_rig(path, second_skeleton=True)
    with pytest.raises(CharacterError, match=r"2 skeletons \(/World/Hand/Skel, /World/Other/Skel"
                                             r"\); warpskin imports one"):
        load_character(path)
    assert load_character(path, skeleton="/World/Other/Skel").skeleton.names == ("z",)
    assert load_character(path, skeleton="/World/Hand/Skel").joint_count == 3
    with pytest.raises(CharacterError, match="no Skeleton prim at '/World/Nope'"):
        load_character(path, skeleton="/World/Nope")


def test_files_without_a_skeleton_or_unreadable(tmp_path):
    empty = tmp_path / "empty.usda"
    stage = Usd.Stage.CreateNew(str(empty))
    UsdGeom.Xform.Define(stage, "/World")
    stage.GetRootLayer().Save()
    with pytest.raises(CharacterError, match="no UsdSkel Skeleton in the file"):
        load_character(empty)
    junk = tmp_path / "junk.usda"
    junk.write_text("#usda 1.0\n(\n  this is not usd\n")
    with pytest.raises(CharacterError, match="junk.usda: cannot open USD file"):
        load_character(junk)
