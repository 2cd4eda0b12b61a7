"""Write small glTF 2.0 files (``.gltf``: data URI or external ``.bin``; ``.glb``) with numpy.

A test helper: every accessor form the importer reads can be produced (component types,
normalized integers, interleaved ``byteStride`` views, sparse accessors, accessors without a
buffer view), plus nodes (TRS or ``matrix``), skins and animations. Matrices are given as
``(4, 4)`` column-vector numpy arrays and stored column-major, as the spec says.

    b = GltfBuilder()
    j0 = b.node("root")
    ...
    b.write(tmp_path / "x.glb")
"""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np

COMPONENT = {"i1": 5120, "u1": 5121, "i2": 5122, "u2": 5123, "u4": 5125, "f4": 5126}
TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4", 9: "MAT3"}


def encode(values: np.ndarray, component: str, normalized: bool) -> np.ndarray:
    """``values`` as the little-endian component type (normalized ints rounded per spec)."""
    dtype = np.dtype("<" + component)
    if normalized:
        top = np.iinfo(dtype).max
        return np.round(np.asarray(values, np.float64) * top).astype(dtype)
    return np.asarray(values).astype(dtype)


class GltfBuilder:
    """Accumulates a glTF document and one binary blob."""

    def __init__(self) -> None:
        self.doc: dict = {
            "asset": {"version": "2.0", "generator": "warpskin tests"},
            "scene": 0,
            "scenes": [{"nodes": []}],
            "nodes": [],
            "meshes": [],
            "skins": [],
            "animations": [],
            "accessors": [],
            "bufferViews": [],
            "buffers": [],
        }
        self.blob = bytearray()

    # -- raw data --------------------------------------------------------------------------
    def view(self, data: bytes, *, stride: int | None = None) -> int:
        """A bufferView over ``data`` appended to the blob (4-byte aligned)."""
        self.blob.extend(b"\0" * (-len(self.blob) % 4))
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if stride is not None:
            view["byteStride"] = stride
        self.blob.extend(data)
        self.doc["bufferViews"].append(view)
        return len(self.doc["bufferViews"]) - 1

    def accessor(self, values, *, component: str = "f4", normalized: bool = False,
                 type: str | None = None, view: int | None = None, byte_offset: int = 0,  # noqa: A002
                 count: int | None = None, minmax: bool = False) -> int:
        """An accessor of ``values`` ``(N, C)`` (a new tightly packed view unless ``view``)."""
        values = np.asarray(values)
        if values.ndim == 1:
            values = values[:, None]
        n, c = values.shape
        if view is None and count is None:
            view = self.view(encode(values, component, normalized).tobytes())
        acc = {"componentType": COMPONENT[component], "count": n if count is None else count,
               "type": type or TYPES[c]}
        if view is not None:
            acc["bufferView"] = view
            if byte_offset:
                acc["byteOffset"] = byte_offset
        if normalized:
            acc["normalized"] = True
        if minmax:
            acc["min"] = values.min(axis=0).tolist()
            acc["max"] = values.max(axis=0).tolist()
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1

    def interleaved(self, arrays: list[tuple[np.ndarray, str, bool]], *, pad: int = 0) -> list[int]:
        """Accessors sharing one strided view: ``[(values (N, C), component, normalized)]``.

        Each element's attributes follow each other (4-byte aligned), then ``pad`` bytes.
        """
        encoded = [encode(v, comp, norm) for v, comp, norm in arrays]
        n = len(encoded[0])
        offsets, size = [], 0
        for e in encoded:
            offsets.append(size)
            size += e.itemsize * e.shape[1]
            size += -size % 4
        stride = size + pad
        data = np.zeros((n, stride), dtype=np.uint8)
        for e, off in zip(encoded, offsets, strict=True):
            raw = np.ascontiguousarray(e).view(np.uint8).reshape(n, -1)
            data[:, off : off + raw.shape[1]] = raw
        view = self.view(data.tobytes(), stride=stride)
        return [self.accessor(v, component=comp, normalized=norm, view=view, byte_offset=off)
                for (v, comp, norm), off in zip(arrays, offsets, strict=True)]

    def sparse(self, accessor: int, indices, values, *, index_component: str = "u2",
               component: str = "f4", normalized: bool = False) -> int:
        """Add a sparse substitution to ``accessor`` (rows ``indices`` become ``values``)."""
        values = np.asarray(values)
        if values.ndim == 1:
            values = values[:, None]
        iv = self.view(encode(np.asarray(indices), index_component, False).tobytes())
        vv = self.view(encode(values, component, normalized).tobytes())
        self.doc["accessors"][accessor]["sparse"] = {
            "count": len(indices),
            "indices": {"bufferView": iv, "componentType": COMPONENT[index_component]},
            "values": {"bufferView": vv},
        }
        return accessor

    def matrices(self, matrices: np.ndarray) -> int:
        """A MAT4 accessor of ``(N, 4, 4)`` column-vector matrices (stored column-major)."""
        flat = np.asarray(matrices, np.float64).transpose(0, 2, 1).reshape(-1, 16)
        return self.accessor(flat, type="MAT4")

    # -- structure ---------------------------------------------------------------------------
    def node(self, name: str | None = None, *, parent: int | None = None, root: bool = None,
             translation=None, rotation=None, scale=None, matrix=None, mesh: int | None = None,
             skin: int | None = None) -> int:
        """A node; a child of ``parent`` or a scene root (``root`` defaults to no parent)."""
        node: dict = {}
        if name is not None:
            node["name"] = name
        for key, value in (("translation", translation), ("rotation", rotation),
                           ("scale", scale)):
            if value is not None:
                node[key] = [float(x) for x in value]
        if matrix is not None:
            node["matrix"] = np.asarray(matrix, np.float64).T.reshape(-1).tolist()
        if mesh is not None:
            node["mesh"] = mesh
        if skin is not None:
            node["skin"] = skin
        self.doc["nodes"].append(node)
        index = len(self.doc["nodes"]) - 1
        if parent is not None:
            self.doc["nodes"][parent].setdefault("children", []).append(index)
        elif root is None or root:
            self.doc["scenes"][0]["nodes"].append(index)
        return index

    def mesh(self, points, faces, *, joints=(), weights=(), name: str | None = None,
             joint_component: str = "u2", weight_component: str = "f4",
             weight_normalized: bool = False, extra: dict | None = None) -> int:
        """A one-primitive mesh; ``joints``/``weights``: lists of ``(V, 4)`` sets."""
        attributes = {"POSITION": self.accessor(np.asarray(points, np.float64), minmax=True)}
        for n, (j, w) in enumerate(zip(joints, weights, strict=True)):
            attributes[f"JOINTS_{n}"] = self.accessor(j, component=joint_component)
            attributes[f"WEIGHTS_{n}"] = self.accessor(w, component=weight_component,
                                                       normalized=weight_normalized)
        primitive = {"attributes": attributes,
                     "indices": self.accessor(np.asarray(faces).reshape(-1), component="u4")}
        primitive.update(extra or {})
        mesh: dict = {"primitives": [primitive]}
        if name is not None:
            mesh["name"] = name
        self.doc["meshes"].append(mesh)
        return len(self.doc["meshes"]) - 1

    def skin(self, joints: list[int], inverse_bind: np.ndarray | None = None) -> int:
        skin: dict = {"joints": list(joints)}
        if inverse_bind is not None:
            skin["inverseBindMatrices"] = self.matrices(inverse_bind)
        self.doc["skins"].append(skin)
        return len(self.doc["skins"]) - 1

    def animation(self, channels: list[tuple], name: str | None = None) -> int:
        """``channels``: ``(node, path, times (K,), values, interpolation)`` tuples.

        ``values`` is ``(K, D)``, or ``(3K, D)`` (in-tangent, value, out-tangent per key) for
        CUBICSPLINE; a pre-made output accessor index may be given instead.
        """
        anim: dict = {"channels": [], "samplers": []}
        if name is not None:
            anim["name"] = name
        for node, path, times, values, interp in channels:
            out = values if isinstance(values, int) else self.accessor(np.asarray(values))
            anim["samplers"].append({"input": self.accessor(np.asarray(times, np.float64),
                                                            minmax=True),
                                     "output": out, "interpolation": interp})
            anim["channels"].append({"sampler": len(anim["samplers"]) - 1,
                                     "target": {"node": node, "path": path}})
        self.doc["animations"].append(anim)
        return len(self.doc["animations"]) - 1

    # -- files --------------------------------------------------------------------------------
    def _document(self, uri: str | None) -> dict:
        doc = {k: v for k, v in self.doc.items() if v != []}
        buffer: dict = {"byteLength": len(self.blob)}
        if uri is not None:
            buffer["uri"] = uri
        doc["buffers"] = [buffer]
        return doc

    def write(self, path: str | Path, *, external: bool = False) -> Path:
        """Write ``.glb`` (binary chunk) or ``.gltf`` (data URI, or ``external`` ``.bin``)."""
        path = Path(path)
        if path.suffix == ".glb":
            path.write_bytes(glb_bytes(self._document(None), bytes(self.blob)))
        elif external:
            bin_path = path.with_suffix(".bin")
            bin_path.write_bytes(bytes(self.blob))
            path.write_text(json.dumps(self._document(bin_path.name)))
        else:
            uri = "data:application/octet-stream;base64," + base64.b64encode(
                bytes(self.blob)).decode()
            path.write_text(json.dumps(self._document(uri)))
        return path


