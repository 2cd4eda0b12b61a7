"""A :class:`~warpskin.crowd.Crowd` as one glTF 2.0 asset: shared meshes, a skin per instance.

What is written (docs/CROWDS.md says which client plays which crowd form):

* **Each rig's meshes once**: one glTF mesh per part of each :class:`~warpskin.crowd.CrowdRig`
  (bind-pose ``POSITION``, unit rest ``NORMAL``, ``JOINTS_0``/``WEIGHTS_0``, ``indices``), and
  one ``inverseBindMatrices`` accessor per rig; every instance's skin points at them.
* **One skin per instance**: a set of joint nodes (the rig's rest pose as TRS) under a
  placement node carrying the instance's root transform (and the conversion to glTF's Y-up
  metres), a ``skin`` over those joints, and one node per part that uses the rig's shared mesh
  with that skin (glTF lets several nodes use one mesh with different skins). Skinned mesh
  nodes are scene roots without transform, as the spec asks.
* **One animation** for the whole crowd, named after it: per instance, the
  ``translation``/``rotation``/``scale`` channels of its joints, ``LINEAR``, one key per frame
  at ``k / fps`` seconds, holding exactly the local poses the crowd kernels sampled
  (:attr:`CrowdModel.joint_translations <warpskin.crowd.CrowdModel>` …, copied back once per
  frame as :mod:`warpskin.usd.crowd` does, scales in float32 rather than USD's half floats);
  rotations made sign-continuous along the frames (a negated quaternion is the same rotation,
  so slerp between keys takes the short way).

glTF skins with linear blending only: a crowd with a dual-quaternion rig is refused
(:class:`~warpskin.exporters.gltf.GltfExportError`) unless ``morph=True``, which writes every
instance's part as a morph-target mesh (one target per frame: warpskin's evaluated points,
placed in crowd space) as :func:`~warpskin.exporters.gltf.add_morph_node` does for scenes.
"""

from __future__ import annotations

import os
import time as _time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import transforms
from ._gltf_document import GltfDocument
from ._gltf_parts import (
    GltfExportError,
    GltfExportResult,
    _Animation,
    add_mesh,
    add_morph_node,
    add_skeleton,
    finish,
    stage_to_gltf,
)

__all__ = ["export_crowd_gltf"]


def export_crowd_gltf(
    crowd,
    path: str | os.PathLike,
    *,
    device=None,
    morph: bool = False,
    embed: bool = False,
    progress: Callable[[int, int], None] | None = None,
    model=None,
) -> GltfExportResult:
    """Write every frame of ``crowd`` as one glTF asset (see the module docstring).

    Args:
        crowd: The :class:`~warpskin.crowd.Crowd` (its timeline sets the frames and fps).
        path: ``.glb`` or ``.gltf`` output, written atomically.
        device: Warp device evaluating the crowd.
        morph: Write every instance's parts as morph targets (one per frame) instead of skins:
            the way to keep dual-quaternion rigs.
        embed: ``.gltf``: embed the buffer as a data URI.
        progress: Called as ``progress(frames_done, frame_count)`` after each frame.
        model: An already finalized :class:`~warpskin.crowd.CrowdModel` of ``crowd``.

    Returns:
        A :class:`~warpskin.exporters.gltf.GltfExportResult` (``instances`` set).

    Raises:
        GltfExportError: For a DQS rig without ``morph``, or non-finite poses or points.
        OutputError: If the file cannot be written.
    """
    start = _time.perf_counter()
    path = Path(path)
    if not morph:
        for name in crowd.rigs:
            if crowd.rig_method(name) == "dqs":
                raise GltfExportError(
                    f"crowd {crowd.name!r}, rig {name!r}: dual-quaternion skinning cannot be "
                    "written as a glTF skin (glTF skins with linear blending only); use "
                    "--method lbs, or --gltf-morph to bake warpskin's DQS frames as morph targets")
    model = model if model is not None else crowd.finalize(device)
    timeline = crowd.timeline
    frames = _sample_frames(model, morph, progress)
    conversion = stage_to_gltf(crowd.up_axis, crowd.meters_per_unit)
    doc = GltfDocument()
    animation = _Animation(doc, crowd.name, timeline)
    result = GltfExportResult(path=path, clips=[crowd.name], frames=timeline.frame_count,
                              instances=len(crowd.instances))
    roots = (_add_morph_instances(doc, model, frames, conversion, animation, result) if morph
             else _add_skinned_instances(doc, model, frames, conversion, animation, result))
    doc.add("scenes", {"name": crowd.name, "nodes": roots})
    doc.json["scene"] = 0
    animation.finish()
    return finish(doc, result, embed, start)


