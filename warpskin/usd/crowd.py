"""Bake a :class:`~warpskin.crowd.Crowd` to USD: shared rigs, one SkelAnimation per instance.

Layout of a baked crowd (``/<crowd>`` is the default prim)::

    /<crowd>                        Xform
        /rigs                       Scope
            /<rig>                  class SkelRoot: the shared rig, abstract (never drawn)
                /skeleton           Skeleton: joints, bind and rest transforms
                /<mesh>             Mesh + SkelBindingAPI: rest points, joint indices and
                                    weights, skel:skeleton -> the rig's skeleton
        /animations                 Scope
            /<instance>             SkelAnimation: the instance's joint poses, every frame
        /instances                  Scope
            /<instance>             SkelRoot referencing </<crowd>/rigs/<rig>>, instanceable,
                                    its root transform, skel:animationSource -> its animation
        /baked                      Scope, invisible (format "both"): warpskin's points
            /<instance>/<mesh>      Mesh: points, normals and extent per frame (crowd space)

This is how UsdSkel shares a rig among many characters: the rig's Skeleton and meshes are
written once and referenced by every instance (instanceable, so a renderer shares the
prototype too), and ``skel:animationSource`` on each instance's SkelRoot binds that
instance's own animation to the skeleton below it.

Not every client plays that: Blender (5.0) imports instanceable prims as collection instances
of the one prototype, whose skeleton has no animation, so every instance stands in the rest
pose. ``instancing="none"`` writes the form every UsdSkel client plays: the same shared rig
prims and references (the rig's data is still written once), but the instances are not
instanceable, and each instance's own ``skeleton`` (an ``over`` through the reference) carries
its ``skel:animationSource``, so an importer that looks for the animation on the Skeleton
finds it there (docs/CROWDS.md: which client plays which form).

Format ``"points"`` instead writes a point cache per instance and mesh
(``/instances/<instance>/<mesh>``, crowd-space points, normals and extent every frame,
topology once).

The SkelAnimations hold exactly the joint poses the crowd kernels sampled (copied back once
per frame), so USD's own skinning (``UsdSkel.BakeSkinning`` / the skinning query, with the
instance's transform) reproduces warpskin's points. Each rig's meshes carry its skinning
method (``skel:skinningMethod``: ``classicLinear`` or ``dualQuaternion``).

A ``frame_range`` bakes frames ``start .. stop − 1`` at their absolute time codes (the stage's
start and end time codes are ``start`` and ``stop − 1``), as :func:`warpskin.usd.bake.bake_scene`
does for other scenes: every frame is evaluated on its own, so the chunks of a take hold
exactly the samples of a whole bake (``warpskin batch`` stitches them with value clips).
"""

from __future__ import annotations

import os
import time as _time
from collections.abc import Callable

import numpy as np
import warp as wp
from pxr import Sdf, Usd, UsdGeom, UsdSkel, Vt

from ..atomic import atomic_write_path
from ..crowd import Crowd, CrowdModel
from ..errors import SceneError
from .result import (
    JOINT_FRAME_BYTES,
    POINT_FRAME_BYTES,
    BakeResult,
    frames_to_bake,
    save_stage,
    writing_result,
)
from .skel import bind_skin_weights
from .stage import (
    check_usd_path,
    create_stage,
    define_mesh,
    gf_matrix_array,
    set_transform,
    vec3f_array,
)

__all__ = ["CROWD_FORMATS", "CROWD_INSTANCING", "bake_crowd", "crowd_format",
           "estimate_crowd_frame_bytes"]

#: Formats of a crowd bake: UsdSkel instancing, point caches, or both.
CROWD_FORMATS = ("skel", "points", "both")

#: How a crowd's skel instances are written: instanceable references of the shared rig
#: (renderers share the prototype) or plain references with per-instance bindings (Blender).
CROWD_INSTANCING = ("instanceable", "none")


def crowd_format(requested: str | None) -> str:
    """The format a crowd is baked in when ``requested`` (None: ``"skel"``) is asked for.

    Raises:
        SceneError: For an unknown format.
    """
    fmt = "skel" if requested is None else requested
    if fmt not in CROWD_FORMATS:
        raise SceneError(f"unknown format {fmt!r}; expected one of {', '.join(CROWD_FORMATS)}")
    return fmt


def estimate_crowd_frame_bytes(crowd: Crowd, fmt: str, suffix: str) -> int:
    """Estimated bytes one frame of ``crowd`` adds to a ``suffix`` file baked in ``fmt``.

    A SkelAnimation per instance (``"skel"``, ``"both"``) and a point cache per instance and
    mesh (``"points"``, ``"both"``), at :data:`warpskin.usd.result.JOINT_FRAME_BYTES` and
    :data:`~warpskin.usd.result.POINT_FRAME_BYTES`; the shared rigs are not counted.
    """
    kind = "usda" if suffix.lower() == ".usda" else "usdc"
    total = 0
    if fmt in ("skel", "both"):
        total += JOINT_FRAME_BYTES[kind] * crowd.joint_count
    if fmt in ("points", "both"):
        total += POINT_FRAME_BYTES[kind] * crowd.vertex_count
    return max(total, 1)


