"""Reading mesh prims from a USD file (for previews and checks).

Only what a renderer needs: the stage's up axis and time range, the visible mesh prims, their
triangulated topology, points / normals / ``displayColor`` at a time code and their world
transforms. ``pxr`` is imported only under ``warpskin/usd``; matrices leave this module as
column-vector ``(4, 4)`` float64 arrays (``p' = M @ [p, 1]``), transposed once from USD's
row-vector ``Gf.Matrix4d``.

Per-corner data: a triangle ``j`` has three *corners*; ``MeshTopology.corner_vertices[j, k]`` is
the point index of corner ``k`` and ``MeshTopology.corner_face_vertices[j, k]`` its position in the
prim's flat ``faceVertexIndices`` (what ``faceVarying`` primvars are indexed by), and
``MeshTopology.triangle_polygon[j]`` the polygon it was cut from (``uniform`` primvars).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from ..errors import WarpskinError

__all__ = [
    "UsdReadError",
    "MeshTopology",
    "PrimvarData",
    "open_stage",
    "stage_up_axis",
    "stage_time_range",
    "find_mesh_prims",
    "read_mesh_topology",
    "read_points",
    "read_normals",
    "read_display_color",
    "read_world_transform",
    "corner_indices",
    "make_xform_cache",
    "SkinnedMeshes",
]

#: Purposes a preview draws; ``guide`` and ``proxy`` prims are skipped.
DRAWN_PURPOSES = (UsdGeom.Tokens.default_, UsdGeom.Tokens.render)


class UsdReadError(WarpskinError, ValueError):
    """A USD file cannot be opened or holds no usable mesh data."""


@dataclass(frozen=True)
class MeshTopology:
    """Triangulated topology of one ``UsdGeom.Mesh`` prim (fixed over time).

    Attributes:
        path: The prim path, for messages.
        point_count: Number of points ``V`` the topology refers to.
        corner_vertices: ``(F, 3)`` int32 point indices of each triangle, counter-clockwise
            (a ``leftHanded`` prim has its winding reversed here).
        corner_face_vertices: ``(F, 3)`` int32 index of each corner in the flat
            ``faceVertexIndices`` array.
        triangle_polygon: ``(F,)`` int32 index of the polygon each triangle was cut from.
    """

    path: str
    point_count: int
    corner_vertices: np.ndarray
    corner_face_vertices: np.ndarray
    triangle_polygon: np.ndarray

    @property
    def triangle_count(self) -> int:
        return int(self.corner_vertices.shape[0])


@dataclass(frozen=True)
class PrimvarData:
    """Values of a primvar (flattened, indices applied) and their interpolation.

    Attributes:
        values: ``(N, 3)`` float64 values.
        interpolation: ``constant``, ``uniform``, ``vertex``, ``varying`` or ``faceVarying``.
    """

    values: np.ndarray
    interpolation: str


def open_stage(path: str | os.PathLike) -> Usd.Stage:
    """Open a USD file (``.usd``, ``.usda``, ``.usdc``) read-only.

    Raises:
        UsdReadError: If the file is missing or USD cannot read it.
    """
    path = Path(path)
    if not path.is_file():
        raise UsdReadError(f"{path}: no such file")
    if not Sdf.FileFormat.FindByExtension(path.suffix.lstrip(".") or "-"):
        raise UsdReadError(f"{path}: not a USD file (extension {path.suffix or '(none)'!r})")
    try:
        stage = Usd.Stage.Open(str(path), load=Usd.Stage.LoadAll)
    except Exception as exc:  # pxr raises Tf.ErrorException with a multi-line text
        raise UsdReadError(f"{path}: cannot open USD file: {_error_reason(exc)}") from None
    if stage is None:
        raise UsdReadError(f"{path}: cannot open USD file")
    return stage


def _error_reason(exc: Exception) -> str:
    """The last line of a pxr error, or what is known when its text cannot be decoded.

    pxr's ``Tf.ErrorException`` decodes the parser's message as UTF-8 only when printed; for
    a binary file named ``.usda`` the message quotes the undecodable bytes.
    """
    try:
        text = str(exc).strip()
    except UnicodeError:
        return "it is not USD text (bytes that are not UTF-8: a binary file named .usda?)"
    return text.splitlines()[-1].strip() if text else type(exc).__name__


def stage_up_axis(stage: Usd.Stage) -> str:
    """The stage's up axis, ``"Y"`` or ``"Z"``."""
    return "Z" if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z else "Y"


