"""glTF 2.0 export (``.glb``, ``.gltf`` + ``.bin`` or embedded) of scenes and characters.

What is written (docs/GLTF.md has the clients' checks):

* **Skinned meshes** (objects whose only deformation is a linear-blend skinning: a character's
  meshes, the lab's skeleton scenes): the mesh in bind pose (``POSITION``, unit ``NORMAL`` of
  the rest pose, ``indices``), ``JOINTS_n``/``WEIGHTS_n`` in sets of four (``UNSIGNED_BYTE``
  joint indices up to 256 joints, else ``UNSIGNED_SHORT``; float weights normalized in
  float32), and a ``skin`` whose ``joints`` are the skeleton's joints in warpskin's stored
  order with ``inverseBindMatrices`` (the skeleton's ``inverse_bind``, so a bind pose that
  differs from the rest pose is kept). Skinned mesh nodes are scene roots without transform,
  as the spec asks; the objects' placement goes on a parent node of the joints.
* **Skeleton**: one node per joint with the rest pose as ``translation``/``rotation``/
  ``scale``; objects sharing a skeleton, animation and placement share one skin.
* **Animation**: one glTF animation per clip (``--all-clips``: every clip) with
  ``translation``/``rotation``/``scale`` channels, ``LINEAR``, one key per frame at frame
  ``k / fps`` seconds, the values warpskin skins with
  (:meth:`~warpskin.animation.SkeletonAnimation.sample_trs`); channels that hold the node's
  rest value at every frame are left out.
* **Morph targets** (objects with deformers, scenes without a skeleton, or every object with
  ``morph=True``): the rest mesh plus one target per frame (``POSITION`` and ``NORMAL``
  deltas of warpskin's evaluated frame) and a ``weights`` channel keyed at every frame time
  with that frame's target at 1 and the others at 0: each frame time shows its frame
  exactly, ``LINEAR`` blends neighbouring frames in between. The size grows as frames ×
  vertices × 24 bytes (docs/GLTF.md). The mesh-building step takes any ``targets`` (a
  list of ``{"POSITION": deltas, "NORMAL": deltas}``), so imported blend shapes can use it.
* **Crowds** (:class:`~warpskin.crowd.Crowd`): each rig's meshes once, a skin per instance
  and one animation (:mod:`warpskin.exporters.gltf_crowd`).
* **Axes and units**: glTF is Y-up in metres; a Z-up scene or one in other units gets the
  conversion on its placement nodes (the coordinates in the buffers are the scene's own).

glTF skins only with linear blending: an object skinned with dual quaternions is refused
(:class:`GltfExportError`) unless ``morph=True`` bakes it as morph targets.
"""

from __future__ import annotations

import os
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import GLTF_SUFFIXES, is_gltf_path
from ._gltf_document import GltfDocument
from ._gltf_parts import (
    GltfExportError,
    GltfExportResult,
    _Animation,
    add_mesh,
    add_morph_node,
    add_skeleton,
    finish,
    sample_clip,
    stage_to_gltf,
)

__all__ = [
    "GLTF_SUFFIXES",
    "GltfExportError",
    "GltfExportResult",
    "export_gltf",
    "export_motion_gltf",
    "export_point_cache_gltf",
    "is_gltf_path",
    "stage_to_gltf",
]

# -- scenes ------------------------------------------------------------------------------------


@dataclass(eq=False)
class _Rig:
    """Objects of a scene sharing one skeleton, animation and placement: one skin."""

    skeleton: object
    placement: np.ndarray
    objects: list[int]
    nodes: list[int] = field(default_factory=list)
    skin: int | None = None


def _as_skin(obj) -> bool:
    """Whether ``obj`` is written as a glTF skin: skinned and nothing else deforms it.

    Blend shapes the skinning applies (glTF morph targets brought in) go out as the skin's own
    morph targets (:func:`_shape_targets`), their weights keyed at every frame.
    """
    return obj.skin_only


def _shape_targets(skinning, vertex_count: int) -> tuple[list[dict], list[str]]:
    """The skinning's blend shapes as glTF targets: dense POSITION (and NORMAL) deltas.

    NORMAL is written for every target when any shape has normal offsets (zeros elsewhere),
    so that all targets carry the same attributes.
    """
    shapes = skinning.blend_shapes
    with_normals = any(shape.normal_offsets is not None for shape in shapes)
    targets = []
    for shape in shapes:
        target = {"POSITION": shape.dense(vertex_count)}
        if with_normals:
            target["NORMAL"] = shape.dense(vertex_count, normals=True)
        targets.append(target)
    return targets, [shape.name for shape in shapes]


