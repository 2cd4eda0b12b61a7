"""The frames of a bake, evaluated ahead of the USD writer and handed to it on the host.

A *frame source* evaluates frame ``k`` into one of two slots while the writer writes frame
``k − 1`` from the other (double buffering; :func:`stream_frames`):

* :class:`SceneFrames` steps the scene's :class:`~warpskin.scene.Evaluator` (any scene), one
  :class:`~warpskin.scene.State` per slot. On the CPU the evaluation runs in a worker thread
  (Warp's CPU kernels release the GIL); on CUDA in the calling thread, the results copied
  asynchronously into pinned buffers as below.
* :class:`DeviceFrames` runs one :class:`~warpskin.device_frame.DeviceFrame` per skinned mesh
  (clock, track sampling, FK, skinning, normals: one CUDA graph launch per frame), launches the
  finiteness check, and copies points, normals and the check's flags into *pinned* host
  buffers of the slot, then records a CUDA event; the writer waits on that event only when it
  takes the slot. Everything is enqueued on the device's stream in order (graph ``k``, copies
  ``k``, event ``k``, graph ``k + 1`` …), so slot ``k mod 2`` is overwritten only by frame
  ``k + 2``, submitted after frame ``k`` was written. On the CPU the same source runs the
  kernels one by one in the worker thread and copies host to host.

Everything a frame writes that needs the animation (rig joint values, bones, helper spheres)
is sampled on the evaluating side too: the animation's samplers reuse their buffers and must
not be used from two threads.
"""

from __future__ import annotations

import time as _time
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from ..atomic import deferred_signals
from ..errors import SceneError
from ..kernels.finite import find_non_finite_points_kernel
from ..launch import launch_elements
from ..scene import Evaluator, Model
from ..skinning import check as check_skinning
from ..timeline import FrameTime, Timeline

__all__ = ["FRAME_SOURCES", "DeviceFrames", "Frame", "ObjectFrame", "SceneFrames",
           "device_frame_ready", "first_non_finite", "stream_frames"]

#: ``frame_source=`` values of :func:`warpskin.usd.bake.bake_scene`.
FRAME_SOURCES = ("auto", "scene", "device")

#: Points per thread of the finiteness reduction: the host reads ``ceil(V / 32)`` ints per check
#: (a million points: 31 250 runs, enough for a CPU launch to be split over the cores).
_FINITE_RUN = 32


#: Bytes of points and normals per frame from which a CUDA bake of the scene evaluator runs its
#: frames in a worker thread (H100 host: the 100k dragon's bake 1.32× → 1.20× the writer's
#: time; the 3,014-vertex human would drop from 334 to 233 frames/s).
THREADED_FRAME_BYTES = 1_000_000


