"""Several meshes on one skeleton: one SkelRoot, one Skeleton, one SkelAnimation (issue 11).

A character's meshes (``Character.scene``: one ``Skinning`` per mesh, the same ``Skeleton`` and
clip animation) are written as one UsdSkel rig with the meshes bound to its skeleton. OpenUSD's
own skinning must reproduce warpskin's points for every mesh (scale folding included), the rig
must read back through ``load_usdskel`` and bake to the same points, and value-clip stitching of
chunks must serve the shared rig at every frame.
"""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd, UsdGeom, UsdSkel
from test_gltf import rigged
from test_skel_scales import JOINTS, reference_lbs, reference_skin_matrices, skinning
from usd_checks import tube, usd_skinned_points

from warpskin.animation import JointTrack, SkeletonAnimation, axis_angle_rotation
from warpskin.batch.jobs import expand_chunks
from warpskin.batch.stitch import chunk_path, stitch_take
from warpskin.deform.skin import Skinning
from warpskin.deform.surface import NormalOffset
from warpskin.importers import load_character
from warpskin.scene import Scene
from warpskin.skeleton import Skeleton
from warpskin.timeline import Timeline
from warpskin.usd import bake_scene, baked_points
from warpskin.usd.bake import estimate_frame_bytes
from warpskin.usd.skel import scale_folds
from warpskin.usd.validate import validate_file

HUMAN_MESHES = ("Torso", "Head", "Legs")


def prims_of(stage: Usd.Stage, schema) -> list[str]:
    return [str(p.GetPath()) for p in stage.Traverse() if p.IsA(schema)]


@pytest.fixture(scope="module")
def human():
    return load_character(rigged("bcn_human.glb"))


def test_the_human_as_a_rig_has_one_skeleton_one_animation_three_bound_meshes(
        tmp_path, capsys, human):
    from warpskin.cli import main

    out = tmp_path / "human.usda"
    code = main(["bake", str(rigged("bcn_human.glb")), "-o", str(out), "--fps", "10",
                 "--frames", "4", "--format", "both", "--no-progress"])
    assert code == 0, capsys.readouterr().err
    stage = Usd.Stage.Open(str(out))
    rig = f"/{stage.GetDefaultPrim().GetName()}/rig"
    assert prims_of(stage, UsdSkel.Root) == [rig]
    assert prims_of(stage, UsdSkel.Skeleton) == [f"{rig}/skeleton"]
    assert prims_of(stage, UsdSkel.Animation) == [f"{rig}/animation"]
    assert prims_of(stage, UsdGeom.BasisCurves) == [f"{rig}/helpers/bones"]  # bones drawn once

    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath(rig))
    cache.Populate(root, Usd.PrimDefaultPredicate)
    (binding,) = cache.ComputeSkelBindings(root, Usd.PrimDefaultPredicate)
    assert str(binding.GetSkeleton().GetPrim().GetPath()) == f"{rig}/skeleton"
    targets = binding.GetSkinningTargets()
    assert [t.GetPrim().GetName() for t in targets] == list(HUMAN_MESHES)
    skeleton = UsdSkel.Skeleton(stage.GetPrimAtPath(f"{rig}/skeleton"))
    assert len(skeleton.GetJointsAttr().Get()) == human.joint_count == 54
    anim = UsdSkel.Animation(stage.GetPrimAtPath(f"{rig}/animation"))
    assert len(anim.GetRotationsAttr().GetTimeSamples()) == 4
    for target, source in zip(targets, human.meshes, strict=True):
        api = UsdSkel.BindingAPI(target.GetPrim())
        assert [str(p) for p in api.GetSkeletonRel().GetTargets()] == [f"{rig}/skeleton"]
        assert api.GetSkinningMethodAttr().Get() == "classicLinear"
        k = source.weights.influence_count
        assert target.GetNumInfluencesPerComponent() == k
        indices = np.asarray(api.GetJointIndicesPrimvar().Get()).reshape(-1, k)
        np.testing.assert_array_equal(indices, source.weights.joint_indices)
        weights = np.asarray(api.GetJointWeightsPrimvar().Get()).reshape(-1, k)
        np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-6)
        np.testing.assert_allclose(np.asarray(UsdGeom.Mesh(target.GetPrim()).GetPointsAttr()
                                              .Get()), source.mesh.points, atol=1e-6)
        baked = UsdGeom.Mesh(stage.GetPrimAtPath(f"{rig}/baked/{source.name}"))
        assert baked.GetVisibilityAttr().Get() == UsdGeom.Tokens.invisible
        assert len(baked.GetPointsAttr().GetTimeSamples()) == 4
    assert validate_file(out) == []


