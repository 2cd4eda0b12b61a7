"""glTF 2.0 buffers, buffer views and accessors decoded into numpy arrays (no per-element loops).

Every accessor form of the spec (§3.6, §5.1) is read:

* component types ``BYTE``/``UNSIGNED_BYTE``/``SHORT``/``UNSIGNED_SHORT``/``UNSIGNED_INT``/
  ``FLOAT``, little-endian; ``normalized`` integers are mapped to ``[0, 1]`` (``c / (2ⁿ − 1)``)
  or ``[−1, 1]`` (``max(c / (2ⁿ⁻¹ − 1), −1)``) as the spec's table says;
* ``byteStride`` interleaving (a strided view of the buffer, copied once);
* matrix columns padded to 4 bytes (``MAT2`` of bytes, ``MAT3`` of bytes or shorts);
* sparse accessors (indices + values replacing rows of the base data);
* accessors without ``bufferView`` (zeros, possibly with sparse rows), at most
  :data:`MAX_ZERO_VALUES` values per file (their size is not bounded by any bytes in the file);
* buffers from a GLB's ``BIN`` chunk, ``data:`` URIs (base64 or percent-encoded) or files in
  the ``.gltf``'s folder (percent-decoded relative URIs, checked by
  :mod:`warpskin.importers._uris`: nothing outside the folder unless allowed).

Bounds are checked before any view is made or any array allocated (an accessor over a
``bufferView`` holds at most what the view's bytes hold, so memory follows the file's size);
a bad file raises :class:`~warpskin.character.CharacterError` naming the file, the accessor
and the problem.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..character import CharacterError
from ._uris import decode_data_uri, resolve_file_uri

__all__ = ["AccessorReader", "COMPONENT_DTYPES", "COMPONENT_NAMES", "MAX_ZERO_VALUES",
           "TYPE_SHAPES"]

#: glTF componentType → little-endian numpy dtype.
COMPONENT_DTYPES = {
    5120: np.dtype("<i1"),
    5121: np.dtype("<u1"),
    5122: np.dtype("<i2"),
    5123: np.dtype("<u2"),
    5125: np.dtype("<u4"),
    5126: np.dtype("<f4"),
}
#: glTF componentType → its name in the spec.
COMPONENT_NAMES = {5120: "BYTE", 5121: "UNSIGNED_BYTE", 5122: "SHORT", 5123: "UNSIGNED_SHORT",
                   5125: "UNSIGNED_INT", 5126: "FLOAT"}
#: Most values (elements × components, all accessors of one file together) that accessors
#: without a ``bufferView`` may fill with zeros: 2²⁵, 256 MiB as float64. Such an accessor costs
#: memory no byte of the file pays for, so a 2 kB file could otherwise ask for terabytes.
MAX_ZERO_VALUES = 2**25
#: glTF accessor type → ``(columns, rows)`` of one element (column-major for matrices).
TYPE_SHAPES = {
    "SCALAR": (1, 1),
    "VEC2": (1, 2),
    "VEC3": (1, 3),
    "VEC4": (1, 4),
    "MAT2": (2, 2),
    "MAT3": (3, 3),
    "MAT4": (4, 4),
}
_SPARSE_INDEX_TYPES = (5121, 5123, 5125)


def _layout(accessor_type: str, dtype: np.dtype) -> tuple[int, int, int, int]:
    """``(components, column_bytes, padded_column_bytes, element_bytes)`` of one element."""
    columns, rows = TYPE_SHAPES[accessor_type]
    column_bytes = rows * dtype.itemsize
    padded = column_bytes
    if columns > 1 and column_bytes % 4:  # matrix columns start on 4-byte boundaries
        padded = column_bytes + (4 - column_bytes % 4)
    return columns * rows, column_bytes, padded, columns * padded


def normalize_integers(values: np.ndarray) -> np.ndarray:
    """Normalized integer components as float64, per the glTF spec's table."""
    info = np.iinfo(values.dtype)
    out = values.astype(np.float64) / float(info.max)
    if info.min < 0:
        np.maximum(out, -1.0, out=out)
    return out


