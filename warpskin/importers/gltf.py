"""glTF 2.0 import (``.gltf`` with external or data-URI buffers, ``.glb``) → :class:`Character`.

What is read, following the glTF 2.0 specification where engines disagree:

* **Document**: the JSON is parsed once (:mod:`warpskin.importers._gltf_json`: size, value
  count and depth limits, every read field type-checked); the GLB container (magic, version,
  chunk lengths) is checked here first so a truncated or foreign file gets a one-line error.
  Accessors are decoded with numpy views (:mod:`warpskin.importers._gltf_accessors`).
* **Nodes**: ``matrix`` (column-major, 16 numbers) or ``translation``/``rotation`` (x, y, z,
  w)/``scale``. The default scene (``scene``, else scene 0, else every root node) is imported.
* **Skeleton**: the joints of every skin used by a skinned mesh node, plus their non-joint
  ancestors that are animated or not the identity (they become joints too, so their transform
  and animation apply exactly; identity, unanimated ancestors are dropped). Joint names are
  made unique identifiers (``Character.source_names`` maps them back). The bind pose is given
  by ``inverseBindMatrices`` (identity when absent, as the spec says) and may differ from the
  rest pose of the nodes: :class:`~warpskin.skeleton.Skeleton` keeps both (``bind_world``,
  written as UsdSkel ``bindTransforms``; ``rest_local``, written as ``restTransforms``). Skins
  disagreeing on a shared joint's inverse bind matrix are refused.
* **Meshes**: every primitive (``TRIANGLES``, ``TRIANGLE_STRIP``, ``TRIANGLE_FAN``) of a node
  with ``mesh`` and ``skin`` becomes a :class:`~warpskin.character.SkinBinding` with its
  vertices as stored (skeleton space): the skinned mesh node's own transform is ignored, per
  spec. All ``JOINTS_n``/``WEIGHTS_n`` sets are read; zero weights are dropped, influences are
  sorted by weight, more than :data:`~warpskin.weights.MAX_INFLUENCES` keep the largest ones
  (warning), rows are normalized (warning when a sum is off by more than 1e-3, or the
  quantization step of normalized integer weights). An unskinned mesh whose node is in the
  skeleton or below it (through unanimated nodes) is bound rigidly to that joint; any other
  unskinned mesh is skipped with a warning. Points/lines primitives are skipped (warning).
* **Animations**: every animation is a :class:`~warpskin.character.Clip` (keys shifted so the
  clip starts at 0 s); ``translation``/``rotation``/``scale`` channels on skeleton nodes with
  ``LINEAR`` (slerp for rotations), ``STEP`` and ``CUBICSPLINE`` samplers (Hermite, tangents
  scaled by the key interval, quaternions normalized after), values held outside the keys.
  ``weights`` channels animate the morph targets of the node's mesh (the same three
  samplers; ``Clip.morph_weights`` per mesh).
* **Morph targets**: each primitive's ``targets`` (POSITION and NORMAL displacements, dense or
  sparse accessors) become :class:`~warpskin.blendshapes.BlendShape` s of its
  :class:`~warpskin.character.SkinBinding` (only the vertices a target moves are kept), named
  by ``mesh.extras.targetNames`` when given; default weights from the node's ``weights``, else
  the mesh's, else zeros. They are applied before skinning. Other target attributes
  (TANGENT, colours) are ignored with a warning.
* **Not read**: materials, textures, cameras, lights (warned once where they would change the
  result: materials); files requiring extensions other than
  ``KHR_mesh_quantization`` and ``KHR_materials_*``/``KHR_texture_*`` are refused.
"""

from __future__ import annotations

import struct
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .. import transforms
from ..animation import CONSTANT_SCALE_TOLERANCE, JointTrack, SkeletonAnimation, _trs_matrices
from ..blendshapes import BlendShape, MorphWeights
from ..character import Character, CharacterError, CharacterWarning, Clip, NoRigError, SkinBinding
from ..dynamics.jiggle import custom_vertex_attributes
from ..errors import WarpskinError
from ..mesh import Mesh
from ..skeleton import Skeleton, parent_first_order
from ..weights import MAX_INFLUENCES, SkinWeights
from . import vrm_springs
from ._float32 import FLOAT32_MAX, first_beyond_float32
from ._gltf_accessors import COMPONENT_NAMES, AccessorReader
from ._gltf_json import MAX_JSON_BYTES, document_from_json, parse_json
from ._names import identifier, unique_names
from ._uris import check_document_uris

__all__ = ["load_gltf", "read_gltf_document", "sample_channel"]

_GLB_MAGIC = b"glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942
_SUPPORTED_REQUIRED = ("KHR_mesh_quantization",)
_SUPPORTED_PREFIXES = ("KHR_materials_", "KHR_texture_")
#: Relative tolerance for skins agreeing on a joint's inverse bind matrix.
_BIND_TOLERANCE = 1e-6
_WEIGHT_SUM_TOLERANCE = 1e-3
_PATH_WIDTH = {"translation": 3, "rotation": 4, "scale": 3}


# -- the container ---------------------------------------------------------------------------


def read_gltf_document(path: str | Path) -> tuple[Any, memoryview | None]:
    """Parse a ``.gltf`` or ``.glb`` file: the JSON once, within the limits of ``_gltf_json``.

    Returns:
        ``(document, BIN chunk bytes (a view of the file's) or None)``; the document is a
        :class:`~warpskin.importers._gltf_json.GltfObject` with pygltflib's ``GLTF2`` field
        names (absent fields read as None).

    Raises:
        CharacterError: Truncated or wrong-magic GLB, invalid JSON, JSON over a limit, not
            glTF 2.0, a field of the wrong type, or a required extension warpskin cannot
            honour.
    """
    path = Path(path)
    is_glb = path.suffix.lower() == ".glb"
    try:
        size = path.stat().st_size
        if not is_glb and size > MAX_JSON_BYTES:  # refused before reading it
            raise CharacterError(f"{path}: glTF JSON of {size} bytes is over the limit of "
                                 f"{MAX_JSON_BYTES} (MAX_JSON_BYTES); use .glb or .bin buffers")
        data = path.read_bytes()
    except OSError as exc:
        raise CharacterError(f"{path}: cannot read: {exc.strerror or exc}") from None
    glb_bin = None
    if is_glb or data[:4] == _GLB_MAGIC:
        text, glb_bin = _split_glb(path, data)
    else:
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError:
            raise CharacterError(f"{path}: not a glTF JSON file (not UTF-8 text)") from None
    del data
    raw = parse_json(text, path)
    del text
    asset = raw.get("asset")
    version = str(asset.get("version", "")) if isinstance(asset, dict) else ""
    if not version.startswith("2."):
        raise CharacterError(f"{path}: glTF version {version or '?'!s}; only glTF 2.0 is read")
    doc = document_from_json(raw, path)
    unsupported = [e for e in doc.extensionsRequired if e not in _SUPPORTED_REQUIRED
                   and not e.startswith(_SUPPORTED_PREFIXES)]
    if unsupported:
        raise CharacterError(f"{path}: requires unsupported glTF extensions: {unsupported}")
    return doc, glb_bin