def _sample_frames(model, morph: bool, progress) -> dict[str, np.ndarray]:
    """Every frame of the crowd: the sampled joint poses, or (``morph``) the skinned points.

    Returns:
        ``{"translation": (F, JN, 3), "rotation": (F, JN, 4), "scale": (F, JN, 3)}`` float32
        local poses (rotations sign-continuous along the frames), or ``{"points": (F, VN, 3),
        "normals": (F, VN, 3)}`` float32 in crowd space.

    Raises:
        GltfExportError: When a frame's values are not finite.
    """
    timeline = model.timeline
    count = timeline.frame_count
    if morph:
        out = {"points": np.empty((count, model.vertex_count, 3), np.float32),
               "normals": np.empty((count, model.vertex_count, 3), np.float32)}
    else:
        out = {"translation": np.empty((count, model.joint_count, 3), np.float32),
               "rotation": np.empty((count, model.joint_count, 4), np.float32),
               "scale": np.empty((count, model.joint_count, 3), np.float32)}
    for time in timeline:
        if morph:
            model.step(time)
            out["points"][time.frame] = model.points.numpy()
            out["normals"][time.frame] = (model.normals.numpy() if model.normals.shape[0]
                                          else _host_normals(model))
        else:
            model.pose(time)  # the skinning is the client's
            out["translation"][time.frame] = model.joint_translations.numpy()
            out["rotation"][time.frame] = model.joint_rotations.numpy()
            out["scale"][time.frame] = model.joint_scales.numpy()
        bad = next((key for key, values in out.items()
                    if not np.isfinite(values[time.frame]).all()), None)
        if bad is not None:
            raise GltfExportError(f"crowd {model.crowd.name!r}, frame {time.frame}: non-finite "
                                  f"{bad}; nothing was written")
        if progress is not None:
            progress(time.frame + 1, count)
    if not morph:  # negating a float32 quaternion is exact: the same rotations, short slerps
        out["rotation"] = transforms.quat_sign_continuous(out["rotation"]).astype(np.float32)
    return out


def _host_normals(model) -> np.ndarray:
    """``(VN, 3)`` normals of the current points (a crowd finalized without normals)."""
    from ..normals import vertex_normals

    points = model.points.numpy().astype(np.float64)
    out = np.empty((model.vertex_count, 3), np.float32)
    for k, inst in enumerate(model.crowd.instances):
        start = int(model.vertex_start[k])
        for part in model.crowd.rigs[inst.rig].parts:
            rows = slice(start, start + part.mesh.vertex_count)
            out[rows] = vertex_normals(part.mesh, points[rows], device="cpu")
            start = rows.stop
    return out


def _rest_normals(part) -> np.ndarray:
    from ..normals import vertex_normals

    return vertex_normals(part.mesh, device="cpu")  # as the crowd kernels' bind normals


def _add_skinned_instances(doc: GltfDocument, model, frames: dict, conversion: np.ndarray,
                           animation: _Animation, result: GltfExportResult) -> list[int]:
    """Each rig's meshes and inverse binds once; per instance joints, a skin and mesh nodes.

    Returns:
        The scene's root nodes.
    """
    crowd = model.crowd
    shared: dict[str, tuple[list[int], int]] = {}  # rig → (mesh per part, inverse binds)
    for name, rig in crowd.rigs.items():
        skeleton = rig.skeleton
        meshes = [add_mesh(doc, f"{name}_{part.name}", part.mesh, _rest_normals(part),
                           weights=weights, joint_count=skeleton.joint_count)
                  for part, weights in zip(rig.parts, rig.part_weights(model.device),
                                           strict=True)]
        inverse = np.asarray(skeleton.inverse_bind, np.float64).transpose(0, 2, 1)
        shared[name] = (meshes, doc.add_accessor(inverse.reshape(-1, 16).astype(np.float32)))
        result.skinned_meshes += len(meshes)
    roots = []
    for k, inst in enumerate(crowd.instances):
        rig = crowd.rigs[inst.rig]
        meshes, inverse = shared[inst.rig]
        nodes, joint_roots, common = add_skeleton(doc, rig.skeleton, conversion @ inst.transform,
                                                  inst.name)
        skin = {"name": inst.name, "joints": nodes, "inverseBindMatrices": inverse}
        if common is not None:
            skin["skeleton"] = common
        skin_index = doc.add("skins", skin)
        for part, mesh in zip(rig.parts, meshes, strict=True):
            roots.append(doc.add("nodes", {"name": f"{inst.name}_{part.name}", "mesh": mesh,
                                           "skin": skin_index}))
        roots.extend(joint_roots)
        rows = model.joint_slice(k)
        animation.add_trs(nodes, rig.skeleton, {key: values[:, rows]
                                                for key, values in frames.items()})
        result.joints += rig.joint_count
    return roots


def _add_morph_instances(doc: GltfDocument, model, frames: dict, conversion: np.ndarray,
                         animation: _Animation, result: GltfExportResult) -> list[int]:
    """Every instance's parts as morph-target meshes, one target per frame (crowd space).

    Returns:
        The scene's root nodes.
    """
    crowd = model.crowd
    count = model.timeline.frame_count
    roots = []
    for k, inst in enumerate(crowd.instances):
        start = int(model.vertex_start[k])
        for part in crowd.rigs[inst.rig].parts:
            rows = slice(start, start + part.mesh.vertex_count)
            start = rows.stop
            node = add_morph_node(doc, f"{inst.name}_{part.name}", part.mesh,
                                  _rest_normals(part),
                                  [(frames["points"][:, rows], frames["normals"][:, rows])],
                                  [crowd.name], conversion)
            animation.add_frame_weights(node, 0, count)
            roots.append(node)
            result.morph_meshes += 1
            result.morph_targets += count
    return roots
