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

from .. import transforms
from ..errors import WarpskinError
from ..skeleton import decompose_local
from . import GLTF_SUFFIXES, is_gltf_path
from ._gltf_document import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfDocument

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

#: Largest difference from the identity for which a placement node gets no transform.
_IDENTITY_TOLERANCE = 1e-12


class GltfExportError(WarpskinError, ValueError):
    """A scene glTF cannot hold as asked (dual-quaternion skinning, objects that differ ...)."""


@dataclass
class GltfExportResult:
    """What :func:`export_gltf` wrote.

    Attributes:
        path: The ``.glb`` or ``.gltf`` file.
        files: Every file written (a ``.gltf``'s ``.bin`` too).
        clips: Animation names, one per clip.
        frames: Keyed frames over all clips.
        joints: Joint nodes written.
        instances: Crowd instances written (0 for other scenes).
        skinned_meshes: Meshes with a skin.
        morph_meshes: Meshes animated by morph targets.
        morph_targets: Targets over all morph meshes.
        file_size: Bytes over all files.
        seconds: Wall time of the export.
    """

    path: Path
    files: list[Path] = field(default_factory=list)
    clips: list[str] = field(default_factory=list)
    frames: int = 0
    joints: int = 0
    instances: int = 0
    skinned_meshes: int = 0
    morph_meshes: int = 0
    morph_targets: int = 0
    file_size: int = 0
    seconds: float = 0.0


def stage_to_gltf(up_axis: str, meters_per_unit: float) -> np.ndarray:
    """``(4, 4)`` from a scene's axes and units to glTF's (Y-up, metres).

    A Z-up scene turns −90° about x (``(x, y, z) → (x, z, −y)``), then scales by its
    ``meters_per_unit``.
    """
    m = np.eye(4)
    if up_axis == "Z":
        m[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]
    m[:3, :3] *= float(meters_per_unit)
    return m


# -- pieces of a document --------------------------------------------------------------------


def _trs_fields(matrix: np.ndarray) -> dict:
    """A node's ``translation``/``rotation``/``scale`` (those that are not the default).

    ``matrix`` instead when the transform is sheared (TRS cannot hold it).
    """
    t, r, s = transforms.decompose_trs(matrix)
    if not np.allclose(transforms.trs_matrix(t, r, s), matrix, rtol=0, atol=1e-9 * max(
            1.0, float(np.abs(matrix).max()))):
        return {"matrix": [float(v) for v in np.asarray(matrix).T.ravel()]}
    out = {}
    if np.abs(t).max() > 0:
        out["translation"] = [float(v) for v in t.astype(np.float32)]
    if np.abs(r - (0, 0, 0, 1)).max() > 0:
        out["rotation"] = [float(v) for v in _unit_quats(r[None])[0]]
    if np.abs(s - 1).max() > 0:
        out["scale"] = [float(v) for v in s.astype(np.float32)]
    return out


def _unit_quats(q: np.ndarray) -> np.ndarray:
    """``(N, 4)`` quaternions as float32, normalized in float64 first."""
    q = np.asarray(q, dtype=np.float64)
    return (q / np.linalg.norm(q, axis=-1, keepdims=True)).astype(np.float32)


def _unit_normals(normals: np.ndarray) -> np.ndarray:
    """``(V, 3)`` float32 unit normals; a zero or non-finite one (isolated vertex) becomes +y."""
    n = np.asarray(normals, dtype=np.float64)
    length = np.linalg.norm(n, axis=1)
    bad = ~(np.isfinite(length) & (length > 1e-12))
    n = np.where(bad[:, None], (0.0, 1.0, 0.0), n / np.where(bad, 1.0, length)[:, None])
    return n.astype(np.float32)


