"""The mesh container: points and triangles on the host, uploaded to a Warp device on demand."""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from .devices import get_device
from .errors import MeshError, MeshWarning
from .io import MeshArrays, parse_off_arrays, read_mesh_file, save_mesh, welding_on_load
from .topology import MeshIndexError, Topology, _copy_with_range, build_topology

__all__ = ["Mesh", "DeviceMesh", "MeshIndexError", "get_device", "load_mesh", "parse_off",
           "warn_unwelded"]


@dataclass(frozen=True, eq=False)
class DeviceMesh:
    """Static mesh arrays on one Warp device (uploaded once, read by kernels).

    Attributes:
        device: The Warp device holding the arrays.
        points: ``(V,)`` ``wp.vec3`` rest positions (float32, metres).
        faces: ``(F, 3)`` int32 triangle indices.
        star_offsets: ``(V + 1,)`` int32 1-star CSR offsets.
        star_faces: ``(S,)`` int32 1-star face indices (``S = 3F`` without degenerate faces).
        ring_offsets: ``(V + 1,)`` int32 1-ring CSR offsets.
        ring_vertices: ``(2E,)`` int32 1-ring neighbour indices.
    """

    device: wp.context.Device
    points: wp.array
    faces: wp.array
    star_offsets: wp.array
    star_faces: wp.array
    ring_offsets: wp.array
    ring_vertices: wp.array

    @property
    def vertex_count(self) -> int:
        return self.points.shape[0]

    @property
    def face_count(self) -> int:
        return self.faces.shape[0]