def stage_time_range(
    stage: Usd.Stage, prims: list[Usd.Prim] | None = None
) -> tuple[float, float, float]:
    """The animation's time codes and rate.

    Uses the stage's ``startTimeCode``/``endTimeCode`` when authored, else the span of the
    ``points`` time samples of ``prims``; a file without animation gives ``(0, 0, fps)``.

    Returns:
        ``(start, end, fps)``: first and last time code and time codes per second.
    """
    fps = float(stage.GetTimeCodesPerSecond())
    if stage.HasAuthoredTimeCodeRange():
        return float(stage.GetStartTimeCode()), float(stage.GetEndTimeCode()), fps
    times: list[float] = []
    for prim in prims or []:
        times.extend(UsdGeom.Mesh(prim).GetPointsAttr().GetTimeSamples())
    if not times:
        return 0.0, 0.0, fps
    return float(min(times)), float(max(times)), fps


def find_mesh_prims(stage: Usd.Stage, time: float | None = None) -> list[Usd.Prim]:
    """Mesh prims a viewer would draw: visible, of purpose ``default`` or ``render``.

    Args:
        stage: An open stage.
        time: Time code at which visibility is evaluated (default: the default time).

    Returns:
        The prims in traversal order (instance proxies included).
    """
    code = Usd.TimeCode.Default() if time is None else Usd.TimeCode(time)
    prims = []
    for prim in stage.Traverse(Usd.TraverseInstanceProxies()):
        if not prim.IsA(UsdGeom.Mesh):
            continue
        imageable = UsdGeom.Imageable(prim)
        if imageable.ComputeVisibility(code) == UsdGeom.Tokens.invisible:
            continue
        if imageable.ComputePurpose() not in DRAWN_PURPOSES:
            continue
        prims.append(prim)
    return prims


def read_mesh_topology(prim: Usd.Prim, time: float | None = None) -> MeshTopology:
    """Triangulate a mesh prim's polygons (as fans; USD polygons are convex in practice).

    Args:
        prim: A ``UsdGeom.Mesh`` prim.
        time: Time code to read at (topology is normally not animated).

    Raises:
        UsdReadError: For missing or inconsistent ``faceVertexCounts``/``faceVertexIndices``.
    """
    mesh = UsdGeom.Mesh(prim)
    code = _code(time)
    path = str(prim.GetPath())
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(code) or [], dtype=np.int64)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(code) or [], dtype=np.int64)
    points = mesh.GetPointsAttr().Get(code)
    point_count = 0 if points is None else len(points)
    if counts.size == 0 or indices.size == 0:
        raise UsdReadError(f"{path}: mesh has no faces")
    if (counts < 3).any():
        bad = int(np.argmax(counts < 3))
        raise UsdReadError(f"{path}: face {bad} has {int(counts[bad])} vertices (needs >= 3)")
    if int(counts.sum()) != indices.size:
        raise UsdReadError(
            f"{path}: faceVertexCounts sum to {int(counts.sum())} but faceVertexIndices has "
            f"{indices.size} entries"
        )
    if indices.min() < 0 or indices.max() >= point_count:
        bad = int(np.argmax((indices < 0) | (indices >= point_count)))
        raise UsdReadError(
            f"{path}: faceVertexIndices[{bad}] = {int(indices[bad])} out of range "
            f"[0, {point_count})"
        )
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    fans = counts - 2  # triangles per polygon
    polygon = np.repeat(np.arange(counts.size), fans)
    fan_index = np.arange(polygon.size) - np.repeat(np.cumsum(fans) - fans, fans)
    first = starts[polygon]
    corners = np.stack([first, first + fan_index + 1, first + fan_index + 2], axis=1)
    if mesh.GetOrientationAttr().Get(code) == UsdGeom.Tokens.leftHanded:
        corners = corners[:, ::-1]
    corners = np.ascontiguousarray(corners, dtype=np.int32)
    return MeshTopology(
        path=path,
        point_count=point_count,
        corner_vertices=np.ascontiguousarray(indices[corners], dtype=np.int32),
        corner_face_vertices=corners,
        triangle_polygon=polygon.astype(np.int32),
    )


