"""The UsdSkel rig: USD's own skinning of the exported rig reproduces warpskin's baked points."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd, UsdGeom, UsdSkel
from scipy.spatial.transform import Rotation
from usd_checks import tube, usd_skinned_points

from warpskin.animation import JointTrack, SkeletonAnimation, axis_angle_rotation
from warpskin.deform.rigid import Rotate
from warpskin.deform.skin import Skinning
from warpskin.params import Keyframes
from warpskin.scene import Scene
from warpskin.skeleton import Skeleton
from warpskin.timeline import Timeline
from warpskin.usd import bake_scene, baked_points, validate_file

FRAMES = 6


def rt(rotvec=(0.0, 0.0, 0.0), translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 4) column-vector matrix T(translation) · R(rotvec), built with scipy and numpy."""
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    m[:3, 3] = translation
    return m


def expected_joint_positions(t: float) -> dict[str, np.ndarray]:
    """World positions of :func:`animated_skinning`'s joints at time t, composed by hand.

    Rest rotations are identity (``Skeleton.from_positions``), so each local matrix is the
    translation to the joint from its parent's rest position times the track's rotation.
    """
    root = np.eye(4)
    spine = root @ rt((0, 0, 0.6 * t), (0, 0.7, 0))
    neck = spine @ rt((0, 2.0 * t, 0), (0, 0.8, 0))
    head = neck @ rt(translation=(0.1 * t, 0.5, 0))
    arm = spine @ rt((-1.0 * t, 0, 0), (0.1, 0.5, 0))
    world = {"root": root, "spine": spine, "neck": neck, "head": head, "arm": arm}
    return {name: m[:3, 3] for name, m in world.items()}


def branching_skeleton() -> Skeleton:
    """root → spine → (neck → head, arm): 3 levels and a branch, given child-first."""
    names = ["head", "arm", "neck", "spine", "root"]
    parents = ["neck", "spine", "spine", "root", None]
    positions = [(0, 2.0, 0), (0.1, 1.2, 0), (0, 1.5, 0), (0, 0.7, 0), (0, 0.0, 0)]
    return Skeleton.from_positions(names, parents, positions)


def animated_skinning(method: str, *, scaled: bool = False) -> Skinning:
    skeleton = branching_skeleton()
    # scaled: the spine grows to 1.3 (1.06, 1.12 ... per frame: none exact as a half float)
    spine_scale = Keyframes([0.0, 1.0], [1.0, 1.3]) if scaled else None
    tracks = {
        "spine": JointTrack(rotation=axis_angle_rotation((0, 0, 1), lambda t: 0.6 * t),
                            scale=spine_scale),
        "neck": JointTrack(rotation=axis_angle_rotation((0, 1, 0), lambda t: 2.0 * t),
                           relative_rotation=True),
        "head": JointTrack(translation=lambda t: (0.1 * t, 0.5, 0.0)),
        "arm": JointTrack(rotation=axis_angle_rotation((1, 0, 0), lambda t: -1.0 * t)),
    }
    animation = SkeletonAnimation(skeleton, tracks)
    return Skinning(skeleton, animation, method=method, weight_options={"influences": 3})


def skinned_scene(method: str, *, placement: np.ndarray | None = None, after=(),
                  scaled: bool = False) -> Scene:
    scene = Scene(f"skel_{method}", timeline=Timeline(FRAMES, 24.0))
    scene.add(tube(), skinning=animated_skinning(method, scaled=scaled), deformers=list(after),
              name="tube", transform=placement)
    return scene


