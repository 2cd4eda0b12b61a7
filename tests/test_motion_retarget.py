"""Retargeting (warpskin.motion.retarget): CMU onto the shared human, the A → B → A round trip,
T-pose onto A-pose, intermediates, root scale, against numpy float64 references."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_file

from warpskin.importers import load_character
from warpskin.motion import Retargeter, auto_map, character_with_clip, retarget, sample_clip
from warpskin.motion.errors import MotionError
from warpskin.motion.variants import variant
from warpskin.skeleton import Skeleton
from warpskin.transforms import quat_from_axis_angle

LEGS = ("LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot")
ARMS = ("LeftArm", "LeftForeArm", "RightArm", "RightForeArm")


@pytest.fixture(scope="module")
def cmu():
    return load_character(shared_file("rigged", "cmu_01_01.bvh"))


@pytest.fixture(scope="module")
def human():
    with pytest.warns(UserWarning):  # materials are not imported
        return load_character(shared_file("rigged", "bcn_human.glb"))


def b_variant(a):
    """A renamed, legs ×1.3, arms ×0.8, arms lowered 40° (A-pose) copy of ``a``."""
    down = np.radians(40.0)
    return variant(
        a, rename=lambda n: f"rig_{n}", name="B",
        bone_scale={**{j: 1.3 for j in LEGS}, **{j: 0.8 for j in ARMS}},
        rest_rotation={"LeftArm": quat_from_axis_angle((0, 0, 1), -down),
                       "RightArm": quat_from_axis_angle((0, 0, 1), down)})


def cmu_hip_height(cmu) -> float:
    """CMU's hips over its lowest rest joint or End Site (y up)."""
    world = cmu.skeleton.world_transforms(cmu.skeleton.rest_local)
    sites = [world[cmu.skeleton.index(n)] @ np.append(v, 1) for n, v in cmu.end_sites.items()]
    return world[0, 1, 3] - min(world[:, 1, 3].min(), min(s[1] for s in sites))


def reference_world(skeleton: Skeleton, clip, times) -> np.ndarray:
    """``(F, J, 4, 4)`` world transforms: the clip's own sampler and the skeleton's FK."""
    return np.stack([skeleton.world_transforms(clip.animation.sample_local(float(t)))
                     for t in times])


def test_cmu_maps_the_human_major_joints_without_a_map(cmu, human):
    mapped = auto_map(cmu.skeleton, human.skeleton)
    expected = {
        "B_Root_Pelvis_L": "Hips", "B_Spine1": "LowerBack", "B_Spine4": "Spine1",
        "B_Root_Neck_T": "Neck", "B_Neck": "Head",
        "B_Clavicle_Left": "LeftShoulder", "B_Clavicle_Right": "RightShoulder",
        "B_UpperArm_Left": "LeftArm", "B_UpperArm_Right": "RightArm",
        "B_ForeArm_Left": "LeftForeArm", "B_ForeArm_Right": "RightForeArm",
        "B_Hand_Left": "LeftHand", "B_Hand_Right": "RightHand",
        "B_Hip_Left": "LeftUpLeg", "B_Hip_Right": "RightUpLeg",
        "B_Knee_Left": "LeftLeg", "B_Knee_Right": "RightLeg",
        "B_Ankle_Left": "LeftFoot", "B_Ankle_Right": "RightFoot",
        "B_Toe_Left": "LeftToeBase", "B_Toe_Right": "RightToeBase",
    }
    for target, source in expected.items():
        assert mapped.get(target) == source, target
    assert len(set(mapped.values())) == len(mapped)  # one target per source joint


def test_report_says_why(cmu, human):
    report = Retargeter(cmu, human).report()
    assert report["unmapped_source"]["LHipJoint"].startswith("another joint plays the left upleg")
    assert report["unmapped_source"]["LThumb"] == "no naming rule matches"
    assert report["unmapped_target"]["B_Spine2"] == "between mapped joints: shares their rotation"
    assert report["unmapped_target"]["B_Eye_Left"] == "no naming rule matches"
    assert report["unmapped_target"]["B_LowerPelvis"].startswith("a branch between mapped")
    # hip heights: the human's pelvis over its lowest joint; CMU's hips over its lowest End Site
    hp = human.skeleton.bind_positions[:, 1]
    expected = (hp[0] - hp.min()) / cmu_hip_height(cmu)
    assert report["root_scale"] == pytest.approx(expected, rel=1e-6)


