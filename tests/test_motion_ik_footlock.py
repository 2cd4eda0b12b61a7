"""Foot locking: contact detection, pins, sliding before/after, and crowds in one launch."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_file
from motion_rigs import legs_skeleton, points_near_bones

from warpskin.animation import JointTrack, SkeletonAnimation
from warpskin.crowd import Crowd, CrowdClip, CrowdInstance, CrowdRig
from warpskin.errors import SkeletonError
from warpskin.mesh import Mesh
from warpskin.motion.errors import MotionError
from warpskin.motion.footlock import (
    CrowdFootLock,
    detect_contacts,
    find_feet,
    foot_sliding,
    lock_feet,
    pin_targets,
)
from warpskin.motion.ik import IKError, TwoBoneChain
from warpskin.transforms import axis_angle_matrix4, quat_from_axis_angle, translation_matrix


def _stepping_world(skel, frames=40):
    """World transforms where the left ankle rests (0–9), lifts and moves (10–19), rests
    again (20–39) one step ahead; the right ankle never moves."""
    world = np.repeat(skel.bind_world[None], frames, axis=0).copy()
    ankle = skel.index("ankle_l")
    start = world[0, ankle, :3, 3].copy()
    for f in range(frames):
        if f < 10:
            offset = np.zeros(3)
        elif f < 20:
            u = (f - 9) / 11
            offset = np.array([0.0, 0.2 * np.sin(np.pi * u), 0.4 * u])
        else:
            offset = np.array([0.0, 0.0, 0.4])
        world[f, ankle, :3, 3] = start + offset
    return world


def test_find_feet_by_name():
    skel = legs_skeleton()
    assert find_feet(skel) == ["ankle_l", "ankle_r"]
    bare = legs_skeleton().__class__.from_positions(["a", "b"], [None, "a"], [[0, 0, 0], [0, 1, 0]])
    with pytest.raises(IKError, match="no foot joint"):
        find_feet(bare)


def test_contacts_are_the_low_and_slow_frames():
    skel = legs_skeleton()
    contacts = detect_contacts(skel, _stepping_world(skel), fps=24.0)
    left = contacts.contact[:, 0]
    assert left[:9].all() and left[21:].all()
    assert not left[11:19].any()
    assert contacts.contact[:, 1].all()
    assert contacts.intervals(1) == [(0, 40)]
    # joint positions (F, J, 3) instead of transforms: the same contacts (the retarget measures)
    world = _stepping_world(skel)
    same = detect_contacts(skel, world[..., :3, 3], fps=24.0)
    np.testing.assert_array_equal(same.contact, contacts.contact)
    np.testing.assert_array_equal(same.positions, contacts.positions)
    with pytest.raises(MotionError, match="up_axis must be"):
        detect_contacts(skel, world, fps=24.0, up_axis="W")


def test_ik_errors_are_motion_and_skeleton_errors():
    assert issubclass(IKError, MotionError) and issubclass(IKError, SkeletonError)


def test_sliding_is_the_horizontal_travel_during_contacts():
    skel = legs_skeleton()
    world = _stepping_world(skel)
    contacts = detect_contacts(skel, world, fps=24.0)
    assert foot_sliding(contacts) == pytest.approx([0.0, 0.0], abs=1e-12)
    moved = contacts.positions.copy()
    moved[:, 1, 0] += np.linspace(0.0, 0.3, len(moved))  # right foot drifts 0.3 m along x
    moved[:, 1, 1] += np.linspace(0.0, 5.0, len(moved))  # height does not count
    assert foot_sliding(contacts, moved)[1] == pytest.approx(0.3 / contacts.leg_length[1])


def test_pins_are_the_contacts_mean_positions_with_ramps():
    skel = legs_skeleton()
    contacts = detect_contacts(skel, _stepping_world(skel), fps=24.0)
    targets, weights = pin_targets(contacts, blend_frames=2)
    (a, b), (c, d) = contacts.intervals(0)
    np.testing.assert_array_equal(weights[a:b, 0], 1.0)
    pin = contacts.positions[a:b, 0].mean(axis=0)
    np.testing.assert_allclose(targets[a:b, 0], np.broadcast_to(pin, (b - a, 3)))
    np.testing.assert_allclose(targets[b:b + 2, 0], np.broadcast_to(pin, (2, 3)))
    np.testing.assert_allclose(weights[b:b + 2, 0], [2 / 3, 1 / 3])
    np.testing.assert_allclose(weights[c - 2:c, 0], [1 / 3, 2 / 3])
    assert (weights[b + 2:c - 2, 0] == 0).all()


def test_locking_the_cmu_walk_removes_the_sliding():
    from warpskin.importers import load_character

    walk = load_character(shared_file("rigged", "cmu_01_01.bvh"))
    result = lock_feet(walk, frames=600, device="cpu")
    contacts = result.contacts
    assert contacts.feet == ["LeftFoot", "RightFoot"]
    assert all(len(contacts.intervals(k)) >= 3 for k in range(2))
    assert (result.sliding_before > 0.1).all()
    assert (result.sliding_after < 0.01 * result.sliding_before).all()
    assert (result.pin_error < 1e-4 * contacts.leg_length).all()
    # only the legs changed
    skel = walk.skeleton
    legs = {j for c in contacts.chains for j in c.joints}
    others = [j for j in range(skel.joint_count) if j not in legs]
    original = np.stack([walk.clips[0].animation.sample_local(t) for t in result.times[:50]])
    np.testing.assert_allclose(result.local[:50, others], original[:, others], atol=2e-5)
    clip = result.clip(skel, "locked")
    np.testing.assert_allclose(clip.animation.sample_local(float(result.times[7])),
                               result.local[7], rtol=1e-6, atol=2e-6)  # float32 rounding


def test_locking_cmu_retargeted_onto_the_human_removes_the_sliding():
    """Issue 19 item 3: CMU 01_01 on the shared human, feet locked (120 frames: the first
    second, the feet shuffling)."""
    import warnings

    from warpskin.importers import load_character
    from warpskin.motion import retarget

    cmu = load_character(shared_file("rigged", "cmu_01_01.bvh"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the human's materials are not imported
        human = load_character(shared_file("rigged", "bcn_human.glb"))
    clip = retarget(cmu, human, frames=120)
    result = lock_feet(human, clip, device="cpu")
    contacts = result.contacts
    assert contacts.feet == ["B_Ankle_Left", "B_Ankle_Right"]
    assert result.local.shape[0] == 120
    assert (contacts.contact.sum(axis=0) >= 60).all()  # planted over half the slice
    assert (result.sliding_before > 0.02).all()  # measured 0.050, 0.053 leg lengths
    assert (result.sliding_after < 0.01 * result.sliding_before).all()  # measured 3.7e-5
    assert (result.pin_error < 1e-4 * contacts.leg_length).all()
    # the locked clip is a clip of the human: the feet stay on their pins when it is replayed
    locked = result.clip(human.skeleton, "locked")
    assert locked.animation.skeleton is human.skeleton
    ankle = human.skeleton.index("B_Ankle_Left")
    f = int(np.flatnonzero(contacts.contact[:, 0])[10])
    replayed = human.skeleton.world_transforms(locked.animation.sample_local(
        float(result.times[f])))[ankle, :3, 3]
    np.testing.assert_allclose(replayed, result.positions_after[f, 0], atol=1e-5)


def _bobbing_crowd(instances):
    """The legs rig, knees bent, its pelvis bobbing 2 cm at 1 Hz: both feet planted."""
    skel = legs_skeleton()
    rest = skel.rest_local[0, :3, 3]
    bent = JointTrack(rotation=quat_from_axis_angle((1.0, 0.0, 0.0), -0.8))
    tracks = {"pelvis": JointTrack(translation=lambda t: rest + [0.0, 0.02 * np.sin(
        2 * np.pi * t), 0.0]), "knee_l": bent, "knee_r": bent}
    clip = CrowdClip("bob", SkeletonAnimation(skel, tracks, time_unit="seconds"), 1.0,
                     samples=25)
    rng = np.random.default_rng(3)
    points, weights = points_near_bones(skel, rng, 30, influences=2)
    faces = np.arange(30, dtype=np.int32).reshape(10, 3)
    rig = CrowdRig("legs", skel, [(Mesh(points, faces, name="legs"), weights)], clips=[clip])
    return skel, Crowd("walkers", [rig], instances)


def test_crowd_foot_lock_pins_every_instance_in_one_launch(device):
    roots = [np.eye(4), translation_matrix((2.0, 0.0, 1.0)), translation_matrix((-1.0, 0.5, 0))]
    skel, crowd = _bobbing_crowd([CrowdInstance("legs", "bob", offset=0.25 * k, transform=m)
                                  for k, m in enumerate(roots)])
    model = crowd.finalize(device)
    lock = CrowdFootLock(model)
    feet = [skel.index("ankle_l"), skel.index("ankle_r")]
    mean = None
    for seconds in (0.0, 1.0 / 24.0, 0.5, 0.75):  # 0.5, 0.75: exact table samples
        model.pose(seconds)
        before = model.joint_world.numpy().reshape(3, -1, 4, 4)
        local_before = model.joint_local.numpy().reshape(3, -1, 4, 4)
        lock.lock(seconds)
        after = model.joint_world.numpy().reshape(3, -1, 4, 4)
        pinned = after[:, feet][..., :3, 3] - np.stack([m[:3, 3] for m in roots])[:, None]
        mean = pinned[0] if mean is None else mean
        np.testing.assert_allclose(pinned, np.broadcast_to(mean, pinned.shape), atol=2e-5)
        bob = before[:, feet][..., 1, 3] - np.stack([m[1, 3] for m in roots])[:, None]
        assert np.ptp(bob) > 0.01 or seconds == 0.0  # the unlocked feet do bob
        # the joints the lock solves: each foot's parent and grandparent (on the left leg the
        # twist joint, not hip_l: TwoBoneChain.from_end), the knee and the ankle
        legs = {j for foot in ("ankle_l", "ankle_r")
                for j in TwoBoneChain.from_end(skel, foot).joints}
        assert skel.index("twist_l") in legs and skel.index("hip_l") not in legs
        untouched = [j for j in range(skel.joint_count) if j not in legs]
        np.testing.assert_array_equal(model.joint_local.numpy().reshape(3, -1, 4, 4)[
            :, untouched], local_before[:, untouched])
    lock.step(0.3)  # pose, lock, skin
    assert np.isfinite(model.all_points()).all()


def test_two_bone_ik_on_a_crowd_solves_every_instance_in_one_launch(device):
    from warpskin.motion.ik import TwoBoneChain, TwoBoneIK, two_bone_ik_reference

    roots = [np.eye(4), translation_matrix((2.0, 0.0, 1.0)),
             translation_matrix((-1.0, 0.5, 0)) @ axis_angle_matrix4((0.0, 1.0, 0.0), 0.7)]
    skel, crowd = _bobbing_crowd([CrowdInstance("legs", "bob", offset=0.3 * k, transform=m)
                                  for k, m in enumerate(roots)])
    model = crowd.finalize(device)
    chains = [TwoBoneChain.from_joints(skel, "hip_l", "knee_l", "ankle_l"),
              TwoBoneChain.from_end(skel, "ankle_r")]
    ik = TwoBoneIK(skel, chains, joint_start=model.joint_start[:-1], device=device)
    model.pose(0.4)
    local = model.joint_local.numpy().reshape(3, -1, 4, 4).astype(np.float64)
    world = model.joint_world.numpy().reshape(3, -1, 4, 4)
    offsets = np.array([[0.05, 0.08, 0.1], [-0.06, 0.1, 0.05]])
    targets = np.stack([[world[i, c.end, :3, 3] + offsets[k] for k, c in enumerate(chains)]
                        for i in range(3)])
    ik.targets.assign(targets.reshape(-1, 3).astype(np.float32))
    ik.apply(model.joint_world, model.joint_local)
    model.update_world()
    after = model.joint_world.numpy().reshape(3, -1, 4, 4)
    solved = model.joint_local.numpy().reshape(3, -1, 4, 4)
    for i, root in enumerate(roots):
        expected = local[i]
        inverse = np.linalg.inv(root)
        for k, c in enumerate(chains):
            np.testing.assert_allclose(after[i, c.end, :3, 3], targets[i, k], atol=2e-5)
            skeleton_target = inverse[:3, :3] @ targets[i, k] + inverse[:3, 3]
            expected = two_bone_ik_reference(skel, expected, c, skeleton_target)
        np.testing.assert_allclose(solved[i], expected, atol=5e-5)


def test_crowd_legs_must_hang_below_the_root():
    from warpskin.skeleton import Skeleton

    skel = Skeleton.from_positions(
        ["hips", "knee_l", "ankle_l", "knee_r", "ankle_r"], [None, "hips", "knee_l", "hips",
                                                           "knee_r"],
        [[0, 1, 0], [0.1, 0.5, 0], [0.1, 0, 0], [-0.1, 0.5, 0], [-0.1, 0, 0]])
    clip = CrowdClip("still", SkeletonAnimation(skel, time_unit="seconds"), 1.0)
    points = np.array([[0.1, 0.2, 0.0], [0.1, 0.3, 0.1], [0.2, 0.2, 0.0]])
    from warpskin.weights import SkinWeights

    weights = SkinWeights(np.array([[2], [2], [1]], np.int32), np.ones((3, 1), np.float32))
    rig = CrowdRig("short", skel, [(Mesh(points, np.array([[0, 1, 2]], np.int32)), weights)],
                   clips=[clip])
    model = Crowd("c", [rig], [CrowdInstance("short", "still")]).finalize("cpu")
    with pytest.raises(IKError, match="root joint"):
        CrowdFootLock(model)


def test_sample_poses_matches_the_host_sampling(device):
    from warpskin.importers import load_character
    from warpskin.motion.footlock import sample_poses

    with pytest.warns(UserWarning):
        human = load_character(shared_file("rigged", "bcn_human.glb"))  # glTF: baked joints
    walk = load_character(shared_file("rigged", "cmu_01_01.bvh"))  # BVH: compiled keys
    for character in (human, walk):
        clip = character.clips[0]
        timeline = clip.timeline(frames=12)
        poses = sample_poses(clip.animation, timeline, device)
        expected = np.stack([clip.animation.sample_local(ft.seconds) for ft in timeline])
        scale = np.abs(expected).max()
        np.testing.assert_allclose(poses.local_numpy(), expected, atol=2e-6 * scale)
