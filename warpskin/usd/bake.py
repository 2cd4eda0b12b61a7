"""Bake a scene to a time-sampled USD file: a point cache, a UsdSkel rig, or both.

The stage is written to a temporary file next to the output (same extension, so the same
format) and renamed at the end: an interrupted bake never leaves a truncated file nor replaces a
good one.

Layout of a baked file (``/<scene>`` is the default prim)::

    /<scene>                    Xform
        /<object>               Xform (point cache) or SkelRoot (rig); the object's placement
            /mesh               Mesh: topology once; points, normals, extent every frame
                                (rig: rest points, SkelBindingAPI, skinned by USD)
            /skeleton           Skeleton (rig): joints, bind and rest transforms
            /animation          SkelAnimation (rig): translations, rotations, scales per frame
            /baked              Mesh, invisible (format "both"): warpskin's own points per frame
            /helpers            Xform, purpose guide: influence spheres, bones as curves

Several rig objects skinned by the same ``Skeleton`` with the same animation and placement
(the meshes of one character: :meth:`warpskin.character.Character.scene`) share one rig::

    /<scene>
        /rig                    SkelRoot ("rig_2" … if an object is called "rig"); placement
            /skeleton           the one Skeleton
            /animation          the one SkelAnimation
            /<object>           Mesh + SkelBindingAPI, one per object (its own influences,
                                geomBindTransform, skel:skinningMethod); a name clashing with
                                the other children gets "_2"
            /baked              Xform (format "both")
                /<object>       Mesh, invisible: warpskin's own points per frame
            /helpers            Xform, purpose guide
                /bones          the skeleton's bones, drawn once
                /<object>       that object's influence spheres

Bones are drawn once per skeleton, animation and placement in point caches too: by the first
point-cache object skinned by it, unless a rig already draws them.
"""

from __future__ import annotations

import os
import time as _time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import warp as wp
from pxr import Sdf

from ..atomic import atomic_write_path
from ..errors import OutputError, SceneError
from ..kernels.finite import find_non_finite_points_kernel
from ..launch import launch_elements
from ..scene import Evaluator, Model, ObjectState, Scene, SceneObject
from .helpers import BoneCurvesWriter, SphereHelperWriter, bone_curve_points
from .points import PointCacheWriter
from .stage import Float32RangeError, check_usd_path, create_stage, set_transform

__all__ = [
    "FORMATS",
    "BakeResult",
    "bake_scene",
    "baked_points",
    "choose_format",
    "estimate_frame_bytes",
    "first_non_finite",
]

#: The output formats of :func:`bake_scene`.
FORMATS = ("points", "skel", "both")


@dataclass
class BakeResult:
    """What a bake wrote and how long it took.

    Attributes:
        path: The written file.
        format: ``"points"``, ``"skel"`` or ``"both"``.
        frames: Frames written.
        vertices: Vertices over all objects.
        device: Warp device the frames were evaluated on.
        evaluate_seconds: Time in :meth:`Evaluator.step` (device work, synchronized).
        write_seconds: Time copying frames into USD (``Vt`` arrays, time samples).
        save_seconds: Time serializing the stage to disk.
        setup_seconds: Binding the scene and a first, untimed step (kernel loading/compiling).
        total_seconds: Wall time of the whole bake (including binding the scene).
        file_size: Bytes of the written file.
        notes: Remarks for the user (e.g. a rig that does not reproduce the scene alone).
        evaluated: False when only UsdSkel rigs were written: they need no evaluated points
            (USD skins them at playback), so frames were not evaluated on the device.
    """

    path: Path
    format: str
    frames: int
    vertices: int
    device: str
    evaluate_seconds: float = 0.0
    write_seconds: float = 0.0
    save_seconds: float = 0.0
    setup_seconds: float = 0.0
    total_seconds: float = 0.0
    file_size: int = 0
    notes: list[str] = field(default_factory=list)
    evaluated: bool = True

    @property
    def ms_per_frame(self) -> float:
        """Wall milliseconds per frame of the whole bake."""
        return 1000.0 * self.total_seconds / max(self.frames, 1)