def test_cmu_on_the_human_bones_point_like_the_source(cmu, human):
    retargeter = Retargeter(cmu, human)
    clip = retargeter.clip(fps=30, frames=60)
    times = np.arange(0, 60, 7) / 30.0
    src = reference_world(cmu.skeleton, cmu.clips[0], times)[:, :, :3, 3]
    dst = reference_world(human.skeleton, clip, times)[:, :, :3, 3]
    # one-child limb bones: target direction == source direction (float64 rounding)
    bones = [("B_Hip_Left", "B_Knee_Left", "LeftUpLeg", "LeftLeg"),
             ("B_Knee_Right", "B_Ankle_Right", "RightLeg", "RightFoot"),
             ("B_UpperArm_Left", "B_ForeArm_Left", "LeftArm", "LeftForeArm"),
             ("B_ForeArm_Right", "B_Hand_Right", "RightForeArm", "RightHand"),
             ("B_Clavicle_Left", "B_UpperArm_Left", "LeftShoulder", "LeftArm")]
    hs, cs = human.skeleton, cmu.skeleton
    for tj, tk, sj, sk in bones:
        bt = dst[:, hs.index(tk)] - dst[:, hs.index(tj)]
        bs = src[:, cs.index(sk)] - src[:, cs.index(sj)]
        cos = np.einsum("fk,fk->f", bt, bs) / np.linalg.norm(bt, axis=1) / np.linalg.norm(bs,
                                                                                          axis=1)
        assert np.arccos(np.clip(cos, -1, 1)).max() < 1e-6, (tj, tk)
    # the hips travel the source's path from rest, scaled by the root scale
    rest_pelvis = hs.world_transforms(hs.rest_local)[hs.index("B_Root_Pelvis_L"), :3, 3]
    pelvis = dst[:, hs.index("B_Root_Pelvis_L")] - rest_pelvis
    np.testing.assert_allclose(pelvis, retargeter.root_scale * src[:, 0], atol=1e-9)


def test_unmapped_joints_keep_rest_and_intermediates_share(cmu, human):
    retargeter = Retargeter(cmu, human)
    clip = retargeter.clip(fps=30, frames=40)
    hs = human.skeleton
    for name in ("B_Finger1_Left", "B_Jaw", "B_Eye_Right", "B_LowerPelvis"):
        local = clip.animation.sample_local(1.0)[hs.index(name)]
        np.testing.assert_allclose(local, hs.rest_local[hs.index(name)], atol=1e-12)
    # B_Spine2 sits between B_Spine1 and B_Spine3 (one level each): its world change from rest
    # is half-way (slerp 1/2) between theirs
    world = hs.world_transforms(clip.animation.sample_local(0.8))
    rest = hs.world_transforms(hs.rest_local)
    from warpskin.transforms import quat_from_matrix, quat_slerp

    def change(name):
        j = hs.index(name)
        return quat_from_matrix(world[j][:3, :3] @ rest[j][:3, :3].T)

    half = quat_slerp(change("B_Spine1"), change("B_Spine3"), 0.5)
    got = change("B_Spine2")
    assert min(np.abs(got - half).max(), np.abs(got + half).max()) < 1e-9


def test_round_trip_recovers_local_rotations_and_root_path(cmu):
    b = b_variant(cmu)
    to_b = {f"rig_{n}": n for n in cmu.skeleton.names}
    clip_b = retarget(cmu, b, mapping=to_b)
    assert clip_b.animation.skeleton is b.skeleton
    back = retarget(character_with_clip(b, clip_b), cmu, mapping={v: k for k, v in to_b.items()})
    original = sample_clip(cmu.clips[0])
    recovered = sample_clip(back, original.times)
    dot = np.abs(np.einsum("fjk,fjk->fj", original.rotations, recovered.rotations))
    angle = 2 * np.arccos(np.minimum(dot, 1.0))
    assert angle.max() < 1e-6
    height = np.ptp(cmu.skeleton.bind_positions[:, 1])
    path = np.abs(recovered.translations[:, 0] - original.translations[:, 0]).max()
    assert path < 1e-6 * height


def test_t_pose_onto_a_pose_arm_points_like_the_source(cmu):
    b = b_variant(cmu)
    clip_b = retarget(cmu, b, mapping={f"rig_{n}": n for n in cmu.skeleton.names}, fps=30,
                      frames=10)
    # at frame 0 CMU's arms are nearly level; B's lowered rest arm is lifted to match
    src = reference_world(cmu.skeleton, cmu.clips[0], [0.0])[0, :, :3, 3]
    dst = reference_world(b.skeleton, clip_b, [0.0])[0, :, :3, 3]
    s, t = cmu.skeleton, b.skeleton
    bs = src[s.index("LeftForeArm")] - src[s.index("LeftArm")]
    bt = dst[t.index("rig_LeftForeArm")] - dst[t.index("rig_LeftArm")]
    np.testing.assert_allclose(bt / np.linalg.norm(bt), bs / np.linalg.norm(bs), atol=1e-9)
    # and the bone is 0.8 times as long
    assert np.linalg.norm(bt) == pytest.approx(0.8 * np.linalg.norm(bs), rel=1e-12)