def _split_glb(path: Path, data: bytes) -> tuple[str, memoryview | None]:
    """JSON text and BIN chunk of a GLB container, with its header and chunks checked."""
    if len(data) < 12:
        raise CharacterError(f"{path}: truncated GLB: {len(data)} bytes, the header needs 12")
    magic, version, length = struct.unpack_from("<4sII", data)
    if magic != _GLB_MAGIC:
        raise CharacterError(f"{path}: not a GLB file (magic {magic!r}, expected b'glTF')")
    if version != 2:
        raise CharacterError(f"{path}: GLB container version {version}; only 2 is read")
    if length > len(data):
        raise CharacterError(
            f"{path}: truncated GLB: the header says {length} bytes, the file has {len(data)}"
        )
    offset = 12
    text = None
    binary = None
    chunk = 0
    while offset < length:
        if offset + 8 > length:
            raise CharacterError(f"{path}: truncated GLB: chunk {chunk} header cut off")
        size, kind = struct.unpack_from("<II", data, offset)
        offset += 8
        if offset + size > length:
            raise CharacterError(
                f"{path}: truncated GLB: chunk {chunk} needs {size} bytes, "
                f"{length - offset} are left"
            )
        body = memoryview(data)[offset : offset + size]  # no copy of a big BIN chunk
        if chunk == 0 and kind != _CHUNK_JSON:
            raise CharacterError(f"{path}: GLB's first chunk is not JSON")
        if kind == _CHUNK_JSON and text is None:
            if size > MAX_JSON_BYTES:
                raise CharacterError(f"{path}: GLB JSON chunk of {size} bytes is over the "
                                     f"limit of {MAX_JSON_BYTES} (MAX_JSON_BYTES)")
            try:
                text = str(body, "utf-8")
            except UnicodeDecodeError:
                raise CharacterError(f"{path}: GLB JSON chunk is not UTF-8") from None
        elif kind == _CHUNK_BIN and binary is None:
            binary = body
        offset += size
        chunk += 1
    if text is None:
        raise CharacterError(f"{path}: GLB has no JSON chunk")
    return text, binary


# -- small helpers ------------------------------------------------------------------------------


def _identifier(text: str | None, fallback: str) -> str:
    """:func:`identifier` of ``text``, or ``fallback`` (an identifier) when it is empty."""
    return identifier(text) if text else fallback


def _column_major(values: Any) -> np.ndarray:
    """The 16 column-major numbers of glTF as a ``(4, 4)`` (column-vector) matrix."""
    return np.asarray(values, dtype=np.float64).reshape(4, 4).T.copy()


class _Warner:
    """Each kind of warning once per file."""

    def __init__(self, path: Path):
        self.path = path
        self.seen: set[str] = set()

    def __call__(self, key: str, message: str) -> None:
        if key not in self.seen:
            self.seen.add(key)
            warnings.warn(f"{self.path}: {message}", CharacterWarning, stacklevel=3)


# -- the importer --------------------------------------------------------------------------------