def _host(array: wp.array, staging: dict, key: str) -> np.ndarray:
    """Host view of a device array: zero-copy on the CPU, a reused pinned buffer on CUDA."""
    if array.device.is_cpu:
        return array.numpy()
    buffer = staging.get(key)
    if buffer is None:
        buffer = staging[key] = wp.empty(array.shape, dtype=array.dtype, device="cpu",
                                         pinned=True)
    wp.copy(buffer, array)
    wp.synchronize_device(array.device)
    return buffer.numpy()


class _CrowdWriter:
    """The prims of one crowd bake and their per-frame samples."""

    def __init__(self, stage: Usd.Stage, root: Sdf.Path, model: CrowdModel, fmt: str,
                 instancing: str = "instanceable"):
        crowd = model.crowd
        self.model = model
        self.stage = stage
        self.rig_prims: dict[str, Sdf.Path] = {}
        self.animations: list[tuple[Usd.Attribute, Usd.Attribute, Usd.Attribute]] = []
        self.caches: list[list[tuple[Usd.Attribute, Usd.Attribute, Usd.Attribute, slice]]] = []
        instances_path = root.AppendChild("instances")
        UsdGeom.Scope.Define(stage, instances_path)
        skel = fmt in ("skel", "both")
        if skel:
            rigs_path = root.AppendChild("rigs")
            UsdGeom.Scope.Define(stage, rigs_path)
            for name, rig in crowd.rigs.items():
                self.rig_prims[name] = self._define_rig(rigs_path.AppendChild(name), rig,
                                                        crowd.rig_method(name))
            animations_path = root.AppendChild("animations")
            UsdGeom.Scope.Define(stage, animations_path)
        cache_root = None
        if fmt == "points":
            cache_root = instances_path
        elif fmt == "both":
            cache_root = root.AppendChild("baked")
            UsdGeom.Scope.Define(stage, cache_root).CreateVisibilityAttr(UsdGeom.Tokens.invisible)
        for k, inst in enumerate(crowd.instances):
            rig = crowd.rigs[inst.rig]
            if skel:
                anim = UsdSkel.Animation.Define(stage, animations_path.AppendChild(inst.name))
                anim.CreateJointsAttr(Vt.TokenArray(list(rig.skeleton.joint_paths)))
                self.animations.append((anim.CreateTranslationsAttr(),
                                        anim.CreateRotationsAttr(), anim.CreateScalesAttr()))
                prim = stage.DefinePrim(instances_path.AppendChild(inst.name))
                prim.GetReferences().AddInternalReference(self.rig_prims[inst.rig])
                set_transform(UsdGeom.Xformable(prim), inst.transform)
                UsdSkel.BindingAPI.Apply(prim).CreateAnimationSourceRel().SetTargets(
                    [anim.GetPath()])
                if instancing == "instanceable":
                    prim.SetInstanceable(True)
                else:  # the instance's own skeleton names its animation (module docstring)
                    skeleton = stage.OverridePrim(prim.GetPath().AppendChild("skeleton"))
                    UsdSkel.BindingAPI.Apply(skeleton).CreateAnimationSourceRel().SetTargets(
                        [anim.GetPath()])
            if cache_root is not None:
                self.caches.append(self._define_caches(cache_root.AppendChild(inst.name), k,
                                                       rig))

    def _define_rig(self, path: Sdf.Path, rig, method: str) -> Sdf.Path:
        from ..normals import vertex_normals

        stage = self.stage
        prim = stage.CreateClassPrim(path)
        prim.SetTypeName("SkelRoot")
        skeleton = rig.skeleton
        skel = UsdSkel.Skeleton.Define(stage, path.AppendChild("skeleton"))
        skel.CreateJointsAttr(Vt.TokenArray(list(skeleton.joint_paths)))
        skel.CreateJointNamesAttr(Vt.TokenArray(list(skeleton.names)))
        skel.CreateBindTransformsAttr(gf_matrix_array(skeleton.bind_world))
        skel.CreateRestTransformsAttr(gf_matrix_array(skeleton.rest_local))
        for part, w in zip(rig.parts, rig.part_weights(), strict=True):
            usd_mesh = define_mesh(stage, path.AppendChild(part.name), part.mesh,
                                   normals=vertex_normals(part.mesh, device="cpu"))
            bind_skin_weights(usd_mesh, skel.GetPath(), w, method)
        return path

    def _define_caches(self, path: Sdf.Path, index: int, rig) -> list:
        stage = self.stage
        UsdGeom.Xform.Define(stage, path)
        start = int(self.model.vertex_start[index])
        out = []
        for part in rig.parts:
            usd_mesh = define_mesh(stage, path.AppendChild(part.name), part.mesh)
            usd_mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
            rows = slice(start, start + part.mesh.vertex_count)
            start = rows.stop
            out.append((usd_mesh.GetPointsAttr(), usd_mesh.GetNormalsAttr(),
                        usd_mesh.GetExtentAttr(), rows))
        return out

    def write_frame(self, frame: int, staging: dict) -> None:
        model = self.model
        code = Usd.TimeCode(frame)
        if self.animations:
            translations = _host(model.joint_translations, staging, "t").astype(np.float32)
            rotations = _host(model.joint_rotations, staging, "r").astype(np.float32)
            # sign-continuous from frame to frame as sampled (a function of the clip time
            # alone: a chunk of the take needs no earlier frame)
            scales = _host(model.joint_scales, staging, "s").astype(np.float16)
            for k, (t_attr, r_attr, s_attr) in enumerate(self.animations):
                rows = model.joint_slice(k)
                t_attr.Set(Vt.Vec3fArray.FromNumpy(translations[rows]), code)
                # Gf.Quatf's memory layout is (x, y, z, w), the same as Warp's quaternions
                r_attr.Set(Vt.QuatfArray.FromNumpy(rotations[rows]), code)
                s_attr.Set(Vt.Vec3hArray.FromNumpy(scales[rows]), code)
        if self.caches:
            points = _host(model.points, staging, "p")
            normals = _host(model.normals, staging, "n") if model.normals.shape[0] else None
            for parts in self.caches:
                for p_attr, n_attr, e_attr, rows in parts:
                    values = vec3f_array(points[rows])
                    p_attr.Set(values, code)
                    if normals is not None:
                        n_attr.Set(vec3f_array(normals[rows]), code)
                    e_attr.Set(UsdGeom.PointBased.ComputeExtent(values), code)


