"""Clip layering (warpskin.motion.layering): crossfades, sequences, additive layers, time warps,
against numpy float64 references and analytic cases; the walk → run crossfade has no pop."""

from __future__ import annotations

import numpy as np
import pytest
from motion_clips import FPS, pig_clip, pig_walk_run, world_positions

from warpskin.animation import SkeletonAnimation
from warpskin.character import Clip
from warpskin.motion import additive, crossfade, sample_clip, sequence, warp
from warpskin.motion.errors import MotionError
from warpskin.rigs import make_pig_rig
from warpskin.transforms import quat_multiply, quat_slerp


@pytest.fixture(scope="module")
def pig():
    return pig_walk_run()


def frames_of(clip: Clip) -> np.ndarray:
    return np.arange(clip.default_frames(FPS)) / FPS


def same_rotations(a, b, tol=1e-12):
    """Quaternions equal up to sign."""
    d = np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1))
    return d.max() <= tol


def test_crossfade_of_a_clip_with_itself_at_zero_is_the_clip(pig):
    _, walk, _ = pig
    out = crossfade(walk, walk, 0.0, 0.5)
    a, b = sample_clip(walk, frames_of(walk)), sample_clip(out, frames_of(walk))
    assert out.duration == pytest.approx(walk.duration)
    assert same_rotations(a.rotations, b.rotations)
    np.testing.assert_allclose(b.translations, a.translations, atol=1e-12)


def test_crossfade_of_a_pose_with_itself_is_the_pose(pig):
    skeleton, walk, _ = pig
    pose = warp(walk, offset=0.7, speed=0.0, duration=1.0)  # a still pose, 1 s
    out = crossfade(pose, pose, 0.4, 0.3)
    ref = sample_clip(walk, [0.7])
    got = sample_clip(out, frames_of(out))
    assert same_rotations(got.rotations, ref.rotations[0][None])
    np.testing.assert_allclose(got.translations, np.broadcast_to(ref.translations,
                                                                 got.translations.shape),
                               atol=1e-12)


def test_crossfade_blends_per_joint_and_continues_the_root(pig):
    skeleton, walk, run = pig
    start, duration = 1.5, 0.4
    out = crossfade(walk, run, start, duration)
    assert out.duration == pytest.approx(start + run.duration)
    body = skeleton.index("body")
    tau = start + duration / 2  # smoothstep(1/2) = 1/2
    got = sample_clip(out, [tau])
    wa, wb = sample_clip(walk, [tau]), sample_clip(run, [tau - start])
    for j in range(skeleton.joint_count):
        ref = quat_slerp(wa.rotations[0, j], wb.rotations[0, j], 0.5)
        assert same_rotations(got.rotations[0, j], ref, 1e-12), j
    # ground-plane root motion: the two clips' per-frame steps blended, then summed (a loop)
    times = frames_of(out)
    pa = sample_clip(walk, times).translations[:, body]
    pb = sample_clip(run, np.maximum(times - start, 0.0)).translations[:, body]
    path = [pa[0].copy()]
    for k in range(1, len(times)):
        u = ((times[k] + times[k - 1]) / 2 - start) / duration
        w = 0.0 if u <= 0 else 1.0 if u >= 1 else 3 * u * u - 2 * u ** 3
        path.append(path[-1] + (1 - w) * (pa[k] - pa[k - 1]) + w * (pb[k] - pb[k - 1]))
    path = np.array(path)
    k = int(round(tau * FPS))
    expected = np.array([path[k, 0], 0.5 * pa[k, 1] + 0.5 * pb[k, 1], path[k, 2]])
    np.testing.assert_allclose(got.translations[0, body], expected, atol=1e-12)
    k = len(times) - 1
    whole = sample_clip(out, times).translations[:, body]
    np.testing.assert_allclose(whole[:, [0, 2]], path[:, [0, 2]], atol=1e-12)
    np.testing.assert_allclose(whole[k, 1], pb[k, 1], atol=1e-12)  # after the blend: run's
    np.testing.assert_allclose(whole[: int(start * FPS) + 1], pa[: int(start * FPS) + 1],
                               atol=1e-12)  # before it: walk's


def test_walk_to_run_has_no_pop(pig):
    skeleton, walk, run = pig
    start, duration = 1.4, 0.3
    out = crossfade(walk, run, start, duration)

    def largest_step(clip, t0, t1):
        times = np.arange(round(t0 * FPS), round(t1 * FPS) + 1) / FPS
        p = world_positions(skeleton, clip, times)
        return np.linalg.norm(np.diff(p, axis=0), axis=2).max()

    blend = largest_step(out, start - 1 / FPS, start + duration + 1 / FPS)
    assert blend <= max(largest_step(walk, 0, walk.duration), largest_step(run, 0, run.duration))
    # a plain cut (no crossfade, no root continuation) pops: the same measure catches it
    cut = crossfade(walk, run, start, 0.0, root_motion=False)
    assert largest_step(cut, start - 1 / FPS, start + 1 / FPS) > 3 * blend