class AccessorReader:
    """Decodes the accessors of one glTF document (each at most once).

    Args:
        doc: The parsed document (:func:`~warpskin.importers.gltf.read_gltf_document`).
        path: The file, for error messages and relative buffer URIs.
        glb_bin: The GLB ``BIN`` chunk (buffer 0 without a URI), or None.
        allow_outside_uris: Read buffer files outside the file's folder (absolute paths,
            ``..``); off by default, see :mod:`warpskin.importers._uris`.
    """

    def __init__(self, doc: Any, path: Path, glb_bin: bytes | memoryview | None = None, *,
                 allow_outside_uris: bool = False):
        self.doc = doc
        self.path = Path(path)
        self.glb_bin = glb_bin
        self.allow_outside_uris = allow_outside_uris
        self._buffers: dict[int, bytes] = {}
        self._cache: dict[tuple[int, bool], np.ndarray] = {}
        self._zero_values = 0

    def error(self, message: str) -> CharacterError:
        return CharacterError(f"{self.path}: {message}")

    def check_zero_accessors(self) -> None:
        """Refuse more than :data:`MAX_ZERO_VALUES` zeros declared by accessors without view.

        Checked for the whole file before anything allocates them (also another reader:
        trimesh, for a glTF without skin).
        """
        total = 0
        for index, acc in enumerate(self.doc.accessors or []):
            shape = TYPE_SHAPES.get(acc.type)
            if acc.bufferView is not None or shape is None or not isinstance(acc.count, int):
                continue  # bounded by its view's bytes, or refused when decoded
            total += max(acc.count, 0) * shape[0] * shape[1]
            if total > MAX_ZERO_VALUES:
                raise self._too_many_zeros(index, acc)

    def _too_many_zeros(self, index: int, acc: Any) -> CharacterError:
        return self.error(
            f"accessor {index}: {acc.count} {acc.type} elements without a bufferView (zeros) "
            f"are over the limit of {MAX_ZERO_VALUES} such values per file (MAX_ZERO_VALUES)"
        )

    # -- buffers ------------------------------------------------------------------------
    def buffer(self, index: int) -> bytes:
        """The bytes of buffer ``index`` (loaded once)."""
        if index in self._buffers:
            return self._buffers[index]
        buffers = self.doc.buffers or []
        if not 0 <= index < len(buffers):
            raise self.error(f"buffer {index} does not exist ({len(buffers)} buffers)")
        buffer = buffers[index]
        uri = buffer.uri
        length = buffer.byteLength
        if not isinstance(length, int) or isinstance(length, bool) or length < 0:
            raise self.error(f"buffer {index}: missing or negative byteLength")
        if uri is None:
            if index != 0 or self.glb_bin is None:
                raise self.error(
                    f"buffer {index} has no uri and is not the binary chunk of a GLB"
                )
            data = self.glb_bin
        elif not isinstance(uri, str):
            raise self.error(f"buffer {index}: uri must be a string, got {uri!r}")
        elif uri.startswith("data:"):
            data = decode_data_uri(uri, self.path, f"buffer {index}")
        else:
            file = resolve_file_uri(uri, self.path, f"buffer {index}",
                                    allow_outside=self.allow_outside_uris)
            if not file.is_file():
                raise self.error(f"buffer {index}: file {uri!r} not found (looked for {file})")
            try:
                with open(file, "rb") as stream:  # the declared bytes, not a whole big file
                    data = stream.read(min(length, file.stat().st_size))
            except OSError as exc:
                raise self.error(f"buffer {index}: cannot read {file}: {exc.strerror}") from None
        if len(data) < length:
            raise self.error(
                f"buffer {index}: byteLength is {length} but it holds only {len(data)} bytes "
                "(truncated?)"
            )
        data = memoryview(data)[:length]
        self._buffers[index] = data
        return data

    def buffer_view(self, index: int, what: str) -> tuple[memoryview, int | None]:
        """``(bytes of bufferView index, byteStride or None)``, bounds checked."""
        views = self.doc.bufferViews or []
        if not 0 <= index < len(views):
            raise self.error(f"{what}: bufferView {index} does not exist ({len(views)} views)")
        view = views[index]
        data = self.buffer(view.buffer if view.buffer is not None else -1)
        offset = view.byteOffset or 0
        length = view.byteLength
        if length is None or offset < 0 or length < 0 or offset + length > len(data):
            raise self.error(
                f"{what}: bufferView {index} (bytes {offset}..{offset + (length or 0)}) is out of "
                f"range of buffer {view.buffer} ({len(data)} bytes)"
            )
        stride = view.byteStride
        if stride is not None and not 4 <= stride <= 252:
            raise self.error(f"bufferView {index}: byteStride {stride} outside [4, 252]")
        return data[offset : offset + length], stride

    # -- accessors ------------------------------------------------------------------------
    def read(self, index: int, *, raw: bool = False) -> np.ndarray:
        """Accessor ``index`` as a ``(count, components)`` array.

        Args:
            index: Accessor index.
            raw: Keep integer components as integers even when ``normalized`` (joint indices
                are never normalized; this only matters for odd files).

        Returns:
            float64 for float and normalized components, int64 for integers. Matrices are
            flattened column by column (``MAT4``: 16 values, column-major, as stored).
            The array is shared between calls: do not modify it.
        """
        if index is None:
            raise self.error("a required accessor index is missing")
        key = (int(index), raw)
        if key not in self._cache:
            array = self._decode(int(index), raw)
            array.flags.writeable = False
            self._cache[key] = array
        return self._cache[key]

    def _decode(self, index: int, raw: bool) -> np.ndarray:
        accessors = self.doc.accessors or []
        if not 0 <= index < len(accessors):
            raise self.error(f"accessor {index} does not exist ({len(accessors)} accessors)")
        acc = accessors[index]
        what = f"accessor {index}"
        dtype = COMPONENT_DTYPES.get(acc.componentType)
        if dtype is None:
            raise self.error(f"{what}: unknown componentType {acc.componentType}")
        if acc.type not in TYPE_SHAPES:
            raise self.error(f"{what}: unknown type {acc.type!r}")
        count = acc.count
        if count is None or count < 0:
            raise self.error(f"{what}: missing or negative count")
        components, column_bytes, padded, element = _layout(acc.type, dtype)
        if acc.bufferView is None:
            self._zero_values += count * components
            if self._zero_values > MAX_ZERO_VALUES:
                raise self._too_many_zeros(index, acc)
            values = np.zeros((count, components), dtype=dtype)
        else:
            data, stride = self.buffer_view(acc.bufferView, what)
            values = self._strided(data, acc.byteOffset or 0, stride, count, dtype,
                                   components, column_bytes, padded, element, what)
        if acc.sparse is not None:
            values = self._sparse(acc, values, dtype, components, column_bytes, padded,
                                  element, what)
        if dtype.kind == "f":
            return values.astype(np.float64)
        if acc.normalized and not raw:
            return normalize_integers(values)
        return values.astype(np.int64)

    def _strided(self, data, offset, stride, count, dtype, components, column_bytes, padded,
                 element, what) -> np.ndarray:
        stride = element if stride is None else stride
        if stride < element:
            raise self.error(f"{what}: byteStride {stride} is smaller than an element ({element})")
        if offset < 0 or offset % dtype.itemsize:
            raise self.error(f"{what}: byteOffset {offset} is not a multiple of the component size")
        if count == 0:
            return np.zeros((0, components), dtype=dtype)
        needed = offset + stride * (count - 1) + element
        if needed > len(data):
            raise self.error(
                f"{what}: {count} elements of {element} bytes (stride {stride}, offset {offset}) "
                f"need {needed} bytes but its bufferView has {len(data)}: out of range"
            )
        if stride == element and padded == column_bytes:  # tightly packed: a plain view
            return np.frombuffer(data, dtype=dtype, count=count * components,
                                 offset=offset).reshape(count, components)
        base = np.frombuffer(data, dtype=np.uint8, count=needed - offset, offset=offset)
        rows = np.lib.stride_tricks.as_strided(base, shape=(count, element), strides=(stride, 1),
                                               writeable=False)
        if padded != column_bytes:  # drop the padding at the end of each matrix column
            rows = rows.reshape(count, element // padded, padded)[:, :, :column_bytes]
        packed = np.ascontiguousarray(rows).reshape(count, -1)
        return packed.view(dtype).reshape(count, components)

    def _sparse(self, acc, values, dtype, components, column_bytes, padded, element,
                what) -> np.ndarray:
        sparse = acc.sparse
        what = f"{what} (sparse)"
        n = sparse.count
        if n is None or not 1 <= n <= acc.count:
            raise self.error(f"{what}: count {n} must be in [1, {acc.count}]")
        ind = sparse.indices
        if ind is None or ind.bufferView is None or ind.componentType not in _SPARSE_INDEX_TYPES:
            raise self.error(f"{what}: indices need a bufferView and an unsigned componentType")
        itype = COMPONENT_DTYPES[ind.componentType]
        data, _ = self.buffer_view(ind.bufferView, f"{what} indices")
        indices = self._strided(data, ind.byteOffset or 0, None, n, itype, 1, itype.itemsize,
                                itype.itemsize, itype.itemsize, f"{what} indices")[:, 0]
        indices = indices.astype(np.int64)
        if (indices >= acc.count).any():
            bad = int(np.argmax(indices >= acc.count))
            raise self.error(
                f"{what}: index {int(indices[bad])} (entry {bad}) out of range [0, {acc.count})"
            )
        if n > 1 and (np.diff(indices) <= 0).any():
            raise self.error(f"{what}: indices must be strictly increasing")
        val = sparse.values
        if val is None or val.bufferView is None:
            raise self.error(f"{what}: values need a bufferView")
        data, _ = self.buffer_view(val.bufferView, f"{what} values")
        replaced = self._strided(data, val.byteOffset or 0, None, n, dtype, components,
                                 column_bytes, padded, element, f"{what} values")
        out = np.array(values, dtype=dtype, copy=True)
        out[indices] = replaced
        return out
