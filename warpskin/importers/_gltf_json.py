"""The glTF JSON parsed once, bounded, and its fields type-checked into plain objects.

``json.loads`` runs once on the text; the result is turned into :class:`GltfObject` trees
(attribute access with the glTF property names, ``None`` for an absent field) following the
glTF 2.0 schema for the properties warpskin reads, so the importer sees the same interface as
pygltflib's ``GLTF2`` without its second, per-object decoding (dataclasses-json: 69 s for a
file of 200,000 empty nodes). Each field the importer reads is type-checked here, so a string
where an index belongs is one line naming the file and the field, not a ``TypeError`` later.
``extensions`` and ``extras`` stay plain dicts, as pygltflib keeps them.

Limits, so a hostile file costs at most what its content justifies (each refused in one line
that names the limit):

* :data:`MAX_JSON_BYTES` of JSON text (a ``.gltf`` file, a GLB's JSON chunk);
* :data:`MAX_JSON_VALUES` JSON values (counted as ``,``, ``[`` and ``{`` in the text before
  parsing: each parsed value costs ~50–100 bytes of Python objects);
* nesting deeper than Python's JSON decoder allows (its recursion limit).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import MappingProxyType
from typing import Any

from ..character import CharacterError

__all__ = ["MAX_JSON_BYTES", "MAX_JSON_VALUES", "GltfObject", "document_from_json", "parse_json"]

#: Largest JSON text read (bytes): a ``.gltf`` with more should be a ``.glb`` or keep its
#: buffers in ``.bin`` files (base64 data URIs are the only big part of a real glTF's JSON).
MAX_JSON_BYTES = 256 * 1024 * 1024
#: Most JSON values (``,`` + ``[`` + ``{`` in the text) parsed. The shared human's JSON has
#: 8,350, a scene of 100,000 nodes about 1 M; 4 M empty arrays (the costliest value, ~70 bytes
#: of Python objects each) are about 300 MB while parsing.
MAX_JSON_VALUES = 4_000_000


class GltfObject:
    """One glTF JSON object: its fields as attributes; an absent field reads as ``None``.

    Absent fields are class attributes (None; ``()`` for the lists pygltflib defaults to
    empty; an empty read-only mapping for ``extensions``/``extras``), so reading them costs
    nothing per object.
    """

    extensions: Any = MappingProxyType({})
    extras: Any = MappingProxyType({})

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return None

    def __repr__(self) -> str:
        return f"GltfObject({vars(self)!r})"


# -- the schema: for each object kind, the fields warpskin reads and their JSON type ---------

_INT, _INTS, _NUMS, _STR, _BOOL = "int", "ints", "nums", "str", "bool"
#: Objects warpskin does not read (materials, textures, ...): attribute access, no type checks.
_LOOSE = "loose"
#: How deep such objects are turned into GltfObjects (deeper stays plain JSON).
_LOOSE_DEPTH = 6
_SCHEMA: dict[str, dict[str, Any]] = {
    "root": {
        "accessors": ["accessor"], "animations": ["animation"], "asset": "asset",
        "bufferViews": ["bufferView"], "buffers": ["buffer"], "images": ["image"],
        "meshes": ["mesh"], "nodes": ["node"], "scene": _INT, "scenes": ["scene"],
        "skins": ["skin"], "materials": [_LOOSE], "textures": [_LOOSE], "samplers": [_LOOSE],
        "cameras": [_LOOSE], "extensionsUsed": [_STR], "extensionsRequired": [_STR],
    },
    "asset": {"version": _STR, "minVersion": _STR, "generator": _STR},
    "accessor": {
        "bufferView": _INT, "byteOffset": _INT, "componentType": _INT, "normalized": _BOOL,
        "count": _INT, "type": _STR, "sparse": "sparse", "max": _NUMS, "min": _NUMS,
        "name": _STR,
    },
    "sparse": {"count": _INT, "indices": "sparseIndices", "values": "sparseValues"},
    "sparseIndices": {"bufferView": _INT, "byteOffset": _INT, "componentType": _INT},
    "sparseValues": {"bufferView": _INT, "byteOffset": _INT},
    "bufferView": {
        "buffer": _INT, "byteOffset": _INT, "byteLength": _INT, "byteStride": _INT,
        "target": _INT, "name": _STR,
    },
    "buffer": {"uri": _STR, "byteLength": _INT, "name": _STR},
    "image": {"uri": _STR, "mimeType": _STR, "bufferView": _INT, "name": _STR},
    "mesh": {"primitives": ["primitive"], "weights": _NUMS, "name": _STR},
    "primitive": {
        "attributes": "attributes", "indices": _INT, "mode": _INT, "material": _INT,
        "targets": ["attributes"],
    },
    "attributes": {"*": _INT},
    "node": {
        "camera": _INT, "children": _INTS, "skin": _INT, "matrix": _NUMS, "mesh": _INT,
        "rotation": _NUMS, "scale": _NUMS, "translation": _NUMS, "weights": _NUMS,
        "name": _STR,
    },
    "skin": {"inverseBindMatrices": _INT, "skeleton": _INT, "joints": _INTS, "name": _STR},
    "scene": {"nodes": _INTS, "name": _STR},
    "animation": {"channels": ["channel"], "samplers": ["animationSampler"], "name": _STR},
    "channel": {"sampler": _INT, "target": "target"},
    "target": {"node": _INT, "path": _STR},
    "animationSampler": {"input": _INT, "interpolation": _STR, "output": _INT},
}
#: Fields pygltflib defaults to an empty list rather than None.
_EMPTY_LIST_FIELDS = {
    *(k for k, v in _SCHEMA["root"].items() if isinstance(v, list)),
    "children", "joints", "nodes", "primitives", "targets", "channels", "samplers",
}
for _kind in _SCHEMA.values():
    for _name in _kind:
        if _name != "*" and not hasattr(GltfObject, _name):
            setattr(GltfObject, _name, () if _name in _EMPTY_LIST_FIELDS else None)
_TYPE_NAMES = {_INT: "an integer", _INTS: "a list of integers", _NUMS: "a list of numbers",
               _STR: "a string", _BOOL: "true or false"}


_PLURALS = {_INT: "integers", _STR: "strings"}


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _type_ok(kind: str, value: Any) -> bool:
    if kind == _INT:
        return _is_int(value)
    if kind == _INTS:
        return isinstance(value, list) and all(_is_int(v) for v in value)
    if kind == _NUMS:
        return isinstance(value, list) and all(_is_number(v) for v in value)
    if kind == _STR:
        return isinstance(value, str)
    return isinstance(value, bool)


class _Builder:
    def __init__(self, path: Path):
        self.path = path

    def error(self, where: str, message: str) -> CharacterError:
        return CharacterError(f"{self.path}: {where or 'the top level'} {message}")

    def build(self, kind: str, raw: Any, where: str) -> GltfObject:
        if kind == _LOOSE:
            return _loose(raw, 0)
        if not isinstance(raw, dict):
            raise self.error(where, f"must be a JSON object, got {_short(raw)}")
        schema = _SCHEMA[kind]
        out = GltfObject()
        fields = out.__dict__
        wildcard = schema.get("*")
        for name, value in raw.items():
            spec = schema.get(name, wildcard)
            if value is None or spec is None:
                if name == "extensions" and not isinstance(value, dict):
                    raise self.error(f"{where}.{name}" if where else name,
                                     f"must be a JSON object, got {_short(value)}")
                fields[name] = value
                continue
            field = f"{where}.{name}" if where else name
            if isinstance(spec, list):
                if not isinstance(value, list):
                    raise self.error(field, f"must be a list, got {_short(value)}")
                item = spec[0]
                if item is None:
                    fields[name] = value
                elif item in _TYPE_NAMES:
                    if not all(_type_ok(item, v) for v in value):
                        raise self.error(field, f"must be a list of {_PLURALS[item]}")
                    fields[name] = value
                else:
                    fields[name] = [self.build(item, v, f"{field}[{i}]")
                                    for i, v in enumerate(value)]
            elif spec in _TYPE_NAMES:
                if not _type_ok(spec, value):
                    raise self.error(field, f"must be {_TYPE_NAMES[spec]}, got "
                                     f"{_first_wrong(spec, value)}")
                fields[name] = value
            else:
                fields[name] = self.build(spec, value, field)
        return out


def _loose(value: Any, depth: int) -> Any:
    """JSON objects as GltfObjects down to :data:`_LOOSE_DEPTH`, unchecked.

    Like pygltflib's dataclasses for the parts warpskin does not read; ``extensions`` and
    ``extras`` stay plain.
    """
    if depth >= _LOOSE_DEPTH:
        return value
    if isinstance(value, list):
        return [_loose(v, depth + 1) if isinstance(v, (dict, list)) else v for v in value]
    if not isinstance(value, dict):
        return value
    out = GltfObject()
    for name, v in value.items():
        out.__dict__[name] = v if name in ("extensions", "extras") or \
            not isinstance(v, (dict, list)) else _loose(v, depth + 1)
    return out


def _first_wrong(kind: str, value: Any) -> str:
    """The value, or for a list of the wrong items its first wrong item and where it is."""
    if kind in (_INTS, _NUMS) and isinstance(value, list):
        item = _INT if kind == _INTS else "num"
        for i, v in enumerate(value):
            if not (_is_int(v) if item == _INT else _is_number(v)):
                return f"{_short(v)} at [{i}]"
    return _short(value)


def _short(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, (dict, list)) else type(value).__name__
    return text if len(text) <= 40 else text[:37] + "..."


def parse_json(text: str, path: Path) -> dict:
    """``json.loads(text)`` within :data:`MAX_JSON_BYTES` / :data:`MAX_JSON_VALUES` / depth.

    Raises:
        CharacterError: Too large, too many values, too deep, invalid JSON, or a top level
            that is not an object (one line naming the file and the limit).
    """
    if len(text) > MAX_JSON_BYTES:
        raise CharacterError(f"{path}: glTF JSON of {len(text)} characters is over the limit "
                             f"of {MAX_JSON_BYTES} (MAX_JSON_BYTES); use .glb or .bin buffers")
    values = text.count(",") + text.count("[") + text.count("{")
    if values > MAX_JSON_VALUES:
        raise CharacterError(f"{path}: glTF JSON holds about {values} values, over the limit "
                             f"of {MAX_JSON_VALUES} (MAX_JSON_VALUES)")
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CharacterError(f"{path}: invalid glTF JSON: {exc}") from None
    except RecursionError:
        raise CharacterError(
            f"{path}: invalid glTF JSON: nested deeper than the JSON parser's limit "
            f"(about {sys.getrecursionlimit()} levels)"
        ) from None
    if not isinstance(raw, dict):
        raise CharacterError(f"{path}: invalid glTF JSON: the top level is not an object")
    return raw


def document_from_json(raw: dict, path: Path) -> GltfObject:
    """The parsed JSON as :class:`GltfObject` trees, each read field type-checked.

    Raises:
        CharacterError: A field of the wrong JSON type (``nodes[3].mesh must be an integer,
            got "x"``).
    """
    return _Builder(Path(path)).build("root", raw, "")