def _shape_weight_keys(skinning, timeline) -> np.ndarray:
    """``(F, S)`` float32 blend-shape weights at every frame of ``timeline``."""
    return np.stack([skinning.shape_weights(skinning.animation.time_value(time))
                     for time in timeline]).astype(np.float32)


def _is_crowd(scene) -> bool:
    from ..crowd import Crowd

    return isinstance(scene, Crowd)


def _check_exportable(scene, morph: bool) -> None:
    if _is_crowd(scene):
        raise GltfExportError(f"scene {scene.name!r} is a crowd: export it alone (one glTF "
                              "animation for the whole crowd), not among the clips of a character")
    if not scene.objects:
        raise GltfExportError(f"scene {scene.name!r} has no object")
    if morph:
        return
    for obj in scene.objects:
        if _as_skin(obj) and obj.skinning.method == "dqs":
            raise GltfExportError(
                f"{obj.name}: dual-quaternion skinning cannot be written as a glTF skin (glTF "
                "skins with linear blending only); use --method lbs, or --gltf-morph to bake "
                "warpskin's DQS frames as morph targets"
            )


def export_gltf(
    scenes,
    path: str | os.PathLike,
    *,
    device=None,
    morph: bool = False,
    embed: bool = False,
    clip_names: Sequence[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> GltfExportResult:
    """Write one scene, or several clips of one character, as a glTF 2.0 asset.

    Args:
        scenes: A :class:`~warpskin.scene.Scene`, or several scenes with the same objects
            (the clips of one character: :meth:`~warpskin.character.Character.scene` per
            clip): the first gives meshes, skeletons and placements, each gives one animation.
            A :class:`~warpskin.crowd.Crowd` alone goes to
            :func:`~warpskin.exporters.gltf_crowd.export_crowd_gltf` (each rig's meshes once,
            a skin per instance, one animation).
        path: ``.glb`` or ``.gltf`` output, written atomically.
        device: Warp device evaluating the morph-target frames (and automatic weights).
        morph: Write every object as morph targets (one per frame), skinned ones too.
        embed: ``.gltf``: embed the buffer as a data URI instead of a ``.bin`` beside it.
        clip_names: Animation names (default: each scene's name).
        progress: Called as ``progress(frames_done, frame_total)`` while frames are evaluated.

    Returns:
        A :class:`GltfExportResult`.

    Raises:
        GltfExportError: For a crowd among other scenes, an empty scene, DQS skinning
            without ``morph``,
            non-finite evaluated points or scenes that do not share their objects.
        OutputError: If the file cannot be written.
    """
    from ..usd.bake import _rig_key

    start = _time.perf_counter()
    scenes = [scenes] if not isinstance(scenes, (list, tuple)) else list(scenes)
    path = Path(path)
    if not is_gltf_path(path):
        raise GltfExportError(f"{path}: a glTF output ends in .glb or .gltf")
    first = scenes[0]
    if len(scenes) == 1 and _is_crowd(first):  # shared meshes, a skin per instance
        from .gltf_crowd import export_crowd_gltf

        return export_crowd_gltf(first, path, device=device, morph=morph, embed=embed,
                                 progress=progress)
    for scene in scenes:
        _check_exportable(scene, morph)
        if len(scene.objects) != len(first.objects) or any(
                a.mesh.vertex_count != b.mesh.vertex_count
                for a, b in zip(scene.objects, first.objects, strict=True)):
            raise GltfExportError(f"scene {scene.name!r}: clips of one glTF need the same objects")
    names = list(clip_names) if clip_names is not None else [s.name for s in scenes]
    conversion = stage_to_gltf(first.up_axis, first.meters_per_unit)
    skinned = [k for k, obj in enumerate(first.objects) if _as_skin(obj) and not morph]
    rigs: dict[tuple, _Rig] = {}
    for k in skinned:
        obj = first.objects[k]
        rig = rigs.setdefault(_rig_key(obj), _Rig(obj.skinning.skeleton,
                                                  conversion @ obj.transform, []))
        rig.objects.append(k)
    for scene in scenes[1:]:
        for k in skinned:
            obj = scene.objects[k]
            if not _as_skin(obj) or obj.skinning.skeleton is not first.objects[k].skinning.skeleton:
                raise GltfExportError(f"scene {scene.name!r}: object {obj.name!r} is not skinned "
                                      "by the first clip's skeleton; clips of one glTF share "
                                      "their skins")
    morphed = [k for k in range(len(first.objects)) if k not in skinned]
    frames = _evaluate(scenes, morphed, device, progress)  # binds every scene (weights)

    doc = GltfDocument()
    roots: list[int] = []
    skin_nodes: dict[int, int] = {}
    for number, rig in enumerate(rigs.values()):
        label = "rig" if len(rigs) == 1 else f"rig_{number + 1}"
        rig.nodes, rig_roots, common = add_skeleton(doc, rig.skeleton, rig.placement, label)
        inverse = np.asarray(rig.skeleton.inverse_bind, np.float64).transpose(0, 2, 1)
        skin = {"joints": rig.nodes,
                "inverseBindMatrices": doc.add_accessor(inverse.reshape(-1, 16)
                                                        .astype(np.float32))}
        if common is not None:
            skin["skeleton"] = common
        rig.skin = doc.add("skins", skin)
        for k in rig.objects:
            obj = first.objects[k]
            targets, target_names = _shape_targets(obj.skinning, obj.mesh.vertex_count)
            mesh = add_mesh(doc, obj.name, obj.mesh, _rest_normals(obj),
                            weights=obj.skinning.weights, joint_count=rig.skeleton.joint_count,
                            targets=targets, target_names=target_names,
                            color=obj.display_color)
            if targets:  # the mesh's default weights: the first clip's at its first frame
                doc.json["meshes"][mesh]["weights"] = [
                    float(w) for w in _shape_weight_keys(obj.skinning, first.timeline)[0]]
            skin_nodes[k] = doc.add("nodes", {"name": obj.name, "mesh": mesh, "skin": rig.skin})
            roots.append(skin_nodes[k])
        roots.extend(rig_roots)
    morph_nodes = {}
    for k in morphed:
        obj = first.objects[k]
        morph_nodes[k] = add_morph_node(doc, obj.name, obj.mesh, _rest_normals(obj),
                                        [frames[c][k] for c in range(len(scenes))], names,
                                        conversion @ obj.transform, color=obj.display_color)
        roots.append(morph_nodes[k])
    per_mesh = sum(scene.timeline.frame_count for scene in scenes)
    doc.add("scenes", {"name": first.name, "nodes": roots})
    doc.json["scene"] = 0

    result = GltfExportResult(path=path, joints=sum(r.skeleton.joint_count for r in rigs.values()),
                              skinned_meshes=len(skinned), morph_meshes=len(morphed),
                              morph_targets=per_mesh * len(morphed))
    offset = 0  # first target of the clip (every morph mesh has one per frame of every clip)
    for scene, clip in zip(scenes, names, strict=True):
        animation = _Animation(doc, clip, scene.timeline)
        for rig in rigs.values():
            clip_animation = scene.objects[rig.objects[0]].skinning.animation
            animation.add_trs(rig.nodes, rig.skeleton,
                              sample_clip(clip_animation, scene.timeline))
            for k in rig.objects:
                skinning = scene.objects[k].skinning
                if skinning.blend_shapes:
                    animation.add_channel(skin_nodes[k], "weights",
                                          _shape_weight_keys(skinning, scene.timeline).ravel())
        count = scene.timeline.frame_count
        for k in morphed:
            animation.add_frame_weights(morph_nodes[k], offset, per_mesh)
        offset += count
        result.frames += count
        result.clips.append(clip)
        animation.finish()
    return finish(doc, result, embed, start)


def _rest_normals(obj) -> np.ndarray:
    from ..normals import vertex_normals

    return vertex_normals(obj.mesh, weighting=obj.normal_weighting, device="cpu")


def _evaluate(scenes, objects: list[int], device, progress) -> list[dict[int, tuple]]:
    """Bind the scenes on ``device``; evaluate each frame of the ``objects`` to morph.

    The first scene is always bound (automatic skin weights are computed then); the others
    only when there is something to evaluate.

    Returns:
        Per scene ``{object: ((F, V, 3) float32 points, (F, V, 3) float32 normals)}``.

    Raises:
        GltfExportError: When a frame's points or normals are not finite.
    """
    from ..scene import Evaluator

    total = sum(s.timeline.frame_count for s in scenes) if objects else 0
    done = 0
    out = []
    for number, scene in enumerate(scenes):
        frames: dict[int, tuple] = {}
        if number and not objects:  # the first scene's binding gave the skins their weights
            out.append(frames)
            continue
        model = scene.finalize(device)
        if objects:
            state = model.state()
            evaluator = Evaluator(model)
            count = scene.timeline.frame_count
            for k in objects:
                v = scene.objects[k].mesh.vertex_count
                frames[k] = (np.empty((count, v, 3), np.float32),
                             np.empty((count, v, 3), np.float32))
            for time in scene.timeline:
                evaluator.step(state, time)
                for k in objects:
                    points = state.objects[k].points.numpy()
                    normals = state.objects[k].normals.numpy()
                    if not (np.isfinite(points).all() and np.isfinite(normals).all()):
                        raise GltfExportError(f"frame {time.frame}: object "
                                              f"{scene.objects[k].name!r}: non-finite points or "
                                              "normals; nothing was written")
                    frames[k][0][time.frame] = points
                    frames[k][1][time.frame] = normals
                done += 1
                if progress is not None:
                    progress(done, total)
        out.append(frames)
    return out


# -- motion without mesh -------------------------------------------------------------------


def export_motion_gltf(character, path: str | os.PathLike, *, clips: Sequence[str | None],
                       fps: float | None = None, frames: int | None = None,
                       embed: bool = False) -> GltfExportResult:
    """A character without mesh (motion capture: BVH) as joint nodes and animations.

    Args:
        character: The :class:`~warpskin.character.Character`.
        path: ``.glb`` or ``.gltf`` output.
        clips: Clip names (None: the first clip).
        fps: Frames per second (each clip's own rate, else 24).
        frames: Frame count (default: each clip's length).
        embed: ``.gltf``: embed the buffer.
    """
    start = _time.perf_counter()
    path = Path(path)
    doc = GltfDocument()
    skeleton = character.skeleton
    placement = stage_to_gltf(character.up_axis, character.meters_per_unit)
    nodes, roots, _ = add_skeleton(doc, skeleton, placement, character.name)
    doc.add("scenes", {"name": character.name, "nodes": roots})
    doc.json["scene"] = 0
    result = GltfExportResult(path=path, joints=skeleton.joint_count)
    for name in clips:
        clip = character.clip(name)
        timeline = clip.timeline(fps, frames)
        animation = _Animation(doc, clip.name, timeline)
        animation.add_trs(nodes, skeleton, sample_clip(clip.animation, timeline))
        animation.finish()
        result.clips.append(clip.name)
        result.frames += timeline.frame_count
    return finish(doc, result, embed, start)


# -- point caches read back (a baked USD) ------------------------------------------------------


def export_point_cache_gltf(meshes: Sequence[tuple[str, object, np.ndarray]],
                            path: str | os.PathLike, *, fps: float, name: str = "scene",
                            up_axis: str = "Y", meters_per_unit: float = 1.0,
                            embed: bool = False) -> GltfExportResult:
    """Meshes with given points per frame as morph-target animation (one target per frame).

    Args:
        meshes: ``(name, rest Mesh, (F, V, 3) points per frame)`` each, one frame count.
        path: ``.glb`` or ``.gltf`` output.
        fps: Frames per second (frame ``k`` at ``k / fps`` seconds).
        name: Scene and animation name.
        up_axis: ``"Y"`` or ``"Z"`` of the points.
        meters_per_unit: Units of the points.
        embed: ``.gltf``: embed the buffer.
    """
    from ..normals import vertex_normals
    from ..timeline import Timeline

    start = _time.perf_counter()
    path = Path(path)
    count = len(meshes[0][2])
    timeline = Timeline(count, fps)
    conversion = stage_to_gltf(up_axis, meters_per_unit)
    doc = GltfDocument()
    nodes = []
    for label, mesh, points in meshes:
        normals = np.stack([vertex_normals(mesh, np.asarray(p, np.float64), device="cpu")
                            for p in points])
        nodes.append(add_morph_node(doc, label, mesh, vertex_normals(mesh, device="cpu"),
                                    [(points, normals)], [name], conversion))
    doc.add("scenes", {"name": name, "nodes": nodes})
    doc.json["scene"] = 0
    animation = _Animation(doc, name, timeline)
    for node in nodes:
        animation.add_frame_weights(node, 0, count)
    animation.finish()
    result = GltfExportResult(path=path, clips=[name], frames=count, morph_meshes=len(nodes),
                              morph_targets=count * len(nodes))
    return finish(doc, result, embed, start)