class Mesh:
    """A triangle mesh with get/set access to vertices and faces.

    Derived data is cached on the mesh and dropped when what it depends on changes:
    adjacency (:attr:`topology`) when a face changes, geometric quantities (normals, device
    copies) when a vertex or a face changes.

    Args:
        points: ``(V, 3)`` vertex positions (stored as float64).
        faces: ``(F, 3)`` triangle vertex indices (stored as int32), counter-clockwise.
        vertex_colors: Optional ``(V, 3)`` or ``(V, 4)`` float colours in ``[0, 1]``.
        name: A short name (used for USD prim names).
        source: The file the mesh came from, used in error messages.
        polygon_of_face: Optional ``(F,)`` int32 index of the original polygon each triangle
            was cut from (files with quads or larger polygons).
        polygons: Optional ``(offsets, corners)``: the original polygons (``(P + 1,)`` offsets
            into ``(C,)`` vertex indices), with ``polygon_of_face``; OFF output writes them back
            instead of the triangles. Dropped when a face changes.

    Raises:
        MeshError: If the arrays have the wrong shape, non-finite coordinates, face indices out
            of range, or no faces.
    """

    def __init__(
        self,
        points: np.ndarray,
        faces: np.ndarray,
        *,
        vertex_colors: np.ndarray | None = None,
        name: str = "mesh",
        source: str | os.PathLike | None = None,
        polygon_of_face: np.ndarray | None = None,
        polygons: tuple[np.ndarray, np.ndarray] | None = None,
    ):
        self.source = None if source is None else str(source)
        self.name = name
        self._points = _validated_points(points, self.source)
        self._faces = _validated_faces(faces, self._points.shape[0], self.source)
        self.vertex_colors = _validated_colors(vertex_colors, self._points.shape[0], self.source)
        if polygon_of_face is not None:
            polygon_of_face = np.asarray(polygon_of_face, dtype=np.int32)
            if polygon_of_face.shape != (self._faces.shape[0],):
                raise MeshError(f"polygon_of_face must have shape ({self._faces.shape[0]},), "
                                f"got {polygon_of_face.shape}", path=self.source)
        self.polygon_of_face = polygon_of_face
        self.polygons = _validated_polygons(polygons, polygon_of_face, self._points.shape[0],
                                            self.source)
        self._topology_cache: dict[str, Any] = {}
        self._geometry_cache: dict[Any, Any] = {}

    # -- construction ---------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | os.PathLike, **kwargs: Any) -> Mesh:
        """Load a mesh file (OFF, OBJ, PLY, STL, GLB); see :func:`load_mesh`."""
        return load_mesh(path, **kwargs)

    @classmethod
    def from_arrays(cls, arrays: MeshArrays) -> Mesh:
        """The mesh of a file's arrays (:func:`warpskin.io.read_mesh_file`'s result)."""
        return cls(arrays.points, arrays.faces, vertex_colors=arrays.vertex_colors,
                   name=arrays.name, source=arrays.source,
                   polygon_of_face=arrays.polygon_of_face, polygons=arrays.polygons)

    def save(self, path: str | os.PathLike) -> None:
        """Write the mesh; the format follows the extension (see :func:`warpskin.io.save_mesh`)."""
        save_mesh(self, path)

    def copy(self) -> Mesh:
        """A deep copy without cached data."""
        return self.with_points(self._points)

    def with_points(self, points: np.ndarray) -> Mesh:
        """A new mesh with the same faces (and colours) and other vertex positions.

        Args:
            points: ``(V, 3)`` positions, same vertex count.
        """
        points = np.asarray(points)
        if points.shape != self._points.shape:
            raise MeshError(f"expected points of shape {self._points.shape}, got {points.shape}")
        mesh = Mesh(
            points,
            self._faces.copy(),
            vertex_colors=None if self.vertex_colors is None else self.vertex_colors.copy(),
            name=self.name,
            source=self.source,
            polygon_of_face=self.polygon_of_face,
            polygons=self.polygons,
        )
        if "topology" in self._topology_cache:
            mesh._topology_cache["topology"] = self._topology_cache["topology"]
        return mesh

    # -- sizes and arrays -----------------------------------------------------------------
    @property
    def vertex_count(self) -> int:
        """Number of vertices ``V``."""
        return int(self._points.shape[0])

    @property
    def face_count(self) -> int:
        """Number of triangles ``F``."""
        return int(self._faces.shape[0])

    @property
    def points(self) -> np.ndarray:
        """``(V, 3)`` float64 positions (read-only view; use :meth:`set_vertex` to edit)."""
        view = self._points.view()
        view.flags.writeable = False
        return view

    @property
    def faces(self) -> np.ndarray:
        """``(F, 3)`` int32 triangles (read-only view; use :meth:`set_face` to edit)."""
        view = self._faces.view()
        view.flags.writeable = False
        return view

    @property
    def bounds(self) -> np.ndarray:
        """``(2, 3)`` axis-aligned bounding box: minimum corner, maximum corner."""
        return np.stack([self._points.min(axis=0), self._points.max(axis=0)])

    @property
    def centre(self) -> np.ndarray:
        """``(3,)`` float64 centre of the bounding box.

        Work far from the origin (UTM-like coordinates, 10⁵–10⁶) subtracts it in float64 before
        the float32 upload and adds it back in float64, so float32 rounding is relative to the
        mesh's size, not to its distance from the origin.
        """
        lo, hi = self.bounds
        return 0.5 * (lo + hi)

    def centred(self) -> tuple[Mesh, np.ndarray]:
        """``(mesh, centre)``: a copy moved by ``−centre`` (in float64) and the :attr:`centre`."""
        centre = self.centre
        return self.with_points(self._points - centre), centre

    @property
    def diagonal(self) -> float:
        """Length of the bounding-box diagonal (the mesh's size, in metres)."""
        lo, hi = self.bounds
        return float(np.linalg.norm(hi - lo))

    # -- the lab's get/set access -----------------------------------------------------------
    def get_vertex(self, i: int) -> np.ndarray:
        """Position of vertex ``i`` as a ``(3,)`` float64 copy."""
        return self._points[self._vertex_index(i)].copy()

    def set_vertex(self, i: int, xyz: Any) -> None:
        """Move vertex ``i`` to ``xyz`` (3 finite numbers); drops geometric caches."""
        i = self._vertex_index(i)
        try:
            value = np.asarray(xyz, dtype=np.float64)
        except (TypeError, ValueError):
            value = None
        if value is None or value.shape != (3,) or not np.isfinite(value).all():
            raise MeshError(f"vertex {i}: expected 3 finite coordinates, got {xyz!r}")
        self._points[i] = value
        self._geometry_cache.clear()

    def get_face(self, j: int) -> tuple[int, int, int]:
        """Vertex indices of triangle ``j``."""
        a, b, c = self._faces[self._face_index(j)]
        return int(a), int(b), int(c)

    def set_face(self, j: int, corners: Any) -> None:
        """Replace triangle ``j`` by ``corners`` (3 vertex indices); drops all derived data."""
        j = self._face_index(j)
        value = np.asarray(corners)
        if value.shape != (3,) or value.dtype == bool or not np.issubdtype(value.dtype, np.integer):
            raise MeshError(f"face {j}: expected 3 integer vertex indices, got {corners!r}")
        if value.min() < 0 or value.max() >= self.vertex_count:
            raise MeshError(
                f"face {j}: vertex index out of range [0, {self.vertex_count}): {value.tolist()}"
            )
        self._faces[j] = value
        self.polygons = None  # the file's polygons no longer describe the faces
        self._topology_cache.clear()
        self._geometry_cache.clear()

    def _vertex_index(self, i: int) -> int:
        if not (-self.vertex_count <= int(i) < self.vertex_count):
            raise MeshIndexError(f"vertex index {i} out of range for {self.vertex_count} vertices")
        return int(i) % self.vertex_count

    def _face_index(self, j: int) -> int:
        if not (-self.face_count <= int(j) < self.face_count):
            raise MeshIndexError(f"face index {j} out of range for {self.face_count} faces")
        return int(j) % self.face_count

    # -- derived data -----------------------------------------------------------------------
    @property
    def topology(self) -> Topology:
        """Adjacency (1-star, 1-ring, edges), built on first use and cached until a face changes."""
        topo = self._topology_cache.get("topology")
        if topo is None:
            topo = build_topology(self._faces, self.vertex_count)
            self._topology_cache["topology"] = topo
        return topo

    def cached(self, key: Any, compute: Callable[[], Any]) -> Any:
        """Return geometric data cached under ``key``, computing it once with ``compute()``.

        The cache is dropped whenever a vertex or a face changes.
        """
        if key not in self._geometry_cache:
            self._geometry_cache[key] = compute()
        return self._geometry_cache[key]

    def to_device(self, device: wp.context.Device | str | None = None) -> DeviceMesh:
        """Upload points, faces and CSR adjacency to ``device`` once and cache the copy.

        Args:
            device: A Warp device (``"cpu"``, ``"cuda:0"``); Warp's default when None.
        """
        device = get_device(device)
        return self.cached(("device", str(device)), lambda: self._upload(device))

    def _upload(self, device: wp.context.Device) -> DeviceMesh:
        topo = self.topology
        return DeviceMesh(
            device=device,
            points=wp.array(self._points.astype(np.float32), dtype=wp.vec3, device=device),
            faces=wp.array(self._faces, dtype=wp.int32, device=device),
            star_offsets=wp.array(topo.star_offsets, dtype=wp.int32, device=device),
            star_faces=wp.array(topo.star_faces, dtype=wp.int32, device=device),
            ring_offsets=wp.array(topo.ring_offsets, dtype=wp.int32, device=device),
            ring_vertices=wp.array(topo.ring_vertices, dtype=wp.int32, device=device),
        )

    def coincident_vertex_count(self) -> int:
        """Vertices at exactly the position of an earlier vertex (``V`` − distinct positions).

        Cached until a vertex changes. Many of them mean an unwelded mesh (each face with its
        own corners): smoothing and curvature then see no neighbours; see :meth:`weld`.
        """
        def count() -> int:
            return self.vertex_count - int(np.unique(self._points + 0.0, axis=0).shape[0])

        return self.cached("coincident_vertex_count", count)

    def weld(self, tolerance: float = 0.0) -> Mesh:
        """A copy with coincident vertices merged into one (the first in vertex order).

        Vertices are numbered by first appearance; faces keep their order and winding
        (``polygon_of_face`` too); colours are the first merged vertex's.

        Args:
            tolerance: Merge positions equal after rounding to multiples of ``tolerance``
                (metres); 0 (default) merges exactly equal positions only.

        Raises:
            MeshError: For a negative or non-finite tolerance.
        """
        tolerance = float(tolerance)
        if not (np.isfinite(tolerance) and tolerance >= 0):
            raise MeshError(f"weld tolerance must be a finite number >= 0, got {tolerance}")
        keys = self._points + 0.0  # -0.0 and 0.0 are the same point
        if tolerance > 0:
            keys = np.round(keys / tolerance)
        _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        order = np.argsort(first, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        keep = first[order]
        remap = rank[inverse.ravel()]
        colors = None if self.vertex_colors is None else self.vertex_colors[keep]
        polygons = None
        if self.polygons is not None:
            polygons = (self.polygons[0], remap[self.polygons[1]].astype(np.int32))
        return Mesh(self._points[keep], remap[self._faces], vertex_colors=colors, name=self.name,
                    source=self.source, polygon_of_face=self.polygon_of_face, polygons=polygons)

    def check(self) -> dict[str, int]:
        """Count degenerate faces, unreferenced and coincident vertices, warning about each.

        Coincident vertices (:meth:`coincident_vertex_count`; :meth:`weld` merges them) are
        warned about with their count too.

        Returns:
            ``{"degenerate_faces": n, "unreferenced_vertices": m}``.
        """
        f = self._faces
        repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])
        p = self._points
        cross = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
        double_area = np.linalg.norm(cross, axis=1)
        scale = max(self.diagonal, np.finfo(float).tiny)
        degenerate = int(np.count_nonzero(repeated | (double_area <= 1e-12 * scale * scale)))
        used = np.zeros(self.vertex_count, dtype=bool)
        used[f.ravel()] = True
        unreferenced = int(self.vertex_count - np.count_nonzero(used))
        where = f"{self.source}: " if self.source else ""
        if degenerate:
            warnings.warn(
                f"{where}{degenerate} degenerate face(s) (repeated vertex or zero area)",
                MeshWarning,
                stacklevel=2,
            )
        if unreferenced:
            warnings.warn(
                f"{where}{unreferenced} unreferenced vertex(es) (used by no face)",
                MeshWarning,
                stacklevel=2,
            )
        coincident = self.coincident_vertex_count()
        if coincident:
            warnings.warn(
                f"{where}{coincident} coincident vertex(es) (at the position of another "
                f"vertex: {self.vertex_count - coincident} distinct positions for "
                f"{self.vertex_count} vertices); weld them (Mesh.weld, --weld) if the faces "
                "should be connected",
                MeshWarning,
                stacklevel=2,
            )
        return {"degenerate_faces": degenerate, "unreferenced_vertices": unreferenced}

    def __repr__(self) -> str:
        return f"Mesh(name={self.name!r}, vertices={self.vertex_count}, faces={self.face_count})"


