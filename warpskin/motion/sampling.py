"""A clip sampled at many times at once, and a clip made of per-frame keys.

:func:`sample_clip` returns every joint's local translation, rotation and scale at ``F`` clip
times as arrays (numpy float64), vectorized over the times for the track kinds the importers
make (:class:`~warpskin.animation.RotationKeys`, :class:`~warpskin.params.Keyframes`,
constants, axis-angle rotations); other tracks (Python functions, procedural matrices) are
sampled frame by frame with :meth:`SkeletonAnimation.sample_trs`, so every clip works.
:func:`clip_from_samples` turns such arrays back into a :class:`~warpskin.character.Clip` with
one key per sample (rotations slerped, translations and scales lerped between them), which
bakes, crowds and the USD writers take like an imported clip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..animation import (
    AxisAngleRotation,
    JointTrack,
    RotationKeys,
    SkeletonAnimation,
    _slerp_rows,
)
from ..character import Clip
from ..params import Keyframes
from ..skeleton import Skeleton
from ..transforms import quat_sign_continuous
from .quats import qmul

__all__ = ["ClipSamples", "clip_from_samples", "sample_clip", "world_poses"]


@dataclass(eq=False)
class ClipSamples:
    """Local joint poses of one skeleton at ``F`` times.

    Attributes:
        skeleton: The skeleton (``J`` joints, stored order).
        times: ``(F,)`` clip times (seconds).
        translations: ``(F, J, 3)`` local translations.
        rotations: ``(F, J, 4)`` unit quaternions ``(x, y, z, w)``, sign-continuous in time.
        scales: ``(F, J, 3)`` local scales.
    """

    skeleton: Skeleton
    times: np.ndarray
    translations: np.ndarray
    rotations: np.ndarray
    scales: np.ndarray

    @property
    def frame_count(self) -> int:
        return int(self.times.shape[0])


def _keys_at(times: np.ndarray, key_times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Key interval index and fraction of each time; values held outside the key range."""
    if key_times.size == 1:
        return np.zeros(times.size, int), np.zeros(times.size)
    lo = np.clip(np.searchsorted(key_times, times, side="right") - 1, 0, key_times.size - 2)
    u = np.clip((times - key_times[lo]) / (key_times[lo + 1] - key_times[lo]), 0.0, 1.0)
    return lo, u


def _lerp_keys(times: np.ndarray, keys: Keyframes, width: int) -> np.ndarray:
    values = np.asarray(keys.values, np.float64).reshape(len(keys.times), -1)
    if values.shape[1] == 1 and width == 3:
        values = np.repeat(values, 3, axis=1)
    lo, u = _keys_at(times, keys.times)
    if keys.times.size == 1:
        return np.repeat(values[:1], times.size, axis=0)
    return values[lo] + u[:, None] * (values[lo + 1] - values[lo])


def _slerp_keys(times: np.ndarray, keys: RotationKeys) -> np.ndarray:
    lo, u = _keys_at(times, keys.times)
    rots = keys.rotations
    if keys.times.size == 1:
        return np.repeat(rots[:1], times.size, axis=0)
    return _slerp_rows(rots[lo], rots[lo + 1], u)


def _vector(value, times: np.ndarray, width: int) -> np.ndarray | None:
    """A constant or keyed translation / scale over ``times``; None for a function."""
    if isinstance(value, Keyframes):
        return _lerp_keys(times, value, width)
    if callable(value):
        return None
    v = np.broadcast_to(np.asarray(value, np.float64), (width,))
    return np.repeat(v[None], times.size, axis=0)


def _rotation(value, times: np.ndarray) -> np.ndarray | None:
    if isinstance(value, RotationKeys):
        return _slerp_keys(times, value)
    if isinstance(value, AxisAngleRotation):
        angle = value.angle
        if isinstance(angle, Keyframes):
            a = _lerp_keys(times, angle, 1)[:, 0]
        elif callable(angle):
            return None
        else:
            a = np.full(times.size, float(angle))
        return np.concatenate([value.axis * np.sin(a / 2)[:, None], np.cos(a / 2)[:, None]], 1)
    if callable(value):
        return None
    q = np.asarray(value, np.float64)
    return np.repeat((q / np.linalg.norm(q))[None], times.size, axis=0)