def test_sequence_is_root_continuous_and_sums_durations(pig):
    skeleton, walk, run = pig
    body = skeleton.index("body")
    cut = sequence([walk, run, walk])
    assert cut.duration == pytest.approx(2 * walk.duration + run.duration)
    path = sample_clip(cut, frames_of(cut)).translations[:, body]
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert steps.max() <= 1.6 / FPS * 1.01 + 0.03  # never a jump back to a clip's start
    faded = sequence([walk, run], crossfade=0.3, name="walk_run")
    assert faded.name == "walk_run" and faded.duration == pytest.approx(2.7)
    with pytest.raises(MotionError, match="longer than clip"):
        sequence([walk, run], crossfade=1.5)
    with pytest.raises(MotionError, match="at least one clip"):
        sequence([])


def test_speed_two_is_every_other_frame(pig):
    _, walk, _ = pig
    fast = warp(walk, speed=2.0)
    assert fast.duration == pytest.approx(walk.duration / 2)
    a = sample_clip(walk, 2 * frames_of(fast))
    b = sample_clip(fast, frames_of(fast))
    assert same_rotations(a.rotations, b.rotations)
    np.testing.assert_allclose(b.translations, a.translations, atol=1e-12)
    slow = warp(walk, speed=0.5, offset=0.5)
    assert slow.duration == pytest.approx(3.0)
    np.testing.assert_allclose(sample_clip(slow, [1.0]).translations,
                               sample_clip(walk, [1.0]).translations, atol=1e-12)


def test_ping_pong_is_symmetric_and_loop_continues_the_root(pig):
    skeleton, walk, _ = pig
    d = walk.duration
    ping = warp(walk, loop="pingpong", duration=2 * d)
    times = frames_of(ping)
    forth = sample_clip(ping, times)
    back = sample_clip(ping, 2 * d - times)
    assert same_rotations(forth.rotations, back.rotations)
    np.testing.assert_allclose(forth.translations, back.translations, atol=1e-12)
    looped = warp(walk, loop="loop", duration=3 * d)
    body = skeleton.index("body")
    ends = sample_clip(walk, [0.0, d]).translations[:, body]
    step = ends[1] - ends[0]
    step[1] = 0.0
    x = 0.4
    for cycle in (1, 2):
        got = sample_clip(looped, [cycle * d + x]).translations[0, body]
        want = sample_clip(walk, [x]).translations[0, body] + cycle * step
        np.testing.assert_allclose(got, want, atol=1e-12)
    same = warp(walk, loop=True, duration=3 * d)  # True: the plain loop
    np.testing.assert_allclose(sample_clip(same, [2.3]).translations,
                               sample_clip(looped, [2.3]).translations, atol=1e-15)
    with pytest.raises(MotionError, match="loop must be one of"):
        warp(walk, loop="bounce")
    with pytest.raises(MotionError, match="speed 0 needs a duration"):
        warp(walk, speed=0.0)


def test_additive_of_the_reference_pose_is_identity(pig):
    skeleton, walk, run = pig
    pose = warp(run, offset=0.3, speed=0.0, duration=1.0)
    out = additive(walk, pose, reference=0.0)
    a, b = sample_clip(walk, frames_of(walk)), sample_clip(out, frames_of(walk))
    assert same_rotations(a.rotations, b.rotations)
    np.testing.assert_allclose(b.translations, a.translations, atol=1e-12)
    rest = Clip("rest", SkeletonAnimation(skeleton, time_unit="seconds"), 0.0)
    out = additive(walk, rest, reference="rest")
    assert same_rotations(sample_clip(out, frames_of(walk)).rotations, a.rotations)


def test_additive_adds_the_layer_difference(pig):
    skeleton, walk, run = pig
    out = additive(walk, run, reference=0.25, weight=1.0, loop=True)
    tau = 1.3
    base = sample_clip(walk, [tau])
    layer = sample_clip(run, [np.mod(tau, run.duration)])
    ref = sample_clip(run, [0.25])
    got = sample_clip(out, [tau])
    for j in range(skeleton.joint_count):
        inv = ref.rotations[0, j] * np.array([-1, -1, -1, 1.0])
        want = quat_multiply(base.rotations[0, j], quat_multiply(inv, layer.rotations[0, j]))
        assert same_rotations(got.rotations[0, j], want, 1e-12)
    want_t = base.translations + layer.translations - ref.translations
    np.testing.assert_allclose(got.translations, want_t, atol=1e-12)
    half = additive(walk, run, reference=0.25, weight=0.5)
    body = skeleton.index("body")
    np.testing.assert_allclose(
        sample_clip(half, [0.5]).translations[0, body],
        sample_clip(walk, [0.5]).translations[0, body] + 0.5 * (
            sample_clip(run, [0.5]).translations[0, body] - ref.translations[0, body]),
        atol=1e-12)


def test_clips_of_other_skeletons_are_refused(pig):
    _, walk, _ = pig
    other, _ = make_pig_rig()
    stranger = pig_clip(other, "x", duration=1.0, speed=1.0, swing=0.1, hertz=1.0, bob=0.0)
    stranger.animation.skeleton = type(other)(
        [n + "_b" for n in other.names], other.parents, other.rest_local)
    with pytest.raises(MotionError, match="different skeletons"):
        crossfade(walk, stranger, 1.0, 0.2)
    with pytest.raises(MotionError, match="crossfade duration must be a finite number >= 0"):
        crossfade(walk, walk, 1.0, -0.2)