def strip_mesh(rows: int) -> tuple[np.ndarray, np.ndarray]:
    """A 0.5-wide strip up +y from 0 to 2: ``rows`` rows of two vertices, two triangles a row."""
    points = np.array([[x, y, 0.0] for y in np.linspace(0.0, 2.0, rows) for x in (-0.25, 0.25)])
    faces = np.array([[2 * i + a, 2 * i + b, 2 * i + c] for i in range(rows - 1)
                      for a, b, c in ((0, 1, 3), (0, 3, 2))])
    return points, faces


def chain_strip(b: GltfBuilder, points: np.ndarray, faces: np.ndarray) -> tuple:
    """Joints root → mid → tip at y = 0, 1, 2 and the strip ``points`` weighted linearly
    between the two joints around each vertex.

    Returns:
        ``(joint nodes [root, mid, tip], mesh index, (3, 4, 4) inverse bind matrices)``; the
        caller makes the skin and the mesh node (after adding targets, say).
    """
    root = b.node("root")
    mid = b.node("mid", parent=root, translation=(0.0, 1.0, 0.0))
    tip = b.node("tip", parent=mid, translation=(0.0, 1.0, 0.0))
    joints = np.zeros((len(points), 4), int)
    weights = np.zeros((len(points), 4))
    for v, (_, y, _) in enumerate(points):
        j = min(int(y), 1)
        joints[v, :2] = (j, j + 1)
        weights[v, :2] = (1 - (y - j), y - j)
    mesh = b.mesh(points, faces, joints=[joints], weights=[weights], name="strip")
    bind = np.stack([np.eye(4)] * 3)
    bind[:, 1, 3] = [0.0, -1.0, -2.0]
    return [root, mid, tip], mesh, bind


