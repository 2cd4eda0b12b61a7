"""Mesh connectivity as CSR arrays, and the lab's adjacency queries.

Two compressed-sparse-row (CSR) structures are built from the triangle list, vectorized with
numpy (no Python loop over vertices):

* the **1-star** (vertex → faces): the faces around vertex ``i`` are
  ``star_faces[star_offsets[i]:star_offsets[i + 1]]``, in increasing face order;
* the **1-ring** (vertex → vertices): the neighbours of ``i`` are
  ``ring_vertices[ring_offsets[i]:ring_offsets[i + 1]]``, sorted increasingly.

Offsets have ``V + 1`` entries; all index arrays are ``int32``. The complexity of each query is
discussed in ``docs/ADJACENCY.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .errors import MeshError

__all__ = [
    "Topology",
    "build_topology",
    "csr_from_pairs",
    "face_count_around_vertex",
    "is_vertex_in_face",
    "share_a_face",
    "add_face_to_star",
    "remove_vertices",
]


def csr_from_pairs(rows: np.ndarray, cols: np.ndarray, row_count: int) -> tuple[np.ndarray, np.ndarray]:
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
    """Connectivity of a triangle mesh.

    Attributes:
        vertex_count: Number of vertices ``V`` (unreferenced ones included).
        faces: ``(F, 3)`` int32 triangle vertex indices.
        star_offsets: ``(V + 1,)`` int32 CSR offsets of the vertex → face 1-star.
        star_faces: ``(3F,)`` int32 face indices of the 1-star, increasing within a vertex.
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
        return np.diff(self.star_offsets).astype(np.int32)

    @cached_property
    def vertex_degrees(self) -> np.ndarray:
        """``(V,)`` int32 number of neighbours of each vertex (the 1-ring size)."""
        return np.diff(self.ring_offsets).astype(np.int32)

    @cached_property
    def boundary_edges(self) -> np.ndarray:
        """``(B, 2)`` int32 edges used by exactly one face."""
        return self.edges[self.edge_face_counts == 1]

    @cached_property
    def boundary_vertices(self) -> np.ndarray:
        """``(V,)`` bool, True for vertices on a boundary edge."""
        mask = np.zeros(self.vertex_count, dtype=bool)
        mask[self.boundary_edges.ravel()] = True
        return mask

    @cached_property
    def nonmanifold_edges(self) -> np.ndarray:
        """``(N, 2)`` int32 edges shared by more than two faces."""
        return self.edges[self.edge_face_counts > 2]

    @property
    def is_manifold(self) -> bool:
        """True when no edge is shared by more than two faces."""
        return self.nonmanifold_edges.shape[0] == 0

    @property
    def is_closed(self) -> bool:
        """True when every edge is shared by exactly two faces."""
        return bool(np.all(self.edge_face_counts == 2))

    @cached_property
    def isolated_vertices(self) -> np.ndarray:
        """``(V,)`` bool, True for vertices referenced by no face."""
        return self.vertex_face_counts == 0

    @property
    def euler_characteristic(self) -> int:
        """``V − E + F`` over all vertices (isolated ones count) and triangulated faces."""
        return self.vertex_count - self.edge_count + self.face_count

    @cached_property
    def component_labels(self) -> np.ndarray:
        """``(V,)`` int32 connected-component label of each vertex over face edges."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        v = self.vertex_count
        e = self.edges
        graph = coo_matrix(
            (np.ones(len(e), dtype=np.int8), (e[:, 0], e[:, 1])), shape=(v, v)
        ).tocsr()
        _, labels = connected_components(graph, directed=False)
        return labels.astype(np.int32)

    @property
    def component_count(self) -> int:
        """Number of connected components; an unreferenced vertex is a component of its own."""
        labels = self.component_labels
        return int(labels.max()) + 1 if labels.size else 0

    def star(self, vertex: int) -> np.ndarray:
        """Faces around ``vertex`` (a view into :attr:`star_faces`)."""
        return self.star_faces[self.star_offsets[vertex] : self.star_offsets[vertex + 1]]

    def ring(self, vertex: int) -> np.ndarray:
        """Neighbours of ``vertex``, sorted (a view into :attr:`ring_vertices`)."""
        return self.ring_vertices[self.ring_offsets[vertex] : self.ring_offsets[vertex + 1]]


def build_topology(faces: np.ndarray, vertex_count: int) -> Topology:
    """Build the 1-star, edges and 1-ring of a triangle mesh.

    Args:
        faces: ``(F, 3)`` integer vertex indices, each in ``[0, vertex_count)``.
        vertex_count: Number of vertices ``V``.

    Returns:
        The mesh :class:`Topology`.

    Raises:
        MeshError: If ``faces`` has the wrong shape or an index is out of range.
    """
    faces = np.ascontiguousarray(faces, dtype=np.int32)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise MeshError(f"faces must have shape (F, 3), got {faces.shape}")
    if faces.size and (faces.min() < 0 or faces.max() >= vertex_count):
        bad = int(np.argmax((faces < 0).any(1) | (faces >= vertex_count).any(1)))
        raise MeshError(
            f"face {bad} has vertex index out of range [0, {vertex_count}): {faces[bad].tolist()}"
        )
    v = int(vertex_count)
    f = faces.shape[0]
    flat = faces.ravel()
    star_offsets, star_faces = csr_from_pairs(flat, np.repeat(np.arange(f, dtype=np.int32), 3), v)

    # Undirected edges as int64 keys a * V + b with a < b.
    a = faces[:, [0, 1, 2]].ravel().astype(np.int64)
    b = faces[:, [1, 2, 0]].ravel().astype(np.int64)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    keep = lo != hi  # a degenerate face contributes no edge between a vertex and itself
    keys = lo[keep] * v + hi[keep]
    keys.sort()
    if keys.size:
        starts = np.flatnonzero(np.concatenate(([True], keys[1:] != keys[:-1])))
        unique = keys[starts]
        counts = np.diff(np.append(starts, keys.size))
    else:
        unique = keys
        counts = np.zeros(0, dtype=np.int64)
    edges = np.stack([unique // v, unique % v], axis=1).astype(np.int32)

    # 1-ring: each undirected edge in both directions, sorted by (source, target).
    directed = np.concatenate([unique, (unique % v) * v + unique // v])
    directed.sort()
    ring_src = directed // v
    ring_offsets = np.zeros(v + 1, dtype=np.int64)
    np.cumsum(np.bincount(ring_src, minlength=v), out=ring_offsets[1:])
    return Topology(
        vertex_count=v,
        faces=faces,
        star_offsets=star_offsets,
        star_faces=star_faces,
        edges=edges.reshape(-1, 2),
        edge_face_counts=counts.astype(np.int32),
        ring_offsets=ring_offsets.astype(np.int32),
        ring_vertices=(directed % v).astype(np.int32),
    )


def face_count_around_vertex(topology: Topology, vertex: int) -> int:
    """Number of faces around ``vertex``: O(1), a difference of two CSR offsets."""
    return int(topology.star_offsets[vertex + 1] - topology.star_offsets[vertex])


def is_vertex_in_face(faces: np.ndarray, vertex: int, face: int) -> bool:
    """Whether ``vertex`` is a corner of ``face``: O(1), three comparisons."""
    row = faces[face]
    return bool(row[0] == vertex or row[1] == vertex or row[2] == vertex)


def share_a_face(topology: Topology, i: int, j: int) -> bool:
    """Whether vertices ``i`` and ``j`` are corners of a common face.

    O(deg(i)): scans the 1-star of ``i`` (the smaller star of the two is scanned) and tests
    each face for ``j`` in O(1).
    """
    if topology.vertex_face_counts[j] < topology.vertex_face_counts[i]:
        i, j = j, i
    corners = topology.faces[topology.star(i)]
    return bool((corners == j).any())


def add_face_to_star(
    star_offsets: np.ndarray, star_faces: np.ndarray, vertex: int, face: int
) -> tuple[np.ndarray, np.ndarray]:
    """Record that ``face`` is incident to ``vertex`` in a 1-star CSR.

    CSR is immutable in place: inserting costs O(V + nnz) (one shifted copy of the arrays) —
    the price of its O(1) queries. The face keeps the star's increasing order; adding a face
    that is already present returns the arrays unchanged.

    Args:
        star_offsets: ``(V + 1,)`` int32 CSR offsets.
        star_faces: ``(nnz,)`` int32 face indices.
        vertex: Vertex index in ``[0, V)``.
        face: Face index to add.

    Returns:
        New ``(star_offsets, star_faces)`` arrays.
    """
    lo, hi = int(star_offsets[vertex]), int(star_offsets[vertex + 1])
    row = star_faces[lo:hi]
    pos = lo + int(np.searchsorted(row, face))
    if pos < hi and star_faces[pos] == face:
        return star_offsets, star_faces
    new_faces = np.insert(star_faces, pos, np.int32(face))
    new_offsets = star_offsets.copy()
    new_offsets[vertex + 1 :] += 1
    return new_offsets, new_faces


def remove_vertices(
    points: np.ndarray, faces: np.ndarray, vertices: np.ndarray | list[int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Delete vertices, drop the faces that used them and re-index the remaining faces.

    O(V + F) and vectorized: an old → new index map is built with a cumulative sum.

    Args:
        points: ``(V, 3)`` vertex positions.
        faces: ``(F, 3)`` integer vertex indices.
        vertices: Indices of the vertices to delete.

    Returns:
        ``(points, faces, old_to_new)``: the kept points, the re-indexed kept faces (int32), and
        ``(V,)`` int32 map from old to new vertex index (−1 for deleted vertices). Rebuild the
        adjacency of the result with :func:`build_topology`.

    Raises:
        MeshError: If an index to delete is out of range.
    """
    points = np.asarray(points)
    faces = np.asarray(faces)
    v = points.shape[0]
    vertices = np.asarray(vertices, dtype=np.int64).ravel()
    if vertices.size and (vertices.min() < 0 or vertices.max() >= v):
        bad = vertices[(vertices < 0) | (vertices >= v)][0]
        raise MeshError(f"cannot remove vertex {int(bad)}: index out of range [0, {v})")
    keep = np.ones(v, dtype=bool)
    keep[vertices] = False
    old_to_new = np.full(v, -1, dtype=np.int32)
    old_to_new[keep] = np.arange(int(keep.sum()), dtype=np.int32)
    face_kept = keep[faces].all(axis=1) if faces.size else np.zeros(0, dtype=bool)
    return points[keep], old_to_new[faces[face_kept]].astype(np.int32), old_to_new
