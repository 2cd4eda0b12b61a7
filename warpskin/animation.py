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

Sampling is exact: every scale is used as the tracks give it, never rounded, so a point cache
reproduces the source. A UsdSkel ``SkelAnimation`` stores scales as ``half3[]``, so the rig
writer (``warpskin.usd.skel``) folds what it can hold exactly: a joint whose scale is constant
(keys equal to within float32 jitter, :data:`CONSTANT_SCALE_TOLERANCE`) with one magnitude on
its three axes (``1.4547``, a mirror ``(-1, 1, 1)``, both together:
:meth:`SkeletonAnimation.fixed_scales`) is folded into the written translations and bind
transforms, so USD plays it to float precision; any other scale the rig rounds through float16
(:func:`half_scales`) and measures what that moves the points by. A
procedural ``(4, 4)`` matrix must be shear-free (:func:`warpskin.skeleton.matrix_shear` at
most :data:`~warpskin.skeleton.SHEAR_TOLERANCE`): it is decomposed into translation, rotation
and scale like UsdSkel stores it, and a sheared one raises
:class:`~warpskin.errors.SkeletonError` at sample time.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import transforms
from .errors import SkeletonError
from .params import Keyframes, Param, evaluate
from .skeleton import SHEAR_TOLERANCE, Skeleton, matrix_shear
from .timeline import FrameTime, Timeline

