"""Sampling many frames at once: the bits of frame-by-frame sampling, for a fraction of the cost.

``SkeletonAnimation.sample_trs_many`` (keyed and constant tracks vectorized over the frames),
``Skeleton.world_transforms`` of ``(F, J, 4, 4)``, ``JointSampler.sample_many`` (signs and
folded scales) and the skeleton-only writer built on them (``warpskin.usd.skel_only``).
"""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd, UsdSkel

from warpskin.animation import JointTrack, RotationKeys, SkeletonAnimation, axis_angle_rotation
from warpskin.errors import SkeletonError
from warpskin.params import Keyframes
from warpskin.skeleton import Skeleton
from warpskin.timeline import Timeline
from warpskin.usd.skel import JointSampler


def unit_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1)[:, None]


def skeleton():
    return (Skeleton.builder()
            .joint("root", translation=(0, 1, 0))
            .joint("spine", "root", translation=(0, 0.5, 0), scale=1.5)
            .joint("arm", "spine", translation=(0.5, 0, 0), rotation=(0, 0, 0.3, 0.954), scale=2.0)
            .joint("hand", "arm", translation=(0.3, 0, 0))
            .joint("finger", "hand", translation=(0.1, 0, 0))
            .joint("still", "root", translation=(-0.4, 0, 0))
            .build())


def keyed_animation(skel, rng, *, procedural=False):
    """Every kind of vectorized track (and optionally a Python function among them)."""
    times = np.sort(rng.uniform(0.0, 1.0, 9))
    tracks = {
        "root": JointTrack(translation=Keyframes(times, rng.normal(size=(9, 3))),
                           rotation=RotationKeys(times, unit_quats(rng, 9))),
        "spine": JointTrack(rotation=RotationKeys(times[:4], unit_quats(rng, 4)),
                            scale=Keyframes(times[:3], rng.uniform(0.5, 2.0, (3, 3))),
                            relative_rotation=True),
        "arm": JointTrack(rotation=axis_angle_rotation((1, 2, 3), Keyframes(times, rng.normal(
            size=9)))),
        "hand": JointTrack(translation=(0.2, 0.1, 0.0), relative_rotation=True),
        "finger": JointTrack(scale=Keyframes([0.5], [[3.0, 3.0, 3.0]])),  # a single key
    }
    if procedural:
        tracks["hand"] = JointTrack(rotation=lambda t: (np.sin(t), 0.0, 0.0, np.cos(t)))
    return SkeletonAnimation(skel, tracks)


def sample_times(rng):
    """Before the first key, at keys, between them, after the last (and repeated)."""
    return np.concatenate([[-0.5, 0.0, 1.0, 1.5, 0.25, 0.25], rng.uniform(-0.1, 1.1, 200)])


@pytest.mark.parametrize("procedural", [False, True])
def test_many_frames_give_the_bits_of_one_frame_at_a_time(procedural):
    rng = np.random.default_rng(3)
    skel = skeleton()
    animation = keyed_animation(skel, rng, procedural=procedural)
    times = sample_times(rng)
    many = animation.sample_trs_many(times)
    single = [animation.sample_trs(float(t)) for t in times]
    for k, name in enumerate(("translations", "rotations", "scales")):
        expected = np.stack([values[k] for values in single])
        assert many[k].shape == expected.shape, name
        assert np.array_equal(many[k], expected), name
    local = animation.local_matrices(*many)
    expected_local = np.stack([animation.sample_local(float(t)) for t in times])
    np.testing.assert_allclose(local, expected_local, rtol=0, atol=1e-15)
    if not procedural:  # the same products: the same bits
        assert np.array_equal(local, expected_local)


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_many_frames_refuse_what_one_frame_refuses():
    skel = skeleton()
    huge = Keyframes([0.0, 1.0], [[1e308, 0, 0], [-1e308, 0, 0]])  # b - a overflows
    animation = SkeletonAnimation(skel, {"arm": JointTrack(translation=huge)})
    with pytest.raises(SkeletonError) as one:
        animation.sample_trs(0.25)
    with pytest.raises(SkeletonError) as many:
        animation.sample_trs_many([0.25, 0.5])
    assert str(many.value) == str(one.value)
    assert "'arm'" in str(many.value)