class _Importer:
    def __init__(self, path: Path, *, allow_outside_uris: bool = False):
        self.path = path
        self.doc, glb_bin = read_gltf_document(path)
        self.reader = AccessorReader(self.doc, path, glb_bin,
                                     allow_outside_uris=allow_outside_uris)
        check_document_uris(self.doc, path, allow_outside=allow_outside_uris)
        self.reader.check_zero_accessors()  # also guards trimesh's read of a skinless file
        self.warn = _Warner(path)
        self.nodes = self.doc.nodes or []
        #: node index → the SkinBindings of its mesh's primitives that have morph targets
        self.morph_bindings: dict[int, list[SkinBinding]] = {}

    def error(self, message: str) -> CharacterError:
        return CharacterError(f"{self.path}: {message}")

    # nodes
    def node_hierarchy(self) -> None:
        count = len(self.nodes)
        parent = np.full(count, -1, dtype=np.int64)
        for i, node in enumerate(self.nodes):
            for c in node.children or []:
                if not 0 <= c < count:
                    raise self.error(f"node {i}: child {c} does not exist ({count} nodes)")
                if parent[c] >= 0:
                    raise self.error(f"node {c} has two parents ({int(parent[c])} and {i})")
                parent[c] = i
        self.parent = parent
        self.local = self._node_matrices()
        order = parent_first_order(  # parents before children, cycles reported
            parent, lambda cycle: self.error(f"node hierarchy has a cycle through node {cycle[0]}")
        )
        self.world = self._global_matrices(order)
        bad = first_beyond_float32(self.world)
        if bad is not None:
            i = bad[0]
            raise self.error(
                f"node {i} ({self.nodes[i].name or 'unnamed'}): its global transform holds "
                f"{self.world[bad]:.4g}, beyond the float32 range (±{FLOAT32_MAX:.4g}) of USD "
                "and the device"
            )
        self.order = order
        self.names = [n.name for n in self.nodes]

    def _node_matrices(self) -> np.ndarray:
        """``(N, 4, 4)`` local matrices of every node, computed together (no per-node numpy)."""
        count = len(self.nodes)
        t = np.zeros((count, 3))
        r = np.zeros((count, 4))
        r[:, 3] = 1.0
        s = np.ones((count, 3))
        matrices: dict[int, Any] = {}
        for i, node in enumerate(self.nodes):
            fields = vars(node)
            if fields.get("matrix") is not None:
                if len(node.matrix) != 16:
                    raise self.error(f"node {i}: matrix must be 16 finite numbers")
                matrices[i] = node.matrix
                continue
            for values, out, width in ((fields.get("translation"), t, 3),
                                       (fields.get("rotation"), r, 4),
                                       (fields.get("scale"), s, 3)):
                if values is not None:
                    if len(values) != width:
                        raise self.error(f"node {i}: translation/rotation/scale need 3/4/3 "
                                         "numbers")
                    out[i] = values
        finite = np.isfinite(t).all(axis=1) & np.isfinite(r).all(axis=1) & \
            np.isfinite(s).all(axis=1)
        if not finite.all():
            raise self.error(f"node {int(np.argmin(finite))}: translation/rotation/scale must "
                             "be finite")
        norm = np.linalg.norm(r, axis=1)
        if (norm < 1e-12).any():
            raise self.error(f"node {int(np.argmax(norm < 1e-12))}: rotation quaternion is zero")
        local = np.empty((count, 4, 4))
        _trs_matrices(t, r / norm[:, None], s, local)
        for i, values in matrices.items():
            m = np.asarray(values, dtype=np.float64)
            if not np.isfinite(m).all():
                raise self.error(f"node {i}: matrix must be 16 finite numbers")
            local[i] = _column_major(m)
        return local

    def _global_matrices(self, order: list[int]) -> np.ndarray:
        """``(N, 4, 4)`` global matrices: one batched product per depth of the node tree."""
        parent = self.parent
        depth = np.zeros(len(order), dtype=np.int64)
        for i in order:
            if parent[i] >= 0:
                depth[i] = depth[parent[i]] + 1
        world = self.local.copy()
        by_depth = np.argsort(depth, kind="stable")
        bounds = np.searchsorted(depth[by_depth], np.arange(1, int(depth.max(initial=0)) + 2))
        with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported by the caller
            for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
                level = by_depth[lo:hi]
                world[level] = world[parent[level]] @ self.local[level]
        return world

    def scene_nodes(self) -> set[int]:
        scenes = self.doc.scenes or []
        if not scenes:
            roots = [i for i in range(len(self.nodes)) if self.parent[i] < 0]
        else:
            index = self.doc.scene if self.doc.scene is not None else 0
            if not 0 <= index < len(scenes):
                raise self.error(f"scene {index} does not exist ({len(scenes)} scenes)")
            roots = scenes[index].nodes or []
        out: set[int] = set()
        stack = list(roots)
        while stack:
            i = stack.pop()
            if not 0 <= i < len(self.nodes):
                raise self.error(f"scene node {i} does not exist ({len(self.nodes)} nodes)")
            if i not in out:
                out.add(i)
                stack.extend(self.nodes[i].children or [])
        return out

    # skeleton
    def animated_nodes(self) -> set[int]:
        out = set()
        for anim in self.doc.animations or []:
            for ch in anim.channels or []:
                if ch.target is not None and ch.target.node is not None \
                        and ch.target.path in _PATH_WIDTH:
                    out.add(int(ch.target.node))
        return out

    def build_skeleton(self, skins: list[int], animated: set[int], extra: set[int] = frozenset()
                       ) -> None:
        doc_skins = self.doc.skins or []
        bind_inverse: dict[int, tuple[int, np.ndarray]] = {}
        joint_nodes: set[int] = set()
        self.skin_joints: dict[int, list[int]] = {}
        for s in skins:
            skin = doc_skins[s]
            joints = [int(j) for j in (skin.joints or [])]
            if not joints:
                raise self.error(f"skin {s} has no joints")
            for j in joints:
                if not 0 <= j < len(self.nodes):
                    raise self.error(f"skin {s}: joint node {j} does not exist")
            if len(set(joints)) != len(joints):
                raise self.error(f"skin {s}: a joint node is listed twice")
            if skin.inverseBindMatrices is None:
                ibm = np.repeat(np.eye(4)[None], len(joints), axis=0)
            else:
                flat = self.reader.read(skin.inverseBindMatrices)
                if flat.shape != (len(joints), 16):
                    raise self.error(
                        f"skin {s}: inverseBindMatrices accessor {skin.inverseBindMatrices} "
                        f"has {flat.shape[0]} elements of {flat.shape[1]} values; "
                        f"{len(joints)} MAT4 expected"
                    )
                ibm = flat.reshape(-1, 4, 4).transpose(0, 2, 1)
            self._check_inverse_binds(s, joints, ibm)
            for j, m in zip(joints, ibm, strict=True):
                if j in bind_inverse:
                    other, previous = bind_inverse[j]
                    scale = max(1.0, float(np.abs(previous).max()))
                    if not np.allclose(previous, m, atol=_BIND_TOLERANCE * scale):
                        raise self.error(
                            f"joint node {j} has different inverse bind matrices in skins "
                            f"{other} and {s}; warpskin reads one skeleton per file"
                        )
                else:
                    bind_inverse[j] = (s, m)
            joint_nodes.update(joints)
            self.skin_joints[s] = joints
        joint_nodes.update(extra)  # nodes other parts need as joints (vrm_springs)
        # non-joint ancestors: kept when animated or not the identity
        members = set(joint_nodes)
        identity = np.isclose(self.local, np.eye(4), atol=1e-12).all(axis=(1, 2))
        walked: set[int] = set()  # each ancestor decided once: linear in the node count
        for j in joint_nodes:
            p = int(self.parent[j])
            while p >= 0 and p not in joint_nodes and p not in walked:
                walked.add(p)
                if p in animated or not identity[p]:
                    members.add(p)
                p = int(self.parent[p])
        nodes = [i for i in self.order if i in members]
        parents = []
        for i in nodes:
            p = int(self.parent[i])
            while p >= 0 and p not in members:
                p = int(self.parent[p])
            parents.append(p)
        names = unique_names([_identifier(self.names[i], f"node{i}") for i in nodes])
        self.source_names = {
            n: (self.names[i] if self.names[i] is not None else f"node {i}")
            for n, i in zip(names, nodes, strict=True)
            if self.names[i] != n
        }
        index = {node: k for k, node in enumerate(nodes)}
        bind = self.world[nodes]
        bound = [k for k, i in enumerate(nodes) if i in bind_inverse]
        if bound:  # one batched inverse (each matrix was checked invertible)
            bind[bound] = np.linalg.inv(np.stack([bind_inverse[nodes[k]][1] for k in bound]))
        try:
            self.skeleton = Skeleton(
                names,
                [index[p] if p >= 0 else -1 for p in parents],
                self.local[nodes],
                single_root=False,
                bind_world=bind,
            )
        except WarpskinError as exc:
            raise self.error(f"skeleton: {exc}") from None
        self.skeleton_nodes = nodes
        self.joint_of_node = {i: int(self.skeleton.stored_index[k]) for i, k in index.items()}

    def _check_inverse_binds(self, s: int, joints: list[int], ibm: np.ndarray) -> None:
        """Refuse the first singular or non-affine ``(J, 4, 4)`` inverse bind of skin ``s``.

        All matrices are checked together (one batched determinant); a non-finite matrix counts
        as singular (det 0), and the bottom row must be ``(0, 0, 0, 1)`` within 1e-6.
        """
        finite = np.isfinite(ibm).all(axis=(1, 2))
        det = np.zeros(len(ibm))
        det[finite] = np.linalg.det(ibm[finite, :3, :3])
        affine = np.isclose(ibm[:, 3], [0.0, 0.0, 0.0, 1.0], atol=1e-6).all(axis=1)
        bad = (np.abs(det) < 1e-12) | ~affine
        if bad.any():
            k = int(np.argmax(bad))
            raise self.error(
                f"skin {s}: inverse bind matrix {k} (joint node {joints[k]}) is singular or "
                f"not affine (det {det[k]:.3g})"
            )

    def warn_joints_outside_scene(self, skins: list[int], in_scene: set[int]) -> None:
        """glTF-Validator's NODE_SKIN_NO_SCENE: joints that are not in the imported scene.

        The spec defines a joint's transform by the node tree alone (its global transform), so
        such joints are kept and posed exactly as the nodes say; the file is only suspicious.
        """
        for s in skins:
            outside = [j for j in self.skin_joints[s] if j not in in_scene]
            if outside:
                listed = ", ".join(str(j) for j in outside[:5]) + (", ..." if len(outside) > 5
                                                                   else "")
                self.warn(f"noscene{s}", f"skin {s}: joint nodes {listed} are not in the scene "
                          "(glTF-Validator NODE_SKIN_NO_SCENE); their node-tree transforms are "
                          "used, as the spec defines joint transforms")

    # meshes
    def primitive_mesh(self, m: int, p: int, prim: Any, name: str) -> Mesh | None:
        what = f"mesh {m} primitive {p}"
        mode = 4 if prim.mode is None else prim.mode
        if mode not in (4, 5, 6):
            self.warn(f"mode{mode}", f"{what}: mode {mode} (points or lines) skipped; "
                      "only triangles are imported")
            return None
        position = getattr(prim.attributes, "POSITION", None)
        if position is None:
            raise self.error(f"{what}: no POSITION attribute")
        points = self.reader.read(position)
        if points.shape[1] != 3:
            raise self.error(f"{what}: POSITION accessor {position} is not VEC3")
        if prim.indices is not None:
            idx = self.reader.read(prim.indices, raw=True)
            if idx.shape[1] != 1:
                raise self.error(f"{what}: indices accessor {prim.indices} is not SCALAR")
            idx = idx[:, 0]
        else:
            idx = np.arange(points.shape[0], dtype=np.int64)
        if mode == 4:
            if len(idx) % 3:
                raise self.error(f"{what}: {len(idx)} triangle indices, not a multiple of 3")
            faces = idx.reshape(-1, 3)
        elif mode == 5:  # strip: (i, i+1, i+2), every other one flipped
            k = np.arange(max(len(idx) - 2, 0))
            even = (k % 2) == 0
            faces = np.stack([idx[k], np.where(even, idx[k + 1], idx[k + 2]),
                              np.where(even, idx[k + 2], idx[k + 1])], axis=1)
        else:  # fan: (0, i+1, i+2)
            k = np.arange(max(len(idx) - 2, 0))
            faces = np.stack([np.full(len(k), idx[0] if len(idx) else 0), idx[k + 1],
                              idx[k + 2]], axis=1)
        try:
            return Mesh(points, faces, name=name, source=self.path)
        except WarpskinError as exc:
            raise self.error(f"{what}: {exc}") from None

    def primitive_weights(self, m: int, p: int, prim: Any, skin: int, count: int) -> SkinWeights:
        what = f"mesh {m} primitive {p}"
        attrs = vars(prim.attributes)
        sets = []
        n = 0
        while f"JOINTS_{n}" in attrs and attrs[f"JOINTS_{n}"] is not None:
            wi = attrs.get(f"WEIGHTS_{n}")
            if wi is None:
                raise self.error(f"{what}: JOINTS_{n} without WEIGHTS_{n}")
            sets.append((n, attrs[f"JOINTS_{n}"], wi))
            n += 1
        if not sets:
            raise self.error(f"{what}: skinned but has no JOINTS_0/WEIGHTS_0")
        joints_skin = self.skin_joints[skin]
        tolerance = _WEIGHT_SUM_TOLERANCE
        columns_j, columns_w = [], []
        for n, ji, wi in sets:
            self._check_skin_accessors(what, n, ji, wi)
            joints = self.reader.read(ji, raw=True)
            weights = self.reader.read(wi)
            if joints.shape != (count, 4) or weights.shape != (count, 4):
                raise self.error(
                    f"{what}: JOINTS_{n}/WEIGHTS_{n} must be VEC4 with {count} elements, got "
                    f"{joints.shape} and {weights.shape}"
                )
            acc = self.doc.accessors[wi]
            if acc.normalized and acc.componentType in (5121, 5123):
                step = 1.0 / (255 if acc.componentType == 5121 else 65535)
                tolerance = max(tolerance, 4 * len(sets) * step)
            bad = ~np.isfinite(weights) | (weights < 0)
            if bad.any():
                v, c = np.argwhere(bad)[0]
                raise self.error(
                    f"{what}: vertex {v} has a negative or NaN weight in WEIGHTS_{n} "
                    f"({weights[v, c]})"
                )
            out = ((joints >= len(joints_skin)) | (joints < 0)) & (weights > 0)
            if out.any():
                v, c = np.argwhere(out)[0]
                raise self.error(
                    f"{what}: vertex {v} JOINTS_{n} index {int(joints[v, c])} "
                    + ("is negative" if joints[v, c] < 0 else
                       f">= the skin's joint count {len(joints_skin)}")
                )
            columns_j.append(joints)
            columns_w.append(weights)
        joints = np.concatenate(columns_j, axis=1)
        weights = np.concatenate(columns_w, axis=1)
        inside = (joints >= 0) & (joints < len(joints_skin))
        weights = np.where(inside, weights, 0.0)
        joints = np.where(inside, joints, 0)
        sums = weights.sum(axis=1)
        zero = sums <= 0
        if zero.any():
            raise self.error(f"{what}: vertex {int(np.argmax(zero))} has weights summing to 0")
        nonzero = (weights > 0).sum(axis=1)
        most = int(nonzero.max())
        order = np.argsort(-weights, axis=1, kind="stable")
        rows = np.arange(count)[:, None]
        weights = weights[rows, order]
        joints = joints[rows, order]
        if most > MAX_INFLUENCES:
            over = int((nonzero > MAX_INFLUENCES).sum())
            self.warn("influences", f"{what}: {over} vertices have more than "
                      f"{MAX_INFLUENCES} influences (up to {most}); the {MAX_INFLUENCES} "
                      "largest are kept and renormalized")
            most = MAX_INFLUENCES
        keep = 4 if most <= 4 else most
        if weights.shape[1] < keep:
            pad = keep - weights.shape[1]
            weights = np.pad(weights, ((0, 0), (0, pad)))
            joints = np.pad(joints, ((0, 0), (0, pad)))
        weights = weights[:, :keep]
        joints = joints[:, :keep]
        off = np.abs(sums - 1.0)
        if (off > tolerance).any():
            v = int(np.argmax(off))
            self.warn("sum", f"{what}: skin weights of {int((off > tolerance).sum())} vertices "
                      f"do not sum to 1 (vertex {v}: {sums[v]:.6g}); normalized")
        weights = weights / weights.sum(axis=1, keepdims=True)
        # unused slots repeat the first joint with weight 0 (warpskin's layout)
        joints = np.where(weights > 0, joints, joints[:, :1])
        node_to_joint = np.array([self.joint_of_node[j] for j in joints_skin], dtype=np.int32)
        return SkinWeights(node_to_joint[joints], weights)

    def _check_skin_accessors(self, what: str, n: int, joints: int, weights: int) -> None:
        """JOINTS_n / WEIGHTS_n component types as the spec's Meshes section allows them."""
        accessors = self.doc.accessors
        for name, index in ((f"JOINTS_{n}", joints), (f"WEIGHTS_{n}", weights)):
            if not 0 <= index < len(accessors):
                raise self.error(f"{what}: {name} accessor {index} does not exist")
            acc = accessors[index]
            kind = COMPONENT_NAMES.get(acc.componentType, str(acc.componentType))
            if name[0] == "J":
                ok = acc.componentType in (5121, 5123) and not acc.normalized
                allowed = "UNSIGNED_BYTE or UNSIGNED_SHORT (not normalized)"
            else:
                ok = acc.componentType == 5126 or (acc.componentType in (5121, 5123)
                                                   and acc.normalized)
                allowed = "FLOAT, or normalized UNSIGNED_BYTE / UNSIGNED_SHORT"
            if not ok:
                normalized = " normalized" if acc.normalized else ""
                raise self.error(f"{what}: {name} accessor {index} is{normalized} {kind}; the "
                                 f"glTF spec allows {allowed}")

    def bindings(self, skinned: list[int], rigid: list[tuple[int, int]]) -> list[SkinBinding]:
        out: list[SkinBinding] = []
        names: list[str] = []
        custom: list[dict] = []  # each binding's _NAME vertex attributes (jiggle weight maps)
        meshes = self.doc.meshes or []
        entries = [(i, None) for i in skinned] + rigid
        for i, joint in entries:
            node = self.nodes[i]
            m = node.mesh
            if not 0 <= m < len(meshes):
                raise self.error(f"node {i}: mesh {m} does not exist")
            mesh = meshes[m]
            base = node.name or mesh.name or f"mesh{m}"
            prims = mesh.primitives or []
            for p, prim in enumerate(prims):
                name = base if len(prims) == 1 else f"{base}_{p}"
                geometry = self.primitive_mesh(m, p, prim, name)
                if geometry is None:
                    continue
                custom.append(custom_vertex_attributes(self.reader, prim.attributes,
                                                       geometry.vertex_count, self.error))
                if prim.material is not None:
                    self.warn("material", "materials are not imported")
                shapes = self.primitive_blend_shapes(m, p, prim, mesh, geometry.vertex_count)
                if joint is None:
                    weights = self.primitive_weights(m, p, prim, node.skin, geometry.vertex_count)
                else:
                    linear = self._rigid_matrix(i, joint)[:3, :3]
                    geometry = geometry.with_points(
                        transforms.transform_points(self._rigid_matrix(i, joint), geometry.points))
                    shapes = [_transformed_shape(shape, linear) for shape in shapes]
                    weights = SkinWeights.rigid(np.full(geometry.vertex_count, joint))
                defaults = None
                if shapes:
                    defaults = self.default_morph_weights(i, m, mesh, len(shapes))
                out.append(SkinBinding(name, geometry, weights, blend_shapes=shapes,
                                       default_weights=defaults))
                if shapes:
                    self.morph_bindings.setdefault(i, []).append(out[-1])
                names.append(_identifier(name, "mesh"))
        for binding, name in zip(out, unique_names(names), strict=True):
            binding.name = name
            binding.mesh.name = name
        for binding, attributes in zip(out, custom, strict=True):
            binding.attributes = attributes
        return out

    def _rigid_matrix(self, node: int, joint: int) -> np.ndarray:
        """``(4, 4)`` from an unskinned mesh node ``node`` carried by ``joint`` to bind space."""
        joint_node = self.skeleton_nodes[int(self.skeleton.source_index[joint])]
        return self.skeleton.bind_world[joint] @ np.linalg.inv(self.world[joint_node]) @ \
            self.world[node]

    # morph targets
    def primitive_blend_shapes(self, m: int, p: int, prim: Any, mesh: Any,
                               count: int) -> list[BlendShape]:
        """The primitive's morph targets (POSITION and NORMAL displacements, dense or sparse)."""
        targets = prim.targets or []
        if not targets:
            return []
        names = _target_names(mesh, len(targets))
        shapes = []
        for t, target in enumerate(targets):
            what = f"mesh {m} primitive {p} morph target {t}"
            offsets = {}
            for attribute in ("POSITION", "NORMAL"):
                index = _target_attribute(target, attribute)
                if index is None:
                    continue
                values = self.reader.read(index)
                if values.shape != (count, 3) or not np.isfinite(values).all():
                    raise self.error(f"{what}: {attribute} accessor {index} must hold {count} "
                                     f"finite VEC3 displacements, has shape {values.shape}")
                offsets[attribute] = values
            if "POSITION" not in offsets:
                offsets["POSITION"] = np.zeros((count, 3))
            unknown = sorted(set(_target_keys(target)) - {"POSITION", "NORMAL"})
            if unknown:
                self.warn("target_attributes", f"{what}: morph target attributes "
                          f"{', '.join(unknown)} are not imported (POSITION and NORMAL are)")
            shapes.append(BlendShape.from_dense(names[t], offsets["POSITION"],
                                                offsets.get("NORMAL")))
        return shapes

    def default_morph_weights(self, node: int, m: int, mesh: Any, count: int) -> np.ndarray:
        """The node's ``weights``, else the mesh's, else zeros (glTF 2.0 §3.7.2.2)."""
        raw = getattr(self.nodes[node], "weights", None)
        for source, what in ((raw, f"node {node}"), (mesh.weights, f"mesh {m}")):
            if source is None:
                continue
            values = np.asarray(source, dtype=np.float64).reshape(-1)
            if values.shape != (count,) or not np.isfinite(values).all():
                raise self.error(f"{what}: weights must be {count} finite numbers (one per "
                                 f"morph target), got {list(source)}")
            return values
        return np.zeros(count)

    # animations
    def clips(self) -> list[Clip]:
        out = []
        names = []
        for a, anim in enumerate(self.doc.animations or []):
            out.append(self.clip(a, anim))
            names.append(anim.name or f"animation{a}")
        for clip, name in zip(out, unique_names(names), strict=True):
            clip.name = name
        return out

    def morph_channel(self, a: int, c: int, ch: Any, samplers: list, morph: dict,
                      all_times: list) -> None:
        """Read a ``weights`` channel into ``morph[node] = (interpolation, times, (K·, S))``."""
        what = f"animation {a} channel {c}"
        node = int(ch.target.node)
        bindings = self.morph_bindings.get(node)
        if not bindings:  # no imported mesh with morph targets on that node
            return
        if not 0 <= ch.sampler < len(samplers):
            raise self.error(f"{what}: sampler {ch.sampler} does not exist")
        sampler = samplers[ch.sampler]
        interpolation = sampler.interpolation or "LINEAR"
        if interpolation not in ("LINEAR", "STEP", "CUBICSPLINE"):
            raise self.error(f"{what}: unknown interpolation {interpolation!r}")
        times = self.reader.read(sampler.input)[:, 0]
        values = self.reader.read(sampler.output)
        count = len(bindings[0].blend_shapes)
        per_key = 3 if interpolation == "CUBICSPLINE" else 1
        if values.shape[1] != 1 or values.shape[0] != per_key * len(times) * count:
            raise self.error(f"{what}: output accessor {sampler.output} holds "
                             f"{values.size} values; {per_key * len(times) * count} morph "
                             f"weights expected ({len(times)} keys × {count} targets)")
        if not (np.isfinite(times).all() and np.isfinite(values).all()) or (
                np.diff(times) <= 0).any():
            raise self.error(f"{what}: morph weight keys must be finite, times increasing")
        all_times.append(times)
        morph[node] = (interpolation, times, values.reshape(-1, count))

    def clip(self, a: int, anim: Any) -> Clip:
        samplers = anim.samplers or []
        channels: dict[tuple[int, str], tuple[str, np.ndarray, np.ndarray]] = {}
        morph: dict[int, tuple[str, np.ndarray, np.ndarray]] = {}
        all_times = []
        for c, ch in enumerate(anim.channels or []):
            what = f"animation {a} channel {c}"
            target = ch.target
            if target is None or target.node is None:
                continue
            if target.path == "weights":
                self.morph_channel(a, c, ch, samplers, morph, all_times)
                continue
            if target.path not in _PATH_WIDTH:
                continue
            if ch.sampler is None or not 0 <= ch.sampler < len(samplers):
                raise self.error(f"{what}: sampler {ch.sampler} does not exist")
            sampler = samplers[ch.sampler]
            interpolation = sampler.interpolation or "LINEAR"
            if interpolation not in ("LINEAR", "STEP", "CUBICSPLINE"):
                raise self.error(f"{what}: unknown interpolation {interpolation!r}")
            if sampler.input is None or sampler.output is None:
                raise self.error(f"{what}: sampler {ch.sampler} needs input and output accessors")
            times = self.reader.read(sampler.input)
            values = self.reader.read(sampler.output)
            if times.shape[1] != 1 or len(times) == 0:
                raise self.error(f"{what}: input accessor {sampler.input} must be SCALAR keys")
            times = times[:, 0]
            if not np.isfinite(times).all() or (np.diff(times) <= 0).any():
                raise self.error(f"{what}: key times must be finite and strictly increasing")
            width = _PATH_WIDTH[target.path]
            per_key = 3 if interpolation == "CUBICSPLINE" else 1
            if values.shape != (len(times) * per_key, width) or not np.isfinite(values).all():
                raise self.error(
                    f"{what}: output accessor {sampler.output} has shape {values.shape}; "
                    f"{len(times) * per_key} finite {target.path} values of {width} expected"
                )
            all_times.append(times)
            node = int(target.node)
            if not 0 <= node < len(self.nodes):
                raise self.error(f"{what}: target node {node} does not exist")
            if target.path == "rotation":
                keys = values[1::3] if interpolation == "CUBICSPLINE" else values
                zero = np.linalg.norm(keys, axis=1) < 1e-12
                if zero.any():
                    raise self.error(
                        f"{what}: rotation key {int(np.argmax(zero))} (node {node}, "
                        f"{self.names[node] or 'unnamed'}) is a zero quaternion"
                    )
            if node not in self.joint_of_node:
                continue  # a node that does not move the skeleton (e.g. a mesh node)
            key = (self.joint_of_node[node], target.path)
            if key in channels:
                self.warn(f"twice{a}", f"{what}: a second channel for the same node and path "
                          "(the last one is used)")
            channels[key] = (interpolation, times, values)
        start = float(min(t[0] for t in all_times)) if all_times else 0.0
        end = float(max(t[-1] for t in all_times)) if all_times else 0.0
        # a scale keyed with one value (3ds Max exports): a constant, so that the UsdSkel rig
        # can fold it exactly instead of rounding it to half3 (warpskin.usd.skel); the sampler
        # only samples the other channels
        constants = {key: _constant_keys(interp, values) if key[1] == "scale" else None
                     for key, (interp, _, values) in channels.items()}
        sampled = [key for key, constant in constants.items() if constant is None]
        sampler = _ClipSampler([(key[1], channels[key][0], channels[key][1] - start,
                                 channels[key][2]) for key in sampled])
        rows = {key: k for k, key in enumerate(sampled)}
        tracks: dict[int, dict[str, Any]] = {}
        for (joint, path), constant in constants.items():
            component = constant
            if constant is None:
                component = _ChannelValue(sampler, rows[joint, path], _PATH_WIDTH[path])
                if path == "scale":  # constant but for float32 jitter: the rig may fold it
                    interp, _, values = channels[joint, path]
                    component.fixed_value = _constant_keys(interp, values,
                                                           CONSTANT_SCALE_TOLERANCE)
            tracks.setdefault(joint, {})[path] = component
        names = self.skeleton.names
        animation = SkeletonAnimation(
            self.skeleton,
            {names[j]: JointTrack(**components) for j, components in tracks.items()},
            time_unit="seconds",
        )
        rate = _frame_rate(np.concatenate(all_times) - start) if all_times else None
        morph_weights = {}
        for node, (interp, times, values) in morph.items():
            for binding in self.morph_bindings[node]:  # every primitive of the node's mesh
                morph_weights[binding.name] = MorphWeights(times - start, values, interp)
        return Clip(anim.name or f"animation{a}", animation, end - start, start=start,
                    frame_rate=rate, morph_weights=morph_weights)

    def run(self) -> Character:
        self.node_hierarchy()
        in_scene = self.scene_nodes()
        doc_skins = self.doc.skins or []
        skinned = []
        unskinned = []
        for i in sorted(in_scene):
            node = self.nodes[i]
            if node.mesh is None:
                continue
            if node.skin is not None:
                if not 0 <= node.skin < len(doc_skins):
                    raise self.error(f"node {i}: skin {node.skin} does not exist")
                skinned.append(i)
            else:
                unskinned.append(i)
        skins = sorted({self.nodes[i].skin for i in skinned})
        if not skins:
            skins = list(range(len(doc_skins)))
        springs = vrm_springs.spring_extension(self.doc.extensionsUsed, self.doc.extensions,
                                               self.path)  # VRMC_springBone: a rig even unskinned
        spring_nodes = vrm_springs.spring_nodes(springs, len(self.nodes))
        if not skins and not spring_nodes:
            raise NoRigError(f"{self.path}: has no skin (not a rigged character)")
        animated = self.animated_nodes()
        self.build_skeleton(skins, animated, spring_nodes)
        self.warn_joints_outside_scene(skins, in_scene)
        rigid = []
        for i in unskinned:
            j = i
            while j >= 0 and j not in self.joint_of_node and j not in animated:
                j = int(self.parent[j])
            if j >= 0 and j in self.joint_of_node:
                rigid.append((i, self.joint_of_node[j]))
            else:
                self.warn(f"unskinned{i}", f"node {i} ({self.names[i] or 'unnamed'}): "
                          "unskinned mesh not attached to the skeleton; skipped")
        meshes = self.bindings(skinned, rigid)
        clips = self.clips()
        scenes = self.doc.scenes or []
        scene_name = None
        if scenes:
            scene_name = scenes[self.doc.scene if self.doc.scene is not None else 0].name
        return Character(
            name=_identifier(scene_name or self.path.stem, "character"),
            skeleton=self.skeleton,
            meshes=meshes,
            clips=clips,
            source=self.path,
            up_axis="Y",
            meters_per_unit=1.0,
            source_names=self.source_names,
            springs=vrm_springs.read_springs(
                springs, lambda i: self.skeleton.names[self.joint_of_node[i]], len(self.nodes),
                self.path),
        )


