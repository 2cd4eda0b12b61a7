"""Rigid and coordinate-dependent rotations: Rotate, Twist, Bend, PositionRotation.

The lab's codes [6]–[8]. Every parameter may vary with time (a :data:`warpskin.params.Param`:
constant, function of the normalized time ``t``, or :class:`~warpskin.params.Keyframes`) and is
evaluated on the host once per frame; the per-frame values reach the kernels as launch
arguments (``wp.mat44``, ``wp.vec3``, floats), so :meth:`apply` allocates nothing on the device.

Angles are radians, positive counter-clockwise looking down the axis (right-hand rule);
lengths are metres, in the mesh's coordinates. Matrices follow the column-vector convention of
:mod:`warpskin.transforms`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import warp as wp

from .. import transforms
from ..errors import DeformerError
from ..kernels import rigid as rigid_kernels
from ..launch import launch_elements
from ..mesh import Mesh
from ..params import Keyframes, Param, evaluate
from ..timeline import FrameTime
from .base import Deformer

__all__ = [
    "DeformerError",
    "Rotate",
    "Twist",
    "Bend",
    "PositionRotation",
    "rotation_matrix_at",
]


# -- parameter evaluation (host) -------------------------------------------------------------


def _probe_times(param: Param) -> list[float]:
    """Times at which a parameter is checked when the deformer is built."""
    if isinstance(param, Keyframes):
        return sorted({0.0, 1.0, *np.asarray(param.times, float).tolist()})
    return [0.0]


def _vec3(param: Param, t: float, what: str, owner: str) -> np.ndarray:
    value = np.asarray(evaluate(param, t), dtype=np.float64)
    if value.shape != (3,) or not np.isfinite(value).all():
        raise DeformerError(f"{owner}: {what} must be 3 finite numbers at t={t:g}, got {value!r}")
    return value


def _axis(param: Param, t: float, what: str, owner: str) -> np.ndarray:
    value = _vec3(param, t, what, owner)
    norm = float(np.linalg.norm(value))
    if norm < 1e-12:
        raise DeformerError(f"{owner}: {what} must not be the zero vector (t={t:g})")
    return value / norm


def _scalar(param: Param, t: float, what: str, owner: str) -> float:
    value = np.asarray(evaluate(param, t), dtype=np.float64)
    if value.shape != () or not np.isfinite(value):
        raise DeformerError(f"{owner}: {what} must be one finite number at t={t:g}, got {value!r}")
    return float(value)


def _positive(param: Param, t: float, what: str, owner: str) -> float:
    value = _scalar(param, t, what, owner)
    if not value > 0.0:
        raise DeformerError(f"{owner}: {what} must be > 0 at t={t:g}, got {value:g}")
    return value


def _check_now(check: Callable[[float], Any], *params: Param) -> None:
    """Evaluate ``check`` at the probe times of ``params`` so bad constants fail at once."""
    times = sorted({t for p in params for t in _probe_times(p)})
    for t in times:
        check(t)


def _mat44(m: np.ndarray) -> wp.mat44:
    return wp.mat44(*np.asarray(m, dtype=np.float64).ravel().tolist())


def _vec(v: np.ndarray) -> wp.vec3:
    return wp.vec3(float(v[0]), float(v[1]), float(v[2]))


def rotation_matrix_at(
    angle: Param, axis: Param, center: Param, t: float, *, owner: str = "rotation"
):
    """``(4, 4)`` rotation ``x ↦ R(x − c) + c`` from time-varying angle, axis and centre.

    Args:
        angle: Angle in radians (a Param).
        axis: ``(3,)`` axis, any non-zero length (a Param).
        center: ``(3,)`` point on the axis, metres (a Param).
        t: Normalized time at which the parameters are evaluated.
        owner: Name used in error messages.

    Returns:
        ``(4, 4)`` float64 matrix.

    Raises:
        DeformerError: If the axis is zero or a value is not finite.
    """
    theta = _scalar(angle, t, "angle", owner)
    u = _axis(axis, t, "axis", owner)
    c = _vec3(center, t, "center", owner)
    return transforms.rotation_about(c, u, theta)


class StagedArray:
    """A small device array refilled from the host every frame without allocating.

    On the CPU device the device array is host memory and is written in place; on CUDA a host
    array of the same shape is filled and copied to the device. The host array is pageable
    (not pinned) on purpose: a copy from pageable memory has consumed the source when it
    returns, so the next frame may overwrite it without a synchronization.

    Args:
        shape: Element count.
        dtype: Warp dtype (``float``, ``int``, ``wp.vec3``, ``wp.mat44`` ...).
        device: The Warp device of :attr:`array`.
    """

    def __init__(self, shape: int, dtype: Any, device: wp.context.Device):
        self.array = wp.zeros(shape, dtype=dtype, device=device)
        self._host = self.array if device.is_cpu else wp.zeros(shape, dtype=dtype, device="cpu")
        self._view = self._host.numpy()

    def upload(self, values: np.ndarray) -> wp.array:
        """Copy ``values`` (numpy, the array's numpy shape) to the device; returns the array."""
        self._view[...] = values
        if self._host is not self.array:
            wp.copy(self.array, self._host)
        return self.array


# -- deformers --------------------------------------------------------------------------------


class Rotate(Deformer):
    """Global rotation ``x' = R(θ, u)(x − c) + c`` (the lab's code [6]).

    Angle, axis and centre may each vary with time; the rotation is applied as one 4×4 matrix.

    Args:
        angle: Angle θ in radians (Param).
        axis: ``(3,)`` rotation axis u, any non-zero length (Param); +y by default.
        center: ``(3,)`` centre of rotation c in metres (Param); the origin by default.
        name: Label for messages and prim names.

    Raises:
        DeformerError: If a constant (or keyframed) axis is zero or a value is not finite.
    """

    name = "rotate"

    def __init__(self, angle: Param, axis: Param = (0.0, 1.0, 0.0), center: Param = (0.0, 0.0, 0.0),
                 *, name: str = "rotate"):
        self.angle, self.axis, self.center, self.name = angle, axis, center, name
        _check_now(self.matrix, angle, axis, center)

    def matrix(self, t: float) -> np.ndarray:
        """``(4, 4)`` float64 matrix applied at normalized time ``t``."""
        return rotation_matrix_at(self.angle, self.axis, self.center, t, owner=self.name)

    def apply(self, points_in: wp.array, points_out: wp.array, time: FrameTime) -> None:
        launch_elements(
            rigid_kernels.transform_points_kernel,
            points_in.shape[0],
            inputs=[points_in, _mat44(self.matrix(time.t))],
            outputs=[points_out],
            device=self.device,
        )


class Twist(Deformer):
    """Twist about an axis: each point turns by an angle proportional to its height on the axis.

    With unit axis u and ``s = (x − c) · u`` (clamped to ``limits`` when given), the point is
    rotated by ``θ = rate · s`` about the line through c along u (code [7]). Beyond the limits the
    angle stays at its end value, so those parts turn rigidly.

    Args:
        rate: Twist rate in radians per metre (Param).
        axis: ``(3,)`` twist axis (Param); +y by default.
        center: ``(3,)`` point of the axis where the angle is 0, metres (Param).
        limits: Optional ``(s_min, s_max)`` range of ``s`` in metres (constant), ``s_min < s_max``.
        name: Label.

    Raises:
        DeformerError: On a zero axis, non-finite values or ``s_min >= s_max``.
    """

    name = "twist"

    def __init__(self, rate: Param, axis: Param = (0.0, 1.0, 0.0), center: Param = (0.0, 0.0, 0.0),
                 *, limits: tuple[float, float] | None = None, name: str = "twist"):
        self.rate, self.axis, self.center, self.name = rate, axis, center, name
        if limits is not None:
            lo, hi = (float(v) for v in limits)
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise DeformerError(
                    f"{name}: limits must be finite with s_min < s_max, got {limits}")
            limits = (lo, hi)
        self.limits = limits
        _check_now(self.values, rate, axis, center)

    def values(self, t: float) -> tuple[float, np.ndarray, np.ndarray]:
        """``(rate, unit axis, centre)`` at normalized time ``t``."""
        return (
            _scalar(self.rate, t, "rate", self.name),
            _axis(self.axis, t, "axis", self.name),
            _vec3(self.center, t, "center", self.name),
        )

    def apply(self, points_in: wp.array, points_out: wp.array, time: FrameTime) -> None:
        rate, axis, center = self.values(time.t)
        lo, hi = self.limits if self.limits is not None else (0.0, 0.0)
        launch_elements(
            rigid_kernels.twist_points_kernel,
            points_in.shape[0],
            inputs=[points_in, _vec(axis), _vec(center), rate, int(self.limits is not None),
                    lo, hi],
            outputs=[points_out],
            device=self.device,
        )


class Bend(Deformer):
    """Bend the part of a mesh beyond a start plane onto a circular arc (the lab's code [8]).

    Frame: ``origin`` o on the start plane, unit ``direction`` d (normal of the plane, pointing
    into the part to bend), unit bend ``axis`` a (made orthogonal to d), and ``b = a × d`` (the
    side the part bends towards for a positive angle). For ``s = (x − o) · d``:

    * ``s ≤ 0`` (behind the plane): unchanged.
    * ``0 < s ≤ length``: the slab is wrapped onto an arc of curvature ``κ = angle / length``
      (radius ``1 / κ``) about the line through ``o + b / κ`` along a; the point at the start
      plane with the same (a, b) coordinates is rotated by ``κ s`` about that line, so the
      centre line keeps its length, material on the b side is compressed, the other side
      stretched (as Blender's SimpleDeform *Bend* with a one-sided limit).
    * ``s > length``: carried rigidly by the end rotation (angle ``angle``), continuing
      tangentially.

    The map is continuous, and ``angle = 0`` is the identity.

    Args:
        angle: Total bend angle in radians (Param); positive turns d towards b.
        length: Length of the bent slab along d, metres (Param, > 0).
        origin: ``(3,)`` point of the start plane (Param).
        direction: ``(3,)`` direction d into the bent part (Param).
        axis: ``(3,)`` bend axis a, not parallel to d (Param).
        name: Label.

    Raises:
        DeformerError: On zero or parallel vectors, a non-positive length, non-finite values.
    """

    name = "bend"

    def __init__(self, angle: Param, length: Param, origin: Param = (0.0, 0.0, 0.0),
                 direction: Param = (0.0, 0.0, 1.0), axis: Param = (1.0, 0.0, 0.0),
                 *, name: str = "bend"):
        self.angle, self.length, self.origin = angle, length, origin
        self.direction, self.axis, self.name = direction, axis, name
        _check_now(self.frame, angle, length, origin, direction, axis)

    def frame(self, t: float) -> dict[str, Any]:
        """Values at ``t``: ``origin, along, toward, axis`` (unit), ``curvature, length``."""
        d = _axis(self.direction, t, "direction", self.name)
        a = _axis(self.axis, t, "axis", self.name)
        a = a - np.dot(a, d) * d
        norm = float(np.linalg.norm(a))
        if norm < 1e-6:
            raise DeformerError(f"{self.name}: axis must not be parallel to direction (t={t:g})")
        a /= norm
        length = _positive(self.length, t, "length", self.name)
        return {
            "origin": _vec3(self.origin, t, "origin", self.name),
            "along": d,
            "toward": np.cross(a, d),
            "axis": a,
            "curvature": _scalar(self.angle, t, "angle", self.name) / length,
            "length": length,
        }

    def apply(self, points_in: wp.array, points_out: wp.array, time: FrameTime) -> None:
        f = self.frame(time.t)
        launch_elements(
            rigid_kernels.bend_points_kernel,
            points_in.shape[0],
            inputs=[points_in, _vec(f["origin"]), _vec(f["along"]), _vec(f["toward"]),
                    _vec(f["axis"]), f["curvature"], f["length"]],
            outputs=[points_out],
            device=self.device,
        )


class PositionRotation(Deformer):
    """Rotation whose angle is any Python function of the vertex position (codes [7]–[8]).

    A Python function cannot run in a Warp kernel, so each frame ``angle_fn`` is called once,
    vectorized, on the host with all ``(V, 3)`` float64 positions; the ``(V,)`` angles are
    copied into a device array allocated in :meth:`bind`, and a kernel rotates every vertex by
    its angle about ``axis`` through ``center``.

    Args:
        angle_fn: ``angle_fn(points, t) -> (V,)`` angles in radians; ``points`` is ``(V, 3)``
            float64, ``t`` the normalized time. Must be vectorized (numpy), not per vertex.
        axis: ``(3,)`` rotation axis (Param).
        center: ``(3,)`` point on the axis (Param).
        positions: ``"rest"`` (default): the function sees the bound mesh's rest positions (no
            device → host copy; the lab's "angle depends on the original coordinates").
            ``"input"``: it sees this frame's ``points_in`` (one copy to the host per frame,
            into a buffer allocated in :meth:`bind`), for use after other deformers.
        name: Label.

    Raises:
        DeformerError: On a zero axis, an unknown ``positions``, or when ``angle_fn`` returns
            something that is not ``V`` finite numbers.
    """

    name = "position_rotation"

    def __init__(self, angle_fn: Callable[[np.ndarray, float], Any], axis: Param = (0.0, 1.0, 0.0),
                 center: Param = (0.0, 0.0, 0.0), *, positions: str = "rest",
                 name: str = "position_rotation"):
        if not callable(angle_fn):
            raise DeformerError(f"{name}: angle_fn must be callable, got {angle_fn!r}")
        if positions not in ("rest", "input"):
            raise DeformerError(f"{name}: positions must be 'rest' or 'input', got {positions!r}")
        self.angle_fn, self.axis, self.center = angle_fn, axis, center
        self.positions, self.name = positions, name
        _check_now(lambda t: (_axis(axis, t, "axis", name), _vec3(center, t, "center", name)),
                   axis, center)

    def bind(self, mesh: Mesh, device: wp.context.Device | str | None = None) -> None:
        super().bind(mesh, device)
        v = mesh.vertex_count
        self._rest = np.array(mesh.points, dtype=np.float64)
        self._angles = StagedArray(v, float, self.device)
        self._input_host = None
        if self.positions == "input":
            self._input_host = wp.zeros(v, dtype=wp.vec3, device="cpu", pinned=self.device.is_cuda)

    def angles(self, points: np.ndarray, t: float) -> np.ndarray:
        """``(V,)`` float64 angles of ``angle_fn`` at ``points``, validated."""
        values = np.asarray(self.angle_fn(points, t), dtype=np.float64)
        values = np.broadcast_to(values, (points.shape[0],)) if values.ndim == 0 else values
        if values.shape != (points.shape[0],):
            raise DeformerError(
                f"{self.name}: angle_fn must return {points.shape[0]} angles, "
                f"got shape {values.shape}"
            )
        if not np.isfinite(values).all():
            bad = int(np.flatnonzero(~np.isfinite(values))[0])
            raise DeformerError(f"{self.name}: angle_fn returned {values[bad]} at vertex {bad}")
        return values

    def apply(self, points_in: wp.array, points_out: wp.array, time: FrameTime) -> None:
        if self.positions == "input":
            wp.copy(self._input_host, points_in)
            wp.synchronize_device(self.device)
            points = self._input_host.numpy().astype(np.float64)
        else:
            points = self._rest
        angles = self._angles.upload(self.angles(points, time.t))
        axis = _axis(self.axis, time.t, "axis", self.name)
        center = _vec3(self.center, time.t, "center", self.name)
        launch_elements(
            rigid_kernels.rotate_points_kernel,
            points_in.shape[0],
            inputs=[points_in, angles, _vec(axis), _vec(center)],
            outputs=[points_out],
            device=self.device,
        )