def glb_bytes(doc: dict, blob: bytes) -> bytes:
    """A GLB container: header, JSON chunk (space padded), BIN chunk (zero padded)."""
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    blob = blob + b"\0" * (-len(blob) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text
    if blob:
        body += struct.pack("<II", len(blob), 0x004E4942) + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


# -- an independent reference: glTF skinning straight from the spec ----------------------------

_REF_DTYPES = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_REF_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def reference_document(path: str | Path) -> tuple[dict, list[bytes]]:
    """``(JSON dict, buffers)`` of a ``.gltf``/``.glb`` read with the standard library only."""
    path = Path(path)
    data = path.read_bytes()
    if data[:4] == b"glTF":
        json_length = struct.unpack_from("<I", data, 12)[0]
        doc = json.loads(data[20 : 20 + json_length])
        rest = 20 + json_length
        blob = data[rest + 8 :] if rest < len(data) else b""
    else:
        doc = json.loads(data)
        blob = b""
    buffers = []
    for buffer in doc["buffers"]:
        uri = buffer.get("uri")
        if uri is None:
            buffers.append(blob)
        elif uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.partition(",")[2]))
        else:
            buffers.append((path.parent / uri).read_bytes())
    return doc, buffers


def reference_accessor(doc: dict, buffers: list[bytes], index: int) -> np.ndarray:
    """A non-sparse accessor, element by element: float64 ``(count, width)``, spec normalization."""
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    assert "sparse" not in acc
    dtype = np.dtype(_REF_DTYPES[acc["componentType"]])
    width = _REF_WIDTH[acc["type"]]
    stride = view.get("byteStride", dtype.itemsize * width)
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    raw = np.array([np.frombuffer(buffers[view["buffer"]], dtype=dtype, count=width,
                                  offset=start + i * stride) for i in range(acc["count"])])
    raw = raw.reshape(acc["count"], width)
    if acc.get("normalized"):
        top = float(np.iinfo(dtype).max)
        return np.maximum(raw / top, -1.0)
    return raw.astype(np.float64)