def _target_keys(target: Any) -> list[str]:
    """Attribute names of a morph target (its JSON fields)."""
    return [k for k, v in vars(target).items() if v is not None]


def _target_attribute(target: Any, name: str) -> int | None:
    value = getattr(target, name, None)
    return None if value is None else int(value)


def _target_names(mesh: Any, count: int) -> list[str]:
    """Morph target names: ``mesh.extras.targetNames``, else ``target<k>`` (unique)."""
    extras = mesh.extras if isinstance(mesh.extras, Mapping) else {}
    given = extras.get("targetNames")
    names = [str(n) for n in given] if isinstance(given, list) and len(given) == count else []
    names = names or [f"target{k}" for k in range(count)]
    return unique_names([_identifier(n, f"target{k}") for k, n in enumerate(names)])


def _transformed_shape(shape: BlendShape, linear: np.ndarray) -> BlendShape:
    """``shape`` with its offsets carried by the 3×3 ``linear``.

    Normal offsets go by its inverse transpose, left unnormalized (they are displacements).
    """
    normals = shape.normal_offsets
    if normals is not None:
        normals = normals @ np.linalg.inv(linear)
    return BlendShape(shape.name, shape.indices, shape.offsets @ linear.T, normals)


def _constant_keys(interpolation: str, values: np.ndarray,
                   tolerance: float = 0.0) -> np.ndarray | None:
    """The one value every key of a channel holds (zero tangents for CUBICSPLINE), or None.

    With ``tolerance``, keys within that relative difference of the first key count as one.
    """
    if interpolation == "CUBICSPLINE":
        keys = values.reshape(-1, 3, values.shape[1])
        if keys[:, 0].any() or keys[:, 2].any():
            return None
        values = keys[:, 1]
    first = values[0].astype(np.float64)
    same = np.abs(values - first) <= tolerance * np.abs(first)
    return first if same.all() else None


