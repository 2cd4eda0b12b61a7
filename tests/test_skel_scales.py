"""Joint scales float16 cannot hold: the rig written still plays the source's own skinning.

A UsdSkel ``SkelAnimation`` stores scales as ``half3``; 1.4547 would be played as 1.455078125.
warpskin folds constant uniform scales into translations and bind transforms
(``warpskin.usd.skel.scale_folds``), so OpenUSD's own skinning of the written rig matches a
float64 numpy reference built here from the exact scales.
"""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd, UsdSkel
from scipy.spatial.transform import Rotation
from usd_checks import tube, usd_skinned_points

from warpskin.animation import JointTrack, SkeletonAnimation, axis_angle_rotation
from warpskin.deform.skin import Skinning
from warpskin.params import Keyframes
from warpskin.scene import Scene
from warpskin.skeleton import Skeleton
from warpskin.timeline import Timeline
from warpskin.usd import bake_scene, baked_points
from warpskin.usd.skel import scale_folds

FRAMES = 5
BIG = 1.4547  # a 3ds Max-style bone scale; float16 holds 1.455078125
HALF_BIG = 1.455078125

# (name, parent, translation, rest rotation about z (radians), scale): a bone, its reciprocal
# on a helper, a mirrored axis, then a mirrored uniform 1.4547 on the leaf (mirrors on x: the
# form warpskin.skeleton.decompose_local gives them, so relative rotations stay as written).
JOINTS = [
    ("root", None, (0.0, 0.0, 0.0), 0.0, (1.0, 1.0, 1.0)),
    ("bone", "root", (0.0, 0.5, 0.0), 0.1, (BIG, BIG, BIG)),
    ("helper", "bone", (0.0, 0.4, 0.0), 0.0, (1 / BIG,) * 3),
    ("mirror", "helper", (0.0, 0.5, 0.0), 0.0, (-1.0, 1.0, 1.0)),
    ("tip", "mirror", (0.0, 0.3, 0.0), 0.0, (-BIG, BIG, BIG)),
]
# animated rotations (axis, radians per unit t), applied after the rest rotation
SPIN = {"bone": ((0, 0, 1), 0.7), "helper": ((1, 0, 0), -0.9), "mirror": ((0, 0, 1), 1.1),
        "tip": ((1, 0, 1), 0.8)}


def skeleton() -> Skeleton:
    builder = Skeleton.builder()
    for name, parent, t, angle, s in JOINTS:
        builder.joint(name, parent, translation=t,
                      rotation=Rotation.from_rotvec([0, 0, angle]).as_quat(), scale=s)
    return builder.build()


def skinning(method: str) -> Skinning:
    skel = skeleton()
    tracks = {}
    for name, (axis, rate) in SPIN.items():
        tracks[name] = JointTrack(
            rotation=axis_angle_rotation(axis, lambda t, rate=rate: rate * t),
            relative_rotation=True,
        )
    # the helper's scale keyed at every key with one value, as exporters write it
    tracks["helper"] = JointTrack(
        rotation=tracks["helper"].rotation, relative_rotation=True,
        scale=Keyframes([0.0, 0.5, 1.0], [[1 / BIG] * 3] * 3),
    )
    return Skinning(skel, SkeletonAnimation(skel, tracks), method=method,
                    weight_options={"influences": 3})


def reference_skin_matrices(t: float, scales) -> np.ndarray:
    """``(J, 4, 4)`` world · inverse bind in float64, from :data:`JOINTS` and :data:`SPIN`.

    The world transforms use ``scales``; the bind pose is the rest pose with the exact scales.
    """

    def world(animated: bool, scales) -> np.ndarray:
        out = []
        for k, (name, _, translation, angle, _) in enumerate(JOINTS):
            r = Rotation.from_rotvec([0, 0, angle])
            if animated and name in SPIN:
                axis, rate = SPIN[name]
                axis = np.asarray(axis, float) / np.linalg.norm(axis)
                r = r * Rotation.from_rotvec(axis * rate * t)
            m = np.eye(4)
            m[:3, :3] = r.as_matrix() * np.asarray(scales[k])
            m[:3, 3] = translation
            out.append(m if k == 0 else out[k - 1] @ m)  # a chain: the parent is k − 1
        return np.stack(out)

    bind = world(False, [s for *_, s in JOINTS])
    return world(True, scales) @ np.linalg.inv(bind)