def sample_clip(clip: Clip, times=None, *, fps: float | None = None,
                frames: int | None = None) -> ClipSamples:
    """Every joint's local pose at many clip times.

    Args:
        clip: The clip (``time_unit="seconds"`` as imported clips are; a ``"t"`` clip is
            sampled at the given values as they are).
        times: ``(F,)`` clip times; default the bake timeline's ``k / fps``
            (:meth:`Clip.timeline`).
        fps: Frames per second of the default times (the clip's rate, else 24).
        frames: Frame count of the default times.

    Returns:
        A :class:`ClipSamples`. Joints without a track hold their rest pose; scales are the
        tracks' values (not float16-rounded) where vectorized.
    """
    animation = clip.animation
    skeleton = animation.skeleton
    if times is None:
        timeline = clip.timeline(fps, frames)
        times = np.arange(timeline.frame_count) / timeline.fps
    times = np.atleast_1d(np.asarray(times, np.float64))
    count = times.size
    rest_t, rest_r, rest_s = skeleton.rest_trs()
    t = np.repeat(rest_t[None], count, axis=0)
    r = np.repeat(rest_r[None], count, axis=0)
    s = np.repeat(rest_s[None], count, axis=0)
    fallback = False
    for j, track in animation.tracks.items():
        if track.matrix is not None:
            fallback = True
            break
        parts = []
        for value, width, target in ((track.translation, 3, t), (track.scale, 3, s)):
            if value is not None:
                sampled = _vector(value, times, width)
                parts.append(sampled is not None)
                if sampled is not None:
                    target[:, j] = sampled
        if track.rotation is not None:
            q = _rotation(track.rotation, times)
            parts.append(q is not None)
            if q is not None:
                r[:, j] = qmul(rest_r[j], q) if track.relative_rotation else q
        elif track.relative_rotation:
            r[:, j] = rest_r[j]
        if not all(parts):
            fallback = True
            break
    if fallback:  # a Python-function track somewhere: the animation's own sampler
        for k, time in enumerate(times):
            t[k], r[k], s[k] = animation.sample_trs(float(time))
    return ClipSamples(skeleton, times, t, quat_sign_continuous(r), s)


def world_poses(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray, *,
                positions_of=None) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics of many frames: world rotations and joint positions.

    Scales are left out: each joint's world rotation is its parent's times its local one
    (exact for unit scales, the case of retargeting's joint frames).

    Args:
        skeleton: The skeleton.
        rotations: ``(F, J, 4)`` local unit quaternions.
        translations: ``(F, J, 3)`` local translations.

        positions_of: Stored indices of the joints whose positions are needed (their
            ancestors' are computed too, the others' rows are left undefined); default all.

    Returns:
        ``(world rotations (F, J, 4), world positions (F, J, 3))`` float64.
    """
    from .quats import qrotate

    parents = skeleton.parents
    need = np.ones(skeleton.joint_count, bool)
    if positions_of is not None:
        need[:] = False
        for j in positions_of:
            while j >= 0 and not need[j]:
                need[j] = True
                j = int(parents[j])
    world_r = np.empty_like(rotations)
    world_p = np.empty_like(translations)
    for j, p in enumerate(parents):
        if p < 0:
            world_r[:, j] = rotations[:, j]
            world_p[:, j] = translations[:, j]
        else:
            world_r[:, j] = qmul(world_r[:, p], rotations[:, j])
            if need[j]:
                world_p[:, j] = world_p[:, p] + qrotate(world_r[:, p], translations[:, j])
    return world_r, world_p


def clip_from_samples(name: str, samples: ClipSamples, *, joints=None, translated=(),
                      frame_rate: float | None = None) -> Clip:
    """A clip with one key per sample time (rotations slerped between keys).

    Args:
        name: Clip name.
        samples: The poses; ``samples.times`` must increase (the first becomes time 0).
        joints: Stored indices of the joints that get a track (default all); the others keep
            their rest pose.
        translated: Stored indices of the joints whose translation is keyed too (the rest
            translation otherwise); scales are keyed where they differ from the rest scale.
        frame_rate: The clip's frame rate (default: from the first two times).

    Returns:
        A :class:`~warpskin.character.Clip` of ``samples.skeleton`` in seconds.
    """
    skeleton = samples.skeleton
    times = samples.times - samples.times[0]
    if frame_rate is None and times.size > 1:
        frame_rate = float(1.0 / (times[1] - times[0]))
    rest_t, _, rest_s = skeleton.rest_trs()
    translated = set(int(j) for j in translated)
    chosen = range(skeleton.joint_count) if joints is None else joints
    tracks = {}
    for j in chosen:
        j = int(j)
        translation = None
        if j in translated or (samples.translations[:, j] != rest_t[j]).any():
            translation = Keyframes(times, samples.translations[:, j])
        scale = None
        if (samples.scales[:, j] != rest_s[j]).any():
            scale = Keyframes(times, samples.scales[:, j])
        tracks[skeleton.names[j]] = JointTrack(
            translation=translation, rotation=RotationKeys(times, samples.rotations[:, j]),
            scale=scale)
    animation = SkeletonAnimation(skeleton, tracks, time_unit="seconds")
    return Clip(name, animation, float(times[-1]), start=0.0, frame_rate=frame_rate)