def _frame_rate(times: np.ndarray) -> float | None:
    """The video rate (24, 25, 30 ... 240 per second) of keys sampled on its grid, else None."""
    unique = np.unique(times)
    if len(unique) < 2:
        return None
    dt = float(np.min(np.diff(unique)))
    if dt <= 0:
        return None
    steps = unique / dt
    if np.abs(steps - np.round(steps)).max() > 1e-3:
        return None
    rate = 1.0 / dt
    for nominal in (24.0, 25.0, 30.0, 48.0, 50.0, 60.0, 120.0, 240.0):
        if abs(rate - nominal) < 1e-3 * nominal:
            return nominal
    return None


# -- sampling ---------------------------------------------------------------------------------


def sample_channel(interpolation: str, path: str, times: np.ndarray, values: np.ndarray,
                   time: float) -> np.ndarray:
    """One glTF animation channel at ``time`` (seconds), per the spec's Appendix C.

    Args:
        interpolation: ``"LINEAR"``, ``"STEP"`` or ``"CUBICSPLINE"``.
        path: ``"translation"``, ``"rotation"`` or ``"scale"`` (rotations slerp / normalize).
        times: ``(K,)`` increasing key times.
        values: ``(K, D)`` key values, or ``(3K, D)`` (in-tangent, value, out-tangent per key)
            for CUBICSPLINE.
        time: Sample time; values are held before the first and after the last key.

    Returns:
        ``(D,)`` float64 value.
    """
    sampler = _ClipSampler([(path, interpolation, np.asarray(times, float),
                             np.asarray(values, float))])
    width = 4 if path == "rotation" else 3
    return sampler.sample(float(time))[0, :width].copy()


