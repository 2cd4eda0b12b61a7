"""Clips sampled at many times at once (warpskin.motion.sampling) against the animation's own
per-frame sampler and the skeleton's FK (float64)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_file

from warpskin.animation import JointTrack, RotationKeys, SkeletonAnimation, axis_angle_rotation
from warpskin.character import Clip
from warpskin.importers import load_character
from warpskin.motion import clip_from_samples, sample_clip, world_poses
from warpskin.motion.errors import MotionError
from warpskin.motion.joints import is_ancestor, up_index, up_vector
from warpskin.motion.quats import (
    perpendicular,
    qangle,
    qmul,
    qrotate,
    quat_exp,
    quat_log,
    rotation_between,
)
from warpskin.params import Keyframes
from warpskin.rigs import make_pig_rig
from warpskin.transforms import axis_angle_matrix, matrix_from_quat, quat_multiply


def per_frame(clip, times):
    t, r, s = zip(*(clip.animation.sample_trs(float(x)) for x in times), strict=True)
    return np.array(t), np.array(r), np.array(s)


def assert_same_pose(samples, reference, tol=1e-12):
    t, r, _ = reference
    np.testing.assert_allclose(samples.translations, t, atol=tol)
    d = np.minimum(np.abs(samples.rotations - r).max(-1), np.abs(samples.rotations + r).max(-1))
    assert d.max() <= tol


def test_keyed_clips_match_the_per_frame_sampler(rng):
    cmu = load_character(shared_file("rigged", "cmu_01_01.bvh"))
    clip = cmu.clips[0]
    times = np.sort(np.concatenate([rng.uniform(-1, clip.duration + 1, 40), [0.0, 1 / 120]]))
    assert_same_pose(sample_clip(clip, times), per_frame(clip, times))
    with pytest.warns(UserWarning):
        human = load_character(shared_file("rigged", "bcn_human.glb"))
    clip = human.clips[0]
    times = rng.uniform(0, clip.duration, 25)
    assert_same_pose(sample_clip(clip, times), per_frame(clip, times))


def test_functions_axis_angles_and_relative_rotations():
    skeleton, animation = make_pig_rig()  # axis-angle tracks of Python functions: per frame
    clip = Clip("trot", animation, 1.0)
    times = np.linspace(0, 1, 9)
    assert_same_pose(sample_clip(clip, times), per_frame(clip, times))
    rest = skeleton.rest_trs()[1]
    q = np.array([[0, 0, 0, 1.0], [0.0, np.sin(0.4), 0.0, np.cos(0.4)]])
    tracks = {"head": JointTrack(rotation=RotationKeys([0.0, 1.0], q), relative_rotation=True),
              "spine": JointTrack(rotation=axis_angle_rotation((1, 0, 0), Keyframes([0, 1],
                                                                                    [0, 0.5]))),
              "body": JointTrack(translation=Keyframes([0.0, 1.0], [[0, 0, 0], [1, 2, 3.0]]))}
    keyed = Clip("k", SkeletonAnimation(skeleton, tracks, time_unit="seconds"), 1.0)
    got = sample_clip(keyed, times)
    assert_same_pose(got, per_frame(keyed, times))
    head = skeleton.index("head")
    want = quat_multiply(rest[head], q[1])
    assert np.abs(np.abs(got.rotations[-1, head] @ want) - 1) < 1e-12


def test_world_poses_and_keyed_round_trip():
    cmu = load_character(shared_file("rigged", "cmu_01_01.bvh"))
    skel = cmu.skeleton
    samples = sample_clip(cmu.clips[0], fps=30, frames=15)
    rot, pos = world_poses(skel, samples.rotations, samples.translations)
    for f in (0, 7, 14):
        world = skel.world_transforms(cmu.clips[0].animation.sample_local(samples.times[f]))
        np.testing.assert_allclose(pos[f], world[:, :3, 3], atol=1e-9)
        for j in range(skel.joint_count):
            np.testing.assert_allclose(matrix_from_quat(rot[f, j]), world[j, :3, :3], atol=1e-12)
    again = clip_from_samples("copy", samples)
    assert again.duration == pytest.approx(14 / 30) and again.frame_rate == pytest.approx(30)
    assert_same_pose(sample_clip(again, samples.times), (samples.translations,
                                                         samples.rotations, None))


def test_batched_quaternions_match_the_host_helpers(rng):
    a = rng.normal(size=(6, 4))
    b = rng.normal(size=(6, 4))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    got = qmul(a, b)
    for k in range(6):
        np.testing.assert_allclose(got[k], quat_multiply(a[k], b[k]), atol=1e-15)
        v = rng.normal(size=3)
        np.testing.assert_allclose(qrotate(a[k], v), matrix_from_quat(a[k]) @ v, atol=1e-14)
    assert qangle(a, a).max() < 1e-7
    u, v = rng.normal(size=3), rng.normal(size=3)
    q = rotation_between(u, v)
    np.testing.assert_allclose(qrotate(q, u / np.linalg.norm(u)), v / np.linalg.norm(v),
                               atol=1e-14)
    inv = rotation_between(v, u)
    np.testing.assert_allclose(qmul(q, inv) * np.sign(qmul(q, inv)[3]), [0, 0, 0, 1],
                               atol=1e-15)
    half = rotation_between((1.0, 0, 0), (-1.0, 0, 0))
    np.testing.assert_allclose(qrotate(half, (1.0, 0, 0)), (-1, 0, 0), atol=1e-15)
    for u in ((1.0, 0, 0), (0, 0, 2.0), (0.3, -0.2, 0.9)):
        n = perpendicular(np.array(u))
        assert abs(np.dot(n, u)) < 1e-15 and abs(np.linalg.norm(n) - 1.0) < 1e-15
        half = rotation_between(u, -np.array(u))
        np.testing.assert_allclose(qrotate(half, u), -np.array(u), atol=1e-15)
    v = rng.normal(size=(5, 3))
    v *= 3.0 * rng.uniform(0.0, 1.0, (5, 1)) / np.linalg.norm(v, axis=1, keepdims=True)  # < π
    np.testing.assert_allclose(quat_log(quat_exp(v)), v, atol=1e-14)
    small = np.array([[0.1, -0.2, 0.3], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(quat_log(quat_exp(small)), small, atol=1e-15)
    np.testing.assert_allclose(matrix_from_quat(quat_exp(small[0])), axis_angle_matrix(
        small[0] / np.linalg.norm(small[0]), np.linalg.norm(small[0])), atol=1e-15)


def test_ancestry_and_up_axes():
    parents = np.array([-1, 0, 1, 0])
    assert is_ancestor(parents, 0, 2) and is_ancestor(parents, 1, 2)
    assert not is_ancestor(parents, 2, 0) and not is_ancestor(parents, 3, 2)
    assert not is_ancestor(parents, 2, 2)  # strict
    assert up_index("z") == 2
    np.testing.assert_array_equal(up_vector("Y"), (0.0, 1.0, 0.0))
    with pytest.raises(MotionError, match="'W'"):
        up_vector("W")