def read_points(prim: Usd.Prim, time: float | None = None) -> np.ndarray:
    """``(V, 3)`` float64 local-space points of a mesh prim at ``time``.

    Raises:
        UsdReadError: If the prim has no points.
    """
    value = UsdGeom.Mesh(prim).GetPointsAttr().Get(_code(time))
    if value is None or len(value) == 0:
        raise UsdReadError(f"{prim.GetPath()}: mesh has no points")
    return np.asarray(value, dtype=np.float64).reshape(-1, 3)


def read_normals(prim: Usd.Prim, time: float | None = None) -> PrimvarData | None:
    """Authored normals (``primvars:normals`` first, else ``normals``) at ``time``, or None."""
    mesh = UsdGeom.Mesh(prim)
    code = _code(time)
    primvar = UsdGeom.PrimvarsAPI(prim).GetPrimvar(UsdGeom.Tokens.normals)
    if primvar and primvar.HasAuthoredValue():
        values = primvar.ComputeFlattened(code)
        if values is not None and len(values):
            return PrimvarData(np.asarray(values, np.float64).reshape(-1, 3),
                               str(primvar.GetInterpolation()))
    attribute = mesh.GetNormalsAttr()
    if attribute.HasAuthoredValue():
        values = attribute.Get(code)
        if values is not None and len(values):
            return PrimvarData(np.asarray(values, np.float64).reshape(-1, 3),
                               str(mesh.GetNormalsInterpolation()))
    return None


def read_display_color(prim: Usd.Prim, time: float | None = None) -> PrimvarData | None:
    """``primvars:displayColor`` (indices applied) at ``time``, or None when not authored."""
    primvar = UsdGeom.Gprim(prim).GetDisplayColorPrimvar()
    if not primvar or not primvar.HasAuthoredValue():
        return None
    values = primvar.ComputeFlattened(_code(time))
    if values is None or len(values) == 0:
        return None
    return PrimvarData(np.asarray(values, np.float64).reshape(-1, 3),
                       str(primvar.GetInterpolation()))


def read_world_transform(cache: UsdGeom.XformCache, prim: Usd.Prim) -> np.ndarray:
    """``(4, 4)`` float64 local-to-world matrix, column-vector convention.

    Args:
        cache: A ``UsdGeom.XformCache`` set to the wanted time (``cache.SetTime``).
        prim: Any imageable prim.
    """
    matrix = cache.GetLocalToWorldTransform(prim)
    return np.array(matrix, dtype=np.float64).reshape(4, 4).T  # Gf is row-vector


def make_xform_cache(time: float | None = None) -> UsdGeom.XformCache:
    """A ``UsdGeom.XformCache`` at ``time`` (move it with ``cache.SetTime(t)``)."""
    return UsdGeom.XformCache(_code(time))