def reference_slerp(a: np.ndarray, b: np.ndarray, u: float) -> np.ndarray:
    """The glTF spec's slerp (Appendix C), one pair of unit quaternions."""
    dot = float(np.dot(a, b))
    angle = np.arccos(min(abs(dot), 1.0))
    if np.sin(angle) < 1e-9:
        return (1 - u) * a + u * np.sign(dot or 1.0) * b
    s = np.sign(dot)
    return (np.sin(angle * (1 - u)) * a + s * np.sin(angle * u) * b) / np.sin(angle)


def reference_sample(interpolation: str, path: str, times, values, t: float) -> np.ndarray:
    """One channel at time ``t`` from the spec's formulas (clamped outside the keys)."""
    times = np.asarray(times, np.float64)
    values = np.asarray(values, np.float64)
    cubic = interpolation == "CUBICSPLINE"
    value = (lambda k: values[3 * k + 1]) if cubic else (lambda k: values[k])
    k = int(np.searchsorted(times, t, side="right")) - 1
    if t <= times[0]:
        out = value(0)
    elif t >= times[-1]:
        out = value(len(times) - 1)
    elif interpolation == "STEP":
        out = value(k)
    elif interpolation == "LINEAR":
        u = (t - times[k]) / (times[k + 1] - times[k])
        if path == "rotation":
            out = reference_slerp(value(k), value(k + 1), u)
        else:
            out = (1 - u) * value(k) + u * value(k + 1)
    else:
        td = times[k + 1] - times[k]
        u = (t - times[k]) / td
        p0, b0 = values[3 * k + 1], values[3 * k + 2]
        p1, a1 = values[3 * (k + 1) + 1], values[3 * (k + 1)]
        out = ((2 * u**3 - 3 * u**2 + 1) * p0 + td * (u**3 - 2 * u**2 + u) * b0
               + (-2 * u**3 + 3 * u**2) * p1 + td * (u**3 - u**2) * a1)
    if path == "rotation":
        out = out / np.linalg.norm(out)
    return out


def reference_quat_matrix(q) -> np.ndarray:
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def reference_globals(doc: dict, buffers: list[bytes], animation: int | None,
                      t: float) -> list[np.ndarray]:
    """Every node's global ``(4, 4)`` at animation time ``t`` (seconds in the file's clock)."""
    trs = []
    for node in doc["nodes"]:
        trs.append({"translation": np.array(node.get("translation", [0, 0, 0]), float),
                    "rotation": np.array(node.get("rotation", [0, 0, 0, 1]), float),
                    "scale": np.array(node.get("scale", [1, 1, 1]), float),
                    "matrix": node.get("matrix")})
    if animation is not None:
        anim = doc["animations"][animation]
        for channel in anim["channels"]:
            target = channel["target"]
            if target["path"] not in ("translation", "rotation", "scale"):
                continue
            sampler = anim["samplers"][channel["sampler"]]
            times = reference_accessor(doc, buffers, sampler["input"])[:, 0]
            values = reference_accessor(doc, buffers, sampler["output"])
            trs[target["node"]][target["path"]] = reference_sample(
                sampler.get("interpolation", "LINEAR"), target["path"], times, values, t)
    local = []
    for item in trs:
        if item["matrix"] is not None:
            local.append(np.array(item["matrix"], float).reshape(4, 4).T)
            continue
        m = np.eye(4)
        m[:3, :3] = reference_quat_matrix(item["rotation"]) * item["scale"]
        m[:3, 3] = item["translation"]
        local.append(m)
    parent = {c: i for i, node in enumerate(doc["nodes"]) for c in node.get("children", [])}
    world: dict[int, np.ndarray] = {}

    def global_of(i: int) -> np.ndarray:
        if i not in world:
            world[i] = local[i] if i not in parent else global_of(parent[i]) @ local[i]
        return world[i]

    return [global_of(i) for i in range(len(doc["nodes"]))]