__all__ = [
    "CONSTANT_SCALE_TOLERANCE",
    "AxisAngleRotation",
    "JointTrack",
    "RotationKeys",
    "SkeletonAnimation",
    "axis_angle_rotation",
    "half_scales",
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
    """A rotation component: ``angle(time)`` radians about a fixed axis.

    Made by :func:`axis_angle_rotation`; :class:`SkeletonAnimation` samples all of them at once.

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
            rest scale. A function may carry a ``fixed_value`` attribute (``(3,)``): the value
            it holds to :data:`CONSTANT_SCALE_TOLERANCE`, which the rig writer then folds
            exactly (the points still see what the function returns).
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


#: Relative difference under which scale values count as one: four float32 ulps (4.8e-7).
#: Scale keys that differ from the first key by less are a constant scale (exporters write a
#: constant channel in float32, with jitter in the last bits: the Panda3D panda's root holds
#: 0.687415 ± 1.2e-7), and three magnitudes within it are a uniform scale.
CONSTANT_SCALE_TOLERANCE = 4.0 * float(np.finfo(np.float32).eps)


def half_scales(scales: np.ndarray) -> np.ndarray:
    """Scales rounded through float16, as a UsdSkel ``SkelAnimation`` stores them (``half3[]``).

    Args:
        scales: ``(..., 3)`` scales.

    Returns:
        ``(..., 3)`` float64 scales, each the nearest float16 (1.3 becomes 1.2998046875).
    """
    return np.asarray(scales).astype(np.float16).astype(np.float64)


def _matrix_trs(name: str, m: np.ndarray, time: float) -> tuple[np.ndarray, ...]:
    """``(t, q, s)`` of a procedural matrix; SkeletonError if it is sheared."""
    shear = matrix_shear(m)
    if shear > SHEAR_TOLERANCE:
        raise SkeletonError(
            f"joint {name!r}: procedural matrix at time {time} has shear {shear:.3g} "
            f"(> {SHEAR_TOLERANCE:g}); UsdSkel stores translation, rotation and scale, so "
            "return a shear-free matrix or a (translation, rotation, scale) tuple"
        )
    return transforms.decompose_trs(m)


# -- vectorized sampling ------------------------------------------------------------------------


def _key_table(rows: list[tuple[np.ndarray, np.ndarray]], width: int) -> tuple:
    """Keys of several joints padded to one table.

    Args:
        rows: ``(times (K,), values (K, width))`` per joint.
        width: Value width ``D``.

    Returns:
        ``(times, values)``: ``(n, Kmax + 1)`` times padded with ``+inf`` and
        ``(n, Kmax + 1, D)`` values padded with each joint's last value, so that the key
        after any real one exists.
    """
    columns = max(len(t) for t, _ in rows) + 1
    times = np.full((len(rows), columns), np.inf)
    values = np.empty((len(rows), columns, width))
    for r, (t, v) in enumerate(rows):
        times[r, : len(t)] = t
        values[r, : len(t)] = v
        values[r, len(t) :] = v[-1]
    return times, values


_KEY_SCAN_LIMIT = 4096
"""Key-table size (rows × keys) up to which :func:`_key_interval` compares every key."""


def _key_interval(times: np.ndarray, time: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows, first key index and fraction ``u ∈ [0, 1]`` of ``time`` in padded key tables.

    Before the first key ``u = 0`` at key 0; after the last key ``u = 0`` at the last key
    (the padding time is ``+inf``): values are held outside the key range.
    """
    rows = np.arange(times.shape[0])
    if times.size <= _KEY_SCAN_LIMIT:  # small tables: one comparison pass is fastest
        after = np.count_nonzero(times <= time, axis=1)
    else:  # long takes: a binary search per row, O(rows · log keys) (a scan made bakes O(F²))
        after = np.array([np.searchsorted(row, time, side="right") for row in times])
    lo = np.maximum(after - 1, 0)
    t0 = times[rows, lo]
    u = np.clip((time - t0) / (times[rows, lo + 1] - t0), 0.0, 1.0)
    return rows, lo, u


def _slerp_rows(a: np.ndarray, b: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Row-wise :func:`warpskin.transforms.quat_slerp` of unit ``(n, 4)`` quaternions."""
    dot = np.einsum("ij,ij->i", a, b)
    b = np.where((dot < 0.0)[:, None], -b, b)
    dot = np.abs(dot)
    near = dot > 0.9995  # nearly parallel: normalized lerp
    theta = np.arccos(np.minimum(dot, 1.0))
    sin_theta = np.where(near, 1.0, np.sin(theta))
    wa = np.where(near, 1.0 - u, np.sin((1.0 - u) * theta) / sin_theta)
    wb = np.where(near, u, np.sin(u * theta) / sin_theta)
    q = wa[:, None] * a + wb[:, None] * b
    norm = np.where(near, np.linalg.norm(q, axis=1), 1.0)
    return q / norm[:, None]


def _interpolate(a: np.ndarray, b: np.ndarray, u: np.ndarray, slerp: bool) -> np.ndarray:
    """Rows ``a`` → ``b`` at fractions ``u`` ``(n,)``: slerp of unit quaternions, else lerp.

    Overflow gives non-finite rows without a numpy warning: the samplers refuse them with a
    :class:`~warpskin.errors.SkeletonError` naming the joint.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        return _slerp_rows(a, b, u) if slerp else a + u[:, None] * (b - a)


def _quat_multiply_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton products ``a ⊗ b`` of ``(n, 4)`` quaternions ``(x, y, z, w)``."""
    ax, ay, az, aw = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    bx, by, bz, bw = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = aw * bx + ax * bw + ay * bz - az * by
    out[:, 1] = aw * by - ax * bz + ay * bw + az * bx
    out[:, 2] = aw * bz + ax * by - ay * bx + az * bw
    out[:, 3] = aw * bw - ax * bx - ay * by - az * bz
    return out


def _trs_matrices(t: np.ndarray, q: np.ndarray, s: np.ndarray, out: np.ndarray) -> None:
    """``T · R · S`` of ``n`` joints (unit quaternions ``q``) into ``out`` ``(n, 4, 4)``."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    out[:, 0, 0] = (1 - 2 * (y * y + z * z)) * s[:, 0]
    out[:, 0, 1] = 2 * (x * y - z * w) * s[:, 1]
    out[:, 0, 2] = 2 * (x * z + y * w) * s[:, 2]
    out[:, 1, 0] = 2 * (x * y + z * w) * s[:, 0]
    out[:, 1, 1] = (1 - 2 * (x * x + z * z)) * s[:, 1]
    out[:, 1, 2] = 2 * (y * z - x * w) * s[:, 2]
    out[:, 2, 0] = 2 * (x * z - y * w) * s[:, 0]
    out[:, 2, 1] = 2 * (y * z + x * w) * s[:, 1]
    out[:, 2, 2] = (1 - 2 * (x * x + y * y)) * s[:, 2]
    out[:, :3, 3] = t
    out[:, 3, :3] = 0.0
    out[:, 3, 3] = 1.0


class _Channel:
    """One component of many joints (``(n, D)`` values), sampled for all of them at once.

    Rows hold a constant unless given linear keys, slerp keys or a function of time.
    """

    def __init__(self, values: np.ndarray, names: Sequence[str], what: str):
        self.values = np.array(values, dtype=np.float64)
        self.width = self.values.shape[1]
        self.names = names
        self.what = what
        self._lerp: list[tuple[int, np.ndarray, np.ndarray]] = []
        self._slerp: list[tuple[int, np.ndarray, np.ndarray]] = []
        self.calls: list[tuple[int, Callable[[float], Any]]] = []

    def coerce(self, row: int, value: Any) -> np.ndarray:
        """``value`` as a ``(D,)`` float64 row (a scale or an angle may be one number)."""
        v = np.asarray(value, dtype=np.float64)
        if (self.what == "scale" or self.width == 1) and v.size == 1:
            return np.full(self.width, float(v.reshape(())))
        if v.shape != (self.width,):
            raise SkeletonError(
                f"joint {self.names[row]!r}: {self.what} must have shape ({self.width},), "
                f"got {v.shape}"
            )
        return v

    def add(self, row: int, param: Any) -> None:
        """Animate ``row`` by ``param`` (constant, Keyframes, RotationKeys or function)."""
        if isinstance(param, RotationKeys):
            self._slerp.append((row, param.times, param.rotations))
        elif isinstance(param, Keyframes):
            values = param.values.reshape(len(param.times), -1)
            if self.what == "scale" and values.shape[1] == 1:
                values = np.repeat(values, self.width, axis=1)
            if values.shape[1] != self.width:
                raise SkeletonError(
                    f"joint {self.names[row]!r}: {self.what} keyframes need {self.width} "
                    f"values per key, got {values.shape[1]}"
                )
            self._lerp.append((row, param.times, values))
        elif callable(param):
            self.calls.append((row, param))
        else:
            v = self.coerce(row, param)
            if not np.isfinite(v).all():
                raise SkeletonError(f"joint {self.names[row]!r}: {self.what} is not finite")
            self.values[row] = v

    def finish(self) -> None:
        """Pack the keys into tables (call once, after the last :meth:`add`)."""
        self._tables = []
        for keys, slerp in ((self._lerp, False), (self._slerp, True)):
            if keys:
                rows = np.array([k[0] for k in keys])
                times, values = _key_table([(k[1], k[2]) for k in keys], self.width)
                self._tables.append((rows, times, values, slerp))

    def sample(self, time: float) -> np.ndarray:
        """Evaluate every animated row at ``time`` into :attr:`values` (returned)."""
        for rows, times, values, slerp in self._tables:
            r, lo, u = _key_interval(times, time)
            self.values[rows] = _interpolate(values[r, lo], values[r, lo + 1], u, slerp)
        scalar_ok = self.width == 1 or self.what == "scale"
        for row, fn in self.calls:
            v = fn(time)
            if scalar_ok and isinstance(v, (float, int, np.floating, np.integer)):
                self.values[row] = v  # the common case, without the checks' cost
            elif isinstance(v, np.ndarray) and v.shape == (self.width,):
                self.values[row] = v
            else:
                self.values[row] = self.coerce(row, v)
        return self.values


    def sample_many(self, times: np.ndarray) -> np.ndarray:
        """``(F, n, D)`` values of every row at each of ``times`` ``(F,)`` (no function rows).

        Row by row over all the frames at once, with the arithmetic of :meth:`sample` (the
        same bits): one binary search per keyed row instead of one per row and frame.
        """
        if self.calls:
            raise ValueError("sample_many: rows animated by functions are sampled per frame")
        out = np.repeat(self.values[None], len(times), axis=0)
        for rows, key_times, key_values, slerp in self._tables:
            for k, row in enumerate(rows):
                after = np.searchsorted(key_times[k], times, side="right")
                lo = np.maximum(after - 1, 0)
                t0 = key_times[k, lo]
                u = np.clip((times - t0) / (key_times[k, lo + 1] - t0), 0.0, 1.0)
                out[:, row] = _interpolate(key_values[k, lo], key_values[k, lo + 1], u, slerp)
        return out


class _TrackSampler:
    """The tracks of a skeleton compiled into per-channel arrays (see the module docstring)."""

    def __init__(self, skeleton: Skeleton, tracks: Mapping[int, JointTrack], rest: tuple):
        names = skeleton.names
        self.matrix_rows = sorted(j for j, tr in tracks.items() if tr.matrix is not None)
        self.rows = np.array(sorted(j for j, tr in tracks.items() if tr.matrix is None), int)
        self.rest_rows = np.array([j for j in range(skeleton.joint_count) if j not in tracks])
        self.rest_set = set(self.rest_rows.tolist())
        self.names = names
        rest_t, rest_r, rest_s = rest
        self.translation = _Channel(rest_t, names, "translation")
        self.rotation = _Channel(rest_r, names, "rotation")
        self.scale = _Channel(rest_s, names, "scale")
        axes: list[tuple[int, np.ndarray, Any]] = []
        relative: list[int] = []
        for j in self.rows:
            track = tracks[j]
            if track.translation is not None:
                self.translation.add(j, track.translation)
            if track.scale is not None:
                self.scale.add(j, track.scale)
            if isinstance(track.rotation, AxisAngleRotation):
                axes.append((j, track.rotation.axis, track.rotation.angle))
            elif track.rotation is not None:
                self.rotation.add(j, track.rotation)
            if track.relative_rotation:
                relative.append(j)
                if track.rotation is None:  # q_rest ⊗ identity: the rest rotation itself
                    self.rotation.values[j] = (0.0, 0.0, 0.0, 1.0)
        for channel in (self.translation, self.rotation, self.scale):
            channel.finish()
        self.axis_rows = np.array([a[0] for a in axes], int)
        self.axes = np.array([a[1] for a in axes]).reshape(-1, 3)
        self.angle = _Channel(np.zeros((len(axes), 1)), [names[a[0]] for a in axes], "angle")
        for k, (_, _, angle) in enumerate(axes):
            self.angle.add(k, angle)
        self.angle.finish()
        self.relative_rows = np.array(relative, int)
        self.rest_rotation = np.asarray(rest_r)[self.relative_rows]
        self.matrix_tracks = {j: tracks[j].matrix for j in self.matrix_rows}
        self._matrices = np.empty((len(self.rows), 4, 4))
        self._rotation = np.empty_like(self.rotation.values)
        self._scale = np.empty_like(self.scale.values)
        self._find_fixed_scales()

    def _find_fixed_scales(self) -> None:
        """Set :attr:`fixed_scales` (NaN rows: not fixed)."""
        fixed = np.array(self.scale.values)  # constants: the rest scale or a track's constant
        varying = set(self.matrix_rows)
        for row, fn in self.scale.calls:  # a function may declare the constant it holds
            value = getattr(fn, "fixed_value", None)
            if value is None:
                varying.add(row)
            else:
                fixed[row] = value
        for row, _, values in self.scale._lerp:
            # keys that all hold one value, to float32 jitter (exporters write such channels)
            if (np.abs(values - values[0]) <= CONSTANT_SCALE_TOLERANCE * np.abs(values[0])).all():
                fixed[row] = values[0]
            else:
                varying.add(row)
        size = np.abs(fixed)
        uniform = np.abs(size - size[:, :1]) <= CONSTANT_SCALE_TOLERANCE * size[:, :1]
        exact = uniform.all(axis=1) & (size[:, 0] > 0)
        exact[sorted(varying)] = False
        fixed[~exact] = np.nan
        self.fixed_scales = fixed

    def _checked_norms(self, times: np.ndarray, t: np.ndarray, r: np.ndarray,
                       s: np.ndarray) -> np.ndarray:
        """``(F, n)`` norms of the tracked rows' quaternions in ``r`` ``(F, J, 4)``.

        Raises:
            SkeletonError: Naming the first joint and time (of ``times`` ``(F,)``) whose
                translation, rotation or scale is not finite, or whose rotation is zero.
        """
        rows = self.rows
        norm = np.linalg.norm(r[:, rows], axis=2)
        ok = (np.isfinite(t[:, rows]).all(2) & np.isfinite(r[:, rows]).all(2)
              & np.isfinite(s[:, rows]).all(2) & (norm >= 1e-12))
        if not ok.all():
            f, k = np.unravel_index(int(np.argmin(ok)), ok.shape)
            raise SkeletonError(f"joint {self.names[rows[k]]!r}: non-finite or zero "
                                f"transform at time {float(times[f])}")
        return norm

    def sample(self, time: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(J, 3)`` translations, ``(J, 4)`` unit quaternions, ``(J, 3)`` scales at ``time``.

        Rows of matrix tracks keep their rest values (see :meth:`matrices`). Scales are exact
        (never rounded). The arrays are reused by the next call.
        """
        t = self.translation.sample(time)
        s = self._scale
        s[...] = self.scale.sample(time)
        r = self._rotation
        r[...] = self.rotation.sample(time)  # constant rows are kept unchanged in the channel
        if len(self.axis_rows):
            half = 0.5 * self.angle.sample(time)[:, 0]
            r[self.axis_rows, :3] = self.axes * np.sin(half)[:, None]
            r[self.axis_rows, 3] = np.cos(half)
        if len(self.rows):
            norm = self._checked_norms(np.array([time]), t[None], r[None], s[None])[0]
            r[self.rows] /= norm[:, None]
        if len(self.relative_rows):
            r[self.relative_rows] = _quat_multiply_rows(self.rest_rotation, r[self.relative_rows])
        return t, r, s

    @property
    def samples_many(self) -> bool:
        """Whether :meth:`sample_many` applies (no Python-function components or matrices)."""
        channels = (self.translation, self.rotation, self.scale, self.angle)
        return not self.matrix_rows and not any(c.calls for c in channels)

    def sample_many(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`sample` at each of ``times`` ``(F,)`` (only where :attr:`samples_many`).

        Returns:
            ``(F, J, 3)``, ``(F, J, 4)``, ``(F, J, 3)`` new arrays, the bits of :meth:`sample`
            frame by frame.
        """
        t = self.translation.sample_many(times)
        s = self.scale.sample_many(times)
        r = self.rotation.sample_many(times)
        if len(self.axis_rows):
            half = 0.5 * self.angle.sample_many(times)[:, :, 0]
            r[:, self.axis_rows, :3] = self.axes[None] * np.sin(half)[:, :, None]
            r[:, self.axis_rows, 3] = np.cos(half)
        if len(self.rows):
            r[:, self.rows] /= self._checked_norms(times, t, r, s)[:, :, None]
        if len(self.relative_rows):
            frames, count = len(times), len(self.relative_rows)
            rest = np.broadcast_to(self.rest_rotation, (frames, count, 4)).reshape(-1, 4)
            relative = r[:, self.relative_rows].reshape(-1, 4)
            r[:, self.relative_rows] = _quat_multiply_rows(rest, relative).reshape(frames,
                                                                                    count, 4)
        return t, r, s

    def matrices(self, time: float) -> dict[int, tuple | np.ndarray]:
        """Values of the matrix tracks: ``{joint: (4, 4) or (t, r, s)}``."""
        return {j: _trs_from_value(self.names[j], fn(time)) for j, fn in self.matrix_tracks.items()}

    def sample_local(self, time: float, out: np.ndarray, rest_local: np.ndarray) -> None:
        """Local matrices of every joint at ``time`` into ``out`` ``(J, 4, 4)``."""
        if len(self.rows):
            t, r, s = self.sample(time)
            _trs_matrices(t[self.rows], r[self.rows], s[self.rows], self._matrices)
            out[self.rows] = self._matrices
        if len(self.rest_rows):
            out[self.rest_rows] = rest_local[self.rest_rows]
        for j, v in self.matrices(time).items():
            t, r, s = _matrix_trs(self.names[j], v, time) if isinstance(v, np.ndarray) else v
            out[j] = transforms.trs_matrix(t, r, s)


class _TrackDict(dict):
    """``{joint index: JointTrack}`` that counts its changes (so sampling knows to recompile)."""

    version = 0

    def _changed(self) -> None:
        self.version += 1

    def __setitem__(self, key, value) -> None:
        super().__setitem__(key, value)
        self._changed()

    def __delitem__(self, key) -> None:
        super().__delitem__(key)
        self._changed()

    def __ior__(self, other):
        self.update(other)
        return self

    def update(self, *args, **kwargs) -> None:
        super().update(*args, **kwargs)
        self._changed()

    def pop(self, *args):
        self._changed()
        return super().pop(*args)

    def popitem(self):
        self._changed()
        return super().popitem()

    def setdefault(self, key, default=None):
        self._changed()
        return super().setdefault(key, default)

    def clear(self) -> None:
        super().clear()
        self._changed()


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
        self.tracks: dict[int, JointTrack] = _TrackDict()
        for name, track in (tracks or {}).items():
            if not isinstance(track, JointTrack):
                raise SkeletonError(f"track of joint {name!r} must be a JointTrack")
            self.tracks[skeleton.index(name)] = track
        self._rest_t, self._rest_r, self._rest_s = skeleton.rest_trs()
        self._sampler()  # compile now: bad constants and keys are reported here

    def time_value(self, time: FrameTime | float) -> float:
        """The scalar the tracks see: ``time.t`` or ``time.seconds`` (a float is used as is)."""
        if isinstance(time, FrameTime):
            return float(time.t if self.time_unit == "t" else time.seconds)
        return float(time)

    def _sampler(self) -> _TrackSampler:
        """The compiled tracks, rebuilt when :attr:`tracks` has changed."""
        tracks = self.tracks
        if isinstance(tracks, _TrackDict):
            key = tracks.version
        else:  # a plain dict assigned by the user: compare its contents
            key = tuple((j, id(track)) for j, track in tracks.items())
        if getattr(self, "_sampler_key", None) != key:
            rest = (self._rest_t, self._rest_r, self._rest_s)
            self._compiled = _TrackSampler(self.skeleton, self.tracks, rest)
            self._sampler_key = key
        return self._compiled

    def sample_local(self, time: FrameTime | float, *, out: np.ndarray | None = None) -> np.ndarray:
        """Local transforms of all joints at ``time`` (all joints at once, see the module doc).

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
        self._sampler().sample_local(self.time_value(time), out, self.skeleton.rest_local)
        return out

    def fixed_scales(self) -> np.ndarray:
        """Scales sampled exactly: constant in time, one magnitude on the three axes.

        The UsdSkel rig writer folds them into translations and bind transforms instead of
        storing them as ``half3`` (see the module docstring). Keys within
        :data:`CONSTANT_SCALE_TOLERANCE` of the first count as constant (the first key's value).

        Returns:
            ``(J, 3)`` float64: the joint's constant scale, or a row of NaN where the scale is
            animated, non-uniform or procedural (the rig stores it as ``half3``).
        """
        return self._sampler().fixed_scales.copy()

    def scales_are_constant(self) -> bool:
        """Whether every joint's sampled scale is the same at every time.

        True when no track animates a scale: no scale keys, functions or matrix tracks.
        """
        sampler = self._sampler()
        return not (sampler.scale._tables or sampler.scale.calls or sampler.matrix_rows)

    def sample_trs(self, time: FrameTime | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Local transforms at ``time`` as UsdSkel needs them.

        Returns:
            ``(translations (J, 3), rotations (J, 4) unit quaternions (x, y, z, w),
            scales (J, 3))`` float64 (new arrays), exact as sampled (the rig writer rounds
            what it stores as ``half3``). A procedural ``(4, 4)`` is decomposed (SkeletonError
            if it is sheared).
        """
        sampler = self._sampler()
        value = self.time_value(time)
        t, r, s = (a.copy() for a in sampler.sample(value))
        for j, v in sampler.matrices(value).items():
            if isinstance(v, np.ndarray):
                t[j], r[j], s[j] = _matrix_trs(self.skeleton.names[j], v, value)
            else:
                t[j] = sampler.translation.coerce(j, v[0])
                r[j] = sampler.rotation.coerce(j, v[1])
                s[j] = sampler.scale.coerce(j, v[2])
                norm = np.linalg.norm(r[j])
                if not (np.isfinite(t[j]).all() and np.isfinite(s[j]).all() and norm >= 1e-12):
                    name = self.skeleton.names[j]
                    raise SkeletonError(
                        f"joint {name!r}: non-finite or zero transform at time {value}"
                    )
                r[j] /= norm
        return t, r, s

    def sample_trs_many(self, times: Sequence[FrameTime | float]
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`sample_trs` at each of ``times``, stacked: the same values, bit for bit.

        Keyframed and constant tracks are sampled for all the frames at once (one binary
        search per keyed joint, not one per joint and frame: a long motion-capture take is
        sampled ~50× faster); tracks with Python functions or matrices frame by frame.

        Returns:
            ``(F, J, 3)`` translations, ``(F, J, 4)`` unit quaternions (x, y, z, w), ``(F, J,
            3)`` scales, float64 (signs as sampled: see :func:`transforms.quat_sign_continuous`).
        """
        sampler = self._sampler()
        values = np.array([self.time_value(time) for time in times], dtype=np.float64)
        if sampler.samples_many:
            return sampler.sample_many(values)
        count = self.skeleton.joint_count
        t = np.empty((len(values), count, 3))
        r = np.empty((len(values), count, 4))
        s = np.empty((len(values), count, 3))
        for f, value in enumerate(values):
            t[f], r[f], s[f] = self.sample_trs(float(value))
        return t, r, s

    def local_matrices(self, translations: np.ndarray, rotations: np.ndarray,
                       scales: np.ndarray) -> np.ndarray:
        """``(F, J, 4, 4)`` local transforms of :meth:`sample_trs_many`'s values.

        Joints without a track take their rest matrix (as :meth:`sample_local` does); the
        others ``T · R · S`` of their values (the bits of :meth:`sample_local`, except for
        matrix tracks, rebuilt from their decomposition: to float precision).
        """
        frames, count = translations.shape[:2]
        local = np.empty((frames, count, 4, 4))
        _trs_matrices(translations.reshape(-1, 3), rotations.reshape(-1, 4),
                      scales.reshape(-1, 3), local.reshape(-1, 4, 4))
        rest = self._sampler().rest_rows
        if len(rest):
            local[:, rest] = self.skeleton.rest_local[rest]
        return local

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
            out["translations"][f], out["rotations"][f], out["scales"][f] = t, r, s
            self.sample_local(time, out=out["local"][f])
        out["rotations"] = transforms.quat_sign_continuous(out["rotations"])
        return out
