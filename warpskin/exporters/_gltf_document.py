"""A glTF 2.0 document under construction: JSON objects plus one binary buffer.

:class:`GltfDocument` knows nothing of warpskin's scenes: it appends objects (``nodes``,
``meshes`` …), packs numpy arrays into 4-byte-aligned buffer views with their accessors (``min``
/ ``max`` where the spec requires them, taken from the stored float32 values so that they match
the data exactly) and writes the result as ``.glb`` (one BIN chunk) or ``.gltf`` (the buffer in a
``.bin`` file beside it, or embedded as a base64 data URI), each file through
:func:`warpskin.atomic.atomic_write_path`.
"""

from __future__ import annotations

import base64
import json
import struct
from contextlib import ExitStack
from pathlib import Path
from urllib.parse import quote

import numpy as np

from ..atomic import atomic_write_path, deferred_signals

__all__ = ["ARRAY_BUFFER", "ELEMENT_ARRAY_BUFFER", "GltfDocument"]

ARRAY_BUFFER = 34962
ELEMENT_ARRAY_BUFFER = 34963

_COMPONENT = {
    np.dtype(np.int8): 5120,
    np.dtype(np.uint8): 5121,
    np.dtype(np.int16): 5122,
    np.dtype(np.uint16): 5123,
    np.dtype(np.uint32): 5125,
    np.dtype(np.float32): 5126,
}
_TYPE = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 9: "MAT3", 16: "MAT4"}
_GLB_MAGIC = 0x46546C67
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942


class GltfDocument:
    """Objects and binary data of one glTF asset.

    Args:
        generator: The ``asset.generator`` string.
    """

    def __init__(self, generator: str = "warpskin"):
        self.json: dict = {"asset": {"version": "2.0", "generator": generator}}
        self._chunks: list[bytes] = []
        self._length = 0

    def add(self, kind: str, obj: dict) -> int:
        """Append ``obj`` to the top-level array ``kind`` (``"nodes"`` …); returns its index."""
        items = self.json.setdefault(kind, [])
        items.append(obj)
        return len(items) - 1

    def add_view(self, data: bytes, *, target: int | None = None) -> int:
        """A buffer view of ``data`` (padded to 4 bytes in the buffer); returns its index."""
        view = {"buffer": 0, "byteOffset": self._length, "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        pad = -len(data) % 4
        self._chunks.append(bytes(data) + b"\0" * pad)
        self._length += len(data) + pad
        return self.add("bufferViews", view)

    def add_accessor(self, values: np.ndarray, *, target: int | None = None,
                     bounds: bool = False, normalized: bool = False) -> int:
        """An accessor (and its own buffer view) of ``values``.

        Args:
            values: ``(N,)`` or ``(N, C)`` array of a glTF component type (float32, uint8,
                uint16, uint32 …); ``C`` in 1, 2, 3, 4, 9, 16 (matrices column-major already).
            target: Buffer view target (:data:`ARRAY_BUFFER` for vertex attributes,
                :data:`ELEMENT_ARRAY_BUFFER` for indices, None for other data).
            bounds: Write ``min`` and ``max`` (positions, animation inputs, target deltas).
            normalized: Integer values read as ``[0, 1]``.

        Returns:
            The accessor index.
        """
        values = np.ascontiguousarray(values)
        rows = values.reshape(len(values), -1)
        accessor = {
            "bufferView": self.add_view(rows.tobytes(), target=target),
            "componentType": _COMPONENT[values.dtype],
            "count": int(rows.shape[0]),
            "type": _TYPE[rows.shape[1]],
        }
        if normalized:
            accessor["normalized"] = True
        if bounds:
            low, high = rows.min(axis=0), rows.max(axis=0)
            as_number = float if values.dtype.kind == "f" else int
            accessor["min"] = [as_number(v) for v in low]
            accessor["max"] = [as_number(v) for v in high]
        return self.add("accessors", accessor)

    @property
    def binary(self) -> bytes:
        """The buffer's bytes (a multiple of 4)."""
        return b"".join(self._chunks)

    def _json_with_buffer(self, uri: str | None) -> dict:
        document = dict(self.json)
        if self._length:
            buffer = {"byteLength": self._length}
            if uri is not None:
                buffer["uri"] = uri
            document["buffers"] = [buffer]
        return document

    def write(self, path: str | Path, *, embed: bool = False) -> list[Path]:
        """Write ``path``: ``.glb``, or ``.gltf`` with ``<stem>.bin`` beside it (or embedded).

        Returns:
            The files written (the ``.gltf`` first, then its ``.bin``).

        Raises:
            OutputError: If a file cannot be written (nothing is replaced then).
        """
        path = Path(path)
        if path.suffix.lower() == ".glb":
            with atomic_write_path(path) as tmp:
                tmp.write_bytes(self.to_glb())
            return [path]
        binary = self.binary
        files = [path]
        if embed or not binary:
            uri = ("data:application/octet-stream;base64," + base64.b64encode(binary).decode()
                   if binary else None)
            bin_path = None
        else:
            bin_path = path.with_suffix(".bin")
            uri = quote(bin_path.name)  # a URI: "my model#1.bin" is "my%20model%231.bin"
            files.append(bin_path)
        text = _dumps(self._json_with_buffer(uri))
        # Both renamed only when both are complete, under deferred signals, the .gltf last
        # (contexts exit last-in first-out): it never points at a .bin of another export.
        with ExitStack() as stack:
            stack.enter_context(deferred_signals())
            stack.enter_context(atomic_write_path(path)).write_text(text, encoding="utf-8")
            if bin_path is not None:
                stack.enter_context(atomic_write_path(bin_path)).write_bytes(binary)
        return files

    def to_glb(self) -> bytes:
        """The asset as one GLB container (JSON chunk padded with spaces, BIN with zeros)."""
        text = _dumps(self._json_with_buffer(None)).encode("utf-8")
        text += b" " * (-len(text) % 4)
        binary = self.binary
        chunks = struct.pack("<II", len(text), _CHUNK_JSON) + text
        if binary:
            chunks += struct.pack("<II", len(binary), _CHUNK_BIN) + binary
        return struct.pack("<III", _GLB_MAGIC, 2, 12 + len(chunks)) + chunks


def _dumps(document: dict) -> str:
    return json.dumps(document, separators=(",", ":"), allow_nan=False)
