"""The ``VRMC_springBone`` 1.0 glTF extension (and ``VRMC_springBone_extended_collider``).

Read from the glTF JSON the way ``@pixiv/three-vrm-springbone`` 3.5.5's
``VRMSpringBoneLoaderPlugin`` reads it, so a file plays as in the reference implementation:

* the extension is read only when ``extensionsUsed`` lists it and its ``specVersion`` is
  ``"1.0"`` or ``"1.0-beta"`` (otherwise warned and ignored);
* ``springs[].joints[]``: each joint but the last is simulated with *its own* settings
  (``stiffness``, ``dragForce``, ``gravityPower``, ``gravityDir``, ``hitRadius``), the next
  joint being its tail; missing settings take the reference's defaults (drag 0.4, where the
  spec says 0.5);
* ``colliders[]``: ``shape.sphere`` / ``shape.capsule``; an ``extensions.
  VRMC_springBone_extended_collider`` (``specVersion`` ``"1.0"``) replaces the shape with its
  own sphere / capsule (with ``inside``) or plane; an unknown version falls back to the base
  shape;
* ``colliderGroups[]``, ``springs[].colliderGroups``, ``springs[].center``.

References to missing nodes, colliders or groups are skipped with a warning, as the reference
does; numbers that are not finite are refused (:class:`~warpskin.character.CharacterError`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from ..character import CharacterError, CharacterWarning
from ..dynamics.springs import Collider, ColliderGroup, SpringChain, SpringError, SpringSet

__all__ = ["EXTENSION", "read_springs", "spring_extension", "spring_nodes"]

EXTENSION = "VRMC_springBone"
EXTENDED_COLLIDER = "VRMC_springBone_extended_collider"
_VERSIONS = ("1.0", "1.0-beta")
_EXTENDED_VERSIONS = ("1.0",)


def _warn(path: Path, message: str) -> None:
    warnings.warn(f"{path}: {EXTENSION}: {message}", CharacterWarning, stacklevel=4)


def spring_extension(extensions_used: Any, extensions: Any, path: Path) -> dict | None:
    """The extension object when the file uses it in a version the reference plays, else None."""
    if not isinstance(extensions, Mapping) or EXTENSION not in (extensions_used or []):
        return None
    ext = extensions.get(EXTENSION)
    if not isinstance(ext, dict):
        return None
    version = ext.get("specVersion")
    if version not in _VERSIONS:
        _warn(path, f"unknown specVersion {version!r}; springs ignored")
        return None
    return ext


def _list(value: Any) -> list:
    return value if isinstance(value, list) else []


def _dict(value: Any) -> dict:
    return value if isinstance(value, dict) else {}


def _node(value: Any, count: int) -> int | None:
    """``value`` when it is an index ``0 .. count − 1`` (node, collider or group), else None."""
    if isinstance(value, int) and not isinstance(value, bool) and 0 <= value < count:
        return value
    return None


def spring_nodes(ext: dict | None, node_count: int) -> set[int]:
    """Every node the springs need as joints: spring joints, collider nodes, centers."""
    if ext is None:
        return set()
    out = set()
    for spring in _list(ext.get("springs")):
        if not isinstance(spring, dict):
            continue
        for joint in _list(spring.get("joints")):
            if isinstance(joint, dict) and _node(joint.get("node"), node_count) is not None:
                out.add(joint["node"])
        if _node(spring.get("center"), node_count) is not None:
            out.add(spring["center"])
    for collider in _list(ext.get("colliders")):
        if isinstance(collider, dict) and _node(collider.get("node"), node_count) is not None:
            out.add(collider["node"])
    return out


def _resolve(path: Path, refs: Any, table: list, what: str, kind: str) -> list:
    """``table[i]`` for each index ``i`` in ``refs``; a missing one is warned about and skipped."""
    out = []
    for ref in _list(refs):
        index = _node(ref, len(table))
        if index is None or table[index] is None:
            _warn(path, f"{what} refers to {kind} {ref!r}, which does not exist; skipped")
            continue
        out.append(table[index])
    return out


class _Reader:
    def __init__(self, path: Path, joint_name: Callable[[int], str], node_count: int):
        self.path = path
        self.joint_name = joint_name
        self.node_count = node_count

    def number(self, obj: dict, key: str, default: float, what: str) -> float:
        value = obj.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise CharacterError(f"{self.path}: {EXTENSION} {what}: {key} must be a finite "
                                 f"number, got {value!r}")
        return float(value)

    def vector(self, obj: dict, key: str, default: tuple, what: str) -> tuple:
        value = obj.get(key, default)
        if not (isinstance(value, list | tuple) and len(value) == 3 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                for x in value)):
            raise CharacterError(f"{self.path}: {EXTENSION} {what}: {key} must be 3 finite "
                                 f"numbers, got {value!r}")
        return tuple(float(x) for x in value)

    def shape(self, joint: str, shape: dict, what: str, extended: bool) -> Collider | None:
        for kind in ("sphere", "capsule") + (("plane",) if extended else ()):
            body = shape.get(kind)
            if not isinstance(body, dict):
                continue
            inside = body.get("inside") is True if extended and kind != "plane" else False
            try:
                return Collider(
                    joint, kind,
                    offset=self.vector(body, "offset", (0.0, 0.0, 0.0), what),
                    radius=self.number(body, "radius", 0.0, what) if kind != "plane" else 0.0,
                    tail=self.vector(body, "tail", (0.0, 0.0, 0.0), what)
                    if kind == "capsule" else (0.0, 0.0, 0.0),
                    normal=self.vector(body, "normal", (0.0, 0.0, 1.0), what)
                    if kind == "plane" else (0.0, 0.0, 1.0),
                    inside=inside,
                )
            except SpringError as exc:
                raise CharacterError(f"{self.path}: {EXTENSION} {what}: {exc}") from None
        return None

    def collider(self, c: int, collider: Any) -> Collider | None:
        what = f"collider {c}"
        if not isinstance(collider, dict):
            _warn(self.path, f"{what} is not an object; skipped")
            return None
        node = _node(collider.get("node"), self.node_count)
        if node is None:
            _warn(self.path, f"{what} refers to node {collider.get('node')!r}, which does not "
                  "exist; skipped")
            return None
        joint = self.joint_name(node)
        ext = _dict(collider.get("extensions")).get(EXTENDED_COLLIDER)
        if isinstance(ext, dict):
            if ext.get("specVersion") in _EXTENDED_VERSIONS:
                shape = self.shape(joint, _dict(ext.get("shape")), what, True)
                if shape is not None:
                    return shape
            else:
                _warn(self.path, f"{what}: unknown {EXTENDED_COLLIDER} specVersion "
                      f"{ext.get('specVersion')!r}; the base shape is used")
        shape = self.shape(joint, _dict(collider.get("shape")), what, False)
        if shape is None:
            _warn(self.path, f"{what} has no valid shape; skipped")
        return shape

    def chain(self, s: int, spring: dict, groups: list[int | None]) -> SpringChain | None:
        what = f"spring {s}"
        nodes, settings = [], []
        for k, joint in enumerate(_list(spring.get("joints"))):
            if not isinstance(joint, dict):
                raise CharacterError(f"{self.path}: {EXTENSION} {what} joint {k}: not an object "
                                     f"({joint!r})")
            node = _node(joint.get("node"), self.node_count)
            if node is None:
                raise CharacterError(f"{self.path}: {EXTENSION} {what} joint {k}: node "
                                     f"{joint.get('node')!r} does not exist")
            nodes.append(node)
            where = f"{what} joint {k}"
            settings.append((
                self.number(joint, "stiffness", 1.0, where),
                self.number(joint, "dragForce", 0.4, where),
                self.number(joint, "gravityPower", 0.0, where),
                self.vector(joint, "gravityDir", (0.0, -1.0, 0.0), where),
                self.number(joint, "hitRadius", 0.0, where),
            ))
        if len(nodes) < 2:
            _warn(self.path, f"{what} has {len(nodes)} joint(s); nothing to simulate, skipped")
            return None
        used = _resolve(self.path, spring.get("colliderGroups"), groups, what, "collider group")
        center = spring.get("center")
        if center is not None and _node(center, self.node_count) is None:
            _warn(self.path, f"{what}: center node {center!r} does not exist; world space used")
            center = None
        simulated = settings[:-1]
        try:
            return SpringChain(
                [self.joint_name(n) for n in nodes],
                stiffness=[x[0] for x in simulated],
                drag=[min(max(x[1], 0.0), 1.0) for x in simulated],
                gravity_power=[x[2] for x in simulated],
                gravity_dir=[x[3] for x in simulated],
                hit_radius=[x[4] for x in simulated],
                collider_groups=used,
                center=None if center is None else self.joint_name(center),
                name=str(spring.get("name") or ""),
            )
        except SpringError as exc:
            raise CharacterError(f"{self.path}: {EXTENSION} {what}: {exc}") from None


def read_springs(ext: dict | None, joint_name: Callable[[int], str], node_count: int,
                 path: str | Path) -> SpringSet | None:
    """The file's springs as a :class:`~warpskin.dynamics.SpringSet` (None without any).

    Args:
        ext: :func:`spring_extension`'s result.
        joint_name: Skeleton joint name of a node (every node of :func:`spring_nodes`).
        node_count: Number of nodes in the file.
        path: The file, for messages.

    Raises:
        CharacterError: For a non-finite number or a spring joint that does not exist.
    """
    if ext is None:
        return None
    reader = _Reader(Path(path), joint_name, node_count)
    colliders: list[Collider] = []
    slot: list[int | None] = []
    for c, collider in enumerate(_list(ext.get("colliders"))):
        shape = reader.collider(c, collider)
        slot.append(None if shape is None else len(colliders))
        if shape is not None:
            colliders.append(shape)
    groups: list[ColliderGroup] = []
    group_slot: list[int | None] = []
    for g, group in enumerate(_list(ext.get("colliderGroups"))):
        group = _dict(group)
        members = _resolve(reader.path, group.get("colliders"), slot, f"collider group {g}",
                           "collider")
        group_slot.append(len(groups))
        groups.append(ColliderGroup(members, str(group.get("name") or "")))
    chains = []
    for s, spring in enumerate(_list(ext.get("springs"))):
        if not isinstance(spring, dict):
            continue
        chain = reader.chain(s, spring, group_slot)
        if chain is not None:
            chains.append(chain)
    return SpringSet(chains, colliders, groups) if chains else None