#: Bytes one vertex adds to a frame of a point cache (points + normals, 3 float32 each) in a
#: binary (.usdc) and a text (.usda) file; measured on the pig (text: ~13 characters a number).
POINT_FRAME_BYTES = {"usdc": 25, "usda": 82}
#: Bytes one joint adds to a frame of a SkelAnimation (translation float3, rotation quatf,
#: scale half3), binary and text.
JOINT_FRAME_BYTES = {"usdc": 34, "usda": 120}


def estimate_frame_bytes(scene: Scene, fmt: str, suffix: str) -> int:
    """Estimated bytes one frame of ``scene`` adds to a ``suffix`` file baked in ``fmt``.

    Args:
        scene: The scene.
        fmt: ``"points"``, ``"skel"`` or ``"both"`` (as :func:`choose_format` returns).
        suffix: The output's extension (``.usda`` is text, anything else binary).

    Returns:
        Bytes per frame (at least 1); helpers and the time-independent data are not counted.
        A :class:`~warpskin.crowd.Crowd`'s: :func:`warpskin.usd.crowd.estimate_crowd_frame_bytes`.
    """
    from ..crowd import Crowd

    if isinstance(scene, Crowd):
        from .crowd import estimate_crowd_frame_bytes

        return estimate_crowd_frame_bytes(scene, fmt, suffix)
    kind = "usda" if suffix.lower() == ".usda" else "usdc"
    total = 0
    animated: set[tuple] = set()  # one SkelAnimation per shared rig
    for obj in scene.objects:
        rig = fmt in ("skel", "both") and obj.skinning is not None and obj.skin_only
        if not rig or fmt == "both":
            total += POINT_FRAME_BYTES[kind] * obj.mesh.vertex_count
        if rig and _rig_key(obj) not in animated:
            animated.add(_rig_key(obj))
            skeleton = getattr(obj.skinning, "skeleton", None)
            total += JOINT_FRAME_BYTES[kind] * int(getattr(skeleton, "joint_count", 0) or 0)
    return max(total, 1)


def choose_format(scene: Scene, requested: str | None) -> str:
    """The format to bake ``scene`` in when the user asked for ``requested`` (None: default).

    The default is ``"skel"`` for a skeletal scene whose skinned objects have no deformer after
    the skinning, ``"points"`` otherwise; a :class:`~warpskin.crowd.Crowd`'s is
    :func:`warpskin.usd.crowd.crowd_format`'s (``"skel"``), as :func:`bake_scene` bakes it.

    Raises:
        SceneError: For an unknown format.
    """
    from ..crowd import Crowd

    if isinstance(scene, Crowd):
        from .crowd import crowd_format

        return crowd_format(requested)
    if requested is None:
        skinned = [obj for obj in scene.objects if obj.skinning is not None]
        if skinned and all(obj.skin_only for obj in skinned):
            return "skel"
        return "points"
    if requested not in FORMATS:
        raise SceneError(f"unknown format {requested!r}; expected one of {', '.join(FORMATS)}")
    return requested


#: Points per thread of the finiteness reduction: the host reads ``ceil(V / 32)`` ints per check
#: (a million points: 31 250 runs, enough for a CPU launch to be split over the cores).
_FINITE_RUN = 32