def bake_crowd(
    crowd: Crowd,
    path: str | os.PathLike,
    *,
    device: wp.context.Device | str | None = None,
    format: str | None = None,  # noqa: A002 - the CLI's name
    progress: Callable[[int, int], None] | None = None,
    model: CrowdModel | None = None,
    frame_range: tuple[int, int] | None = None,
    instancing: str | None = None,
) -> BakeResult:
    """Evaluate every frame of ``crowd`` and write it to ``path`` (.usda or .usdc).

    Args:
        crowd: The crowd (its timeline sets the frames and fps).
        path: Output file; written atomically.
        device: Warp device to evaluate on.
        format: ``"skel"`` (default: shared rigs, a SkelAnimation per instance), ``"points"``
            (a point cache per instance) or ``"both"``.
        progress: Called as ``progress(frames_done, frame_count)`` after each frame.
        model: An already finalized model of ``crowd`` (skips binding).
        frame_range: ``(start, stop)``: bake only frames ``start .. stop − 1`` of the crowd's
            timeline, at their absolute time codes (a chunk of a longer take). None: every
            frame.
        instancing: ``"instanceable"`` (default) or ``"none"`` (:data:`CROWD_INSTANCING`;
            the module docstring says which clients play which).

    Returns:
        A :class:`~warpskin.usd.result.BakeResult`.

    Raises:
        OutputError: If the output cannot be written.
        SceneError: For an unknown format or instancing, or a frame range outside the
            timeline.
    """
    start = _time.perf_counter()
    path = check_usd_path(path)
    fmt = crowd_format(format)
    instancing = "instanceable" if instancing is None else instancing
    if instancing not in CROWD_INSTANCING:
        raise SceneError(f"unknown instancing {instancing!r}; expected one of "
                         f"{', '.join(CROWD_INSTANCING)}")
    frames = frames_to_bake(crowd, frame_range)
    model = model if model is not None else crowd.finalize(device)
    timeline = crowd.timeline
    model.step(timeline.at(frames.start))  # loads (maybe compiles) every kernel, untimed
    wp.synchronize_device(model.device)
    result = BakeResult(path=path, format=fmt, frames=len(frames),
                        vertices=crowd.vertex_count, device=str(model.device),
                        setup_seconds=_time.perf_counter() - start)
    methods = sorted({crowd.rig_method(name) for name in crowd.rigs})
    skinning = " and ".join(m.upper() for m in methods)
    result.notes.append(f"{len(crowd.instances)} instances of {len(crowd.rigs)} rig(s), "
                        f"{model.joint_count} joints, skinning {skinning}")
    with writing_result(path, result, start), atomic_write_path(path) as tmp:
        stage, root = create_stage(tmp, default_prim=crowd.name, fps=timeline.fps,
                                   start=frames.start, end=frames.stop - 1, up_axis=crowd.up_axis,
                                   meters_per_unit=crowd.meters_per_unit)
        if crowd.description:
            root.SetDocumentation(crowd.description)
        writer = _CrowdWriter(stage, root.GetPath(), model, fmt, instancing)
        staging: dict = {}
        for frame_time in map(timeline.at, frames):
            t0 = _time.perf_counter()
            model.step(frame_time)
            wp.synchronize_device(model.device)
            t1 = _time.perf_counter()
            writer.write_frame(frame_time.frame, staging)
            result.evaluate_seconds += t1 - t0
            result.write_seconds += _time.perf_counter() - t1
            if progress is not None:
                progress(frame_time.frame - frames.start + 1, len(frames))
        save_stage(stage, path, result)
        del stage
    return result
