"""Mesh connectivity as CSR arrays, and the lab's adjacency queries.

Two compressed-sparse-row (CSR) structures are built from the triangle list by Warp kernels
(:mod:`warpskin.kernels.topology`, one thread per face or per vertex, no Python loop):

* the **1-star** (vertex → faces): the faces around vertex ``i`` are
  ``star_faces[star_offsets[i]:star_offsets[i + 1]]``, each once, increasing;
* the **1-ring** (vertex → vertices): the neighbours of ``i`` (vertices sharing a face edge
  with it) are ``ring_vertices[ring_offsets[i]:ring_offsets[i + 1]]``, each once, increasing.

Offsets have ``V + 1`` entries; all index arrays are ``int32`` and read-only. A face with a
repeated corner (degenerate) is in the star of each distinct corner once. The complexity of
each query is discussed in ``docs/ADJACENCY.md``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import warp as wp

from .errors import MeshError
from .launch import cpu_thread_count, launch_elements, single_threaded

__all__ = [
    "MeshIndexError",
    "Topology",
    "build_topology",
    "build_vertex_star",
    "csr_from_pairs",
    "face_count_around_vertex",
    "is_vertex_in_face",
    "share_a_face",
    "add_face_to_star",
    "insert_into_csr",
    "remove_vertices",
    "remove_vertices_from_topology",
]

#: Fewest faces worth one CPU thread of the 1-star scatter.
MIN_FACES_PER_THREAD = 65536

#: Fewest counts whose prefix sum goes to Warp's scan rather than numpy's.
_SCAN_MIN = 65536

#: Largest face count whose candidate array (6 F entries) still fits int32 offsets.
MAX_FACES = (2**31 - 1) // 6


class MeshIndexError(MeshError, IndexError):
    """A vertex or face index is out of range."""


def _readonly(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def csr_from_pairs(
    rows: np.ndarray, cols: np.ndarray, row_count: int
) -> tuple[np.ndarray, np.ndarray]:
    """Group ``cols`` by ``rows`` into CSR arrays, keeping the input order inside each row.

    Args:
        rows: ``(N,)`` integer row index of each entry, in ``[0, row_count)``.
        cols: ``(N,)`` integer value of each entry.
        row_count: Number of rows.

    Returns:
        ``(offsets, values)``: ``(row_count + 1,)`` int32 offsets and ``(N,)`` int32 values.
    """
    rows = np.asarray(rows)
    counts = np.bincount(rows, minlength=row_count)
    offsets = np.zeros(row_count + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    order = np.argsort(rows, kind="stable")
    values = np.asarray(cols)[order].astype(np.int32, copy=False)
    return offsets.astype(np.int32), values


@dataclass(frozen=True, eq=False)
class Topology:
    """Connectivity of a triangle mesh (all arrays read-only).

    Attributes:
        vertex_count: Number of vertices ``V`` (unreferenced ones included).
        faces: ``(F, 3)`` int32 triangle vertex indices.
        star_offsets: ``(V + 1,)`` int32 CSR offsets of the vertex → face 1-star.
        star_faces: ``(S,)`` int32 face indices of the 1-star, increasing within a vertex
            (``S = 3F`` when no face repeats a corner).
        edges: ``(E, 2)`` int32 undirected edges ``(a, b)`` with ``a < b``, sorted.
        edge_face_counts: ``(E,)`` int32 number of faces using each edge.
        ring_offsets: ``(V + 1,)`` int32 CSR offsets of the vertex → vertex 1-ring.
        ring_vertices: ``(2E,)`` int32 neighbour indices, increasing within a vertex.
    """

    vertex_count: int
    faces: np.ndarray
    star_offsets: np.ndarray
    star_faces: np.ndarray
    edges: np.ndarray
    edge_face_counts: np.ndarray
    ring_offsets: np.ndarray
    ring_vertices: np.ndarray
    _extra: dict = field(default_factory=dict, repr=False)

    @property
    def face_count(self) -> int:
        """Number of triangles ``F``."""
        return int(self.faces.shape[0])

    @property
    def edge_count(self) -> int:
        """Number of undirected edges ``E``."""
        return int(self.edges.shape[0])

    @cached_property
    def vertex_face_counts(self) -> np.ndarray:
        """``(V,)`` int32 number of faces around each vertex (the 1-star size)."""
        return _readonly(np.diff(self.star_offsets).astype(np.int32))

    @cached_property
    def vertex_degrees(self) -> np.ndarray:
        """``(V,)`` int32 number of neighbours of each vertex (the 1-ring size)."""
        return _readonly(np.diff(self.ring_offsets).astype(np.int32))

    @cached_property
    def boundary_edges(self) -> np.ndarray:
        """``(B, 2)`` int32 edges used by exactly one face."""
        return _readonly(self.edges[self.edge_face_counts == 1])

    @cached_property
    def boundary_vertices(self) -> np.ndarray:
        """``(V,)`` bool, True for vertices on a boundary edge."""
        mask = np.zeros(self.vertex_count, dtype=bool)
        mask[self.boundary_edges.ravel()] = True
        return _readonly(mask)

    @cached_property
    def nonmanifold_edges(self) -> np.ndarray:
        """``(N, 2)`` int32 edges shared by more than two faces."""
        return _readonly(self.edges[self.edge_face_counts > 2])

    @cached_property
    def vertex_fan_counts(self) -> np.ndarray:
        """``(V,)`` int32 number of fans (edge-connected pieces of the 1-star) per vertex.

        Faces around a vertex are joined across the edges through it: 1 fan inside a surface
        or on a simple boundary, 2 for two cones touching at a point, 0 for an unreferenced
        vertex.
        """
        return _readonly(_vertex_fan_counts(self.faces, self.vertex_count))

    @cached_property
    def nonmanifold_vertices(self) -> np.ndarray:
        """``(V,)`` bool, True for vertices with more than one fan (pieces touching at a point)."""
        return _readonly(self.vertex_fan_counts > 1)

    @property
    def is_manifold(self) -> bool:
        """True when no edge is shared by more than two faces and every vertex has one fan."""
        return self.nonmanifold_edges.shape[0] == 0 and not self.nonmanifold_vertices.any()

    @cached_property
    def misoriented_edges(self) -> np.ndarray:
        """``(M, 2)`` int32 directed edges ``(a, b)`` that more than one face runs from a to b.

        Consistently oriented faces run each shared edge in opposite directions; every edge
        listed here has two faces of opposite winding (or belongs to a non-manifold fin).
        """
        return _readonly(misoriented_edges(self.faces, self.vertex_count))

    @property
    def is_consistently_oriented(self) -> bool:
        """True when no two faces run an edge in the same direction (see misoriented_edges)."""
        return self.misoriented_edges.shape[0] == 0

    @property
    def is_closed(self) -> bool:
        """True when every edge is shared by exactly two faces."""
        return bool(np.all(self.edge_face_counts == 2))

    @cached_property
    def isolated_vertices(self) -> np.ndarray:
        """``(V,)`` bool, True for vertices referenced by no face."""
        return _readonly(self.vertex_face_counts == 0)

    @property
    def euler_characteristic(self) -> int:
        """``V − E + F`` over all vertices (isolated ones count) and triangulated faces."""
        return self.vertex_count - self.edge_count + self.face_count

    @cached_property
    def component_labels(self) -> np.ndarray:
        """``(V,)`` int32 label of each vertex's piece of the vertex graph of face edges.

        Labels are numbered in order of each piece's smallest vertex. Pieces that touch only at
        a vertex are one component (see :attr:`face_component_labels` for the pieces connected
        across edges); an unreferenced vertex is a component of its own.
        """
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import connected_components

        v = self.vertex_count
        graph = csr_matrix(
            (np.ones(self.ring_vertices.size, dtype=np.int8), self.ring_vertices,
             self.ring_offsets),
            shape=(v, v),
        )
        _, labels = connected_components(graph, directed=False)
        return _readonly(labels.astype(np.int32))

    @property
    def component_count(self) -> int:
        """Number of connected components; an unreferenced vertex is a component of its own."""
        labels = self.component_labels
        return int(labels.max()) + 1 if labels.size else 0

    @cached_property
    def face_component_labels(self) -> np.ndarray:
        """``(F,)`` int32 label of each face's piece, faces joined when they share an edge.

        Pieces that touch only at vertices get different labels (a triangle soup merged at
        coincident vertices, such as an STL of separately modelled parts, has several).
        """
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        f = self.face_count
        if f == 0:
            return _readonly(np.zeros(0, dtype=np.int32))
        a = self.faces.astype(np.int64)
        lo = np.minimum(a, np.roll(a, -1, axis=1)).ravel()
        hi = np.maximum(a, np.roll(a, -1, axis=1)).ravel()
        face = np.repeat(np.arange(f), 3)
        keep = lo != hi
        keys = lo[keep] * self.vertex_count + hi[keep]
        face = face[keep]
        order = np.argsort(keys, kind="stable")
        keys, face = keys[order], face[order]
        same = keys[1:] == keys[:-1]  # consecutive uses of one edge: join their faces
        graph = coo_matrix(
            (np.ones(int(same.sum()), dtype=np.int8), (face[:-1][same], face[1:][same])),
            shape=(f, f),
        )
        _, labels = connected_components(graph, directed=False)
        return _readonly(labels.astype(np.int32))

    @property
    def face_component_count(self) -> int:
        """Number of edge-connected pieces of faces (unreferenced vertices not counted)."""
        labels = self.face_component_labels
        return int(labels.max()) + 1 if labels.size else 0

    def star(self, vertex: int) -> np.ndarray:
        """Faces around ``vertex``, increasing (a view into :attr:`star_faces`)."""
        vertex = _vertex_index(self, vertex)
        return self.star_faces[self.star_offsets[vertex] : self.star_offsets[vertex + 1]]

    def ring(self, vertex: int) -> np.ndarray:
        """Neighbours of ``vertex``, increasing (a view into :attr:`ring_vertices`)."""
        vertex = _vertex_index(self, vertex)
        return self.ring_vertices[self.ring_offsets[vertex] : self.ring_offsets[vertex + 1]]


def misoriented_edges(faces: np.ndarray, vertex_count: int) -> np.ndarray:
    """``(M, 2)`` int32 directed edges that more than one of ``faces`` runs the same way.

    Needs no :class:`Topology` (one sort of the ``3F`` directed edges); empty when the faces
    are consistently oriented.
    """
    f = np.asarray(faces).astype(np.int64)
    v = max(int(vertex_count), 1)
    a, b = f.ravel(), np.roll(f, -1, axis=1).ravel()
    keep = a != b
    keys, counts = np.unique(a[keep] * v + b[keep], return_counts=True)
    repeated = keys[counts > 1]
    return np.stack([repeated // v, repeated % v], axis=1).astype(np.int32)


def _vertex_fan_counts(faces: np.ndarray, vertex_count: int) -> np.ndarray:
    """Fans per vertex: corners of a vertex joined when their faces share an edge at it."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = faces.astype(np.int64)
    corners = f.size
    if corners == 0:
        return np.zeros(vertex_count, dtype=np.int32)
    # one node per (face, vertex): a face repeating a corner has it once
    canonical = np.tile(np.arange(3), (f.shape[0], 1))
    canonical[f[:, 1] == f[:, 0], 1] = 0
    canonical[f[:, 2] == f[:, 1], 2] = canonical[f[:, 2] == f[:, 1], 1]
    canonical[f[:, 2] == f[:, 0], 2] = 0
    node = 3 * np.arange(f.shape[0])[:, None] + canonical
    vertex = f.ravel()
    # the two edges of each corner: towards the next and the previous corner
    v = np.tile(vertex, 2)
    w = np.concatenate([np.roll(f, -shift, axis=1).ravel() for shift in (1, 2)])
    n = np.tile(node.ravel(), 2)
    keep = v != w
    keys = v[keep] * max(vertex_count, 1) + w[keep]
    n = n[keep]
    order = np.argsort(keys, kind="stable")
    keys, n = keys[order], n[order]
    same = keys[1:] == keys[:-1]  # two corners of one vertex whose faces share the edge (v, w)
    graph = coo_matrix((np.ones(int(same.sum()), dtype=np.int8), (n[:-1][same], n[1:][same])),
                       shape=(corners, corners))
    _, labels = connected_components(graph, directed=False)
    pairs = np.unique(vertex * corners + labels[node.ravel()])  # distinct (vertex, fan) pairs
    return np.bincount(pairs // corners, minlength=vertex_count).astype(np.int32)


def _vertex_index(topology: Topology, vertex: int) -> int:
    index = int(vertex)
    if not 0 <= index < topology.vertex_count:
        raise MeshIndexError(
            f"vertex index {vertex} out of range [0, {topology.vertex_count})"
        )
    return index


def _face_index(face_count: int, face: int) -> int:
    index = int(face)
    if not 0 <= index < face_count:
        raise MeshIndexError(f"face index {face} out of range [0, {face_count})")
    return index


def _validated_faces(faces: np.ndarray, vertex_count: int) -> np.ndarray:
    array = np.asarray(faces)
    if array.ndim != 2 or array.shape[1] != 3:
        raise MeshError(f"faces must have shape (F, 3), got {array.shape}")
    if array.size and not np.issubdtype(array.dtype, np.integer):
        raise MeshError(f"face indices must be integers, got dtype {array.dtype}")
    if array.shape[0] > MAX_FACES:
        raise MeshError(f"too many faces for int32 adjacency: {array.shape[0]} > {MAX_FACES}")
    if vertex_count < 0 or vertex_count > 2**31 - 1:
        raise MeshError(f"vertex count {vertex_count} out of range [0, 2^31)")
    if array.dtype == np.int32:  # no cast: copy first, check the copy (one pass per thread)
        copy, low, high = _copy_with_range(array)
    else:
        copy = None
        low, high = (int(array.min()), int(array.max())) if array.size else (0, 0)
    if array.size and (low < 0 or high >= vertex_count):
        bad = int(np.argmax(((array < 0) | (array >= vertex_count)).any(axis=1)))
        raise MeshError(
            f"face {bad} has vertex index out of range [0, {vertex_count}): {array[bad].tolist()}"
        )
    if copy is None:
        copy = np.array(array, dtype=np.int32, order="C")
    return _readonly(copy)


def _copy_with_range(array: np.ndarray) -> tuple[np.ndarray, int, int]:
    """A C-ordered copy of an int32 array and its minimum and maximum (0, 0 when empty).

    Large arrays are copied in one slice per CPU thread (numpy releases the GIL, and the new
    pages are faulted in by both threads).
    """
    copy = np.empty(array.shape, dtype=np.int32)
    rows = array.shape[0]
    chunks = max(1, min(cpu_thread_count(), rows // MIN_FACES_PER_THREAD))
    bounds = [rows * c // chunks for c in range(chunks + 1)]
    ranges = [(0, 0)] * chunks

    def run(c: int) -> None:
        part = copy[bounds[c]:bounds[c + 1]]
        np.copyto(part, array[bounds[c]:bounds[c + 1]])
        if part.size:
            ranges[c] = (int(part.min()), int(part.max()))

    threads = [threading.Thread(target=run, args=(c,)) for c in range(1, chunks)]
    for thread in threads:
        thread.start()
    run(0)
    for thread in threads:
        thread.join()
    if not copy.size:
        return copy, 0, 0
    filled = [r for c, r in enumerate(ranges) if bounds[c + 1] > bounds[c]]
    return copy, min(r[0] for r in filled), max(r[1] for r in filled)


def build_topology(
    faces: np.ndarray, vertex_count: int, *, device: wp.context.Device | str | None = "cpu"
) -> Topology:
    """Build the 1-star, edges and 1-ring of a triangle mesh.

    The result does not depend on the device nor on thread scheduling.

    Args:
        faces: ``(F, 3)`` integer vertex indices, each in ``[0, vertex_count)``.
        vertex_count: Number of vertices ``V``.
        device: Warp device that runs the build kernels (``"cpu"`` by default; the arrays
            are returned on the host either way).

    Returns:
        The mesh :class:`Topology`; it keeps its own copy of ``faces``.

    Raises:
        MeshError: If ``faces`` has the wrong shape or type, or an index is out of range.
    """
    from .kernels import topology as kt

    faces = _validated_faces(faces, int(vertex_count))
    v = int(vertex_count)
    f = faces.shape[0]
    device = wp.get_device(device)
    arrays = _Arrays(device)

    flat = arrays.upload(faces.ravel())
    star_offsets, star_faces = _build_star(kt, flat, f, v, device, arrays)
    star_offsets_wp = arrays.upload(star_offsets)
    star_size = int(star_offsets[-1])
    if not device.is_cpu:  # GPU threads scatter in any order: sort the rows
        launch_elements(kt.sort_vertex_faces_kernel, v, inputs=[star_offsets_wp],
                        outputs=[star_faces], device=device)
    candidates = arrays.empty(2 * star_size)
    ring_counts = arrays.empty(v)
    upper_counts = arrays.empty(v)
    launch_elements(kt.count_vertex_neighbors_kernel, v,
                    inputs=[flat, star_offsets_wp, star_faces],
                    outputs=[candidates, ring_counts, upper_counts], device=device)
    ring_offsets = _offsets(arrays.host(ring_counts))
    edge_offsets = _offsets(arrays.host(upper_counts))
    edge_count = int(edge_offsets[-1])
    ring_vertices = arrays.empty(int(ring_offsets[-1]))
    edges = arrays.empty(2 * edge_count)
    edge_face_counts = arrays.empty(edge_count)
    launch_elements(
        kt.write_vertex_neighbors_kernel, v,
        inputs=[star_offsets_wp, candidates, arrays.upload(ring_offsets),
                arrays.upload(edge_offsets)],
        outputs=[ring_vertices, edges, edge_face_counts], device=device,
    )
    return Topology(
        vertex_count=v,
        faces=faces,
        star_offsets=_readonly(star_offsets),
        star_faces=_readonly(arrays.host(star_faces)),
        edges=_readonly(arrays.host(edges).reshape(-1, 2)),
        edge_face_counts=_readonly(arrays.host(edge_face_counts)),
        ring_offsets=_readonly(ring_offsets),
        ring_vertices=_readonly(arrays.host(ring_vertices)),
    )


def build_vertex_star(
    faces: np.ndarray, vertex_count: int, *, device: wp.context.Device | str | None = "cpu"
) -> tuple[np.ndarray, wp.array, wp.array]:
    """Only the 1-star CSR (vertex → faces), left on ``device``: the one-shot normals' input.

    The same rows as :attr:`Topology.star_faces` (each increasing), without the edges and
    the 1-ring that :func:`build_topology` also builds.

    Args:
        faces: ``(F, 3)`` integer vertex indices, each in ``[0, vertex_count)``.
        vertex_count: Number of vertices ``V``.
        device: Warp device that runs the kernels and keeps the arrays.

    Returns:
        ``(offsets, star_offsets, star_faces)``: the ``(V + 1,)`` int32 host offsets and the
        offsets and ``(S,)`` face indices as ``wp.array`` on ``device``.

    Raises:
        MeshError: If ``faces`` has the wrong shape or type, or an index is out of range.
    """
    from .kernels import topology as kt

    faces = _validated_faces(faces, int(vertex_count))
    v = int(vertex_count)
    device = wp.get_device(device)
    arrays = _Arrays(device)
    flat = arrays.upload(faces.ravel())
    star_offsets, star_faces = _build_star(kt, flat, faces.shape[0], v, device, arrays)
    offsets_wp = wp.array(star_offsets, dtype=wp.int32, device=device)
    if not device.is_cpu:  # GPU threads scatter in any order: sort the rows
        launch_elements(kt.sort_vertex_faces_kernel, v, inputs=[offsets_wp],
                        outputs=[star_faces], device=device)
    return star_offsets, offsets_wp, star_faces


class _Arrays:
    """int32 work arrays on one device; on the CPU they are numpy memory shared with Warp.

    numpy memory is cheaper to fault in than Warp's CPU allocations (numpy asks the kernel for
    huge pages), and the results need no copy back.
    """

    def __init__(self, device: wp.context.Device):
        self.device = device
        self._numpy: dict[int, np.ndarray] = {}

    def _wrap(self, array: np.ndarray) -> wp.array:
        wrapped = wp.array(array, dtype=wp.int32, device=self.device, copy=False)
        self._numpy[id(wrapped)] = array
        return wrapped

    def upload(self, array: np.ndarray) -> wp.array:
        if self.device.is_cpu:
            return self._wrap(np.ascontiguousarray(array, dtype=np.int32))
        return wp.array(array, dtype=wp.int32, device=self.device)

    def empty(self, size: int) -> wp.array:
        if self.device.is_cpu:
            return self._wrap(np.empty(size, dtype=np.int32))
        return wp.empty(size, dtype=wp.int32, device=self.device)

    def zeros(self, size: int) -> wp.array:
        if self.device.is_cpu:
            return self._wrap(np.zeros(size, dtype=np.int32))
        return wp.zeros(size, dtype=wp.int32, device=self.device)

    def host(self, array: wp.array) -> np.ndarray:
        """The host array holding ``array``'s values (the shared numpy array on the CPU)."""
        if self.device.is_cpu:
            return self._numpy[id(array)]
        return array.numpy()


def _build_star(kt, flat: wp.array, face_count: int, vertex_count: int, device, arrays):
    """The 1-star CSR: ``(V + 1,)`` host offsets and the device array of face indices.

    Counting and scattering use integer atomics. On the CPU the faces are cut into one range
    per thread, each counted and scattered by one thread into its own part of every row, so
    each row lists its faces in increasing order, as one thread would.
    """
    chunks = 1
    if device.is_cpu:
        chunks = max(1, min(cpu_thread_count(), face_count // MIN_FACES_PER_THREAD))
    bounds = [face_count * c // chunks for c in range(chunks + 1)]
    counts = [arrays.zeros(vertex_count) for _ in range(chunks)]
    wp.load_module(kt, device=device)  # before threads launch its kernels

    def in_parallel(task):
        threads = [threading.Thread(target=task, args=(c,)) for c in range(1, chunks)]
        for thread in threads:
            thread.start()
        task(0)
        for thread in threads:
            thread.join()

    def count(c):
        with single_threaded():
            launch_elements(kt.count_vertex_faces_kernel, bounds[c + 1] - bounds[c],
                            inputs=[flat, bounds[c]], outputs=[counts[c]], device=device)

    in_parallel(count)
    per_chunk = [arrays.host(c) for c in counts]
    total = per_chunk[-1]  # the last chunk's counts are not needed for any cursor: sum there
    for more in per_chunk[:-1]:  # at most 3F in all: no int32 overflow (MAX_FACES)
        np.add(total, more, out=total)
    star_offsets = _offsets(total)
    # chunk c writes after the faces of earlier chunks in each row; the cursor of chunk c + 1
    # takes the place of chunk c's counts (no longer needed)
    start = star_offsets[:-1].copy()
    cursors = [arrays.upload(start)]
    for c in range(chunks - 1):
        start = np.add(start, per_chunk[c], out=per_chunk[c])
        cursors.append(arrays.upload(start))
    star_faces = arrays.empty(int(star_offsets[-1]))

    def scatter(c):
        with single_threaded():
            launch_elements(kt.scatter_vertex_faces_kernel, bounds[c + 1] - bounds[c],
                            inputs=[flat, bounds[c]], outputs=[cursors[c], star_faces],
                            device=device)

    in_parallel(scatter)
    return star_offsets, star_faces


def _offsets(counts: np.ndarray) -> np.ndarray:
    """``(N + 1,)`` int32 exclusive prefix sum of ``counts``; raises if it overflows int32."""
    total = int(counts.sum(dtype=np.int64))
    if total > 2**31 - 1:
        raise MeshError(f"adjacency too large for int32 offsets ({total} entries)")
    offsets = np.empty(counts.shape[0] + 1, dtype=np.int32)
    offsets[0] = 0
    if counts.dtype == np.int32 and counts.flags.c_contiguous and counts.shape[0] >= _SCAN_MIN:
        # Warp's CPU scan runs ~4× faster than np.cumsum; both sum int32 exactly
        wp.utils.array_scan(wp.array(counts, dtype=wp.int32, device="cpu", copy=False),
                            wp.array(offsets[1:], dtype=wp.int32, device="cpu", copy=False),
                            inclusive=True)
    else:
        np.cumsum(counts, dtype=np.int32, out=offsets[1:])
    return offsets


# -- the lab's queries -----------------------------------------------------------------------
def face_count_around_vertex(topology: Topology, vertex: int) -> int:
    """Number of faces around ``vertex``: O(1), a difference of two CSR offsets."""
    vertex = _vertex_index(topology, vertex)
    return int(topology.star_offsets[vertex + 1] - topology.star_offsets[vertex])


def is_vertex_in_face(faces: np.ndarray | Topology, vertex: int, face: int) -> bool:
    """Whether ``vertex`` is a corner of ``face``: O(1), three comparisons.

    Args:
        faces: ``(F, 3)`` triangle indices, or a :class:`Topology`.
        vertex: Vertex index.
        face: Face index in ``[0, F)``.
    """
    if isinstance(faces, Topology):
        faces = faces.faces
    row = faces[_face_index(faces.shape[0], face)]
    vertex = int(vertex)
    return bool(row[0] == vertex or row[1] == vertex or row[2] == vertex)


def share_a_face(topology: Topology, i: int, j: int) -> bool:
    """Whether vertices ``i`` and ``j`` are corners of a common face.

    O(min(deg i, deg j)): scans the smaller of the two 1-stars and tests each face for the
    other vertex in O(1). A vertex shares a face with itself when it has any face.
    """
    i = _vertex_index(topology, i)
    j = _vertex_index(topology, j)
    counts = topology.star_offsets
    if counts[j + 1] - counts[j] < counts[i + 1] - counts[i]:
        i, j = j, i
    corners = topology.faces[topology.star(i)]
    return bool((corners == j).any())


def insert_into_csr(
    offsets: np.ndarray, values: np.ndarray, row: int, value: int
) -> tuple[np.ndarray, np.ndarray]:
    """Insert ``value`` into row ``row`` of a CSR structure whose rows are sorted sets.

    CSR is immutable in place: inserting costs O(V + nnz) (one shifted copy of the arrays), the
    price of its O(1) queries. Inserting a value already present returns the arrays unchanged.

    Args:
        offsets: ``(V + 1,)`` int32 CSR offsets.
        values: ``(nnz,)`` int32 values, increasing within each row.
        row: Row index in ``[0, V)``.
        value: Value to add.

    Returns:
        New ``(offsets, values)`` arrays (int32), the inputs untouched.
    """
    row = int(row)
    if not 0 <= row < offsets.shape[0] - 1:
        raise MeshIndexError(f"row {row} out of range [0, {offsets.shape[0] - 1})")
    lo, hi = int(offsets[row]), int(offsets[row + 1])
    pos = lo + int(np.searchsorted(values[lo:hi], value))
    if pos < hi and values[pos] == value:
        return offsets, values
    new_values = np.insert(np.asarray(values, dtype=np.int32), pos, np.int32(value))
    new_offsets = np.array(offsets, dtype=np.int32)
    new_offsets[row + 1 :] += 1
    return new_offsets, new_values


def add_face_to_star(
    star_offsets: np.ndarray, star_faces: np.ndarray, vertex: int, face: int
) -> tuple[np.ndarray, np.ndarray]:
    """Record that ``face`` is incident to ``vertex`` in a 1-star CSR ("add an adjacency").

    O(V + nnz): see :func:`insert_into_csr`. The star keeps its increasing order.

    Args:
        star_offsets: ``(V + 1,)`` int32 CSR offsets.
        star_faces: ``(nnz,)`` int32 face indices.
        vertex: Vertex index in ``[0, V)``.
        face: Face index to add (non-negative).

    Returns:
        New ``(star_offsets, star_faces)`` arrays.
    """
    if int(face) < 0:
        raise MeshIndexError(f"face index {face} is negative")
    return insert_into_csr(star_offsets, star_faces, vertex, face)


def _vertex_mask(vertex_count: int, vertices) -> np.ndarray:
    vertices = np.asarray(vertices, dtype=np.int64).ravel()
    if vertices.size and (vertices.min() < 0 or vertices.max() >= vertex_count):
        bad = vertices[(vertices < 0) | (vertices >= vertex_count)][0]
        raise MeshIndexError(
            f"cannot remove vertex {int(bad)}: index out of range [0, {vertex_count})"
        )
    keep = np.ones(vertex_count, dtype=bool)
    keep[vertices] = False
    return keep


def _index_map(keep: np.ndarray) -> np.ndarray:
    """``(N,)`` int32 old → new index for a keep mask; −1 where dropped."""
    index_map = np.full(keep.shape[0], -1, dtype=np.int32)
    index_map[keep] = np.arange(int(keep.sum()), dtype=np.int32)
    return index_map


def remove_vertices(
    points: np.ndarray, faces: np.ndarray, vertices: np.ndarray | list[int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Delete vertices, drop the faces that used them and re-index the remaining faces.

    O(V + F) and vectorized: an old → new index map is built with a cumulative sum. The kept
    vertices and faces keep their relative order.

    Args:
        points: ``(V, 3)`` vertex positions.
        faces: ``(F, 3)`` integer vertex indices.
        vertices: Indices of the vertices to delete (repeats allowed).

    Returns:
        ``(points, faces, old_to_new)``: the kept points, the re-indexed kept faces (int32), and
        ``(V,)`` int32 map from old to new vertex index (−1 for deleted vertices).

    Raises:
        MeshError: If an index to delete is out of range.
    """
    points = np.asarray(points)
    faces = np.asarray(faces).reshape(-1, 3)
    keep = _vertex_mask(points.shape[0], vertices)
    old_to_new = _index_map(keep)
    face_kept = keep[faces].all(axis=1)
    return points[keep], old_to_new[faces[face_kept]].astype(np.int32), old_to_new


def remove_vertices_from_topology(
    topology: Topology, vertices: np.ndarray | list[int]
) -> tuple[Topology, np.ndarray, np.ndarray]:
    """Delete vertices and update the adjacency in place of a rebuild.

    The faces that use a deleted vertex go too. Rows of deleted vertices are cut out of both
    CSR structures, deleted faces are filtered out of the stars and kept faces renumbered; an
    edge loses one face count per deleted face using it and disappears (from the edges and the
    1-ring) when no face is left. All vectorized, O(V + F + nnz), plus a binary search per
    edge of a deleted face. The result equals
    :func:`build_topology` on the output of :func:`remove_vertices`.

    Args:
        topology: The adjacency to update (left unchanged).
        vertices: Indices of the vertices to delete (repeats allowed).

    Returns:
        ``(topology, vertex_map, face_map)``: the new :class:`Topology` and the ``(V,)`` and
        ``(F,)`` int32 old → new index maps (−1 for deleted vertices and faces).

    Raises:
        MeshError: If an index to delete is out of range.
    """
    v = topology.vertex_count
    keep_vertex = _vertex_mask(v, vertices)
    vertex_map = _index_map(keep_vertex)
    faces = topology.faces
    keep_face = keep_vertex[faces].all(axis=1)
    face_map = _index_map(keep_face)

    # 1-star: keep rows of kept vertices, entries of kept faces (renumbering keeps the order).
    star_rows = np.repeat(np.arange(v, dtype=np.int32), np.diff(topology.star_offsets))
    entry = keep_vertex[star_rows] & keep_face[topology.star_faces]
    star_counts = np.bincount(star_rows[entry], minlength=v)[keep_vertex]
    star_faces = face_map[topology.star_faces[entry]]

    # Edges: subtract the deleted faces from the counts of the edges they use.
    edge_keys = topology.edges[:, 0].astype(np.int64) * v + topology.edges[:, 1]
    gone = faces[~keep_face].astype(np.int64)
    if gone.size:
        lo = np.minimum(gone, np.roll(gone, -1, axis=1))
        hi = np.maximum(gone, np.roll(gone, -1, axis=1))
        distinct = lo != hi
        keys = lo * v + hi
        distinct[:, 1] &= keys[:, 1] != keys[:, 0]  # a degenerate face uses an edge once
        distinct[:, 2] &= (keys[:, 2] != keys[:, 0]) & (keys[:, 2] != keys[:, 1])
        lost = np.searchsorted(edge_keys, keys[distinct])
        edge_face_counts = topology.edge_face_counts - np.bincount(
            lost, minlength=edge_keys.size
        ).astype(np.int32)
    else:
        edge_face_counts = topology.edge_face_counts.copy()
    keep_edge = edge_face_counts > 0
    edges = vertex_map[topology.edges[keep_edge]]

    # 1-ring: drop entries at deleted vertices, and both entries of each edge between kept
    # vertices that lost its last face (few: only edges of deleted faces can).
    ring_rows = np.repeat(np.arange(v, dtype=np.int64), np.diff(topology.ring_offsets))
    entry = keep_vertex[ring_rows] & keep_vertex[topology.ring_vertices]
    dead = topology.edges[~keep_edge & keep_vertex[topology.edges].all(axis=1)].astype(np.int64)
    if dead.size:
        ring_keys = ring_rows * v + topology.ring_vertices  # increasing: rows, then columns
        entry[np.searchsorted(ring_keys, dead[:, 0] * v + dead[:, 1])] = False
        entry[np.searchsorted(ring_keys, dead[:, 1] * v + dead[:, 0])] = False
    ring_counts = np.bincount(ring_rows[entry], minlength=v)[keep_vertex]
    ring_vertices = vertex_map[topology.ring_vertices[entry]]

    updated = Topology(
        vertex_count=int(keep_vertex.sum()),
        faces=_readonly(vertex_map[faces[keep_face]].astype(np.int32)),
        star_offsets=_readonly(_offsets(star_counts)),
        star_faces=_readonly(star_faces.astype(np.int32)),
        edges=_readonly(edges.astype(np.int32).reshape(-1, 2)),
        edge_face_counts=_readonly(edge_face_counts[keep_edge].astype(np.int32)),
        ring_offsets=_readonly(_offsets(ring_counts)),
        ring_vertices=_readonly(ring_vertices.astype(np.int32)),
    )
    return updated, vertex_map, face_map