def test_up_axis_z_source_plays_on_a_y_up_target(cmu):
    # the same skeleton turned Z-up (rest offsets and motion turned 90° about x)
    b = variant(cmu, rename=lambda n: f"z_{n}", name="zup")
    b.up_axis = "Z"
    turn = quat_from_axis_angle((1, 0, 0), np.pi / 2)
    rest = b.skeleton.rest_local.copy()
    from warpskin.transforms import matrix_from_quat

    m = matrix_from_quat(turn)
    rest[:, :3, 3] = rest[:, :3, 3] @ m.T
    b.skeleton = Skeleton(b.skeleton.names, b.skeleton.parents, rest, single_root=False)
    clip = retarget(cmu, b, mapping={f"z_{n}": n for n in cmu.skeleton.names}, fps=30, frames=20)
    src = reference_world(cmu.skeleton, cmu.clips[0], [0.3])[0, :, :3, 3]
    dst = reference_world(b.skeleton, clip, [0.3])[0, :, :3, 3]
    np.testing.assert_allclose(dst, src @ m.T, atol=1e-9)


def test_bad_maps_are_one_line_errors(cmu, human, tmp_path):
    with pytest.raises(MotionError, match="not in the target skeleton"):
        Retargeter(cmu, human, {"Nope": "Hips"})
    with pytest.raises(MotionError, match="'Nope' .* not in the source"):
        Retargeter(cmu, human, {"B_Neck": "Nope"})
    bad = tmp_path / "map.toml"
    bad.write_text("[joints]\nB_Neck = 3\n")
    with pytest.raises(MotionError, match=r"map.toml: \[joints\] B_Neck must be"):
        Retargeter(cmu, human, bad)
    bad.write_text("joints = [")
    with pytest.raises(MotionError, match="not valid TOML"):
        Retargeter(cmu, human, bad)
    with pytest.raises(MotionError, match="no joint of"):
        Retargeter(cmu, human, {n: "" for n in auto_map(cmu.skeleton, human.skeleton)})


def test_toml_map_overrides(cmu, human, tmp_path):
    path = tmp_path / "map.toml"
    path.write_text('[joints]\nB_Spine2 = "Spine"\nB_Spine3 = ""\nB_Jaw = "Neck1"\n')
    report = Retargeter(cmu, human, path).report()
    assert report["mapped"]["B_Spine2"] == "Spine"
    assert report["mapped"]["B_Jaw"] == "Neck1"
    assert "B_Root_Neck_H" not in report["mapped"]  # Neck1 went to the jaw
    assert report["unmapped_target"]["B_Spine3"] in ("unmapped by the map file",
                                                      "between mapped joints: shares their "
                                                      "rotation")


def test_hips_below_a_ground_root_carry_the_root_motion(cmu):
    from test_motion_mapping import humanoid

    from warpskin.character import Character

    body = humanoid("unreal")
    names = ["root", *body.names]
    parents = [None] + [body.names[p] if p >= 0 else "root" for p in body.parents]
    rest = np.concatenate([np.eye(4)[None], body.rest_local])
    rest[0, :3, 3] = (0.3, 0.0, -0.2)  # the ground root off the origin
    target = Character("unreal", Skeleton(names, parents, rest))
    r = Retargeter(cmu, target)
    assert r.hips == ("pelvis", "Hips") and "root" in r.mapping.unmapped_target
    clip = r.clip(fps=30, frames=30)
    times = np.arange(0, 30, 6) / 30.0
    dst = reference_world(target.skeleton, clip, times)
    src = reference_world(cmu.skeleton, cmu.clips[0], times)
    rest_world = target.skeleton.world_transforms(target.skeleton.rest_local)
    pelvis = target.skeleton.index("pelvis")
    expected = rest_world[pelvis, :3, 3] + r.root_scale * src[:, 0, :3, 3]  # CMU rest hips: 0
    np.testing.assert_allclose(dst[:, pelvis, :3, 3], expected, atol=1e-9)
    np.testing.assert_allclose(dst[:, 0], np.broadcast_to(rest_world[0], dst[:, 0].shape),
                               atol=1e-12)  # the unmapped root keeps its rest
    # hip height: the pelvis (y = 1) over the balls of the feet (y = 0), against CMU's
    assert r.root_scale == pytest.approx(1.0 / cmu_hip_height(cmu), rel=1e-12)


def test_retargeting_onto_itself_is_the_identity(cmu):
    r = Retargeter(cmu, cmu)
    # auto_map: the 23 role joints, then the fingers and thumbs by their own names
    assert r.root_scale == 1.0 and r.mapping.mapped == {n: n for n in cmu.skeleton.names}
    full = retarget(cmu, cmu, mapping={n: n for n in cmu.skeleton.names}, fps=30, frames=40)
    times = np.arange(40) / 30.0
    want = reference_world(cmu.skeleton, cmu.clips[0], times)
    got = reference_world(cmu.skeleton, full, times)
    np.testing.assert_allclose(got, want, atol=1e-9)