class _ClipSampler:
    """Every channel of a clip, sampled at once per time (padded key tables, numpy).

    Channels are grouped by interpolation, width and key count within a factor of 2, so the
    padding costs at most as much as the keys themselves: one long channel beside many short
    ones is not copied into every row. Long rows find their key by binary search.
    """

    #: Rows of more keys than this find the key by ``np.searchsorted`` (else one comparison
    #: pass over the padded row, faster for short rows).
    SEARCH_KEYS = 64

    def __init__(self, channels: list[tuple[str, str, np.ndarray, np.ndarray]]):
        self.count = len(channels)
        self.out = np.zeros((self.count, 4))
        self.time: float | None = None
        self.groups = []
        keyed: dict[tuple[str, bool, int], list[int]] = {}
        for k, (path, interp, times, _) in enumerate(channels):
            size = int(len(times)).bit_length()  # key counts within a factor of 2
            keyed.setdefault((interp, path == "rotation", size), []).append(k)
        for (interp, rotation, _), rows in keyed.items():
            width = 4 if rotation else 3
            kmax = max(len(channels[k][2]) for k in rows) + 1
            times = np.full((len(rows), kmax), np.inf)
            values = np.zeros((len(rows), kmax, 3, width))  # in-tangent, value, out-tangent
            counts = np.empty(len(rows), dtype=np.int64)
            for r, k in enumerate(rows):
                t, v = channels[k][2], channels[k][3]
                n = len(t)
                times[r, :n] = t
                counts[r] = n
                if interp == "CUBICSPLINE":
                    values[r, :n] = v.reshape(n, 3, width)
                else:
                    values[r, :n, 1] = v
                values[r, n:] = values[r, n - 1]
            self.groups.append((interp, rotation, np.array(rows), times, values, counts, width))

    def sample(self, time: float) -> np.ndarray:
        """``(channels, 4)`` values at ``time`` (rows of 3-wide channels use 3 columns)."""
        if time == self.time:
            return self.out
        for interp, rotation, rows, times, values, counts, width in self.groups:
            n = len(rows)
            r = np.arange(n)
            if times.shape[1] > self.SEARCH_KEYS:
                k = np.array([np.searchsorted(times[i, : counts[i]], time, side="right")
                              for i in range(n)]) - 1
            else:
                k = np.count_nonzero(times <= time, axis=1) - 1
            before = k < 0
            after = k >= counts - 1
            k = np.clip(k, 0, np.maximum(counts - 2, 0))
            t0 = times[r, k]
            t1 = times[r, k + 1]
            inside = ~(before | after)
            dt = np.where(inside, t1 - t0, 1.0)
            u = np.where(inside, (time - t0) / dt, 0.0)[:, None]
            v0 = values[r, k, 1]
            v1 = values[r, k + 1, 1]
            if interp == "STEP":
                result = v0.copy()
            elif interp == "LINEAR":
                result = _slerp(v0, v1, u[:, 0]) if rotation else v0 + u * (v1 - v0)
            else:
                m0 = dt[:, None] * values[r, k, 2]
                m1 = dt[:, None] * values[r, k + 1, 0]
                u2, u3 = u * u, u * u * u
                result = ((2 * u3 - 3 * u2 + 1) * v0 + (u3 - 2 * u2 + u) * m0
                          + (-2 * u3 + 3 * u2) * v1 + (u3 - u2) * m1)
            result = np.where(before[:, None], values[:, 0, 1], result)
            last = values[r, counts - 1, 1]
            result = np.where(after[:, None] & ~before[:, None], last, result)
            if rotation:
                norm = np.linalg.norm(result, axis=1, keepdims=True)
                result = result / np.where(norm > 0, norm, 1.0)
            self.out[rows, :width] = result
        self.time = time
        return self.out