def reference_lbs(points, indices, weights, skin) -> np.ndarray:
    homogeneous = np.c_[points, np.ones(len(points))]
    moved = np.einsum("jab,vb->vja", skin, homogeneous)[..., :3]  # (V, J, 3)
    return np.einsum("vk,vka->va", weights, moved[np.arange(len(points))[:, None], indices])


def test_folds_are_the_products_of_the_exact_over_half_ratios():
    skin = skinning("lbs")
    folds = scale_folds(skin.skeleton, skin.animation)
    r = BIG / HALF_BIG
    r_helper = (1 / BIG) / float(np.float16(1 / BIG))
    order = [skin.skeleton.index(n) for n, *_ in JOINTS]
    np.testing.assert_allclose(folds[order], [1, r, r * r_helper, r * r_helper,
                                              r * r_helper * r], rtol=1e-15)
    fixed = skin.animation.fixed_scales()[order]
    np.testing.assert_array_equal(fixed[1], BIG)
    np.testing.assert_array_equal(fixed[3], [-1, 1, 1])
    # an animated scale is not fixed: it is rounded through float16 and written as it is
    skel = skeleton()
    animated = SkeletonAnimation(skel, {"bone": JointTrack(scale=Keyframes([0, 1], [1.0, BIG]))})
    assert np.isnan(animated.fixed_scales()[skel.index("bone")]).all()
    assert scale_folds(skel, animated)[skel.index("bone")] == 1.0


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_openusd_plays_the_exact_scales(tmp_path, method):
    skin = skinning(method)
    scene = Scene(f"scaled_{method}", timeline=Timeline(FRAMES, 24.0))
    mesh = tube(rings=11, segments=12, radius=0.15, length=1.9)
    scene.add(mesh, skinning=skin, name="tube")
    path = tmp_path / f"scaled_{method}.usdc"
    result = bake_scene(scene, path, device="cpu", format="both")
    assert result.format == "both" and not result.notes
    size = mesh.diagonal
    theirs = usd_skinned_points(path, f"/scaled_{method}/tube")
    ours = baked_points(path, f"/scaled_{method}/tube/baked").astype(np.float64)
    exact = [s for *_, s in JOINTS]
    rounded = [np.float16(s).astype(np.float64) for s in exact]
    order = [skin.skeleton.index(n) for n, *_ in JOINTS]  # reference order → stored order
    indices = np.asarray(skin.weights.joint_indices)
    back = np.argsort(order)  # stored index → reference index
    weights = np.asarray(skin.weights.joint_weights, dtype=np.float64)
    weights = weights / weights.sum(axis=1, keepdims=True)
    assert np.abs(theirs[-1] - theirs[0]).max() > 0.2 * size  # the pose really changes
    for frame in range(FRAMES):
        t = frame / (FRAMES - 1)
        if method == "lbs":  # the source's own skinning, in float64, from the exact scales
            source = reference_lbs(mesh.points, back[indices], weights,
                                   reference_skin_matrices(t, exact))
            error = np.abs(theirs[frame] - source).max()
            assert error <= 1e-5 * size, f"frame {frame}: {error / size:.2e} of the size"
            np.testing.assert_allclose(ours[frame], source, atol=1e-5 * size)
            if frame:  # what the half3 scales alone would play is off by more than 1e-5
                naive = reference_lbs(mesh.points, back[indices], weights,
                                      reference_skin_matrices(t, rounded))
                assert np.abs(naive - source).max() > 1e-5 * size
        error = np.abs(theirs[frame] - ours[frame]).max()  # warpskin's own skinning
        assert error <= 1e-5 * size, f"frame {frame}: {error / size:.2e} of the size"

    stage = Usd.Stage.Open(str(path))
    anim = UsdSkel.Animation(stage.GetPrimAtPath(f"/scaled_{method}/tube/animation"))
    joints = list(anim.GetJointsAttr().Get())
    scales = np.asarray(anim.GetScalesAttr().Get(2), dtype=np.float64)
    bone = joints.index("root/bone")
    np.testing.assert_array_equal(scales[bone], HALF_BIG)  # float16 nearest, rest in folds
    np.testing.assert_array_equal(scales[joints.index("root/bone/helper/mirror")], [-1, 1, 1])
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(f"/scaled_{method}/tube/skeleton"))
    bind = np.array([np.array(m).T for m in skel.GetBindTransformsAttr().Get()])
    np.testing.assert_allclose(bind[bone][:3, :3] * (BIG / HALF_BIG),
                               skin.skeleton.bind_world[bone][:3, :3], rtol=1e-12)


