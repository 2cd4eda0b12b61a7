"""Adjacency against a brute-force ``vector<set<int>>`` reference, and the lab's queries."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import warp as wp
from conftest import PROJECT_DATA, shared_mesh
from warpskin.kernels import topology as kt

from warpskin import MeshError, MeshWarning, build_topology
from warpskin.launch import launch_elements
from warpskin.mesh import load_mesh
from warpskin.topology import (
    MeshIndexError,
    add_face_to_star,
    csr_from_pairs,
    face_count_around_vertex,
    insert_into_csr,
    is_vertex_in_face,
    remove_vertices,
    remove_vertices_from_topology,
    share_a_face,
)


# -- the reference: plain Python sets built with loops -----------------------------------------
class Reference:
    def __init__(self, faces, vertex_count):
        faces = [tuple(int(x) for x in f) for f in faces]
        self.faces = faces
        self.vertex_count = vertex_count
        self.star = [set() for _ in range(vertex_count)]
        self.ring = [set() for _ in range(vertex_count)]
        self.edge_faces = {}
        for j, (a, b, c) in enumerate(faces):
            for corner in (a, b, c):
                self.star[corner].add(j)
            for p, q in ((a, b), (b, c), (c, a)):
                if p != q:
                    self.ring[p].add(q)
                    self.ring[q].add(p)
                    self.edge_faces.setdefault((min(p, q), max(p, q)), set()).add(j)
        self.edges = sorted(self.edge_faces)
        self.boundary = [e for e in self.edges if len(self.edge_faces[e]) == 1]
        # fans: faces around a vertex joined when they share an edge at it (another corner)
        self.fans = []
        for i in range(vertex_count):
            groups = []
            for j in sorted(self.star[i]):
                others = set(faces[j]) - {i}
                joined = [g for g in groups if any(others & (set(faces[k]) - {i}) for k in g)]
                merged = {j}.union(*joined)
                groups = [g for g in groups if g not in joined] + [merged]
            self.fans.append(len(groups))
        self.manifold = (all(len(s) <= 2 for s in self.edge_faces.values())
                         and all(n <= 1 for n in self.fans))
        self.euler = vertex_count - len(self.edges) + len(faces)
        # components by breadth-first search over the ring, in order of smallest vertex
        self.component = [-1] * vertex_count
        count = 0
        for start in range(vertex_count):
            if self.component[start] < 0:
                self.component[start] = count
                queue = [start]
                while queue:
                    i = queue.pop()
                    for j in self.ring[i]:
                        if self.component[j] < 0:
                            self.component[j] = count
                            queue.append(j)
                count += 1
        self.component_count = count
        # faces joined across shared edges, by union-find
        parent = list(range(len(faces)))

        def root(x):
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x

        for users in self.edge_faces.values():
            users = sorted(users)
            for other in users[1:]:
                parent[root(other)] = root(users[0])
        self.face_component_count = len({root(j) for j in range(len(faces))})
        self.face_root = [root(j) for j in range(len(faces))]


def assert_matches(topology, ref):
    v = ref.vertex_count
    assert topology.vertex_count == v
    assert topology.star_offsets.dtype == np.int32 and topology.ring_vertices.dtype == np.int32
    assert topology.star_offsets.shape == topology.ring_offsets.shape == (v + 1,)
    for i in range(v):
        assert topology.star(i).tolist() == sorted(ref.star[i]), f"star of {i}"
        assert topology.ring(i).tolist() == sorted(ref.ring[i]), f"ring of {i}"
    assert [tuple(e) for e in topology.edges.tolist()] == ref.edges
    assert topology.edge_face_counts.tolist() == [len(ref.edge_faces[e]) for e in ref.edges]
    assert [tuple(e) for e in topology.boundary_edges.tolist()] == ref.boundary
    on_boundary = {x for e in ref.boundary for x in e}
    assert np.flatnonzero(topology.boundary_vertices).tolist() == sorted(on_boundary)
    assert topology.is_manifold == ref.manifold
    assert topology.vertex_fan_counts.tolist() == ref.fans
    assert topology.euler_characteristic == ref.euler
    assert topology.component_count == ref.component_count
    assert topology.component_labels.tolist() == ref.component
    assert topology.face_component_count == ref.face_component_count
    labels = topology.face_component_labels
    for j, r in enumerate(ref.face_root):  # same partition of the faces
        assert labels[j] == labels[r]
    assert np.flatnonzero(topology.isolated_vertices).tolist() == [
        i for i in range(v) if not ref.star[i]]


def random_faces(rng, vertex_count, face_count):
    """Random triangles, some degenerate (repeated corners), some edges shared by 3+ faces."""
    faces = rng.integers(0, vertex_count, size=(face_count, 3))
    repeat = rng.random(face_count) < 0.1
    faces[repeat, 1] = faces[repeat, 0]
    return faces


@pytest.mark.parametrize("seed", range(6))
def test_random_meshes_match_reference(device, seed):
    rng = np.random.default_rng(seed)
    v = int(rng.integers(1, 40))
    faces = random_faces(rng, v, int(rng.integers(1, 80)))
    assert_matches(build_topology(faces, v + 3, device=device), Reference(faces, v + 3))


def test_star_scatter_split_over_threads_matches_one_thread(monkeypatch, rng):
    # the CPU scatter gives each thread its own range of faces: rows stay in face order
    import warpskin.topology as topology_module

    faces = random_faces(rng, 60, 500)
    single = build_topology(faces, 60)
    monkeypatch.setattr(topology_module, "MIN_FACES_PER_THREAD", 16)
    monkeypatch.setattr(topology_module, "cpu_thread_count", lambda: 5)
    split = build_topology(faces, 60)
    for name in ("star_offsets", "star_faces", "ring_offsets", "ring_vertices", "edges",
                 "edge_face_counts"):
        assert np.array_equal(getattr(split, name), getattr(single, name)), name
    assert_matches(split, Reference(faces, 60))


def test_int32_faces_copied_and_checked_in_slices(monkeypatch, rng):
    # int32 faces are copied and range-checked one slice per thread: same copy, same errors
    import warpskin.topology as topology_module

    faces = random_faces(rng, 60, 500).astype(np.int32)
    single = build_topology(faces, 60)
    monkeypatch.setattr(topology_module, "MIN_FACES_PER_THREAD", 16)
    monkeypatch.setattr(topology_module, "cpu_thread_count", lambda: 3)
    split = build_topology(faces, 60)
    assert np.array_equal(split.faces, faces) and not np.shares_memory(split.faces, faces)
    assert np.array_equal(split.ring_vertices, single.ring_vertices)
    for row, value in ((0, -1), (250, 60), (499, 61)):  # in the first, middle and last slice
        bad = faces.copy()
        bad[row, 2] = value
        with pytest.raises(MeshError, match=rf"face {row} has vertex index out of range"):
            build_topology(bad, 60)


def test_offsets_of_many_counts_match_cumsum(rng):
    # long int32 counts take Warp's scan; short and int64 ones numpy's
    from warpskin.topology import _SCAN_MIN, _offsets

    for size, dtype in ((_SCAN_MIN + 17, np.int32), (100, np.int32), (_SCAN_MIN, np.int64)):
        counts = rng.integers(0, 9, size).astype(dtype)
        expected = np.concatenate([[0], np.cumsum(counts)])
        got = _offsets(counts)
        assert got.dtype == np.int32 and np.array_equal(got, expected)
    with pytest.raises(MeshError, match="too large"):
        _offsets(np.full(_SCAN_MIN, 2**20, dtype=np.int32))


@pytest.mark.parametrize("variant", ["disc", "flipped", "degenerate", "centre twice", "repeated",
                                     "open"])
def test_valence_six_vertex(device, variant):
    # vertex 0 with six faces takes a register fast path when its fan is an oriented disc
    faces = [[0, 1 + k, 1 + (k + 1) % 6] for k in range(6)]
    if variant == "flipped":
        faces[2] = faces[2][::-1]
    elif variant == "degenerate":
        faces[3] = [0, 4, 4]
    elif variant == "centre twice":  # the fan vertex repeated: the face still counts once
        faces[3] = [4, 0, 0]
    elif variant == "repeated":
        faces[5] = faces[1]
    elif variant == "open":
        faces[4] = [0, 5, 8]
    faces = np.array(faces)
    assert_matches(build_topology(faces, 9, device=device), Reference(faces, 9))


def test_fan_with_high_valence_vertex(device, rng):
    # a disc of 70 triangles around vertex 0, faces shuffled: long rows take the heapsort path
    n = 70
    faces = np.array([[0, 1 + k, 1 + (k + 1) % n] for k in range(n)])
    faces = faces[rng.permutation(n)]
    topology = build_topology(faces, n + 1, device=device)
    assert topology.ring(0).tolist() == list(range(1, n + 1))
    assert topology.star(0).tolist() == list(range(n))
    assert topology.boundary_edges.shape[0] == n
    assert_matches(topology, Reference(faces, n + 1))


@pytest.mark.parametrize("name", ["pig.off", "cow.off", "3torus.off", "cube_quad.off"])
def test_project_meshes_match_reference(name):
    mesh = load_mesh(PROJECT_DATA / name)
    assert_matches(mesh.topology, Reference(mesh.faces, mesh.vertex_count))


@pytest.mark.parametrize("name", ["pig_cartoon.stl", "elephant-with-holes.off", "dragon_100k.ply"])
def test_shared_meshes_match_reference(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)  # the dragon has unreferenced vertices
        mesh = load_mesh(shared_mesh(name))
    assert_matches(mesh.topology, Reference(mesh.faces, mesh.vertex_count))


def test_pig_cartoon_pieces_touch_at_vertices():
    # the data README's "17 separate pieces" are edge-connected patches; they meet at vertices
    topology = load_mesh(shared_mesh("pig_cartoon.stl")).topology
    assert topology.face_component_count == 17
    assert topology.component_count == 1
    labels = topology.face_component_labels
    pieces_at_vertex = [len(set(labels[topology.star(i)].tolist())) for i in range(8642)]
    assert max(pieces_at_vertex) > 1  # some vertices are corners of several pieces
    assert topology.boundary_edges.shape[0] == 1296 and topology.nonmanifold_edges.size == 0
    # pieces meeting only at a vertex give it several fans: not manifold (issue 15)
    assert not topology.is_manifold and topology.nonmanifold_vertices.any()


def test_closed_genus(device):
    # Euler characteristic 2 - 2g on closed surfaces: sphere 0, 3-torus 3
    for name, genus in [("sphere.off", 0), ("3torus.off", 3)]:
        mesh = load_mesh(PROJECT_DATA / name)
        topology = build_topology(mesh.faces, mesh.vertex_count, device=device)
        assert topology.is_closed
        assert topology.euler_characteristic == 2 - 2 * genus


def test_empty_and_invalid_faces():
    topology = build_topology(np.zeros((0, 3), dtype=np.int32), 4)
    assert topology.edge_count == 0 and topology.component_count == 4
    assert topology.star_offsets.tolist() == [0] * 5
    with pytest.raises(MeshError, match=r"face 1 has vertex index out of range \[0, 3\)"):
        build_topology([[0, 1, 2], [0, 1, 3]], 3)
    with pytest.raises(MeshError, match=r"face 0 has vertex index out of range"):
        build_topology([[0, -1, 2]], 3)
    with pytest.raises(MeshError, match=r"shape \(F, 3\)"):
        build_topology([[0, 1]], 3)
    with pytest.raises(MeshError, match=r"must be integers"):
        build_topology([[0.0, 1.0, 2.0]], 3)


def test_arrays_are_read_only_and_owned(rng):
    faces = random_faces(rng, 10, 20).astype(np.int32)
    topology = build_topology(faces, 10)
    faces[:] = 0  # the caller's array may change: the topology keeps its own copy
    assert topology.faces.max() > 0
    with pytest.raises(ValueError):
        topology.star_faces[0] = 1


def test_sort_kernel_against_numpy(rng):
    # the 1-star sort (needed where faces are scattered by many threads) on short and long rows
    sizes = [0, 1, 2, 5, 31, 32, 33, 100, 7]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int32)
    values = rng.integers(-50, 50, size=int(offsets[-1])).astype(np.int32)
    out = wp.array(values, dtype=wp.int32, device="cpu")
    launch_elements(kt.sort_vertex_faces_kernel, len(sizes),
                    inputs=[wp.array(offsets, dtype=wp.int32, device="cpu")], outputs=[out],
                    device="cpu")
    expected = np.concatenate([np.sort(values[a:b]) for a, b in zip(offsets[:-1], offsets[1:])])
    assert np.array_equal(out.numpy(), expected)


def test_csr_from_pairs_keeps_input_order():
    offsets, values = csr_from_pairs(np.array([2, 0, 2, 1, 0]), np.array([9, 8, 7, 6, 5]), 4)
    assert offsets.tolist() == [0, 2, 3, 5, 5]
    assert values.tolist() == [8, 5, 6, 9, 7]


# -- the lab's queries --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pig():
    return load_mesh(PROJECT_DATA / "pig.off")


def test_queries_against_reference(pig, rng):
    topology = pig.topology
    ref = Reference(pig.faces, pig.vertex_count)
    for i in range(pig.vertex_count):
        assert face_count_around_vertex(topology, i) == len(ref.star[i])
    for _ in range(3000):
        i, j = (int(x) for x in rng.integers(0, pig.vertex_count, 2))
        face = int(rng.integers(0, pig.face_count))
        assert is_vertex_in_face(topology, i, face) == (i in ref.faces[face])
        assert is_vertex_in_face(pig.faces, i, face) == (i in ref.faces[face])
        expected = any(i in f and j in f for f in ref.faces)
        assert share_a_face(topology, i, j) == expected
    for i in range(0, pig.vertex_count, 7):  # every neighbour shares a face
        for j in ref.ring[i]:
            assert share_a_face(topology, i, j) and share_a_face(topology, j, i)


def test_query_index_errors(pig):
    topology = pig.topology
    for call in (lambda: face_count_around_vertex(topology, 468),
                 lambda: face_count_around_vertex(topology, -1),
                 lambda: share_a_face(topology, 0, 500),
                 lambda: is_vertex_in_face(topology, 0, 891),
                 lambda: topology.star(-1)):
        with pytest.raises(MeshIndexError):
            call()
    assert issubclass(MeshIndexError, IndexError) and issubclass(MeshIndexError, MeshError)


def test_add_face_to_star(pig):
    topology = pig.topology
    ref = Reference(pig.faces, pig.vertex_count)
    offsets, faces = add_face_to_star(topology.star_offsets, topology.star_faces, 5, 700)
    ref.star[5].add(700)
    for i in range(pig.vertex_count):
        assert faces[offsets[i] : offsets[i + 1]].tolist() == sorted(ref.star[i])
    again = add_face_to_star(offsets, faces, 5, 700)  # already there: unchanged
    assert again[0] is offsets and again[1] is faces
    assert topology.star(5).tolist() != sorted(ref.star[5])  # the input was not modified
    with pytest.raises(MeshIndexError):
        add_face_to_star(offsets, faces, 468, 0)
    with pytest.raises(MeshIndexError):
        add_face_to_star(offsets, faces, 0, -3)
    # the same insert on the 1-ring (a new neighbour)
    ring_offsets, ring = insert_into_csr(topology.ring_offsets, topology.ring_vertices, 0, 467)
    assert ring[ring_offsets[0] : ring_offsets[1]].tolist() == sorted(ref.ring[0] | {467})


def reference_after_removal(points, faces, removed):
    """Brute force: drop vertices and their faces with loops, renumber the rest."""
    removed = set(int(x) for x in removed)
    kept = [i for i in range(len(points)) if i not in removed]
    new = {old: k for k, old in enumerate(kept)}
    new_faces = [[new[x] for x in f] for f in faces.tolist() if not removed & set(f)]
    return points[kept], np.array(new_faces, dtype=np.int64).reshape(-1, 3), len(kept)


def check_removal(points, faces, removed):
    topology = build_topology(faces, len(points))
    kept_points, kept_faces, kept_count = reference_after_removal(points, faces, removed)
    new_points, new_faces, vertex_map = remove_vertices(points, faces, removed)
    assert np.array_equal(new_points, kept_points)
    assert np.array_equal(new_faces, kept_faces)
    updated, vertex_map2, face_map = remove_vertices_from_topology(topology, removed)
    assert np.array_equal(vertex_map, vertex_map2)
    assert np.array_equal(updated.faces, kept_faces)
    kept_face_rows = [j for j, f in enumerate(faces.tolist()) if not set(f) & set(removed)]
    assert np.flatnonzero(face_map >= 0).tolist() == kept_face_rows
    assert np.array_equal(face_map[kept_face_rows], np.arange(len(kept_face_rows)))
    assert_matches(updated, Reference(kept_faces, kept_count))


def test_remove_three_consecutive_vertices(pig):
    # the lab's question 6: delete vertices 100, 101, 102 and update the structure
    check_removal(np.array(pig.points), np.array(pig.faces), [100, 101, 102])
    updated, vertex_map, _ = remove_vertices_from_topology(pig.topology, [100, 101, 102])
    assert updated.vertex_count == 465
    assert vertex_map[99] == 99 and vertex_map[103] == 100 and (vertex_map[100:103] == -1).all()


@pytest.mark.parametrize("seed", range(5))
def test_remove_random_vertices(seed):
    rng = np.random.default_rng(100 + seed)
    v = int(rng.integers(3, 30))
    faces = random_faces(rng, v, int(rng.integers(1, 60)))
    points = rng.normal(size=(v, 3))
    removed = rng.choice(v, size=int(rng.integers(0, v)), replace=False)
    check_removal(points, faces, np.concatenate([removed, removed[:2]]))  # repeats allowed


def test_remove_vertices_errors(pig):
    with pytest.raises(MeshIndexError, match=r"cannot remove vertex 468"):
        remove_vertices(pig.points, pig.faces, [3, 468])
    with pytest.raises(MeshIndexError, match=r"cannot remove vertex -1"):
        remove_vertices_from_topology(pig.topology, [-1])