def test_a_shared_rig_reads_back_and_bakes_to_the_same_points(tmp_path, human, device):
    scene = human.scene(fps=10.0, frames=6)
    rig = tmp_path / "human.usdc"
    bake_scene(scene, rig, device="cpu", format="both")
    again_character = load_character(rig)
    assert again_character.joint_count == 54
    assert again_character.skeleton.names == human.skeleton.names
    assert [b.name for b in again_character.meshes] == list(HUMAN_MESHES)
    assert [c.name for c in again_character.clips] == ["animation"]
    again = again_character.scene(fps=10.0)
    assert again.timeline.frame_count == 6
    out = tmp_path / "again.usdc"
    bake_scene(again, out, device=device, format="points")  # Warp's kernels, CPU and CUDA
    for source, binding in zip(human.meshes, again_character.meshes, strict=True):
        np.testing.assert_allclose(binding.transform, np.eye(4), atol=1e-12)
        np.testing.assert_allclose(binding.weights.dense(54), source.weights.dense(54),
                                   atol=1e-6)
        original = baked_points(rig, f"/{scene.name}/rig/baked/{source.name}")
        points = baked_points(out, f"/{again.name}/{source.name}/mesh")
        size = source.mesh.diagonal
        assert np.abs(original - original[0]).max() > 0.02 * size  # the pose really changes
        error = np.abs(points.astype(np.float64) - original).max()
        assert error <= 1e-6 * size, f"{source.name}: {error / size:.2e} of the mesh size"


def test_two_meshes_on_a_scaled_skeleton_share_the_folds_and_keep_their_methods(tmp_path):
    frames = 5
    lbs = skinning("lbs")  # the 3ds Max-style scales of test_skel_scales: folds ≠ 1
    assert (scale_folds(lbs.skeleton, lbs.animation) != 1.0).any()
    dqs = Skinning(lbs.skeleton, lbs.animation, method="dqs", weight_options={"influences": 3})
    scene = Scene("pair", timeline=Timeline(frames, 24.0))
    body = tube(rings=11, segments=12, radius=0.15, length=1.9)
    sleeve = tube(rings=7, segments=10, radius=0.25, length=1.9)
    scene.add(body, skinning=lbs, name="body")
    scene.add(sleeve, skinning=dqs, name="sleeve")
    path = tmp_path / "pair.usdc"
    result = bake_scene(scene, path, device="cpu", format="both")
    assert not result.notes
    stage = Usd.Stage.Open(str(path))
    assert prims_of(stage, UsdSkel.Skeleton) == ["/pair/rig/skeleton"]
    assert prims_of(stage, UsdSkel.Animation) == ["/pair/rig/animation"]
    methods = {name: UsdSkel.BindingAPI(stage.GetPrimAtPath(f"/pair/rig/{name}"))
               .GetSkinningMethodAttr().Get() for name in ("body", "sleeve")}
    assert methods == {"body": "classicLinear", "sleeve": "dualQuaternion"}

    exact = [s for *_, s in JOINTS]
    order = [lbs.skeleton.index(n) for n, *_ in JOINTS]
    back = np.argsort(order)  # stored index → reference index
    for name, mesh, skin in (("body", body, lbs), ("sleeve", sleeve, dqs)):
        size = mesh.diagonal
        theirs = usd_skinned_points(path, "/pair/rig", mesh=name)
        ours = baked_points(path, f"/pair/rig/baked/{name}").astype(np.float64)
        assert theirs.shape == (frames, mesh.vertex_count, 3)
        assert np.abs(theirs[-1] - theirs[0]).max() > 0.2 * size  # the pose really changes
        error = np.abs(theirs - ours).max()
        assert error <= 1e-5 * size, f"{name}: {error / size:.2e} of the size"
        if skin.method == "lbs":  # the source's own skinning, float64, from the exact scales
            weights = np.asarray(skin.weights.joint_weights, dtype=np.float64)
            weights = weights / weights.sum(axis=1, keepdims=True)
            indices = back[np.asarray(skin.weights.joint_indices)]
            for frame in range(frames):
                source = reference_lbs(mesh.points, indices, weights,
                                       reference_skin_matrices(frame / (frames - 1), exact))
                error = np.abs(theirs[frame] - source).max()
                assert error <= 1e-5 * size, f"frame {frame}: {error / size:.2e} of the size"
    assert validate_file(path) == []


def chain(length: float = 2.0) -> Skeleton:
    builder = Skeleton.builder()
    builder.joint("root", None, translation=(0.0, 0.0, 0.0))
    builder.joint("tip", "root", translation=(0.0, length / 2, 0.0))
    return builder.build()