@pytest.mark.parametrize("scaled", [False, True], ids=["rigid", "scaled"])
@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_usd_skinning_reproduces_baked_points(tmp_path, method, scaled):
    placement = rt((0, 0.3, 0), (1.0, 0.0, 0.5))
    scene = skinned_scene(method, placement=placement, scaled=scaled)
    path = tmp_path / f"rig_{method}.usdc"
    result = bake_scene(scene, path, device="cpu", format="both")
    assert result.format == "both"
    assert [i for i in validate_file(path) if i.severity == "error"] == []
    ours = baked_points(path, f"/skel_{method}/tube/baked").astype(np.float64)
    theirs = usd_skinned_points(path, f"/skel_{method}/tube", FRAMES)
    size = scene.objects[0].mesh.diagonal
    assert np.abs(ours[-1] - ours[0]).max() > 0.1 * size  # the pose really changes
    # the point cache is exact; USD plays the rig's half3 scales (1.3 is 1.2998046875)
    error = np.linalg.norm(theirs - ours, axis=2).max()
    if not scaled:
        assert not result.notes and result.rig_scale_deviation == 0.0
        assert error <= 1e-5 * size, f"{error / size:.2e} of the mesh size"
    else:  # the rig's deviation is measured, reported and advised on
        assert error > 1e-5 * size  # really off: the half3 scales cannot hold the spine's
        deviation = result.rig_scale_deviation
        tolerance = {"lbs": 1e-6 * size, "dqs": 0.5 * error}[method]  # LBS: the same formula
        assert abs(deviation - error) <= tolerance, (deviation, error)
        assert len(result.notes) == 1 and "--format both" in result.notes[0]
        assert f"{deviation:.3g}" in result.notes[0]
    if scaled:
        stage = Usd.Stage.Open(str(path))
        anim = UsdSkel.Animation(stage.GetPrimAtPath(f"/skel_{method}/tube/animation"))
        spine = list(anim.GetJointsAttr().Get()).index("root/spine")
        last = anim.GetScalesAttr().Get(FRAMES - 1)[spine]
        np.testing.assert_array_equal(last, [1.2998046875] * 3)

    stage = Usd.Stage.Open(str(path))
    binding = UsdSkel.BindingAPI(stage.GetPrimAtPath(f"/skel_{method}/tube/mesh"))
    expected = {"lbs": "classicLinear", "dqs": "dualQuaternion"}[method]
    assert binding.GetSkinningMethodAttr().Get() == expected
    assert binding.GetJointIndicesPrimvar().GetElementSize() == 3
    weights = np.asarray(binding.GetJointWeightsPrimvar().Get()).reshape(-1, 3)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-6)
    baked = UsdGeom.Mesh(stage.GetPrimAtPath(f"/skel_{method}/tube/baked"))
    assert baked.GetVisibilityAttr().Get() == UsdGeom.Tokens.invisible
    assert list(baked.GetFaceVertexIndicesAttr().Get()) == list(
        UsdGeom.Mesh(binding.GetPrim()).GetFaceVertexIndicesAttr().Get())


def test_skeleton_and_animation_prims(tmp_path):
    scene = skinned_scene("lbs")
    path = tmp_path / "rig.usda"
    assert bake_scene(scene, path, device="cpu").format == "skel"  # the default for pure skinning
    stage = Usd.Stage.Open(str(path))
    skeleton = scene.objects[0].skinning.skeleton
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/skel_lbs/tube/skeleton"))
    # no guide purpose on the Skeleton: importers that drop guide prims would lose the armature
    assert not skel.GetPurposeAttr().HasAuthoredValue()
    assert UsdGeom.Imageable(skel).ComputePurpose() == UsdGeom.Tokens.default_
    # the tube is open (two boundary loops): double-sided so culling viewers show no holes
    assert UsdGeom.Mesh(stage.GetPrimAtPath("/skel_lbs/tube/mesh")).GetDoubleSidedAttr().Get()
    joints = list(skel.GetJointsAttr().Get())
    assert sorted(joints) == ["root", "root/spine", "root/spine/arm", "root/spine/neck",
                              "root/spine/neck/head"]
    assert joints == list(skeleton.joint_paths)
    for k, joint in enumerate(joints):  # parents before children
        parent = joint.rpartition("/")[0]
        assert parent == "" or joints.index(parent) < k
    bind = np.array([np.array(m).T for m in skel.GetBindTransformsAttr().Get()])
    np.testing.assert_allclose(bind, skeleton.bind_world, atol=1e-12)
    rest = np.array([np.array(m).T for m in skel.GetRestTransformsAttr().Get()])
    np.testing.assert_allclose(rest, skeleton.rest_local, atol=1e-12)
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/skel_lbs/tube/animation"))
    binding = UsdSkel.BindingAPI(skel.GetPrim())
    assert binding.GetAnimationSourceRel().GetTargets() == [anim.GetPath()]
    for attr in (anim.GetTranslationsAttr(), anim.GetRotationsAttr(), anim.GetScalesAttr()):
        assert attr.GetTimeSamples() == [float(f) for f in range(FRAMES)]
    # the neck turns by 2 t about +y on top of its (identity) rest rotation
    neck = joints.index("root/spine/neck")
    q = anim.GetRotationsAttr().Get(FRAMES - 1)[neck]
    expected = Rotation.from_rotvec([0, 2.0, 0]).as_quat()  # (x, y, z, w)
    got = np.array([*q.GetImaginary(), q.GetReal()])
    np.testing.assert_allclose(np.abs(np.dot(got, expected)), 1.0, atol=1e-6)
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/skel_lbs/tube/mesh"))
    assert mesh.GetPointsAttr().GetNumTimeSamples() == 0
    bones = UsdGeom.BasisCurves(stage.GetPrimAtPath("/skel_lbs/tube/helpers/bones"))
    assert bones.GetTypeAttr().Get() == UsdGeom.Tokens.linear
    assert list(bones.GetCurveVertexCountsAttr().Get()) == [2] * 4
    assert UsdGeom.Imageable(bones).ComputePurpose() == UsdGeom.Tokens.guide