def _finite_blocks(n: int) -> int:
    return max(1, -(-n // _FINITE_RUN))


def first_non_finite(points: wp.array, flags: wp.array | None = None) -> int:
    """Index of the first point with a NaN or infinite coordinate, or −1 when all are finite.

    A device reduction (``kernels/finite.py``): each thread scans a run of
    :data:`_FINITE_RUN` points; the host reads one int per run.

    Args:
        points: ``(V,)`` ``wp.vec3`` points on any device.
        flags: Optional ``(ceil(V / 32),)`` int32 scratch on the same device (allocated when
            None or of another size).
    """
    n = points.shape[0]
    blocks = _finite_blocks(n)
    if flags is None or flags.shape[0] != blocks or flags.device != points.device:
        flags = wp.empty(blocks, dtype=wp.int32, device=points.device)
    launch_elements(find_non_finite_points_kernel, blocks, inputs=[points, _FINITE_RUN],
                    outputs=[flags], device=points.device)
    found = flags.numpy()
    bad = found[found >= 0]
    return int(bad[0]) if bad.size else -1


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


#: A mesh whose centre is farther from the origin than this many times its size is written
#: relative to its centre (a double-precision translate on the prim; see PointCacheWriter).
FAR_FROM_ORIGIN = 100.0


def far_origin(mesh) -> np.ndarray | None:
    """The mesh's centre when it lies far from the origin (:data:`FAR_FROM_ORIGIN`), else None."""
    centre = mesh.centre
    return centre if np.abs(centre).max() > FAR_FROM_ORIGIN * mesh.diagonal else None


def _rig_key(obj: SceneObject) -> tuple:
    """What objects written under one ``SkelRoot`` share: skeleton, animation, placement."""
    skinning = obj.skinning
    return (id(getattr(skinning, "skeleton", None)), id(getattr(skinning, "animation", None)),
            np.asarray(obj.transform, dtype=np.float64).tobytes())


def _wants_rig(obj: SceneObject, fmt: str, notes: list[str], explicit: bool) -> bool:
    """Whether ``obj`` is written as (part of) a UsdSkel rig in ``fmt``; notes say why not."""
    rig = fmt in ("skel", "both") and obj.skinning is not None
    if rig and not obj.skin_only:
        names = ", ".join(d.name for d in obj.deformers)
        notes.append(
            f"{obj.name}: deformers after the skinning ({names}); the UsdSkel rig alone does "
            "not reproduce them, so its point cache is written instead"
        )
        rig = False
    if fmt == "skel" and obj.skinning is None and explicit:
        notes.append(f"{obj.name}: no skeleton; written as a point cache")
    return rig


#: Names a shared rig's mesh prims never take: its other children, and ``mesh`` (the
#: one-object layout, which the UsdSkel importer names after the SkelRoot).
_RIG_CHILDREN = ("skeleton", "animation", "baked", "helpers", "mesh")


def _unique(name: str, taken: set[str]) -> str:
    """``name``, or ``name_2``, ``name_3`` … : the first not in ``taken`` (then added to it)."""
    candidate, k = name, 2
    while candidate in taken:
        candidate, k = f"{name}_{k}", k + 1
    taken.add(candidate)
    return candidate


def _make_writers(stage, root_path, objects: list[SceneObject], fmt: str, notes: list[str],
                  explicit: bool) -> tuple[list[_ObjectWriter], list]:
    """``(one writer per object, the rig writers)`` of a bake (layout: module docstring).

    Rig objects skinned by the same skeleton with the same animation and placement go under
    one ``SkelRoot`` (``rig``, or ``rig_2`` … when an object has that name) with one Skeleton
    and one SkelAnimation; a rig object alone keeps its own ``SkelRoot`` named after it.
    """
    from pxr import UsdGeom

    from .skel import SkelRigWriter

    rigged = [_wants_rig(obj, fmt, notes, explicit) for obj in objects]
    groups: dict[tuple, list[int]] = {}
    for k, obj in enumerate(objects):
        if rigged[k]:
            groups.setdefault(_rig_key(obj), []).append(k)
    shared = {k: members for members in groups.values() if len(members) > 1 for k in members}
    taken = {obj.name for k, obj in enumerate(objects) if k not in shared}
    drawn: set[tuple] = set(groups)  # skeletons whose bones a rig draws
    rigs: list = []
    writers: list[_ObjectWriter] = []
    placed: dict[int, tuple[Sdf.Path, str]] = {}  # object → (its shared rig, its mesh's name)
    for k, obj in enumerate(objects):
        if k in shared and k not in placed:  # the first object of a shared rig: write the rig
            members = shared[k]
            path = root_path.AppendChild(_unique("rig", taken))
            names_taken = set(_RIG_CHILDREN)
            names = [_unique(objects[m].name, names_taken) for m in members]
            rigs.append(SkelRigWriter(stage, path, [objects[m] for m in members],
                                      mesh_names=names))
            if fmt == "both":
                UsdGeom.Xform.Define(stage, path.AppendChild("baked"))
            placed.update({m: (path, name) for m, name in zip(members, names, strict=True)})
        if k in placed:
            path, name = placed[k]
            writers.append(_ObjectWriter(stage, obj, fmt, rig=True,
                                         baked_path=path.AppendChild("baked").AppendChild(name),
                                         helpers_path=path.AppendChild("helpers")
                                         .AppendChild(name)))
            continue
        path = root_path.AppendChild(obj.name)
        if rigged[k]:
            rigs.append(SkelRigWriter(stage, path, obj))
        bones = False
        if not rigged[k] and obj.skinning is not None and _rig_key(obj) not in drawn:
            drawn.add(_rig_key(obj))  # bones once per skeleton, animation and placement
            bones = True
        writers.append(_ObjectWriter(stage, obj, fmt, rig=rigged[k], path=path,
                                     baked_path=path.AppendChild("baked"),
                                     helpers_path=path.AppendChild("helpers"), bones=bones))
    return writers, rigs


class _ObjectWriter:
    """Everything written for one scene object but its rig (a :class:`SkelRigWriter`).

    Args:
        stage: The stage.
        obj: The object.
        fmt: The bake's format.
        rig: True when the object is written as (part of) a rig: only its invisible baked
            points (format ``"both"``) and helper spheres are written here.
        path: The object's ``Xform`` (point cache: placement, ``mesh`` below it).
        baked_path: Where the invisible baked mesh of a rig object goes.
        helpers_path: Where the object's helper spheres go.
        bones: Draw the skeleton's bones (a point-cache object whose skeleton no rig draws).
    """

    def __init__(self, stage, obj: SceneObject, fmt: str, *, rig: bool,
                 path: Sdf.Path | None = None, baked_path: Sdf.Path, helpers_path: Sdf.Path,
                 bones: bool = False):
        self.object = obj
        self.cache = None
        self.baked = None
        if rig:
            if fmt == "both":
                self.baked = PointCacheWriter(stage, baked_path, obj.mesh, invisible=True,
                                              origin=far_origin(obj.mesh))
        else:
            from pxr import UsdGeom

            xform = UsdGeom.Xform.Define(stage, path)
            set_transform(xform, obj.transform)
            self.cache = PointCacheWriter(stage, path.AppendChild("mesh"), obj.mesh,
                                          display_color=obj.display_color,
                                          origin=far_origin(obj.mesh))
        self.helpers_path = helpers_path
        self.draw_bones = bones
        self.spheres: SphereHelperWriter | None = None
        self.bones: BoneCurvesWriter | None = None
        self.stage = stage
        self._staging: dict[int, wp.array] = {}
        self._flags: wp.array | None = None

    def _host(self, array: wp.array, slot: int) -> np.ndarray:
        """A host view of a device array: zero-copy on the CPU, else a reused pinned buffer."""
        if array.device.is_cpu:
            return array.numpy()
        staging = self._staging.get(slot)
        if staging is None or staging.shape != array.shape:
            staging = wp.empty(array.shape, dtype=array.dtype, device="cpu", pinned=True)
            self._staging[slot] = staging
        wp.copy(staging, array)
        wp.synchronize_device(array.device)
        return staging.numpy()

    def _check_finite(self, frame: int, buffers: ObjectState, model_object, time) -> None:
        """Raise :class:`SceneError` naming the frame and the step when points are not finite."""
        if self._flags is None:
            self._flags = wp.empty(_finite_blocks(buffers.points.shape[0]), dtype=wp.int32,
                                   device=buffers.points.device)
        if first_non_finite(buffers.points, self._flags) >= 0:
            label, vertex = _blame(model_object, time)
            raise SceneError(f"frame {frame}: object {self.object.name!r}: {label} produced "
                             f"non-finite points (vertex {vertex}); nothing was written")
        if first_non_finite(buffers.normals, self._flags) >= 0:
            raise SceneError(f"frame {frame}: object {self.object.name!r}: non-finite vertex "
                             "normals (points too large for float32 products?); nothing was "
                             "written")

    def _helpers_root(self):
        from pxr import UsdGeom

        missing = []
        path = self.helpers_path
        while not self.stage.GetPrimAtPath(path):  # a shared rig's helpers/<mesh>, maybe
            missing.append(path)                   # before helpers itself
            path = path.GetParentPath()
        for path in reversed(missing):
            xform = UsdGeom.Xform.Define(self.stage, path)
            xform.CreatePurposeAttr(UsdGeom.Tokens.guide)
        return self.helpers_path

    def write_frame(self, frame: int, buffers: ObjectState, model_object, time,
                    evaluated: bool = True) -> None:
        needs_points = self.cache is not None or self.baked is not None
        if needs_points:
            self._check_finite(frame, buffers, model_object, time)
            points = self._host(buffers.points, 0)
            normals = self._host(buffers.normals, 1)
            for writer in (self.cache, self.baked):
                if writer is not None:
                    writer.write_frame(frame, points, normals)
        helpers = model_object.helpers(time)
        if helpers:
            if self.spheres is None:
                self.spheres = SphereHelperWriter(self.stage, self._helpers_root())
            self.spheres.write_frame(frame, helpers)
        if self.draw_bones:
            self._write_bones(frame, self.object.skinning, time, evaluated)

    def _write_bones(self, frame: int, skinning, time, evaluated: bool) -> None:
        from .skel import rig_parts

        skeleton, animation, _, _ = rig_parts(skinning)
        device_skeleton = getattr(skinning, "device_skeleton", None)
        if evaluated and device_skeleton is not None:  # the frame's FK result, already computed
            world = device_skeleton.world.numpy().astype(np.float64)
        else:
            world = skeleton.world_transforms(animation.sample_local(time))
        segments = bone_curve_points(world, skeleton.parents)
        if not len(segments):
            return
        if self.bones is None:
            self.bones = BoneCurvesWriter(
                self.stage, self._helpers_root().AppendChild("bones"), len(segments),
                width=0.004 * self.object.mesh.diagonal,
            )
        self.bones.write_frame(frame, segments)


def bake_scene(
    scene: Scene,
    path: str | os.PathLike,
    *,
    device: wp.context.Device | str | None = None,
    format: str | None = None,  # noqa: A002 - the CLI's name
    progress: Callable[[int, int], None] | None = None,
    model: Model | None = None,
    frame_range: tuple[int, int] | None = None,
) -> BakeResult:
    """Evaluate every frame of ``scene`` and write it to ``path`` (.usda, .usdc or .usd).

    Args:
        scene: The scene (its timeline sets the frames and fps).
        path: Output file; written atomically.
        device: Warp device to evaluate on.
        format: ``"points"``, ``"skel"``, ``"both"`` or None for :func:`choose_format`.
        progress: Called as ``progress(frames_done, frame_count)`` after each frame.
        model: An already finalized model of ``scene`` on ``device`` (skips binding).
        frame_range: ``(start, stop)``: bake only frames ``start .. stop − 1`` of the scene's
            timeline, at their absolute time codes (the stage's start and end time codes are
            ``start`` and ``stop − 1``); a chunk of a longer take. None: every frame.

    Returns:
        A :class:`BakeResult`.

    Raises:
        OutputError: If the output cannot be written.
        SceneError: For an unknown format, an empty scene or a frame range outside the
            timeline; or when a frame's points (or normals) are not finite: the message names
            the frame, the object and the step that produced them, and no file is written.
    """
    from ..crowd import Crowd

    if isinstance(scene, Crowd):  # shared rigs and one launch per stage: warpskin.usd.crowd
        from .crowd import bake_crowd

        return bake_crowd(scene, path, device=device, format=format, progress=progress,
                          model=model, frame_range=frame_range)
    start = _time.perf_counter()
    path = check_usd_path(path)
    fmt = choose_format(scene, format)
    frames = _frame_range(scene, frame_range)
    model = model if model is not None else scene.finalize(device)
    state = model.state()
    evaluator = Evaluator(model)
    timeline = scene.timeline
    evaluator.step(state, timeline.at(0))  # loads (maybe compiles) every kernel, untimed
    wp.synchronize_device(model.device)
    result = BakeResult(
        path=path,
        format=fmt,
        frames=len(frames),
        vertices=scene.vertex_count,
        device=str(model.device),
        setup_seconds=_time.perf_counter() - start,
    )
    with _writing(path, result, start):
        _bake_into(scene, path, fmt, model, state, evaluator, result, progress, format is not None,
                   frames)
    return result


@contextmanager
def _writing(path: Path, result: BakeResult, start: float) -> Iterator[None]:
    """Wrap the writing of ``result``'s file (a bake's last step).

    An ``OSError`` or values beyond float32 become a one-line ``OutputError`` naming
    ``path``; on success the file's size and the wall time since ``start``
    (``time.perf_counter()`` seconds) go into ``result.file_size`` and
    ``result.total_seconds``.
    """
    try:
        yield
    except OSError as exc:
        raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    except Float32RangeError as exc:  # name the file it was not written to
        raise OutputError(f"{path}: {exc}") from None
    result.file_size = path.stat().st_size
    result.total_seconds = _time.perf_counter() - start


def _frame_range(scene: Scene, frame_range: tuple[int, int] | None) -> range:
    """The frames to bake: all of the timeline, or ``frame_range`` checked against it."""
    count = scene.timeline.frame_count
    if frame_range is None:
        return range(count)
    first, stop = (int(v) for v in frame_range)
    if not 0 <= first < stop <= count:
        raise SceneError(
            f"{scene.name}: frame range {first}..{stop - 1} is outside the timeline's "
            f"frames 0..{count - 1} (or empty)"
        )
    return range(first, stop)


def _bake_into(scene, path, fmt, model, state, evaluator, result, progress, explicit,
               frames) -> None:
    timeline = scene.timeline
    with atomic_write_path(path) as tmp:
        stage, root = create_stage(
            tmp,
            default_prim=scene.name,
            fps=timeline.fps,
            start=frames.start,
            end=frames.stop - 1,
            up_axis=scene.up_axis,
            meters_per_unit=scene.meters_per_unit,
        )
        if scene.description:
            root.SetDocumentation(scene.description)
        writers, rigs = _make_writers(stage, root.GetPath(), list(scene.objects), fmt,
                                      result.notes, explicit)
        # A rig alone needs no evaluated points: USD skins it at playback.
        evaluate = any(w.cache is not None or w.baked is not None for w in writers)
        result.evaluated = evaluate
        for frame_time in map(timeline.at, frames):
            t0 = _time.perf_counter()
            if evaluate:
                evaluator.step(state, frame_time)
                wp.synchronize_device(model.device)
            t1 = _time.perf_counter()
            for writer, buffers, model_object in zip(writers, state.objects, model.objects):
                writer.write_frame(frame_time.frame, buffers, model_object, frame_time, evaluate)
            for rig in rigs:
                rig.write_frame(frame_time.frame, frame_time)
            t2 = _time.perf_counter()
            result.evaluate_seconds += t1 - t0
            result.write_seconds += t2 - t1
            if progress is not None:
                progress(frame_time.frame - frames.start + 1, len(frames))
        _save(stage, path, result)
        del stage


def _save(stage, path: Path, result: BakeResult) -> None:
    """Save ``stage``'s root layer (``path`` names it in errors), timed in ``result.save_seconds``.

    Raises:
        OutputError: If USD cannot write the file.
    """
    from pxr import Tf

    t0 = _time.perf_counter()
    try:
        saved = stage.GetRootLayer().Save()
    except Tf.ErrorException as exc:
        raise OutputError(f"{path}: USD could not write the file: {exc}") from None
    if not saved:
        raise OutputError(f"{path}: USD could not write the file")
    result.save_seconds = _time.perf_counter() - t0


def baked_points(path: str | os.PathLike, prim_path: str) -> np.ndarray:
    """``(frames, V, 3)`` points of a baked mesh read back (tests and comparisons)."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(prim_path))
    frames = range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)
    return np.stack([np.asarray(mesh.GetPointsAttr().Get(f)) for f in frames])