def test_grouping_names_and_bones_once_per_skeleton(tmp_path):
    shared, other = chain(), chain()

    def bend(skeleton):
        return SkeletonAnimation(skeleton, {"tip": JointTrack(
            rotation=axis_angle_rotation((0, 0, 1), lambda t: 0.8 * t), relative_rotation=True)})

    clip = bend(shared)
    moved = np.eye(4)
    moved[0, 3] = 1.0
    scene = Scene("groups", timeline=Timeline(3, 24.0))
    scene.add(tube(), name="rig", skinning=Skinning(other, bend(other)))  # a rig of its own
    scene.add(tube(), name="skeleton", skinning=Skinning(shared, clip))  # shared with "arm"
    scene.add(tube(radius=0.3), name="mesh", skinning=Skinning(shared, clip))
    scene.add(tube(radius=0.1), name="arm", skinning=Skinning(shared, clip))
    scene.add(tube(), name="apart", skinning=Skinning(shared, clip), transform=moved)
    scene.add(tube(), name="puffy", skinning=Skinning(shared, clip),
              deformers=[NormalOffset(0.01)])
    result = bake_scene(scene, tmp_path / "g.usda", device="cpu", format="skel")
    assert any("puffy" in note for note in result.notes)  # deformers after the skinning
    stage = Usd.Stage.Open(str(tmp_path / "g.usda"))
    assert prims_of(stage, UsdSkel.Root) == ["/groups/rig", "/groups/rig_2", "/groups/apart"]
    assert prims_of(stage, UsdSkel.Skeleton) == [
        "/groups/rig/skeleton", "/groups/rig_2/skeleton", "/groups/apart/skeleton"]
    # the shared rig: meshes named after their objects, one clashing with "skeleton"
    assert UsdSkel.BindingAPI(stage.GetPrimAtPath("/groups/rig_2/skeleton_2")).GetSkeletonRel() \
        .GetTargets() == ["/groups/rig_2/skeleton"]
    assert stage.GetPrimAtPath("/groups/rig_2/arm").IsA(UsdGeom.Mesh)
    assert stage.GetPrimAtPath("/groups/rig_2/mesh_2").IsA(UsdGeom.Mesh)  # not the 1-mesh name
    assert [b.name for b in load_character(tmp_path / "g.usda", skeleton="/groups/rig_2/skeleton")
            .meshes] == ["skeleton_2", "mesh_2", "arm"]
    # bones once per skeleton, animation and placement: the point cache "puffy" draws none
    assert prims_of(stage, UsdGeom.BasisCurves) == [
        "/groups/rig/helpers/bones", "/groups/rig_2/helpers/bones", "/groups/apart/helpers/bones"]
    assert stage.GetPrimAtPath("/groups/puffy/mesh").IsA(UsdGeom.Mesh)
    # OpenUSD skins both shared meshes: the thin tube's top turns about the tip joint (0, 1, 0)
    # by 0.8 rad at the last frame (t = 1) as much as its weight on the tip says
    arm = usd_skinned_points(tmp_path / "g.usda", "/groups/rig_2", mesh="arm")
    rest = tube(radius=0.1).points
    top = int(np.argmax(rest[:, 1]))
    w_root, w_tip = scene.objects[2].skinning.weights.dense(2)[top]
    assert w_tip >= 0.5
    x, y, z = rest[top] - [0.0, 1.0, 0.0]
    c, s_ = np.cos(0.8), np.sin(0.8)
    turned = np.array([c * x - s_ * y, s_ * x + c * y + 1.0, z])
    np.testing.assert_allclose(arm[-1, top], w_root * rest[top] + w_tip * turned, atol=1e-5)
    # a frame of the shared rig's animation is counted once
    per_frame = estimate_frame_bytes(scene, "skel", ".usdc")
    assert per_frame == 3 * 34 * 2 + 25 * tube().vertex_count  # 3 rigs of 2 joints + "puffy"
    assert validate_file(tmp_path / "g.usda") == []

    points = tmp_path / "p.usda"
    bake_scene(scene, points, device="cpu", format="points")
    stage = Usd.Stage.Open(str(points))
    assert prims_of(stage, UsdGeom.BasisCurves) == [
        "/groups/rig/helpers/bones", "/groups/skeleton/helpers/bones",
        "/groups/apart/helpers/bones"]


def test_chunks_of_a_shared_rig_stitch_into_one_take(tmp_path, human):
    scene = human.scene(fps=10.0, frames=7)
    single = tmp_path / "single.usda"
    bake_scene(scene, single, device="cpu", format="both")
    output = tmp_path / "take.usda"
    files = []
    for chunk in expand_chunks(0, 6, 3):
        path = chunk_path(output, chunk, "0123456789abcdef")
        path.parent.mkdir(exist_ok=True)
        bake_scene(scene, path, device="cpu", format="both", frame_range=(chunk.first, chunk.stop))
        files.append((chunk, path))
    stitch_take(output, files, digest="0123456789abcdef", scene_name=scene.name, fps=10.0,
                first=0, last=6)
    a, b = Usd.Stage.Open(str(output)), Usd.Stage.Open(str(single))
    assert prims_of(a, UsdSkel.Skeleton) == prims_of(b, UsdSkel.Skeleton)
    assert len(prims_of(a, UsdSkel.Animation)) == 1
    rig = f"/{scene.name}/rig"
    for frame in range(7):
        for attribute in (f"{rig}/animation.rotations", f"{rig}/animation.translations",
                          f"{rig}/baked/Head.points", f"{rig}/helpers/bones.points"):
            got = a.GetAttributeAtPath(attribute).Get(frame)
            assert got == b.GetAttributeAtPath(attribute).Get(frame), f"{attribute} at {frame}"
    theirs = usd_skinned_points(output, rig, 7, mesh="Legs")
    ours = baked_points(single, f"{rig}/baked/Legs")
    np.testing.assert_allclose(theirs, ours, atol=1e-5 * human.meshes[2].mesh.diagonal)
    assert validate_file(output) == []
