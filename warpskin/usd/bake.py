"""Bake a scene to a time-sampled USD file: a point cache, a UsdSkel rig, or both.

The stage is written to a temporary file next to the output (same extension, so the same
format) and renamed at the end: an interrupted bake never leaves a truncated file nor replaces a
good one. A take whose frames do not fit the memory budget is written as value-clip chunks in
``<stem>.chunks/`` beside the output, which opens them (see :func:`bake_scene`, docs/BAKE.md);
each chunk has the layout below for its frames.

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
from collections.abc import Callable
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import warp as wp
from pxr import Sdf

from ..atomic import atomic_write_path, deferred_signals
from ..errors import SceneError
from ..scene import Evaluator, Model, Scene, SceneObject
from .frames import (
    FRAME_SOURCES,
    DeviceFrames,
    Frame,
    ObjectFrame,
    ObjectNeeds,
    SceneFrames,
    device_frame_ready,
    first_non_finite,
    stream_frames,
)
from .helpers import BoneCurvesWriter, SphereHelperWriter
from .points import PointCacheWriter
from .result import (
    JOINT_FRAME_BYTES,
    POINT_FRAME_BYTES,
    BakeResult,
    frames_to_bake,
    save_stage,
    writing_result,
)
from .stage import check_usd_path, create_stage, set_transform

__all__ = [
    "FORMATS",
    "MEMORY_BUDGET",
    "UNBOUNDED",
    "BakeResult",
    "bake_scene",
    "baked_points",
    "choose_format",
    "estimate_frame_bytes",
    "first_non_finite",
    "memory_frame_bytes",
    "plan_chunks",
]

#: The output formats of :func:`bake_scene`.
FORMATS = ("points", "skel", "both")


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
    """Everything written for one scene object on one stage but its rig (a SkelRigWriter).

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
        self.needs = ObjectNeeds(points=self.cache is not None or self.baked is not None,
                                 bones=bones)
        self.spheres: SphereHelperWriter | None = None
        self.bones: BoneCurvesWriter | None = None
        self.stage = stage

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

    def write_frame(self, frame: int, data: ObjectFrame) -> None:
        """Time-sample ``data`` (gathered by a frame source) at ``frame``."""
        if data.points is not None:
            for writer in (self.cache, self.baked):
                if writer is not None:
                    writer.write_frame(frame, data.points, data.normals)
        if data.helpers:
            if self.spheres is None:
                self.spheres = SphereHelperWriter(self.stage, self._helpers_root())
            self.spheres.write_frame(frame, data.helpers)
        if data.bones is not None and len(data.bones):
            if self.bones is None:
                self.bones = BoneCurvesWriter(
                    self.stage, self._helpers_root().AppendChild("bones"), len(data.bones),
                    width=0.004 * self.object.mesh.diagonal,
                )
            self.bones.write_frame(frame, data.bones)


#: Bytes of frames one layer of a bake holds in memory by default (``memory_budget=``).
MEMORY_BUDGET = 1_000_000_000
#: A ``memory_budget=`` that never chunks (for callers sizing their chunks themselves).
UNBOUNDED = 2**63 - 1


def memory_frame_bytes(scene: Scene, fmt: str) -> int:
    """Bytes one frame of ``scene`` baked in ``fmt`` holds in memory until its layer is saved.

    USD holds every time sample of a layer as a ``Vt`` array until the layer is written: the
    binary sizes of :func:`estimate_frame_bytes` (float32 points and normals, joint values).
    """
    return estimate_frame_bytes(scene, fmt, ".usdc")


def plan_chunks(frames: range, frame_bytes: int, budget: int) -> list:
    """The layers of a take: one :class:`~warpskin.batch.jobs.Chunk` when it fits ``budget``.

    Otherwise chunks of ``budget // frame_bytes − 1`` frames (at least one; each chunk but the
    last also holds the next one's first frame, so a chunk holds at most ``budget`` bytes).
    """
    from ..batch.jobs import Chunk, expand_chunks

    per_chunk = budget // max(int(frame_bytes), 1)
    if per_chunk >= len(frames):
        return [Chunk(frames.start, frames.stop - 1, frames.stop)]
    return expand_chunks(frames.start, frames.stop - 1, max(1, per_chunk - 1))


