"""A skeletal frame entirely on the device: clock, pose sampling, FK, skinning and normals.

:func:`compile_clip` turns a :class:`~warpskin.animation.SkeletonAnimation` into tables that
:mod:`warpskin.kernels.tracks` samples in a kernel from a device-side time. Keyframes (linear),
rotation keys (slerp), constants, axis-angle rotations with constant, keyed or
:class:`Oscillation` angles and relative rotations compile exactly; a component given as any
other Python function (and a ``matrix=`` track) cannot run on the device, so that joint is
*baked*: sampled on the host once per frame of the timeline into keys, which the kernel then
reproduces exactly at every frame (in between, it interpolates the baked keys). Clips of
:mod:`warpskin.importers.gltf` sample their channels through Python functions (LINEAR, STEP and
CUBICSPLINE samplers), so they are baked: exact at every frame of the timeline.

:class:`DeviceFrame` owns every buffer of a frame and records, in order: the clock kernel
(frame counter → time value, then the counter steps), track sampling, forward kinematics,
for DQS the dual quaternion conversion, skinning and vertex normals. On CUDA these launches
are captured once as a CUDA graph; :meth:`DeviceFrame.step` replays it, so a frame costs one
graph launch and no host work (no sampling, no upload, no allocation). On the CPU
:meth:`DeviceFrame.step` launches the same kernels. Each vertex's influences are stored in
increasing joint order (:func:`warpskin.skinning.sort_influences`), so that neighbouring GPU
threads gather the same matrices.

Under capture the DQS shortcuts of :class:`warpskin.deform.skin.Skinning` (rigid, aligned)
are not taken: the general kernel is recorded, correct for every pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .animation import AxisAngleRotation, JointTrack, RotationKeys, SkeletonAnimation
from .errors import SkeletonError
from .kernels import skinning as skinning_kernels
from .kernels import tracks as tk
from .launch import launch_elements
from .mesh import Mesh
from .normals import launch_vertex_normals, vertex_fans, weighting_code
from .params import Keyframes
from .skinning import (
    RIGID_TOLERANCE,
    DualQuatBuffers,
    check_method,
    influence_views,
    launch_skin,
    sort_influences,
)
from .timeline import Timeline
from .transforms import quat_sign_continuous
from .weights import SkinWeights

__all__ = ["DeviceClip", "DeviceFrame", "Oscillation", "compile_clip"]


@dataclass(frozen=True)
class Oscillation:
    """A procedural angle ``offset + amplitude · sin(omega · time + phase)`` (radians).

    Callable like any function of time (the host sampler calls it); :func:`compile_clip`
    recognizes it as an :func:`~warpskin.animation.axis_angle_rotation` angle and evaluates it
    in the kernel instead of baking it.

    Attributes:
        amplitude: Radians.
        omega: Angular frequency (radians per unit of the tracks' time).
        phase: Radians.
        offset: Radians added to the oscillation.
    """

    amplitude: float
    omega: float = 2.0 * math.pi
    phase: float = 0.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        values = (self.amplitude, self.omega, self.phase, self.offset)
        if not all(math.isfinite(float(v)) for v in values):
            raise SkeletonError(f"Oscillation parameters must be finite, got {values}")

    def __call__(self, time: float) -> float:
        return self.offset + self.amplitude * math.sin(self.omega * time + self.phase)


@dataclass(frozen=True, eq=False)
class DeviceClip:
    """An animation compiled for :func:`~warpskin.kernels.tracks.sample_joint_tracks_kernel`.

    Attributes:
        device: The Warp device of the arrays.
        channels: ``(J, 10)`` int32 modes and key ranges (see :mod:`warpskin.kernels.tracks`).
        axis: ``(J,)`` ``wp.vec3`` axes of axis-angle rotations.
        rest_rotation: ``(J,)`` ``wp.vec4`` rest rotations (relative tracks).
        key_times: ``(K,)`` float32 key times.
        key_values: ``(K,)`` ``wp.vec4`` key values.
        baked: Joints sampled on the host per frame of the timeline (Python functions, matrix
            tracks), in stored order.
    """

    device: wp.context.Device
    channels: wp.array
    axis: wp.array
    rest_rotation: wp.array
    key_times: wp.array
    key_values: wp.array
    baked: tuple[int, ...]

    @property
    def joint_count(self) -> int:
        return self.channels.shape[0]

    def launch(self, clock_time: wp.array, local_out: wp.array) -> None:
        """Sample every joint at ``clock_time[0]`` into ``local_out`` (no allocation).

        Args:
            clock_time: ``(1,)`` float32 time value on :attr:`device`.
            local_out: ``(J,)`` ``wp.mat44`` local transforms.
        """
        launch_elements(
            tk.sample_joint_tracks_kernel,
            self.joint_count,
            inputs=[
                clock_time,
                self.channels,
                self.axis,
                self.rest_rotation,
                self.key_times,
                self.key_values,
            ],
            outputs=[local_out],
            device=self.device,
        )


class _Tables:
    """Host-side growing key tables of :func:`compile_clip`."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self.values: list[np.ndarray] = []

    def add(self, times, values) -> tuple[int, int]:
        """Append keys; ``(start, count)``. ``values`` ``(K, D)`` with ``D ≤ 4``."""
        values = np.asarray(values, dtype=np.float64)
        values = values.reshape(len(values), -1)
        padded = np.zeros((len(values), 4))
        padded[:, : values.shape[1]] = values
        start = len(self.times)
        self.times += [float(t) for t in np.atleast_1d(times)]
        self.values += list(padded)
        return start, len(values)

    def constant(self, value) -> tuple[int, int, int]:
        start, count = self.add([0.0], [np.asarray(value, dtype=np.float64).ravel()])
        return int(tk.CONSTANT), start, count


def _vector(param, width: int, name: str, what: str) -> np.ndarray:
    v = np.asarray(param, dtype=np.float64).ravel()
    if what == "scale" and v.size == 1:
        v = np.full(3, float(v[0]))
    if v.shape != (width,) or not np.isfinite(v).all():
        raise SkeletonError(f"joint {name!r}: {what} must be {width} finite numbers, got {v}")
    return v


def _linear(tables: _Tables, keys: Keyframes, width: int, name: str, what: str):
    values = keys.values.reshape(len(keys.times), -1)
    if what == "scale" and values.shape[1] == 1:
        values = np.repeat(values, 3, axis=1)
    if values.shape[1] != width:
        raise SkeletonError(
            f"joint {name!r}: {what} keyframes need {width} values per key, got {values.shape[1]}"
        )
    start, count = tables.add(keys.times, values)
    return int(tk.LINEAR), start, count


def _vector_channel(tables: _Tables, param, rest: np.ndarray, name: str, what: str):
    """``(mode, start, count)`` of a translation or scale, or None if it must be baked."""
    if param is None:
        return tables.constant(rest)
    if isinstance(param, Keyframes):
        return _linear(tables, param, 3, name, what)
    if callable(param):
        return None
    return tables.constant(_vector(param, 3, name, what))


def _rotation_channel(tables: _Tables, track: JointTrack, rest_q: np.ndarray, name: str):
    """``(mode, start, count, axis)`` of a rotation, or None if it must be baked."""
    rot = track.rotation
    no_axis = np.zeros(3)
    if rot is None:
        q = np.array([0.0, 0.0, 0.0, 1.0]) if track.relative_rotation else rest_q
        return (*tables.constant(q), no_axis)
    if isinstance(rot, RotationKeys):
        return (int(tk.SLERP), *tables.add(rot.times, rot.rotations), no_axis)
    if isinstance(rot, AxisAngleRotation):
        angle, axis = rot.angle, rot.axis
        if isinstance(angle, Oscillation):
            params = [angle.offset, angle.amplitude, angle.omega, angle.phase]
            return (int(tk.AXIS_OSCILLATE), *tables.add([0.0], [params]), axis)
        if isinstance(angle, Keyframes):
            if angle.values.size != len(angle.times):
                raise SkeletonError(f"joint {name!r}: angle keyframes need one value per key")
            return (int(tk.AXIS_LINEAR), *tables.add(angle.times, angle.values), axis)
        if callable(angle):
            return None
        half = 0.5 * float(angle)
        return (*tables.constant(np.append(axis * math.sin(half), math.cos(half))), no_axis)
    if callable(rot):
        return None
    q = _vector(rot, 4, name, "rotation")
    if not np.linalg.norm(q) > 1e-12:
        raise SkeletonError(f"joint {name!r}: rotation is a zero quaternion")
    return (*tables.constant(q), no_axis)


def _bake_times(animation: SkeletonAnimation, timeline: Timeline | None, name: str) -> np.ndarray:
    if timeline is None:
        raise SkeletonError(
            f"joint {name!r}: its track calls a Python function, which cannot run on the "
            "device; give a timeline so that it is baked per frame (or use keyframes or "
            "Oscillation angles)"
        )
    return np.array([animation.time_value(time) for time in timeline])


def compile_clip(
    animation: SkeletonAnimation,
    *,
    timeline: Timeline | None = None,
    device: wp.context.Device | str | None = None,
) -> DeviceClip:
    """Compile ``animation`` for sampling on ``device`` (see the module docstring).

    Args:
        animation: The clip (any time unit; the device clock gives the same time values).
        timeline: Frames at which joints driven by Python functions are baked; needed only
            when there are such joints.
        device: Warp device of the tables.

    Returns:
        The :class:`DeviceClip`.

    Raises:
        SkeletonError: A bad constant, or a joint that must be baked and no timeline.
    """
    skeleton = animation.skeleton
    count = skeleton.joint_count
    names = skeleton.names
    rest_t, rest_r, rest_s = skeleton.rest_trs()
    tables = _Tables()
    channels = np.zeros((count, tk.CHANNEL_COLUMNS), dtype=np.int32)
    axes = np.zeros((count, 3))
    baked: list[int] = []
    for j in range(count):
        track = animation.tracks.get(j)
        if track is None:
            rows = [tables.constant(rest_t[j]), tables.constant(rest_r[j])]
            rows.append(tables.constant(rest_s[j]))
            channels[j, :9] = np.ravel(rows)
            continue
        parts = None
        if track.matrix is None:
            t = _vector_channel(tables, track.translation, rest_t[j], names[j], "translation")
            r = _rotation_channel(tables, track, rest_r[j], names[j])
            s = _vector_channel(tables, track.scale, rest_s[j], names[j], "scale")
            if t is not None and r is not None and s is not None:
                parts = (t, r, s)
        if parts is None:
            baked.append(j)
            continue
        t, r, s = parts
        channels[j, :9] = [*t, *r[:3], *s]
        channels[j, 9] = int(track.relative_rotation)
        axes[j] = r[3]
    if baked:
        times = _bake_times(animation, timeline, names[baked[0]])
        translations, rotations, scales = animation.sample_trs_many(times)
        for j in baked:
            # sign-continuous keys: slerp takes the short arc anyway
            q = quat_sign_continuous(rotations[:, j])
            start_t, n = tables.add(times, translations[:, j])
            start_r, _ = tables.add(times, q)
            start_s, _ = tables.add(times, scales[:, j])
            channels[j, :9] = [tk.LINEAR, start_t, n, tk.SLERP, start_r, n, tk.LINEAR, start_s, n]
    device = wp.get_device(device)
    rest_rotation = np.asarray(rest_r, dtype=np.float32).reshape(count, 4)
    return DeviceClip(
        device=device,
        channels=wp.array(channels, dtype=wp.int32, device=device),
        axis=wp.array(axes.astype(np.float32), dtype=wp.vec3, device=device),
        rest_rotation=wp.array(rest_rotation, dtype=wp.vec4, device=device),
        key_times=wp.array(np.asarray(tables.times, np.float32), dtype=wp.float32, device=device),
        key_values=wp.array(
            np.asarray(tables.values, np.float32).reshape(-1, 4), dtype=wp.vec4, device=device
        ),
        baked=tuple(baked),
    )


class DeviceFrame:
    """Every buffer of a skinned frame on one device, replayed as one CUDA graph on CUDA.

    Args:
        mesh: The mesh in bind pose.
        skeleton: Its skeleton.
        animation: Joint tracks of ``skeleton``.
        weights: Skinning weights ``(V, K)``.
        timeline: Frames of the clock (it wraps after the last); also where joints driven by
            Python functions are baked (:func:`compile_clip`).
        method: ``"lbs"`` or ``"dqs"``.
        normals: Vertex normal weighting (``"area"``, ``"angle"``, ``"uniform"``) or None to
            skip them.
        device: Warp device.
        graph: On CUDA, capture the frame as a CUDA graph (False: launch kernel by kernel).
        frame_step: Frames the clock advances per :meth:`step` (0 holds the frame: each step
            recomputes it, as a benchmark wants).
        springs: Spring bones (:class:`warpskin.dynamics.SpringSet`) stepped in the frame,
            after the clip's sampling, as a real-time player does: one step of
            ``max(frame_step, 1) / fps`` seconds per :meth:`step`, from the rest state under
            frame 0's pose (the clock's wrap does not reset them).

    Attributes:
        points: ``(V,)`` ``wp.vec3`` skinned positions of the last frame stepped.
        normals: ``(V,)`` ``wp.vec3`` its unit normals (None without normals).
        clip: The :class:`DeviceClip`.
        skeleton_buffers: :class:`~warpskin.skeleton.DeviceSkeleton` (local, world, skin).
        clock_frame: ``(1,)`` int32 device frame counter (the frame the next step shows).
        clock_time: ``(1,)`` float32 time value of the last frame stepped.
    """

    def __init__(
        self,
        mesh: Mesh,
        skeleton,
        animation: SkeletonAnimation,
        weights: SkinWeights,
        *,
        timeline: Timeline,
        method: str = "lbs",
        normals: str | None = "area",
        device: wp.context.Device | str | None = None,
        graph: bool = True,
        frame_step: int = 1,
        springs=None,
    ):
        if animation.skeleton is not skeleton:
            raise SkeletonError("the animation belongs to another skeleton")
        self.method = check_method(method)
        if normals is not None:
            weighting_code(normals)  # raises for an unknown weighting
        weights.check(mesh.vertex_count, skeleton.joint_count)
        self.device = device = wp.get_device(device)
        self.timeline = timeline
        self._frame_step = int(frame_step)
        self.clip = compile_clip(animation, timeline=timeline, device=device)
        self.skeleton_buffers = skeleton.to_device(device)
        self._mesh = mesh.to_device(device)
        self._rest = self._mesh.points
        # influences sorted by joint: neighbouring GPU threads gather the same matrices
        indices, values = sort_influences(weights.joint_indices, weights.joint_weights)
        self._indices, self._weights = influence_views(
            wp.array(indices, dtype=wp.int32, device=device),
            wp.array(values, dtype=wp.float32, device=device),
        )
        self._dual_quats = DualQuatBuffers.allocate(skeleton.joint_count, device)
        self.points = wp.empty_like(self._rest)
        self._weighting = normals
        self.normals = wp.empty_like(self._rest) if normals is not None else None
        if normals is not None:
            self._fans = vertex_fans(self._mesh)
        self.clock_frame = wp.zeros(1, dtype=wp.int32, device=device)
        self.clock_time = wp.zeros(1, dtype=wp.float32, device=device)
        frames = timeline.frame_count
        if animation.time_unit == "t":
            self._time_per_frame = 1.0 / max(frames - 1, 1)
        else:
            self._time_per_frame = 1.0 / float(timeline.fps)
        self._springs = None
        if springs:
            from .dynamics.model import SpringModel

            self._springs = SpringModel(skeleton, springs, device)
            self._spring_state, self._spring_next = self._springs.state(), self._springs.state()
            self._spring_dt = max(self._frame_step, 1) / float(timeline.fps)
        self._graph = None
        if graph and device.is_cuda:
            self._record()  # load every module outside the capture
            wp.synchronize_device(device)
            with wp.ScopedCapture(device=device) as capture:
                self._record()
            self._graph = capture.graph
        if self._springs is not None:  # rest state under frame 0's pose
            self.clock_time.zero_()
            self.clip.launch(self.clock_time, self.skeleton_buffers.local)
            self._springs.init(self._spring_state, self.skeleton_buffers)
        self.seek(0)

    @property
    def uses_graph(self) -> bool:
        """Whether :meth:`step` replays a CUDA graph."""
        return self._graph is not None

    def seek(self, frame: int) -> None:
        """Set the device clock so that the next :meth:`step` shows ``frame`` (host work)."""
        frames = self.timeline.frame_count
        self.clock_frame.fill_(int(frame) % frames)

    def _record(self) -> None:
        device = self.device
        wp.launch(
            tk.advance_clock_kernel,
            dim=1,
            inputs=[
                self.timeline.frame_count, self._time_per_frame, self._frame_step, self.clock_frame
            ],
            outputs=[self.clock_time],
            device=device,
        )
        sk = self.skeleton_buffers
        self.clip.launch(self.clock_time, sk.local)
        if self._springs is not None:  # the step ends with FK of the simulated pose
            self._springs.step(self._spring_state, self._spring_next, self._spring_dt, sk)
            self._spring_state.assign(self._spring_next)
        else:
            sk.update()  # FK: per joint, or one parent-first pass past FK_WALK_DEPTH
        dq = None
        if self.method == "dqs":
            dq = self._dual_quats
            launch_elements(
                skinning_kernels.convert_skin_dual_quats_kernel,
                sk.joint_count,
                inputs=[sk.skin, RIGID_TOLERANCE],
                outputs=[dq.real, dq.dual, dq.stretch, dq.rigid, dq.packed],
                device=device,
            )
        launch_skin(
            self._rest,
            self._indices,
            self._weights,
            sk.skin,
            self.points,
            method=self.method,
            dual_quats=dq,
        )
        if self.normals is not None:
            launch_vertex_normals(
                self._mesh, self.points, self.normals, weighting=self._weighting, fans=self._fans
            )

    def step(self) -> None:
        """Show the clock's frame in :attr:`points` / :attr:`normals`, then advance the clock.

        On CUDA with a graph: one ``wp.capture_launch`` (asynchronous; no host work).
        """
        if self._graph is not None:
            wp.capture_launch(self._graph)
        else:
            self._record()