#: A mesh is reported unwelded when at least this fraction of its vertices are coincident.
UNWELDED_FRACTION = 0.5


def load_mesh(path: str | os.PathLike, *, check: bool = True) -> Mesh:
    """Load a triangle mesh from a file (``Mesh.load``); read by :func:`warpskin.io.read_mesh_file`.

    Args:
        path: An ``.off``, ``.obj``, ``.ply``, ``.stl``, ``.glb`` or ``.gltf`` file.
        check: Warn (:class:`~warpskin.errors.MeshWarning`) about degenerate faces and
            unreferenced vertices, with counts.

    Returns:
        The mesh, its polygons triangulated. ``Mesh.vertex_colors`` holds COFF colours; inside
        :func:`warpskin.io.weld_on_load`, coincident vertices are welded.

    Raises:
        MeshError: If the file is missing, unreadable, of an unsupported format or invalid.
    """
    mesh = Mesh.from_arrays(read_mesh_file(path))
    if welding_on_load():
        mesh = mesh.weld()
    if check:
        mesh.check()
    return mesh


def parse_off(text: str, *, source: str | None = None, name: str | None = None) -> Mesh:
    """The mesh of an OFF file's text (format and errors: :func:`warpskin.io.parse_off_arrays`).

    Args:
        text: The file's contents.
        source: File name for error messages (``"<text>"`` when None).
        name: Mesh name; defaults to the file's stem.

    Returns:
        The triangulated mesh; ``polygon_of_face`` maps each triangle to its polygon.

    Raises:
        MeshError: For a malformed file; the message names the line and the vertex or face.
    """
    return Mesh.from_arrays(parse_off_arrays(text, source=source, name=name))