def _finite_blocks(n: int) -> int:
    return max(1, -(-n // _FINITE_RUN))


def _launch_finite_check(points: wp.array, flags: wp.array) -> None:
    """Write each run's first non-finite index (or −1) into ``flags`` (no host wait)."""
    launch_elements(find_non_finite_points_kernel, flags.shape[0],
                    inputs=[points, _FINITE_RUN], outputs=[flags], device=points.device)


def _first_flagged(flags: np.ndarray) -> int:
    bad = flags[flags >= 0]
    return int(bad[0]) if bad.size else -1


def first_non_finite(points: wp.array, flags: wp.array | None = None) -> int:
    """Index of the first point with a NaN or infinite coordinate, or −1 when all are finite.

    A device reduction (``kernels/finite.py``): each thread scans a run of
    :data:`_FINITE_RUN` points; the host reads one int per run.

    Args:
        points: ``(V,)`` ``wp.vec3`` points on any device.
        flags: Optional ``(ceil(V / 32),)`` int32 scratch on the same device (allocated when
            None or of another size).
    """
    blocks = _finite_blocks(points.shape[0])
    if flags is None or flags.shape[0] != blocks or flags.device != points.device:
        flags = wp.empty(blocks, dtype=wp.int32, device=points.device)
    _launch_finite_check(points, flags)
    found = flags.numpy()
    check_skinning(points.device)  # the host has waited: raise what public skinning recorded
    return _first_flagged(found)


def _blame(model_object, time) -> tuple[str, int]:
    """The first step of an object's evaluation at ``time`` giving non-finite points.

    Only called once a frame failed the check: it evaluates the skinning and each deformer
    again into fresh buffers (allocating) and checks after each.
    """
    obj = model_object.object
    steps = [("skinning", obj.skinning)] if obj.skinning is not None else []
    steps += [(f"deformer {k} ({getattr(d, 'name', type(d).__name__)})", d)
              for k, d in enumerate(model_object.stack.deformers)]
    source = model_object.device_mesh.points
    for label, deformer in steps:
        target = wp.empty_like(source)
        deformer.apply(source, target, time)
        bad = first_non_finite(target)
        if bad >= 0:
            return label, bad
        source = target
    return "the evaluation", first_non_finite(source)


def _non_finite_error(time: FrameTime, name: str, label: str, vertex: int) -> SceneError:
    return SceneError(f"frame {time.frame}: object {name!r}: {label} produced non-finite "
                      f"points (vertex {vertex}); nothing was written")


def _normals_error(time: FrameTime, name: str) -> SceneError:
    return SceneError(f"frame {time.frame}: object {name!r}: non-finite vertex normals (points "
                      "too large for float32 products?); nothing was written")


@dataclass(frozen=True)
class ObjectNeeds:
    """What the writers of one scene object take per frame.

    Attributes:
        points: Evaluated points and normals (a point cache, or a rig's invisible baked mesh).
        bones: The skeleton's bones as curves (a point cache whose skeleton no rig draws).
    """

    points: bool
    bones: bool


@dataclass
class ObjectFrame:
    """One object's share of a frame, on the host.

    Attributes:
        points: ``(V, 3)`` float32 points (a view of the slot's buffer: valid until the slot is
            reused), or None.
        normals: ``(V, 3)`` float32 unit normals, or None.
        helpers: The object's helper spheres at the frame.
        bones: ``(B, 2, 3)`` bone segments (:func:`~warpskin.usd.helpers.bone_curve_points`),
            or None.
    """

    points: np.ndarray | None = None
    normals: np.ndarray | None = None
    helpers: list = field(default_factory=list)
    bones: np.ndarray | None = None


@dataclass
class Frame:
    """Everything one frame writes: per object, then per rig (``RigSampler.sample`` values)."""

    time: FrameTime
    objects: list[ObjectFrame]
    rigs: list


def _bone_segments(skinning, time: FrameTime, world: np.ndarray | None = None) -> np.ndarray:
    from .helpers import bone_curve_points
    from .skel import rig_parts

    skeleton, animation, _, _ = rig_parts(skinning)
    if world is None:
        world = skeleton.world_transforms(animation.sample_local(time))
    return bone_curve_points(world, skeleton.parents)


class _HostCopies:
    """Per-slot host copies of objects' points, normals and finiteness flags.

    :meth:`enqueue` launches the finiteness check of both arrays into device flags and copies
    the arrays and flags into the slot's host buffers; on CUDA the buffers are pinned, so the
    copies are asynchronous, all on the device's stream, and :meth:`record` puts the slot's
    event after them. :meth:`wait` blocks until the slot's copies are done.

    Args:
        device: The device the arrays live on.
        sizes: Vertex count per object index.
    """

    def __init__(self, device: wp.context.Device, sizes: dict[int, int]):
        self.device = device
        pinned = device.is_cuda
        self._flags: dict[int, tuple[wp.array, wp.array]] = {}
        self._host: list[dict[int, tuple[wp.array, ...]]] = [{}, {}]
        for k, count in sizes.items():
            blocks = _finite_blocks(count)
            self._flags[k] = (wp.empty(blocks, dtype=wp.int32, device=device),
                              wp.empty(blocks, dtype=wp.int32, device=device))
            for slot in (0, 1):
                self._host[slot][k] = (
                    wp.empty(count, dtype=wp.vec3, device="cpu", pinned=pinned),
                    wp.empty(count, dtype=wp.vec3, device="cpu", pinned=pinned),
                    wp.empty(blocks, dtype=wp.int32, device="cpu", pinned=pinned),
                    wp.empty(blocks, dtype=wp.int32, device="cpu", pinned=pinned),
                )
        self._events = [wp.Event(device), wp.Event(device)] if device.is_cuda else None

    def enqueue(self, slot: int, k: int, points: wp.array, normals: wp.array) -> None:
        """Check and copy object ``k``'s ``points`` and ``normals`` into ``slot``."""
        points_flags, normals_flags = self._flags[k]
        _launch_finite_check(points, points_flags)
        _launch_finite_check(normals, normals_flags)
        host = self._host[slot][k]
        for target, source in zip(host, (points, normals, points_flags, normals_flags)):
            wp.copy(target, source)  # pinned destination: asynchronous on CUDA

    def record(self, slot: int) -> None:
        """Mark the end of ``slot``'s copies on the stream (CUDA)."""
        if self._events is not None:
            self.device.stream.record_event(self._events[slot])

    def wait(self, slot: int) -> None:
        """Block until ``slot``'s copies are on the host."""
        if self._events is not None:
            wp.synchronize_event(self._events[slot])
            check_skinning(self.device)  # the host has waited: raise what skinning recorded

    def arrays(self, slot: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Host views of object ``k``'s points and normals in ``slot``."""
        points, normals, _, _ = self._host[slot][k]
        return points.numpy(), normals.numpy()

    def first_bad(self, slot: int, k: int) -> tuple[int, int]:
        """``(first non-finite point, first non-finite normal)`` of ``slot`` (−1: none)."""
        _, _, points_flags, normals_flags = self._host[slot][k]
        return _first_flagged(points_flags.numpy()), _first_flagged(normals_flags.numpy())


class SceneFrames:
    """Frames of the scene's :class:`~warpskin.scene.Evaluator` (see the module docstring).

    On the CPU each slot is a :class:`~warpskin.scene.State` read in place (zero-copy) by the
    writer; on CUDA the state's points and normals are copied asynchronously into the slot's
    pinned buffers (:class:`_HostCopies`), so the device evaluates frame ``k + 1`` while the
    host writes frame ``k``.

    Args:
        model: The finalized scene.
        evaluator: Its evaluator.
        state: A state of ``model`` (slot 0; slot 1 is allocated here).
        needs: One :class:`ObjectNeeds` per model object.
        rigs: One :class:`~warpskin.usd.skel.RigSampler` per rig written.
        host_copies: Copy into per-slot host buffers (:class:`_HostCopies`) instead of reading
            the states in place; None: on CUDA only (True on the CPU tests that path).
    """

    name = "scene"

    def __init__(self, model: Model, evaluator: Evaluator, state, needs: Sequence[ObjectNeeds],
                 rigs: Sequence, *, host_copies: bool | None = None):
        self.model = model
        self.evaluator = evaluator
        self.needs = list(needs)
        self.rigs = list(rigs)
        self.evaluate = any(n.points for n in self.needs)
        self.states = [state, model.state() if self.evaluate else state]
        # CPU: one worker thread (the kernels release the GIL). CUDA: the worker runs the
        # Python side of a frame (the deformers' host work, the launches, the copies'
        # enqueueing) beside the writer only where the writer's copies of large frames leave
        # it the GIL; for small frames a hand-off per frame costs more than it hides
        # (:data:`THREADED_FRAME_BYTES`, docs/BAKE.md)
        frame_bytes = sum(b.points.capacity + b.normals.capacity
                          for b, n in zip(state.objects, self.needs) if n.points)
        self.threaded = model.device.is_cpu or frame_bytes >= THREADED_FRAME_BYTES
        self.evaluate_seconds = 0.0
        self._copies = None
        if model.device.is_cuda if host_copies is None else host_copies:
            self._copies = _HostCopies(model.device, {
                k: o.device_mesh.vertex_count
                for k, (o, n) in enumerate(zip(model.objects, self.needs)) if n.points})
        self._frames: list[Frame | None] = [None, None]

    def _check_finite(self, points: np.ndarray, normals: np.ndarray, model_object,
                      time: FrameTime) -> None:
        """Raise for non-finite host ``points`` or ``normals`` (and what skinning recorded).

        numpy on the host arrays: 0.04 ms for 100k points, a tenth of the device reduction's
        launches and host read on the CPU.
        """
        check_skinning(self.model.device)  # the host has waited: raise what skinning recorded
        if not np.isfinite(points).all():
            label, vertex = _blame(model_object, time)
            raise _non_finite_error(time, model_object.object.name, label, vertex)
        if not np.isfinite(normals).all():
            raise _normals_error(time, model_object.object.name)

    def submit(self, time: FrameTime, slot: int) -> None:
        """Evaluate ``time`` into ``slot`` and gather what it writes.

        CPU: synchronous (the evaluation and the finiteness check are done on return). CUDA:
        the launches and copies are enqueued; :meth:`collect` waits for them.
        """
        t0 = _time.perf_counter()
        state = self.states[slot]
        copies = self._copies
        if self.evaluate:
            self.evaluator.step(state, time)
            if copies is None:
                wp.synchronize_device(self.model.device)
        objects = []
        for k, (needs, model_object) in enumerate(zip(self.needs, self.model.objects)):
            part = ObjectFrame(helpers=model_object.helpers(time))
            if needs.points:
                buffers = state.objects[k]
                if copies is None:  # CPU: read in place, checked now
                    part.points, part.normals = buffers.points.numpy(), buffers.normals.numpy()
                    self._check_finite(part.points, part.normals, model_object, time)
                else:
                    copies.enqueue(slot, k, buffers.points, buffers.normals)
                    part.points, part.normals = copies.arrays(slot, k)
            if needs.bones:
                skinning = model_object.object.skinning
                device_skeleton = getattr(skinning, "device_skeleton", None)
                world = None
                if copies is None and self.evaluate and device_skeleton is not None:
                    world = device_skeleton.world.numpy().astype(np.float64)  # this frame's FK
                part.bones = _bone_segments(skinning, time, world)
            objects.append(part)
        if copies is not None:
            copies.record(slot)
        self._frames[slot] = Frame(time, objects, [rig.sample(time) for rig in self.rigs])
        self.evaluate_seconds += _time.perf_counter() - t0

    def collect(self, slot: int) -> Frame:
        """The frame submitted into ``slot`` (CUDA: once its copies are done and checked)."""
        frame = self._frames[slot]
        copies = self._copies
        if copies is not None:
            t0 = _time.perf_counter()
            copies.wait(slot)
            self.evaluate_seconds += _time.perf_counter() - t0
            for k, needs in enumerate(self.needs):
                if not needs.points:
                    continue
                model_object = self.model.objects[k]
                points_bad, normals_bad = copies.first_bad(slot, k)
                if points_bad >= 0:
                    label, vertex = _blame(model_object, frame.time)
                    raise _non_finite_error(frame.time, model_object.object.name, label, vertex)
                if normals_bad >= 0:
                    raise _normals_error(frame.time, model_object.object.name)
        return frame


def device_frame_ready(model: Model, needs: Sequence[ObjectNeeds]) -> str | None:
    """None when every object needing points can run as a DeviceFrame, else why not."""
    from ..deform.skin import Skinning

    for model_object, need in zip(model.objects, needs):
        obj = model_object.object
        if not need.points:
            continue
        if not isinstance(obj.skinning, Skinning) or not obj.skin_only:
            return f"{obj.name}: not skinned only (deformers after the skinning, or none)"
        if obj.skinning.weights is None:
            return f"{obj.name}: no skinning weights"
        if obj.skinning.blend_shapes:
            return f"{obj.name}: blend shapes (a device frame has no blend-shape stage)"
    return None


class DeviceFrames:
    """Frames of one :class:`~warpskin.device_frame.DeviceFrame` per skinned mesh (module doc).

    Args:
        model: The finalized scene; every object needing points is skinned only
            (:func:`device_frame_ready`).
        needs: One :class:`ObjectNeeds` per model object.
        rigs: One :class:`~warpskin.usd.skel.RigSampler` per rig written.
        timeline: The scene's timeline (the device clock's frames).
        first: The first frame to be submitted (the clocks start there and step by one).
    """

    name = "device"

    def __init__(self, model: Model, needs: Sequence[ObjectNeeds], rigs: Sequence,
                 timeline: Timeline, first: int):
        from ..device_frame import DeviceFrame

        self.model = model
        self.needs = list(needs)
        self.rigs = list(rigs)
        self.threaded = model.device.is_cpu
        self.evaluate_seconds = 0.0
        self.frames: dict[int, DeviceFrame] = {}
        for k, (model_object, need) in enumerate(zip(model.objects, self.needs)):
            if not need.points:
                continue
            obj = model_object.object
            skin = obj.skinning
            frame = DeviceFrame(obj.mesh, skin.skeleton, skin.animation, skin.weights,
                                timeline=timeline, method=skin.method,
                                normals=obj.normal_weighting, device=model.device)
            frame.seek(first)
            self.frames[k] = frame
        self._copies = _HostCopies(model.device, {
            k: frame.points.shape[0] for k, frame in self.frames.items()})
        self._pending: list[Frame | None] = [None, None]

    @property
    def uses_graph(self) -> bool:
        """Whether every frame is one CUDA graph launch per mesh."""
        return bool(self.frames) and all(f.uses_graph for f in self.frames.values())

    def submit(self, time: FrameTime, slot: int) -> None:
        """Enqueue frame ``time`` (the clocks' next frame) and its copies into ``slot``.

        On CUDA nothing here waits for the device; the host samples the rigs, bones and
        helpers meanwhile.
        """
        t0 = _time.perf_counter()
        for k, frame in self.frames.items():
            frame.step()
            self._copies.enqueue(slot, k, frame.points, frame.normals)
        self._copies.record(slot)
        objects = []
        for k, (needs, model_object) in enumerate(zip(self.needs, self.model.objects)):
            part = ObjectFrame(helpers=model_object.helpers(time))
            if needs.points:
                part.points, part.normals = self._copies.arrays(slot, k)
            if needs.bones:  # host FK: the device's joints are the next frame's by now
                part.bones = _bone_segments(model_object.object.skinning, time)
            objects.append(part)
        self._pending[slot] = Frame(time, objects, [rig.sample(time) for rig in self.rigs])
        self.evaluate_seconds += _time.perf_counter() - t0

    def collect(self, slot: int) -> Frame:
        """Wait for ``slot``'s copies; check its points and normals; the frame."""
        t0 = _time.perf_counter()
        self._copies.wait(slot)
        self.evaluate_seconds += _time.perf_counter() - t0
        frame = self._pending[slot]
        for k in self.frames:
            name = self.model.objects[k].object.name
            points_bad, normals_bad = self._copies.first_bad(slot, k)
            if points_bad >= 0:
                raise _non_finite_error(frame.time, name, "skinning", points_bad)
            if normals_bad >= 0:
                raise _normals_error(frame.time, name)
        return frame


def stream_frames(source, times: Sequence[FrameTime]) -> Iterator[Frame]:
    """Yield every frame of ``times`` in order, frame ``k + 1`` in flight while ``k`` is used.

    ``source`` is a :class:`SceneFrames` or :class:`DeviceFrames`. A yielded frame's arrays
    stay valid until the generator is resumed. With ``source.threaded`` the evaluation runs in
    one worker thread; otherwise :meth:`submit` is called here (asynchronous on CUDA for
    :class:`DeviceFrames`). On an exception (the consumer's too: ``KeyboardInterrupt``) the
    frame in flight is finished and dropped before it propagates.
    """
    n = len(times)
    if n == 0:
        return
    if not source.threaded:
        source.submit(times[0], 0)
        for k in range(n):
            if k + 1 < n:
                source.submit(times[k + 1], (k + 1) % 2)
            yield source.collect(k % 2)
        return

    def job(time: FrameTime, slot: int) -> Frame:
        source.submit(time, slot)
        return source.collect(slot)

    # Signals are held back while this thread is inside the pool's locks (submit, waiting for a
    # result, shutting down) and delivered right after: a KeyboardInterrupt raised inside
    # threading's internals could leave a lock held that the worker then waits on forever.
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="warpskin-bake")
    pending = None
    try:
        with deferred_signals():
            pending = pool.submit(job, times[0], 0)
        for k in range(n):
            with deferred_signals():
                following = pool.submit(job, times[k + 1], (k + 1) % 2) if k + 1 < n else None
                current, pending = pending, following
                frame = current.result()
            yield frame
    finally:
        with deferred_signals():
            if pending is not None:
                pending.cancel()
            pool.shutdown(wait=True)