def corner_indices(topology: MeshTopology, data: PrimvarData) -> np.ndarray:
    """``(F, 3)`` int32 index into ``data.values`` for every triangle corner.

    Raises:
        UsdReadError: If the value count does not match the interpolation.
    """
    interpolation = data.interpolation
    count = data.values.shape[0]
    if interpolation == UsdGeom.Tokens.constant:
        index, needed = np.zeros_like(topology.corner_vertices), 1
    elif interpolation == UsdGeom.Tokens.uniform:
        index = np.repeat(topology.triangle_polygon[:, None], 3, axis=1)
        needed = int(topology.triangle_polygon.max()) + 1
    elif interpolation in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying):
        index, needed = topology.corner_vertices, topology.point_count
    elif interpolation == UsdGeom.Tokens.faceVarying:
        index = topology.corner_face_vertices
        needed = int(topology.corner_face_vertices.max()) + 1
    else:
        raise UsdReadError(f"{topology.path}: unknown primvar interpolation {interpolation!r}")
    if count < needed:
        raise UsdReadError(
            f"{topology.path}: {interpolation} primvar has {count} values, needs {needed}"
        )
    return np.ascontiguousarray(index, dtype=np.int32)


class SkinnedMeshes:
    """World-space points of the stage's UsdSkel-skinned meshes (``SkelBindingAPI``).

    A skinned mesh's own ``points`` are its rest pose; its posed points come from OpenUSD's
    skinning (``UsdSkel.SkinningQuery``, linear or dual-quaternion as the prim says) in
    skeleton space, then the skeleton's local-to-world transform.

    Args:
        stage: An open stage.
    """

    def __init__(self, stage: Usd.Stage):
        self._cache = UsdSkel.Cache()
        self._targets: dict[str, tuple] = {}
        predicate = Usd.TraverseInstanceProxies()
        for prim in stage.Traverse(predicate):
            if not prim.IsA(UsdSkel.Root):
                continue
            root = UsdSkel.Root(prim)
            self._cache.Populate(root, predicate)
            for binding in self._cache.ComputeSkelBindings(root, predicate):
                skel_query = self._cache.GetSkelQuery(binding.GetSkeleton())
                # the binding's Skeleton, not skel_query's prim: for an instance (a crowd) the
                # query's prim is the shared prototype's, without the instance's placement
                skeleton = binding.GetSkeleton().GetPrim()
                for query in binding.GetSkinningTargets():
                    if query.HasJointInfluences():
                        self._targets[str(query.GetPrim().GetPath())] = (skel_query, query,
                                                                          skeleton)

    def is_skinned(self, prim: Usd.Prim) -> bool:
        """Whether ``prim`` is posed by a skeleton."""
        return str(prim.GetPath()) in self._targets

    def world_points(self, prim: Usd.Prim, cache: UsdGeom.XformCache, time: float) -> np.ndarray:
        """``(V, 3)`` float64 skinned world positions of ``prim`` at ``time``.

        Args:
            prim: A skinned mesh prim (see :meth:`is_skinned`).
            cache: A ``UsdGeom.XformCache`` set to ``time``.
            time: Time code.

        Raises:
            UsdReadError: If USD cannot skin the prim (bad joint data).
        """
        skel_query, query, skeleton = self._targets[str(prim.GetPath())]
        code = Usd.TimeCode(time)
        transforms = skel_query.ComputeSkinningTransforms(code)
        points = UsdGeom.Mesh(prim).GetPointsAttr().Get(code)
        if points is None or len(points) == 0:
            raise UsdReadError(f"{prim.GetPath()}: mesh has no points")
        skel_to_world = read_world_transform(cache, skeleton)
        if query.IsRigidlyDeformed():
            rigid = query.ComputeSkinnedTransform(transforms, code)
            if not rigid:
                raise UsdReadError(f"{prim.GetPath()}: UsdSkel cannot compute its skinning")
            matrix = skel_to_world @ np.array(rigid, dtype=np.float64).reshape(4, 4).T
            local = np.asarray(points, dtype=np.float64)
            return local @ matrix[:3, :3].T + matrix[:3, 3]
        if not query.ComputeSkinnedPoints(transforms, points, code):
            raise UsdReadError(f"{prim.GetPath()}: UsdSkel cannot compute its skinned points")
        skinned = np.asarray(points, dtype=np.float64)
        return skinned @ skel_to_world[:3, :3].T + skel_to_world[:3, 3]


def _code(time: float | None) -> Usd.TimeCode:
    return Usd.TimeCode.Default() if time is None else Usd.TimeCode(time)