def _skin_attributes(weights, joint_count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``[(JOINTS_n, WEIGHTS_n)]``: sets of four, zero-weight slots on joint 0.

    Weights are normalized in float64, rounded to float32, and the rounding left on each
    vertex's largest weight so that the float32 sum is 1 to a few ulps.
    """
    index = np.asarray(weights.joint_indices, dtype=np.int64)
    value = np.asarray(weights.joint_weights, dtype=np.float64)
    value = np.where(value > 0, value, 0.0)
    value = value / value.sum(axis=1, keepdims=True)
    k = value.shape[1]
    pad = -k % 4
    index = np.pad(np.where(value > 0, index, 0), ((0, 0), (0, pad)))
    value = np.pad(value, ((0, 0), (0, pad)))
    value32 = value.astype(np.float32)
    largest = np.argmax(value32, axis=1)
    rows = np.arange(len(value32))
    others = value32.astype(np.float64).sum(axis=1) - value32[rows, largest]
    value32[rows, largest] = np.float32(1.0 - others)
    dtype = np.uint8 if joint_count <= 256 else np.uint16
    index = index.astype(dtype)
    return [(index[:, c:c + 4], value32[:, c:c + 4]) for c in range(0, k + pad, 4)]


def add_mesh(doc: GltfDocument, name: str, mesh, normals: np.ndarray, *,
             weights=None, joint_count: int = 0, targets: Sequence[dict] = (),
             target_names: Sequence[str] = (), color: np.ndarray | None = None) -> int:
    """One mesh of one triangle primitive; returns the mesh index.

    Args:
        doc: The document.
        name: Mesh name.
        mesh: A :class:`~warpskin.mesh.Mesh` (its points in the space the node or skin
            expects).
        normals: ``(V, 3)`` normals of ``mesh`` (made unit float32).
        weights: :class:`~warpskin.weights.SkinWeights` for ``JOINTS_n``/``WEIGHTS_n``, or None.
        joint_count: The skin's joint count (index width).
        targets: Morph targets: ``{"POSITION": (V, 3) deltas, "NORMAL": (V, 3) deltas}``.
        target_names: One name per target (``extras.targetNames``, read by three.js).
        color: Optional ``(V, 3)`` vertex colours in ``[0, 1]`` (``COLOR_0``).
    """
    points = np.asarray(mesh.points, dtype=np.float32)
    faces = np.asarray(mesh.faces)
    index_type = np.uint16 if len(points) <= 65535 else np.uint32
    attributes = {
        "POSITION": doc.add_accessor(points, target=ARRAY_BUFFER, bounds=True),
        "NORMAL": doc.add_accessor(_unit_normals(normals), target=ARRAY_BUFFER),
    }
    if color is not None:
        attributes["COLOR_0"] = doc.add_accessor(np.asarray(color, np.float32),
                                                 target=ARRAY_BUFFER)
    if weights is not None:
        for n, (joints, values) in enumerate(_skin_attributes(weights, joint_count)):
            attributes[f"JOINTS_{n}"] = doc.add_accessor(joints, target=ARRAY_BUFFER)
            attributes[f"WEIGHTS_{n}"] = doc.add_accessor(values, target=ARRAY_BUFFER)
    primitive = {
        "attributes": attributes,
        "indices": doc.add_accessor(faces.astype(index_type).ravel(),
                                    target=ELEMENT_ARRAY_BUFFER),
        "material": _material(doc),
        "mode": 4,
    }
    out = {"name": name, "primitives": [primitive]}
    if targets:
        primitive["targets"] = [
            {key: doc.add_accessor(np.asarray(delta, np.float32), target=ARRAY_BUFFER,
                                   bounds=key == "POSITION")
             for key, delta in target.items()}
            for target in targets
        ]
        out["weights"] = [0.0] * len(targets)
        if target_names:
            out["extras"] = {"targetNames": list(target_names)}
    return doc.add("meshes", out)


def _material(doc: GltfDocument) -> int:
    """The one material of every mesh: matte light grey, double-sided (lab meshes are open)."""
    if not doc.json.get("materials"):
        doc.add("materials", {
            "name": "warpskin",
            "doubleSided": True,
            "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.8, 0.8, 1.0],
                                     "metallicFactor": 0.0, "roughnessFactor": 0.7},
        })
    return 0


def add_skeleton(doc: GltfDocument, skeleton, placement: np.ndarray,
                 name: str) -> tuple[list[int], list[int], int | None]:
    """Joint nodes of ``skeleton`` (rest pose as TRS) under an optional placement node.

    Returns:
        ``(joint node indices in stored order, scene root nodes, the skin's common root
        node or None)``.
    """
    t, r, s = decompose_local(skeleton.rest_local)
    nodes = []
    for j, joint in enumerate(skeleton.names):
        node = {"name": joint}
        node.update(_trs_fields(transforms.trs_matrix(t[j], r[j], s[j])))
        nodes.append(doc.add("nodes", node))
    for j, p in enumerate(skeleton.parents):
        if p >= 0:
            doc.json["nodes"][nodes[p]].setdefault("children", []).append(nodes[j])
    roots = [nodes[j] for j in skeleton.roots]
    if np.abs(placement - np.eye(4)).max() <= _IDENTITY_TOLERANCE:
        return nodes, roots, roots[0] if len(roots) == 1 else None
    holder = {"name": name, "children": roots}
    holder.update(_trs_fields(placement))
    index = doc.add("nodes", holder)
    return nodes, [index], index


class _Animation:
    """One glTF animation being built: channels keyed at every frame of ``timeline``.

    The key times (``frame / fps`` seconds) are written once, with the first channel; an
    animation left without channels is not added (:meth:`finish`).
    """

    def __init__(self, doc: GltfDocument, name: str, timeline):
        self.doc = doc
        self.timeline = timeline
        self.json = {"name": name, "samplers": [], "channels": []}
        self._times: int | None = None

    def add_channel(self, node: int, path: str, values: np.ndarray) -> None:
        """A ``LINEAR`` channel of ``node``'s ``path`` with one value (row) per frame."""
        if self._times is None:
            seconds = np.arange(self.timeline.frame_count, dtype=np.float64) / self.timeline.fps
            self._times = self.doc.add_accessor(seconds.astype(np.float32), bounds=True)
        self.json["samplers"].append({
            "input": self._times,
            "output": self.doc.add_accessor(np.ascontiguousarray(values)),
            "interpolation": "LINEAR",
        })
        self.json["channels"].append({"sampler": len(self.json["samplers"]) - 1,
                                      "target": {"node": node, "path": path}})

    def add_trs(self, nodes: Sequence[int], skeleton, values: dict[str, np.ndarray]) -> None:
        """Translation/rotation/scale channels of the joint ``nodes`` of ``skeleton``.

        Args:
            nodes: Node index of each joint (stored order).
            skeleton: The skeleton; a channel holding a joint's rest value (the node's own
                TRS) at every frame, in float32, is left out.
            values: ``{"translation": (F, J, 3), "rotation": (F, J, 4), "scale": (F, J, 3)}``.
        """
        rest = dict(zip(("translation", "rotation", "scale"),
                        decompose_local(skeleton.rest_local), strict=True))
        for path in ("translation", "rotation", "scale"):
            keyed = values[path]
            stored = _unit_quats(keyed) if path == "rotation" else keyed.astype(np.float32)
            still = (stored == stored[:1]).all(axis=0).all(axis=1)
            own = _unit_quats(rest[path]) if path == "rotation" else rest[path].astype(np.float32)
            at_rest = still & (stored[0] == own).all(axis=1)
            for n, node in enumerate(nodes):
                if not at_rest[n]:
                    self.add_channel(node, path, stored[:, n])

    def add_frame_weights(self, node: int, first: int, targets: int) -> None:
        """A ``weights`` channel of ``node``: frame ``k`` shows target ``first + k`` alone.

        ``targets`` is the mesh's target count; the other targets are 0 at every key.
        """
        count = self.timeline.frame_count
        keys = np.zeros((count, targets), np.float32)
        keys[np.arange(count), first + np.arange(count)] = 1.0
        self.add_channel(node, "weights", keys.ravel())

    def finish(self) -> None:
        if self.json["channels"]:
            self.doc.add("animations", self.json)


def sample_clip(animation, timeline) -> dict[str, np.ndarray]:
    """Per-frame ``sample_trs`` of ``animation`` on ``timeline``, quaternion signs continuous.

    Returns:
        ``{"translation": (F, J, 3), "rotation": (F, J, 4), "scale": (F, J, 3)}`` float64.
    """
    t, r, s = zip(*(animation.sample_trs(time) for time in timeline), strict=True)
    return {"translation": np.stack(t),
            "rotation": transforms.quat_sign_continuous(np.stack(r)),
            "scale": np.stack(s)}


def add_morph_node(doc: GltfDocument, name: str, mesh, rest_normals: np.ndarray,
                   clips: Sequence[tuple[np.ndarray, np.ndarray]], clip_names: Sequence[str],
                   matrix: np.ndarray, *, color: np.ndarray | None = None) -> int:
    """A node with ``mesh`` and one morph target per frame of every clip; returns the node.

    Args:
        doc: The document.
        name: Node and mesh name.
        mesh: The rest mesh (base shape).
        rest_normals: ``(V, 3)`` normals of the rest mesh.
        clips: Per clip ``((F, V, 3) points, (F, V, 3) normals)`` of every frame.
        clip_names: One name per clip (target names ``frame_<k>``, or ``<clip>_<k>``).
        matrix: The node's transform (placement in glTF axes and units).
        color: Optional ``(V, 3)`` vertex colours.
    """
    base = np.asarray(mesh.points, np.float32)
    base_normals = _unit_normals(rest_normals)
    targets, target_names = [], []
    for (points, normals), clip in zip(clips, clip_names, strict=True):
        for f in range(len(points)):
            targets.append({"POSITION": np.asarray(points[f], np.float32) - base,
                            "NORMAL": _unit_normals(normals[f]) - base_normals})
            target_names.append(f"{clip}_{f}" if len(clip_names) > 1 else f"frame_{f}")
    index = add_mesh(doc, name, mesh, base_normals, targets=targets,
                     target_names=target_names, color=color)
    node = {"name": name, "mesh": index}
    node.update(_trs_fields(matrix))
    return doc.add("nodes", node)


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
            normals = np.zeros((vertex_count, 3))
            if shape.normal_offsets is not None:
                normals[shape.indices] = shape.normal_offsets
            target["NORMAL"] = normals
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
    return _finish(doc, result, embed, start)


def _finish(doc: GltfDocument, result: GltfExportResult, embed: bool,
            start: float) -> GltfExportResult:
    """Write ``doc`` to ``result.path``; fill in the files, their size and the wall time."""
    result.files = doc.write(result.path, embed=embed)
    result.file_size = sum(f.stat().st_size for f in result.files)
    result.seconds = _time.perf_counter() - start
    return result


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
    return _finish(doc, result, embed, start)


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
    return _finish(doc, result, embed, start)