def warn_unwelded(mesh: Mesh, what: str, *, stacklevel: int = 3) -> bool:
    """Warn (:class:`MeshWarning`) when most vertices of ``mesh`` are coincident (unshared).

    An unwelded mesh (each face with its own corners) has no neighbours across its faces:
    smoothing collapses every face to a point, curvature sees only single faces.

    Returns:
        True when the warning was given.
    """
    coincident = mesh.coincident_vertex_count()
    if coincident < UNWELDED_FRACTION * mesh.vertex_count or coincident == 0:
        return False
    where = f"{mesh.source}: " if mesh.source else ""
    warnings.warn(
        f"{where}{coincident} of {mesh.vertex_count} vertices are coincident (the faces share "
        f"few vertices): {what} sees no neighbours across faces; weld the mesh first "
        "(Mesh.weld, --weld)",
        MeshWarning,
        stacklevel=stacklevel,
    )
    return True


def _validated_points(points: Any, source: str | None) -> np.ndarray:
    try:
        array = np.array(points, dtype=np.float64, order="C")  # the mesh's own copy
    except (TypeError, ValueError) as exc:
        raise MeshError(f"points must be a (V, 3) array of numbers: {exc}", path=source) from None
    if array.ndim != 2 or array.shape[1] != 3:
        raise MeshError(f"points must have shape (V, 3), got {array.shape}", path=source)
    if array.shape[0] == 0:
        raise MeshError("empty mesh: no vertices", path=source)
    limit = np.finfo(np.float32).max
    # one min and one max (no temporaries): NaN propagates, so this fails for NaN, ±inf and
    # anything beyond float32; only then are the rows searched for the first bad vertex
    if not (-limit <= array.min() and array.max() <= limit):
        finite = np.isfinite(array).all(axis=1)
        if not finite.all():
            bad = int(np.argmin(finite))
            raise MeshError(f"vertex {bad} has a non-finite coordinate: {array[bad].tolist()}",
                            path=source)
        fits = (np.abs(array) <= limit).all(axis=1)
        bad = int(np.argmin(fits))
        raise MeshError(f"vertex {bad} has a coordinate beyond float32's range (|x| > 3.4e38, "
                        f"the devices' precision): {array[bad].tolist()}", path=source)
    return array


