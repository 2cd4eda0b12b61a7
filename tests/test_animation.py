"""Joint tracks: slerped rotation keys, linear keys, procedural tracks, sampling for USD."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from warpskin.animation import JointTrack, RotationKeys, SkeletonAnimation, axis_angle_rotation
from warpskin.errors import SkeletonError
from warpskin.params import Keyframes
from warpskin.skeleton import Skeleton
from warpskin.timeline import Timeline


def quat_z(angle):
    return np.array([0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)])


def same_rotation(a, b, tol=1e-12):
    return abs(abs(float(np.dot(a, b))) - 1.0) < tol


@pytest.fixture
def skel():
    return (
        Skeleton.builder()
        .joint("root", translation=(0, 1, 0))
        .joint("arm", "root", translation=(0.5, 0, 0), rotation=quat_z(0.2), scale=2.0)
        .joint("hand", "arm", translation=(0.3, 0, 0))
        .build()
    )


def test_rotation_keys_slerp_at_constant_angular_speed():
    keys = RotationKeys([0.0, 1.0], [quat_z(0.0), quat_z(2.0)])
    for u in (0.0, 0.25, 0.5, 0.9, 1.0):
        assert same_rotation(keys(u), quat_z(2.0 * u))
    assert same_rotation(keys(-1.0), quat_z(0.0))
    assert same_rotation(keys(5.0), quat_z(2.0))


def test_rotation_keys_take_the_short_arc():
    keys = RotationKeys([0.0, 1.0], [quat_z(0.0), -quat_z(1.0)])  # -q is the same rotation
    assert same_rotation(keys(0.5), quat_z(0.5))


def test_rotation_keys_three_keys_pick_the_right_interval():
    keys = RotationKeys([0.0, 0.5, 1.0], [quat_z(0.0), quat_z(1.0), quat_z(0.0)])
    assert same_rotation(keys(0.75), quat_z(0.5))


def test_missing_components_keep_rest_and_keys_interpolate(skel):
    anim = SkeletonAnimation(
        skel,
        {
            "arm": JointTrack(translation=Keyframes([0, 1], [[0, 0, 0], [1, 2, 3]])),
            "hand": JointTrack(rotation=RotationKeys([0, 1], [quat_z(0), quat_z(1.0)])),
        },
    )
    local = anim.sample_local(0.5)
    np.testing.assert_array_equal(local[skel.index("root")], skel.rest_local[skel.index("root")])
    arm = local[skel.index("arm")]
    np.testing.assert_allclose(arm[:3, 3], [0.5, 1.0, 1.5])
    expected_linear = Rotation.from_rotvec([0, 0, 0.2]).as_matrix() * 2.0  # rest rotation, scale
    np.testing.assert_allclose(arm[:3, :3], expected_linear, atol=1e-12)
    hand = local[skel.index("hand")]
    np.testing.assert_allclose(
        hand[:3, :3], Rotation.from_rotvec([0, 0, 0.5]).as_matrix(), atol=1e-12
    )
    np.testing.assert_allclose(hand[:3, 3], [0.3, 0, 0])


def test_procedural_matrix_and_trs_tracks(skel):
    def matrix(t):
        m = np.eye(4)
        m[:3, 3] = [t, 0, 0]
        return m

    anim = SkeletonAnimation(
        skel,
        {
            "root": JointTrack(matrix=matrix),
            "hand": JointTrack(matrix=lambda t: ((0, t, 0), quat_z(t), 1.5)),
        },
    )
    local = anim.sample_local(0.25)
    np.testing.assert_array_equal(local[0], matrix(0.25))
    hand = local[skel.index("hand")]
    np.testing.assert_allclose(hand[:3, :3], Rotation.from_rotvec([0, 0, 0.25]).as_matrix() * 1.5)
    np.testing.assert_allclose(hand[:3, 3], [0, 0.25, 0])


def test_relative_rotation_composes_after_rest(skel):
    anim = SkeletonAnimation(
        skel, {"arm": JointTrack(rotation=quat_z(0.3), relative_rotation=True)}
    )
    arm = anim.sample_local(0.0)[skel.index("arm")]
    np.testing.assert_allclose(
        arm[:3, :3], Rotation.from_rotvec([0, 0, 0.5]).as_matrix() * 2, atol=1e-12
    )


def test_time_units_seconds_and_normalized(skel):
    timeline = Timeline(frame_count=49, fps=24.0)
    time = timeline.at(24)  # 1 s, t = 0.5
    track = {"hand": JointTrack(rotation=axis_angle_rotation((0, 0, 1), lambda x: x))}
    by_t = SkeletonAnimation(skel, track).sample_local(time)[2]
    by_s = SkeletonAnimation(skel, track, time_unit="seconds").sample_local(time)[2]
    np.testing.assert_allclose(
        by_t[:3, :3], Rotation.from_rotvec([0, 0, 0.5]).as_matrix(), atol=1e-12
    )
    np.testing.assert_allclose(
        by_s[:3, :3], Rotation.from_rotvec([0, 0, 1.0]).as_matrix(), atol=1e-12
    )


def test_sample_trs_recomposes_to_sample_local(skel, rng):
    anim = SkeletonAnimation(
        skel,
        {
            "root": JointTrack(rotation=axis_angle_rotation((1, 1, 0), lambda t: 3 * t)),
            "arm": JointTrack(scale=Keyframes([0, 1], [[1, 1, 1], [2, 0.5, 1]])),
        },
    )
    for t in rng.uniform(0, 1, 5):
        tr, rot, sc = anim.sample_trs(t)
        local = anim.sample_local(t)
        for j in range(skel.joint_count):
            m = np.eye(4)
            m[:3, :3] = Rotation.from_quat(rot[j]).as_matrix() * sc[j]
            m[:3, 3] = tr[j]
            np.testing.assert_allclose(m, local[j], atol=1e-12)


def test_sample_timeline_keeps_quaternions_continuous(skel):
    anim = SkeletonAnimation(
        skel, {"hand": JointTrack(rotation=axis_angle_rotation((0, 0, 1), lambda t: 4 * np.pi * t))}
    )
    frames = anim.sample_timeline(Timeline(frame_count=33))
    rot = frames["rotations"][:, 2]
    assert frames["translations"].shape == (33, 3, 3)
    assert frames["local"].shape == (33, 3, 4, 4)
    assert (np.einsum("fk,fk->f", rot[1:], rot[:-1]) > 0).all()


def test_out_buffer_is_filled_in_place(skel):
    out = np.zeros((3, 4, 4), dtype=np.float32)
    result = SkeletonAnimation(skel).sample_local(0.0, out=out)
    assert result is out
    np.testing.assert_allclose(out, skel.rest_local, atol=1e-7)


def test_animation_errors(skel):
    with pytest.raises(SkeletonError, match="no joint named 'tail'"):
        SkeletonAnimation(skel, {"tail": JointTrack(rotation=quat_z(1))})
    with pytest.raises(SkeletonError, match="time_unit"):
        SkeletonAnimation(skel, time_unit="frames")
    with pytest.raises(SkeletonError, match="either matrix or components"):
        JointTrack(matrix=lambda t: np.eye(4), rotation=quat_z(1))
    with pytest.raises(SkeletonError, match="increase"):
        RotationKeys([0, 0], [quat_z(0), quat_z(1)])
    with pytest.raises(SkeletonError, match="non-zero"):
        RotationKeys([0], [[0, 0, 0, 0]])
    bad = SkeletonAnimation(skel, {"arm": JointTrack(matrix=lambda t: np.eye(3))})
    with pytest.raises(SkeletonError, match="joint 'arm': procedural track must return"):
        bad.sample_local(0.0)
    with pytest.raises(SkeletonError, match="out must have shape"):
        SkeletonAnimation(skel).sample_local(0.0, out=np.zeros((2, 4, 4)))