def test_deformers_after_skinning_fall_back_to_a_point_cache(tmp_path):
    scene = skinned_scene("lbs", after=[Rotate(lambda t: 0.5 * t, (0, 1, 0))])
    path = tmp_path / "mixed.usda"
    result = bake_scene(scene, path, device="cpu", format="skel")
    assert result.notes and "does not reproduce" in result.notes[0]
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/skel_lbs/tube/mesh"))
    assert mesh.GetPointsAttr().GetNumTimeSamples() == FRAMES
    assert not stage.GetPrimAtPath("/skel_lbs/tube/skeleton")
    bones = UsdGeom.BasisCurves(stage.GetPrimAtPath("/skel_lbs/tube/helpers/bones"))
    assert bones.GetPointsAttr().GetNumTimeSamples() == FRAMES


@pytest.mark.parametrize("fmt", ["points", "skel"])
def test_bone_curves_follow_the_posed_joints(tmp_path, fmt):
    scene = skinned_scene("lbs")
    path = tmp_path / f"bones_{fmt}.usda"
    bake_scene(scene, path, device="cpu", format=fmt)
    skeleton = scene.objects[0].skinning.skeleton
    stage = Usd.Stage.Open(str(path))
    bones = UsdGeom.BasisCurves(stage.GetPrimAtPath("/skel_lbs/tube/helpers/bones"))
    parent_of = {"spine": "root", "neck": "spine", "head": "neck", "arm": "spine"}
    children = [name for name in skeleton.names if name in parent_of]  # the writer's bone order
    assert len(children) == 4
    def segments(t: float) -> np.ndarray:
        joints = expected_joint_positions(t)
        return np.stack([[joints[parent_of[name]], joints[name]] for name in children])

    for time in scene.timeline:
        got = np.asarray(bones.GetPointsAttr().Get(time.frame)).reshape(-1, 2, 3)
        np.testing.assert_allclose(got, segments(time.t), atol=1e-5)
    assert np.abs(segments(1.0) - segments(0.0)).max() > 0.3  # the pose really changes


def test_written_rotations_are_sign_continuous(tmp_path):
    skeleton = Skeleton.from_positions(["root", "tip"], [None, "root"], [(0, 0, 0), (0, 1.0, 0)])
    frames = 9  # 4π over 8 steps: π/2 per frame, the quaternion turns by π/4 per frame

    def spin(t: float) -> np.ndarray:  # a matrix track: its quaternions come back with w ≥ 0
        return rt((0, 4 * np.pi * t, 0))

    animation = SkeletonAnimation(skeleton, {"root": JointTrack(matrix=spin)})
    raw = [animation.sample_trs(time)[1][0] for time in Timeline(frames, 24.0)]
    assert min(np.dot(a, b) for a, b in zip(raw, raw[1:])) < 0  # the samples do jump to −q
    scene = Scene("spin", timeline=Timeline(frames, 24.0))
    scene.add(tube(), skinning=Skinning(skeleton, animation), name="tube")
    path = tmp_path / "spin.usda"
    bake_scene(scene, path, device="cpu", format="skel")
    stage = Usd.Stage.Open(str(path))
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/spin/tube/animation"))
    root = list(anim.GetJointsAttr().Get()).index("root")
    quats = []
    for frame in range(frames):
        q = anim.GetRotationsAttr().Get(frame)[root]
        quats.append(np.array([*q.GetImaginary(), q.GetReal()]))
        expected = Rotation.from_rotvec([0, 4 * np.pi * frame / (frames - 1), 0]).as_quat()
        np.testing.assert_allclose(abs(np.dot(quats[-1], expected)), 1.0, atol=1e-6)
    dots = [float(np.dot(a, b)) for a, b in zip(quats, quats[1:])]
    np.testing.assert_allclose(dots, np.cos(np.pi / 4), atol=1e-6)  # never a jump to −q
