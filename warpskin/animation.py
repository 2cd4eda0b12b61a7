"""Joint animation: keyframed or procedural local transforms of a skeleton's joints over time.

A :class:`JointTrack` animates one joint's local transform. Each of its three components
(translation, rotation, scale) is a constant, keyframes or a Python function of time; a missing
component keeps the joint's rest value. Rotation keys (:class:`RotationKeys`) are interpolated
by quaternion slerp, translation and scale keys (:class:`warpskin.params.Keyframes`) linearly;
values are held before the first and after the last key. A fully procedural track gives
``matrix=f(time)`` returning a ``(4, 4)`` local transform or a ``(translation, rotation, scale)``
tuple.

A :class:`SkeletonAnimation` gathers the tracks of a skeleton and samples them per frame, either
as ``(J, 4, 4)`` local matrices (for forward kinematics; written into a preallocated buffer) or
as translations / quaternions / scales (what a UsdSkel ``SkelAnimation`` stores). Tracks see
time as the normalized ``t ∈ [0, 1]`` (default) or in seconds (``time_unit="seconds"``).

Sampling is vectorized over joints: the tracks are compiled once into per-channel arrays
(constants, padded keyframe tables, axis-angle axes); a frame then interpolates every keyed
joint at once (linear keys and slerp in numpy), builds all quaternions of axis-angle tracks at
once and composes all matrices at once. Only Python-function components are called joint by
joint. Changing :attr:`SkeletonAnimation.tracks` after construction is picked up at the next
sample.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import transforms
from .errors import SkeletonError
from .params import Param, evaluate
from .skeleton import Skeleton
from .timeline import FrameTime, Timeline

__all__ = [
    "AxisAngleRotation",
    "JointTrack",
    "RotationKeys",
    "SkeletonAnimation",
    "axis_angle_rotation",
]


@dataclass(frozen=True)
class RotationKeys:
    """Quaternion keyframes interpolated by slerp (shortest arc), held outside the key range.

    Args:
        times: ``(K,)`` strictly increasing key times.
        rotations: ``(K, 4)`` quaternions ``(x, y, z, w)`` (normalized here).

    Raises:
        SkeletonError: If times are not increasing, counts differ, or a quaternion is zero or
            not finite.
    """

    times: Sequence[float]
    rotations: Sequence[Any]

    def __post_init__(self) -> None:
        times = np.asarray(self.times, dtype=np.float64)
        rotations = np.asarray(self.rotations, dtype=np.float64)
        if times.ndim != 1 or times.size == 0:
            raise SkeletonError("rotation keys need at least one key time")
        if rotations.shape != (times.size, 4):
            raise SkeletonError(
                f"{times.size} rotation key times need ({times.size}, 4) quaternions, "
                f"got shape {rotations.shape}"
            )
        if np.any(np.diff(times) <= 0):
            raise SkeletonError(f"rotation key times must increase, got {times.tolist()}")
        norms = np.linalg.norm(rotations, axis=1)
        if not (
            np.isfinite(times).all() and np.isfinite(rotations).all() and (norms > 1e-12).all()
        ):
            raise SkeletonError("rotation keys must be finite, non-zero quaternions")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "rotations", rotations / norms[:, None])

    def __call__(self, time: float) -> np.ndarray:
        times, rots = self.times, self.rotations
        if time <= times[0]:
            return rots[0].copy()
        if time >= times[-1]:
            return rots[-1].copy()
        k = int(np.searchsorted(times, time, side="right")) - 1
        u = (time - times[k]) / (times[k + 1] - times[k])
        return transforms.quat_slerp(rots[k], rots[k + 1], u)


@dataclass(frozen=True)
class AxisAngleRotation:
    """A rotation component: ``angle(time)`` radians about a fixed axis (see
    :func:`axis_angle_rotation`).

    Attributes:
        axis: ``(3,)`` unit rotation axis in the parent's frame.
        angle: Radians: a number, :class:`~warpskin.params.Keyframes` or a function of time.
    """

    axis: np.ndarray
    angle: Param

    def __post_init__(self) -> None:
        axis = np.asarray(self.axis, dtype=np.float64)
        transforms.quat_from_axis_angle(axis, 0.0)  # raises TransformError for a bad axis
        object.__setattr__(self, "axis", axis / np.linalg.norm(axis))

    def __call__(self, time: float) -> np.ndarray:
        return transforms.quat_from_axis_angle(self.axis, float(evaluate(self.angle, time)))


def axis_angle_rotation(axis: Any, angle: Param) -> AxisAngleRotation:
    """A rotation component: quaternion of ``angle(time)`` radians about a fixed ``axis``.

    Args:
        axis: ``(3,)`` rotation axis in the parent's frame (normalized here).
        angle: Radians: a number, :class:`~warpskin.params.Keyframes` or a function of time.

    Returns:
        An :class:`AxisAngleRotation`, callable as ``f(time) -> (4,)`` quaternion; sampled for
        all joints at once by :class:`SkeletonAnimation`.
    """
    return AxisAngleRotation(axis, angle)


@dataclass(frozen=True)
class JointTrack:
    """How one joint's local transform changes with time.

    Attributes:
        translation: ``(3,)`` offset from the parent (metres): constant, Keyframes or
            function of time; None keeps the rest translation.
        rotation: Quaternion ``(x, y, z, w)``: constant, :class:`RotationKeys` or function of
            time; None keeps the rest rotation.
        scale: Number or ``(3,)``: constant, Keyframes or function of time; None keeps the
            rest scale.
        matrix: Procedural track ``f(time)`` returning a ``(4, 4)`` local transform or a
            ``(translation, rotation, scale)`` tuple; replaces the three components.
        relative_rotation: Apply ``rotation`` after the rest rotation (``q_rest ⊗ q``) instead
            of replacing it.
    """

    translation: Param | None = None
    rotation: Param | RotationKeys | None = None
    scale: Param | None = None
    matrix: Callable[[float], Any] | None = None
    relative_rotation: bool = False

    def __post_init__(self) -> None:
        if self.matrix is not None and not callable(self.matrix):
            raise SkeletonError("JointTrack.matrix must be a function of time")
        if self.matrix is not None and any(
            c is not None for c in (self.translation, self.rotation, self.scale)
        ):
            raise SkeletonError("a JointTrack gives either matrix or components, not both")


def _trs_from_value(
    name: str, value: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | np.ndarray:
    if isinstance(value, tuple) and len(value) == 3:
        t, r, s = value
        return (
            np.asarray(t, dtype=np.float64),
            np.asarray(r, dtype=np.float64),
            np.broadcast_to(np.asarray(s, dtype=np.float64), (3,)).copy(),
        )
    m = np.asarray(value, dtype=np.float64)
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise SkeletonError(
            f"joint {name!r}: procedural track must return a finite 4x4 matrix or a "
            f"(translation, rotation, scale) tuple, got shape {m.shape}"
        )
    return m


class SkeletonAnimation:
    """Tracks for some joints of a skeleton; the other joints stay at rest.

    Args:
        skeleton: The animated skeleton.
        tracks: ``{joint name: JointTrack}``.
        time_unit: ``"t"`` (tracks receive the normalized time in ``[0, 1]``) or
            ``"seconds"``.

    Raises:
        SkeletonError: For an unknown joint name or time unit.
    """

    def __init__(
        self,
        skeleton: Skeleton,
        tracks: Mapping[str, JointTrack] | None = None,
        *,
        time_unit: str = "t",
    ):
        if time_unit not in ("t", "seconds"):
            raise SkeletonError(f"time_unit must be 't' or 'seconds', got {time_unit!r}")
        self.skeleton = skeleton
        self.time_unit = time_unit
        self.tracks: dict[int, JointTrack] = {}
        for name, track in (tracks or {}).items():
            if not isinstance(track, JointTrack):
                raise SkeletonError(f"track of joint {name!r} must be a JointTrack")
            self.tracks[skeleton.index(name)] = track
        self._rest_t, self._rest_r, self._rest_s = skeleton.rest_trs()

    def time_value(self, time: FrameTime | float) -> float:
        """The scalar the tracks see: ``time.t`` or ``time.seconds`` (a float is used as is)."""
        if isinstance(time, FrameTime):
            return float(time.t if self.time_unit == "t" else time.seconds)
        return float(time)

    def _joint_value(self, j: int, time: float) -> tuple | np.ndarray:
        track = self.tracks.get(j)
        name = self.skeleton.names[j]
        if track is None:
            return self._rest_t[j], self._rest_r[j], self._rest_s[j]
        if track.matrix is not None:
            return _trs_from_value(name, track.matrix(time))
        t = self._rest_t[j] if track.translation is None else evaluate(track.translation, time)
        r = self._rest_r[j] if track.rotation is None else evaluate(track.rotation, time)
        s = self._rest_s[j] if track.scale is None else evaluate(track.scale, time)
        t = np.asarray(t, dtype=np.float64)
        r = np.asarray(r, dtype=np.float64)
        s = np.broadcast_to(np.asarray(s, dtype=np.float64), (3,))
        if t.shape != (3,) or r.shape != (4,):
            raise SkeletonError(
                f"joint {name!r}: translation must be (3,) and rotation (4,), "
                f"got {t.shape} and {r.shape}"
            )
        norm = np.linalg.norm(r)
        if (
            not (np.isfinite(t).all() and np.isfinite(s).all() and np.isfinite(r).all())
            or norm < 1e-12
        ):
            raise SkeletonError(f"joint {name!r}: non-finite or zero transform at time {time}")
        r = r / norm
        if track.relative_rotation:
            r = transforms.quat_multiply(self._rest_r[j], r)
        return t, r, s

    def sample_local(self, time: FrameTime | float, *, out: np.ndarray | None = None) -> np.ndarray:
        """Local transforms of all joints at ``time``.

        Args:
            time: A :class:`~warpskin.timeline.FrameTime` or the tracks' time value.
            out: Optional ``(J, 4, 4)`` array (float64 or float32) to fill in place.

        Returns:
            ``(J, 4, 4)`` local transforms in stored joint order (``out`` when given).
        """
        count = self.skeleton.joint_count
        if out is None:
            out = np.empty((count, 4, 4))
        elif out.shape != (count, 4, 4):
            raise SkeletonError(f"out must have shape ({count}, 4, 4), got {out.shape}")
        value = self.time_value(time)
        for j in range(count):
            if j not in self.tracks:
                out[j] = self.skeleton.rest_local[j]
                continue
            v = self._joint_value(j, value)
            out[j] = v if isinstance(v, np.ndarray) else transforms.trs_matrix(*v)
        return out

    def sample_trs(self, time: FrameTime | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Local transforms at ``time`` as UsdSkel needs them.

        Returns:
            ``(translations (J, 3), rotations (J, 4) quaternions (x, y, z, w), scales (J, 3))``
            float64. A procedural ``(4, 4)`` is decomposed without shear.
        """
        count = self.skeleton.joint_count
        value = self.time_value(time)
        t, r, s = np.empty((count, 3)), np.empty((count, 4)), np.empty((count, 3))
        for j in range(count):
            v = self._joint_value(j, value)
            t[j], r[j], s[j] = transforms.decompose_trs(v) if isinstance(v, np.ndarray) else v
        return t, r, s

    def sample_timeline(self, timeline: Timeline) -> dict[str, np.ndarray]:
        """Every frame of ``timeline``, for writing a ``SkelAnimation``.

        Quaternion signs are chosen continuous from frame to frame (``q`` and ``−q`` are the
        same rotation, but interpolating between samples needs the nearer one).

        Returns:
            ``{"translations": (F, J, 3), "rotations": (F, J, 4), "scales": (F, J, 3),
            "local": (F, J, 4, 4)}`` float64.
        """
        frames = list(timeline)
        count = self.skeleton.joint_count
        out = {
            "translations": np.empty((len(frames), count, 3)),
            "rotations": np.empty((len(frames), count, 4)),
            "scales": np.empty((len(frames), count, 3)),
            "local": np.empty((len(frames), count, 4, 4)),
        }
        for f, time in enumerate(frames):
            t, r, s = self.sample_trs(time)
            if f > 0:
                flip = np.einsum("jk,jk->j", r, out["rotations"][f - 1]) < 0
                r[flip] = -r[flip]
            out["translations"][f], out["rotations"][f], out["scales"][f] = t, r, s
            self.sample_local(time, out=out["local"][f])
        return out