def _slerp(a: np.ndarray, b: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The glTF spec's slerp of unit quaternion rows (shortest arc)."""
    dot = np.einsum("ij,ij->i", a, b)
    sign = np.where(dot < 0, -1.0, 1.0)
    d = np.minimum(np.abs(dot), 1.0)
    angle = np.arccos(d)
    s = np.sin(angle)
    near = s < 1e-6
    safe = np.where(near, 1.0, s)
    wa = np.where(near, 1.0 - u, np.sin((1.0 - u) * angle) / safe)
    wb = np.where(near, u, np.sin(u * angle) / safe) * sign
    return wa[:, None] * a + wb[:, None] * b


class _ChannelValue:
    """One channel of a :class:`_ClipSampler` as a function of time (a JointTrack component)."""

    def __init__(self, sampler: _ClipSampler, row: int, width: int):
        self.sampler = sampler
        self.row = row
        self.width = width
        #: A scale channel constant to float32 jitter: its value (a rig folds it), else None.
        self.fixed_value: np.ndarray | None = None

    def __call__(self, time: float) -> np.ndarray:
        return self.sampler.sample(float(time))[self.row, : self.width]


def load_gltf(path: str | Path, *, allow_outside_uris: bool = False) -> Character:
    """Import a glTF 2.0 character (``.gltf`` or ``.glb``); see the module docstring.

    Args:
        path: The ``.gltf`` or ``.glb`` file.
        allow_outside_uris: Read buffers (and accept image URIs) outside the file's folder:
            absolute paths and ``..``. Off by default: rig files come from strangers
            (:mod:`warpskin.importers._uris`). Schemes other than ``data:`` stay refused.

    Raises:
        CharacterError: For a file that cannot be read as a rigged glTF character (one line
            naming the file and the problem).
    """
    return _Importer(Path(path), allow_outside_uris=allow_outside_uris).run()