def reference_skinned_points(path: str | Path, t: float, animation: int | None = 0) -> dict:
    """``{node index: (V, 3)}`` skinned points of every skinned mesh node's first primitive.

    ``v' = Σ_i w_i · (G(joint_i) · IBM_i) · v`` with weights divided by their sum, the mesh
    node's own transform ignored (glTF 2.0 §3.7.3).
    """
    doc, buffers = reference_document(path)
    world = reference_globals(doc, buffers, animation, t)
    out = {}
    for n, node in enumerate(doc["nodes"]):
        if "skin" not in node or "mesh" not in node:
            continue
        skin = doc["skins"][node["skin"]]
        if "inverseBindMatrices" in skin:
            ibm = reference_accessor(doc, buffers, skin["inverseBindMatrices"])
            ibm = ibm.reshape(-1, 4, 4).transpose(0, 2, 1)
        else:
            ibm = np.repeat(np.eye(4)[None], len(skin["joints"]), axis=0)
        joint_matrices = [world[j] @ m for j, m in zip(skin["joints"], ibm, strict=True)]
        attributes = doc["meshes"][node["mesh"]]["primitives"][0]["attributes"]
        points = reference_accessor(doc, buffers, attributes["POSITION"])
        skinned = np.zeros_like(points)
        total = np.zeros(len(points))
        k = 0
        while f"JOINTS_{k}" in attributes:
            joints = reference_accessor(doc, buffers, attributes[f"JOINTS_{k}"]).astype(int)
            weights = reference_accessor(doc, buffers, attributes[f"WEIGHTS_{k}"])
            for v in range(len(points)):
                for c in range(4):
                    if weights[v, c] > 0:
                        m = joint_matrices[joints[v, c]]
                        skinned[v] += weights[v, c] * (m[:3, :3] @ points[v] + m[:3, 3])
                        total[v] += weights[v, c]
            k += 1
        out[n] = skinned / total[:, None]
    return out


def reference_morph_points(path, t: float, animation: int = 0) -> dict:
    """``{node: (V, 3)}`` world points of every morph-target mesh node's first primitive.

    ``base + Σ_i w_i · delta_i`` with the node's ``weights`` channel of ``animation`` sampled
    at ``t`` (LINEAR), then the node's global transform (glTF 2.0 §3.7.2.2).
    """
    doc, buffers = reference_document(path)
    world = reference_globals(doc, buffers, animation, t)
    anim = doc["animations"][animation]
    out = {}
    for n, node in enumerate(doc["nodes"]):
        mesh = doc["meshes"][node["mesh"]] if "mesh" in node else None
        if mesh is None or "targets" not in mesh["primitives"][0]:
            continue
        primitive = mesh["primitives"][0]
        weights = np.array(mesh["weights"], float)
        for channel in anim["channels"]:
            if channel["target"] == {"node": n, "path": "weights"}:
                sampler = anim["samplers"][channel["sampler"]]
                times = reference_accessor(doc, buffers, sampler["input"])[:, 0]
                values = reference_accessor(doc, buffers, sampler["output"])
                weights = reference_sample("LINEAR", "weights", times,
                                           values.reshape(len(times), -1), t)
        points = reference_accessor(doc, buffers, primitive["attributes"]["POSITION"])
        for w, target in zip(weights, primitive["targets"], strict=True):
            if w:
                points = points + w * reference_accessor(doc, buffers, target["POSITION"])
        out[n] = points @ world[n][:3, :3].T + world[n][:3, 3]
    return out