def _validated_faces(faces: Any, vertex_count: int, source: str | None) -> np.ndarray:
    try:
        array = np.asarray(faces)
    except (TypeError, ValueError) as exc:
        raise MeshError(f"faces must be an (F, 3) array of integers: {exc}", path=source) from None
    if array.size == 0:
        raise MeshError("empty mesh: no faces", path=source)
    if array.ndim != 2 or array.shape[1] != 3:
        raise MeshError(f"faces must have shape (F, 3), got {array.shape}", path=source)
    if array.dtype == bool or not (np.issubdtype(array.dtype, np.integer)
                                   or np.issubdtype(array.dtype, np.floating)):
        raise MeshError(f"face indices must be integers, got dtype {array.dtype}", path=source)
    if not np.issubdtype(array.dtype, np.integer) and not np.all(np.mod(array, 1) == 0):
        raise MeshError("face indices must be integers", path=source)
    if array.dtype == np.int32:  # the copy and its range in one pass per thread
        copy, low, high = _copy_with_range(array)
    else:  # the range before any cast
        copy, low, high = None, array.min(), array.max()
    if low < 0 or high >= vertex_count:
        bad_rows = ((array < 0) | (array >= vertex_count)).any(axis=1)
        bad = int(np.argmax(bad_rows))
        raise MeshError(
            f"face {bad} has vertex index out of range [0, {vertex_count}): {array[bad].tolist()}",
            path=source,
        )
    return np.array(array, dtype=np.int32, order="C") if copy is None else copy


def _validated_polygons(polygons, polygon_of_face, vertex_count: int, source: str | None):
    if polygons is None:
        return None
    offsets, corners = (np.asarray(a) for a in polygons)
    count = 0 if polygon_of_face is None or not polygon_of_face.size else (
        int(polygon_of_face.max()) + 1)
    if (polygon_of_face is None or offsets.ndim != 1 or offsets.shape[0] != count + 1
            or offsets[0] != 0 or offsets[-1] != corners.shape[0]
            or np.any(np.diff(offsets) < 3)):
        raise MeshError("polygons must be (offsets, corners) of the polygons polygon_of_face "
                        "numbers, each with at least 3 corners", path=source)
    if corners.size and (corners.min() < 0 or corners.max() >= vertex_count):
        raise MeshError(f"polygon corner out of range [0, {vertex_count})", path=source)
    return (np.array(offsets, dtype=np.int64), np.array(corners, dtype=np.int32))


def _validated_colors(colors: Any, vertex_count: int, source: str | None) -> np.ndarray | None:
    if colors is None:
        return None
    try:
        array = np.array(colors, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MeshError(f"vertex colours must be numbers: {exc}", path=source) from None
    if array.ndim != 2 or array.shape[0] != vertex_count or array.shape[1] not in (3, 4):
        raise MeshError(f"vertex colours must have shape ({vertex_count}, 3) or "
                        f"({vertex_count}, 4), got {array.shape}", path=source)
    inside = np.isfinite(array) & (array >= 0) & (array <= 1)
    if not inside.all():
        bad = int(np.argmin(inside.all(axis=1)))
        raise MeshError(f"vertex {bad}: colour {array[bad].tolist()} outside [0, 1]", path=source)
    return array