def test_world_transforms_of_many_frames_match_frame_by_frame():
    rng = np.random.default_rng(4)
    skel = skeleton()
    animation = keyed_animation(skel, rng)
    local = animation.local_matrices(*animation.sample_trs_many(sample_times(rng)))
    world = skel.world_transforms(local)
    expected = np.stack([skel.world_transforms(frame) for frame in local])
    np.testing.assert_allclose(world, expected, rtol=1e-13, atol=1e-13)
    # a reference: the chain multiplied out for the last joint of the arm
    chain = [skel.index(n) for n in ("root", "spine", "arm", "hand", "finger")]
    reference = np.eye(4)
    for j in chain:
        reference = reference @ local[7, j]
    np.testing.assert_allclose(world[7, chain[-1]], reference, rtol=1e-13, atol=1e-13)
    with pytest.raises(SkeletonError, match="shape"):
        skel.world_transforms(local[:, :3])


def test_joint_sampler_many_keeps_signs_continuous_across_blocks():
    rng = np.random.default_rng(5)
    skel = skeleton()
    animation = keyed_animation(skel, rng)
    frames = list(Timeline(97, 24.0))
    one, blocks = JointSampler(skel, animation), JointSampler(skel, animation)
    single = [one.sample(time)[1] for time in frames]
    stored = [blocks.sample_many(frames[a:a + 40])[1] for a in range(0, len(frames), 40)]
    for k in range(3):
        expected = np.stack([values[k] for values in single])
        got = np.concatenate([block[k] for block in stored])
        assert got.dtype == expected.dtype and np.array_equal(got, expected)
    rotations = np.concatenate([block[1] for block in stored]).astype(np.float64)
    dots = np.einsum("fjk,fjk->fj", rotations[1:], rotations[:-1])
    assert (dots >= 0).all()  # continuous signs, also at the block boundaries (40, 80)


def test_skeleton_take_writes_constant_scales_once_and_every_frame_of_the_rest(tmp_path):
    from warpskin.importers import load_character
    from warpskin.usd.skel_only import write_skeleton_animation

    rng = np.random.default_rng(6)
    rows = rng.uniform(-40, 40, (300, 9)).round(4)
    text = ["HIERARCHY", "ROOT hips", "{", "OFFSET 0 0 0",
            "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
            "JOINT knee", "{", "OFFSET 0 -1 0", "CHANNELS 3 Zrotation Xrotation Yrotation",
            "End Site", "{", "OFFSET 0 -1 0", "}", "}", "}", "MOTION", "Frames: 300",
            "Frame Time: 0.008333333"]
    text += [" ".join(f"{v:.4f}" for v in row) for row in rows]
    path = tmp_path / "walk.bvh"
    path.write_text("\n".join(text) + "\n")
    character = load_character(path)
    out = tmp_path / "walk.usda"
    result = write_skeleton_animation(character, out)
    assert result.frames == 300
    stage = Usd.Stage.Open(str(out))
    anim = next(UsdSkel.Animation(p) for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
    assert anim.GetScalesAttr().GetNumTimeSamples() == 0  # one default value
    assert np.array_equal(np.array(anim.GetScalesAttr().Get(17.5)), np.ones((2, 3)))
    assert anim.GetTranslationsAttr().GetNumTimeSamples() == 300
    assert anim.GetRotationsAttr().GetNumTimeSamples() == 300
    sampler = JointSampler(character.skeleton, character.clips[0].animation)
    translations, rotations = anim.GetTranslationsAttr(), anim.GetRotationsAttr()
    for time in character.clip_timeline(character.clips[0]):  # frame by frame, as before
        t, r, _ = sampler.sample(time)[1]
        assert np.array_equal(np.array(translations.Get(time.frame)), t)
        got = np.array([[*q.imaginary, q.real] for q in rotations.Get(time.frame)], np.float32)
        assert np.array_equal(got, r)