def bake_scene(
    scene: Scene,
    path: str | os.PathLike,
    *,
    device: wp.context.Device | str | None = None,
    format: str | None = None,  # noqa: A002 - the CLI's name
    progress: Callable[[int, int], None] | None = None,
    model: Model | None = None,
    frame_range: tuple[int, int] | None = None,
    memory_budget: int | None = None,
    flatten: bool = False,
    frame_source: str = "auto",
    instancing: str | None = None,
) -> BakeResult:
    """Evaluate every frame of ``scene`` and write it to ``path`` (.usda, .usdc or .usd).

    Frames are evaluated one ahead of the writer (double-buffered: :mod:`warpskin.usd.frames`)
    and written as they come. A take whose frames need more than ``memory_budget`` bytes in
    memory (:func:`memory_frame_bytes`) is written in value-clip chunks, each saved (and
    released) as soon as it is full, and stitched by :func:`warpskin.batch.stitch.assemble_take`
    (layout: module docstring of :mod:`warpskin.batch.stitch`; docs/BAKE.md); so peak memory
    is bounded by the budget whatever the frame count.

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
        memory_budget: Bytes of frames held in memory per layer (default
            :data:`MEMORY_BUDGET`, 1 GB); a longer take is chunked.
        flatten: A chunked take is flattened into the one file ``path`` at the end (which
            holds the whole take in memory while it is written) and the chunks removed.
        frame_source: ``"scene"``: the scene's evaluator; ``"device"``: one
            :class:`~warpskin.device_frame.DeviceFrame` per skinned mesh (skeletal scenes and
            characters whose meshes are skinned only); ``"auto"``: the device frame on CUDA
            where it applies, else the scene's evaluator.
        instancing: Crowds only: ``"instanceable"`` (default) or ``"none"``
            (:func:`warpskin.usd.crowd.bake_crowd`); a SceneError for other scenes.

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

        if flatten or memory_budget not in (None, UNBOUNDED):
            raise SceneError(f"{scene.name}: a crowd bake is not chunked (it holds one frame of "
                             "every instance at a time); --memory-budget and --flatten apply "
                             "to other scenes")
        return bake_crowd(scene, path, device=device, format=format, progress=progress,
                          model=model, frame_range=frame_range, instancing=instancing)
    if instancing is not None:
        raise SceneError(f"{scene.name}: instancing applies to crowds; this scene is not one")
    start = _time.perf_counter()
    path = check_usd_path(path)
    fmt = choose_format(scene, format)
    if frame_source not in FRAME_SOURCES:
        raise SceneError(f"unknown frame source {frame_source!r}; expected one of "
                         f"{', '.join(FRAME_SOURCES)}")
    budget = MEMORY_BUDGET if memory_budget is None else int(memory_budget)
    if budget < 1:
        raise SceneError(f"memory budget must be at least 1 byte, got {memory_budget}")
    frames = frames_to_bake(scene, frame_range)
    model = model if model is not None else scene.finalize(device)
    state = model.state()
    evaluator = Evaluator(model)
    evaluator.step(state, scene.timeline.at(0))  # loads (maybe compiles) every kernel, untimed
    wp.synchronize_device(model.device)
    result = BakeResult(
        path=path,
        format=fmt,
        frames=len(frames),
        vertices=scene.vertex_count,
        device=str(model.device),
    )
    chunks = plan_chunks(frames, memory_frame_bytes(scene, fmt), budget)
    take = _Take(scene, path, fmt, result, format is not None, chunks, flatten)
    stream = None
    with writing_result(path, result, start):
        try:
            take.open(0)
            source = _frame_source(frame_source, model, evaluator, state, take, frames)
            result.frame_source = source.name
            result.evaluated = any(writer.needs.points for writer in take.writers)
            result.setup_seconds = _time.perf_counter() - start
            times = [scene.timeline.at(f) for f in frames]
            stream = stream_frames(source, times)
            for done, frame in enumerate(stream, start=1):
                t0 = _time.perf_counter()
                take.write(frame)
                result.write_seconds += _time.perf_counter() - t0
                if progress is not None:
                    progress(done, len(frames))
            result.evaluate_seconds = source.evaluate_seconds
            for sampler in take.samplers:  # what half3 scales cost the rig, against the points
                result.rig_scale_deviation = max(result.rig_scale_deviation,
                                                 sampler.scale_deviation)
                note = sampler.scale_note()
                if note is not None:
                    result.notes.append(note)
            take.finish()
        except BaseException:
            if stream is not None:
                stream.close()  # the worker thread finishes its frame and is joined
            take.abort()
            raise
    return result


def _frame_source(kind: str, model: Model, evaluator: Evaluator, state, take: _Take,
                  frames: range):
    """The frame source of a bake (``bake_scene``'s ``frame_source``)."""
    needs = [writer.needs for writer in take.writers]
    rigs = take.samplers = [rig.make_sampler() for rig in take.rigs]
    if kind != "scene" and any(n.points for n in needs):
        why = device_frame_ready(model, needs)
        if kind == "device" and why is not None:
            raise SceneError(f"frame source 'device': {why}")
        if why is None and (kind == "device" or model.device.is_cuda):
            return DeviceFrames(model, needs, rigs, model.timeline, frames.start)
    return SceneFrames(model, evaluator, state, needs, rigs)


class _Take:
    """The layers a bake writes: ``path`` itself, or value-clip chunks stitched at the end.

    One chunk: the stage is written to a temporary beside ``path`` and renamed onto it (and a
    chunk folder an earlier chunked bake of ``path`` left is removed). Several: each chunk is a
    complete stage of its frames (:func:`~warpskin.batch.stitch.chunk_path`, atomic), saved
    and dropped before the next is opened; :meth:`finish` stitches them
    (:func:`~warpskin.batch.stitch.stitch_take`, or flattened into ``path``) and removes the
    chunks of earlier takes. :meth:`abort` removes everything this take wrote.
    """

    def __init__(self, scene: Scene, path: Path, fmt: str, result: BakeResult, explicit: bool,
                 chunks: list, flatten: bool):
        import secrets

        self.scene = scene
        self.path = path
        self.fmt = fmt
        self.result = result
        self.explicit = explicit
        self.chunks = chunks
        self.flatten = flatten
        self.result.chunks = len(chunks)
        self.digest = secrets.token_hex(8)  # names this take's files (batch: the input hash)
        self.index = -1
        self.stage = None
        self.writers: list[_ObjectWriter] = []
        self.rigs: list = []
        #: One RigSampler per rig, shared by the rig's writers of every chunk.
        self.samplers: list = []
        self._file: atomic_write_path | None = None
        self._written: list[Path] = []  # finished chunk files of this take
        self._committed = False  # the output reads this take: abort removes nothing
        self._folder_made = False

    @property
    def chunked(self) -> bool:
        return len(self.chunks) > 1

    def _chunk_file(self, index: int) -> Path:
        from ..batch.stitch import chunk_path

        return chunk_path(self.path, self.chunks[index], self.digest)

    def open(self, index: int) -> None:
        """Create the stage of chunk ``index`` and its writers."""
        from ..batch.stitch import chunk_folder

        chunk = self.chunks[index]
        target = self.path
        if self.chunked:
            folder = chunk_folder(self.path)
            if not folder.is_dir():
                folder.mkdir()
                self._folder_made = True
            target = self._chunk_file(index)
        self.index = index
        self._file = atomic_write_path(target)
        tmp = self._file.__enter__()
        scene = self.scene
        stage, root = create_stage(tmp, default_prim=scene.name, fps=scene.timeline.fps,
                                   start=chunk.first, end=chunk.stop - 1, up_axis=scene.up_axis,
                                   meters_per_unit=scene.meters_per_unit)
        if scene.description:
            root.SetDocumentation(scene.description)
        notes = self.result.notes if index == 0 else []  # the same notes for every chunk
        self.stage = stage
        self.writers, self.rigs = _make_writers(stage, root.GetPath(), list(scene.objects),
                                                self.fmt, notes, self.explicit)

    def write(self, frame: Frame) -> None:
        """Write ``frame`` into the open chunk; close it (and open the next) at its end."""
        number = frame.time.frame
        self._write_stage(frame)
        chunk = self.chunks[self.index]
        if number == chunk.stop - 1 and self.index + 1 < len(self.chunks):
            self._close()
            self.open(self.index + 1)
            if self.chunks[self.index].first == number:  # the frame both chunks hold
                self._write_stage(frame)

    def _write_stage(self, frame: Frame) -> None:
        number = frame.time.frame
        for writer, data in zip(self.writers, frame.objects):
            writer.write_frame(number, data)
        for rig, sample in zip(self.rigs, frame.rigs):
            rig.write_sample(number, sample)

    def _close(self) -> None:
        """Save the open stage and rename it into place."""
        save_stage(self.stage, self.path, self.result)
        self.stage = None
        self.writers, self.rigs = [], []
        self._file.__exit__(None, None, None)
        if self.chunked:
            self._written.append(self._chunk_file(self.index))
        self._file = None

    def finish(self) -> None:
        """Close the last chunk; stitch (or flatten) a chunked take; drop stale chunks.

        Signals are held back from the last save to the removal of stale files (not over a
        flatten, which may be long and after which nothing of the chunks is needed), so an
        interrupt never leaves an output reading removed chunks, or a chunk folder holding
        files no output reads.
        """
        from ..batch.stitch import assemble_take, chunk_folder, remove_stale

        folder = chunk_folder(self.path)
        if not self.chunked:
            with deferred_signals():
                self._close()
                self._committed = True
                if folder.is_dir():  # an earlier chunked bake of this output
                    remove_stale(self.path, [])
                    _remove_if_empty(folder)
            return
        self._close()
        timeline = self.scene.timeline
        chunk_files = list(zip(self.chunks, self._written, strict=True))
        t0 = _time.perf_counter()
        with deferred_signals() if not self.flatten else nullcontext():
            files = assemble_take(self.path, chunk_files, digest=self.digest,
                                  scene_name=self.scene.name, fps=timeline.fps,
                                  first=self.chunks[0].first, last=self.chunks[-1].last,
                                  flatten=self.flatten)
            self._committed = not self.flatten  # flattened: the chunks are not needed
            self.result.save_seconds += _time.perf_counter() - t0
            self.result.files = files
        if self.flatten:
            remove_stale(self.path, [])
            _remove_if_empty(folder)

    def abort(self) -> None:
        """Remove what this take wrote (on an exception or an interrupt); keep older files.

        Nothing is removed once the output reads this take's chunks (an interrupt delivered
        right after :meth:`finish` committed it).
        """
        import sys

        from ..batch.stitch import chunk_folder

        if self._file is not None:
            self.stage = None
            self._file.__exit__(*sys.exc_info())
            self._file = None
        if self._committed:
            return
        folder = chunk_folder(self.path)
        if self.chunked and folder.is_dir():  # chunks, topology, manifest, take stage
            tag = f".{self.digest[:12]}."
            for path in folder.iterdir():
                if tag in path.name and path.is_file():
                    path.unlink(missing_ok=True)
        if self._folder_made:
            _remove_if_empty(folder)


def _remove_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:  # not empty (another take's files), or gone
        pass


def baked_points(path: str | os.PathLike, prim_path: str) -> np.ndarray:
    """``(frames, V, 3)`` points of a baked mesh read back (tests and comparisons)."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(prim_path))
    frames = range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)
    return np.stack([np.asarray(mesh.GetPointsAttr().Get(f)) for f in frames])
