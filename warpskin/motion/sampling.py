"""A clip sampled at many times at once, and a clip made of per-frame keys.

:func:`sample_clip` returns every joint's local translation, rotation and scale at ``F`` clip
times as arrays (numpy float64): :meth:`SkeletonAnimation.sample_trs_many`, vectorized over
the times for the track kinds the importers make (:class:`~warpskin.animation.RotationKeys`,
:class:`~warpskin.params.Keyframes`, constants, axis-angle rotations) and frame by frame for
the others (Python functions, procedural matrices), with the bits of
:meth:`SkeletonAnimation.sample_trs` either way.
:func:`clip_from_samples` turns such arrays back into a :class:`~warpskin.character.Clip` with
one key per sample (rotations slerped, translations and scales lerped between them), which
bakes, crowds and the USD writers take like an imported clip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..animation import (
    JointTrack,
    RotationKeys,
    SkeletonAnimation,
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
        tracks' values (never float16-rounded).
    """
    animation = clip.animation
    skeleton = animation.skeleton
    if times is None:
        timeline = clip.timeline(fps, frames)
        times = np.arange(timeline.frame_count) / timeline.fps
    times = np.atleast_1d(np.asarray(times, np.float64))
    t, r, s = animation.sample_trs_many(times)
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