def test_a_gltf_with_3ds_max_scales_plays_its_own_skinning_in_usd(tmp_path):
    """Scale channels keyed with one value (1.4547, its reciprocal, a mirror): the rig written
    by ``--format skel`` matches the glTF spec's skinning (float64, ``gltf_builder``)."""
    from gltf_builder import GltfBuilder, reference_skinned_points

    from warpskin.importers import load_character

    b = GltfBuilder()
    scales = [(1.0, 1.0, 1.0), (BIG,) * 3, (1 / BIG,) * 3, (-1.0, 1.0, 1.0)]
    nodes, parent = [], None
    for k, s in enumerate(scales):
        parent = b.node(f"j{k}", parent=parent, translation=(0, 0 if k == 0 else 0.45, 0),
                        scale=s)
        nodes.append(parent)
    rest = np.eye(4)
    inverse_bind = []
    for k, s in enumerate(scales):
        local = np.diag([*s, 1.0])
        local[1, 3] = 0 if k == 0 else 0.45
        rest = rest @ local
        inverse_bind.append(np.linalg.inv(rest))
    mesh = tube(rings=9, segments=8, radius=0.15, length=1.6)
    heights = mesh.points[:, 1] / 1.6 * 3.0  # a bone per 0.53: blend neighbouring joints
    lo = np.clip(np.floor(heights).astype(int), 0, 2)
    u = np.clip(heights - lo, 0.0, 1.0)
    joints = np.stack([lo, lo + 1, np.zeros_like(lo), np.zeros_like(lo)], axis=1)
    weights = np.stack([1 - u, u, 0 * u, 0 * u], axis=1)
    skin = b.skin(nodes, np.stack(inverse_bind))
    b.node("body", mesh=b.mesh(mesh.points, mesh.faces, joints=[joints], weights=[weights]),
           skin=skin)
    times = np.linspace(0.0, 1.0, 5)
    channels = []
    for k, s in enumerate(scales):
        channels.append((nodes[k], "scale", times, np.tile(s, (5, 1)), "LINEAR"))
        angle = 0.6 * (k + 1) * times
        axis = np.eye(3)[k % 3]
        q = np.concatenate([np.sin(angle / 2)[:, None] * axis, np.cos(angle / 2)[:, None]], 1)
        channels.append((nodes[k], "rotation", times, q, "LINEAR"))
    b.animation(channels, name="wave")
    path = b.write(tmp_path / "max.glb")

    character = load_character(path)
    clip = character.clip()
    folds = scale_folds(character.skeleton, clip.animation)
    assert (folds != 1.0).sum() >= 3  # j1, j2 and j3 below them carry folds
    scene = character.scene(fps=4.0, method="lbs")  # frames at the keys, 0 .. 1 s
    out = tmp_path / "max.usdc"
    bake_scene(scene, out, device="cpu", format="skel")
    stage = Usd.Stage.Open(str(out))
    root = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)][0].GetPath()
    theirs = usd_skinned_points(out, str(root))
    size = mesh.diagonal
    for frame, t in enumerate(times):
        expected = next(iter(reference_skinned_points(path, t).values()))
        error = np.abs(theirs[frame] - expected).max()
        assert error <= 1e-5 * size, f"t = {t}: {error / size:.2e} of the mesh size"
    assert np.abs(theirs[-1] - theirs[0]).max() > 0.1 * size
