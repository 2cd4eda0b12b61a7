"""The pieces of a glTF 2.0 asset that every warpskin exporter builds from.

Nodes with TRS, skinned and morph-target meshes, the skeleton's joint nodes, per-frame
animation channels, the stage-to-glTF axis and unit conversion, and the result record;
:mod:`warpskin.exporters.gltf` (scenes, characters, motion, point caches) and
:mod:`warpskin.exporters.gltf_crowd` (crowds) both assemble documents from them.
"""

from __future__ import annotations

import time as _time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import transforms
from ..errors import OutputError, WarpskinError
from ..skeleton import decompose_local
from ._gltf_document import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GltfDocument

__all__ = [
    "GltfExportError",
    "GltfExportResult",
    "add_mesh",
    "add_morph_node",
    "add_skeleton",
    "finish",
    "sample_clip",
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
    """``sample_trs_many`` of ``animation`` on ``timeline``, quaternion signs continuous.

    Returns:
        ``{"translation": (F, J, 3), "rotation": (F, J, 4), "scale": (F, J, 3)}`` float64.
    """
    t, r, s = animation.sample_trs_many(list(timeline))
    return {"translation": t, "rotation": transforms.quat_sign_continuous(r), "scale": s}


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


def finish(doc: GltfDocument, result: GltfExportResult, embed: bool,
            start: float) -> GltfExportResult:
    """Write ``doc`` to ``result.path``; fill in the files, their size and the wall time.

    Raises:
        OutputError: The file (or its ``.bin``) cannot be written: one line naming it; what
            was there before is kept.
    """
    try:
        result.files = doc.write(result.path, embed=embed)
    except OSError as exc:
        raise OutputError(f"{result.path}: cannot write: {exc.strerror or exc}") from None
    result.file_size = sum(f.stat().st_size for f in result.files)
    result.seconds = _time.perf_counter() - start
    return result
