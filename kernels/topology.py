"""Building CSR adjacency: the vertex → face 1-star and the vertex → vertex 1-ring.

The build runs in five launches (the host does the two prefix sums in between):

1. :func:`count_vertex_faces_kernel` counts the distinct faces of each vertex (integer atomics);
2. :func:`scatter_vertex_faces_kernel` drops each face into its corners' rows (integer atomics,
   so the order inside a row depends on scheduling);
3. :func:`sort_vertex_faces_kernel` sorts every row, which makes the 1-star independent of that
   order (needed only on a GPU: on the CPU rows are filled in increasing face order);
4. :func:`count_vertex_neighbors_kernel` lists, for each vertex, the other corners of its faces,
   sorts them and counts the distinct ones;
5. :func:`write_vertex_neighbors_kernel` writes the 1-ring, the edges and their face counts.

Kernels 1 and 2 use integer atomics: on the CPU device each launch must run on one thread
(Warp's CPU atomics are not thread-safe). The host wrapper gives each CPU thread its own range
of faces and its own counters, so rows come out in increasing face order there. Every other
kernel writes only its own vertex's rows, and the result is the same on every device and every
run.

Faces are passed flat, ``faces[3 * f + k]`` is corner ``k`` of face ``f``. A face with a repeated
corner is counted once per distinct corner, and two equal corners give one neighbour.
"""

import warp as wp

from .indexing import NON_NEGATIVE

wp.set_module_options({"enable_backward": False})

#: Six int32 values: the neighbours of a vertex of the usual valence, sorted in registers.
vec6i = wp.types.vector(length=6, dtype=wp.int32)


#: Rows up to this length are insertion-sorted; longer ones are heap-sorted.
INSERTION_SORT_MAX = wp.constant(32)


@wp.func
def sift_down_range(values: wp.array(dtype=wp.int32), start: int, root: int, count: int):
    """Restore the max-heap ``values[start : start + count]`` below position ``root``."""
    r = int(root)
    child = int(2 * r + 1)
    while child < count:
        c = int(child)
        if c + 1 < count:
            if values[start + c + 1] > values[start + c]:
                c = c + 1
        if values[start + r] >= values[start + c]:
            child = count  # heap property holds: stop
        else:
            tmp = values[start + r]
            values[start + r] = values[start + c]
            values[start + c] = tmp
            r = c
            child = 2 * r + 1


@wp.func
def sort_range(values: wp.array(dtype=wp.int32), start: int, end: int):
    """Sort ``values[start:end]`` increasingly in place (insertion sort, heapsort if long)."""
    count = end - start
    if count <= INSERTION_SORT_MAX:
        for i in range(start + 1, end):
            x = values[i]
            j = int(i)
            moving = bool(True)  # noqa: UP018 (a dynamic Warp variable)
            while moving:
                if j > start:
                    if values[j - 1] > x:
                        values[j] = values[j - 1]
                        j = j - 1
                    else:
                        moving = False
                else:
                    moving = False
            values[j] = x
    else:
        root = int(count // 2 - 1)
        while root >= 0:
            sift_down_range(values, start, root, count)
            root = root - 1
        last = int(count - 1)
        while last > 0:
            tmp = values[start]
            values[start] = values[start + last]
            values[start + last] = tmp
            sift_down_range(values, start, 0, last)
            last = last - 1


@wp.kernel
def count_vertex_faces_kernel(
    element_offset: int,
    faces: wp.array(dtype=wp.int32),
    face_base: int,
    counts_out: wp.array(dtype=wp.int32),
):
    """One thread per face ``face_base + i``: add 1 to the count of each distinct corner."""
    f = (face_base + element_offset + wp.tid()) & NON_NEGATIVE
    a = faces[3 * f] & NON_NEGATIVE  # each corner read once: the atomics could alias faces
    b = faces[3 * f + 1] & NON_NEGATIVE
    c = faces[3 * f + 2] & NON_NEGATIVE
    wp.atomic_add(counts_out, a, 1)
    if b != a:
        wp.atomic_add(counts_out, b, 1)
    if c != a and c != b:
        wp.atomic_add(counts_out, c, 1)


@wp.kernel
def scatter_vertex_faces_kernel(
    element_offset: int,
    faces: wp.array(dtype=wp.int32),
    face_base: int,
    cursor_out: wp.array(dtype=wp.int32),
    star_faces_out: wp.array(dtype=wp.int32),
):
    """One thread per face ``face_base + i``: append it to the rows of its distinct corners.

    ``cursor_out[v]`` starts where the face's rows receive faces and moves past each one.
    """
    f = (face_base + element_offset + wp.tid()) & NON_NEGATIVE
    a = faces[3 * f] & NON_NEGATIVE  # corners in order, each distinct one once
    b = faces[3 * f + 1] & NON_NEGATIVE
    c = faces[3 * f + 2] & NON_NEGATIVE
    star_faces_out[wp.atomic_add(cursor_out, a, 1) & NON_NEGATIVE] = f
    if b != a:
        star_faces_out[wp.atomic_add(cursor_out, b, 1) & NON_NEGATIVE] = f
    if c != a and c != b:
        star_faces_out[wp.atomic_add(cursor_out, c, 1) & NON_NEGATIVE] = f


@wp.kernel
def sort_vertex_faces_kernel(
    element_offset: int,
    star_offsets: wp.array(dtype=wp.int32),
    star_faces_out: wp.array(dtype=wp.int32),
):
    """One thread per vertex: sort the vertex's 1-star row in place."""
    v = element_offset + wp.tid()
    sort_range(star_faces_out, star_offsets[v], star_offsets[v + 1])


@wp.func
def corners_around_fast(faces: wp.array(dtype=wp.int32), f: int, v: int) -> wp.vec3i:
    """``(after, before, degenerate)`` like :func:`corners_around`, branch-free.

    Without the degenerate case: where the face repeats a corner, ``degenerate`` is 1 and
    ``after``, ``before`` are meaningless (the caller then takes :func:`corners_around`'s way).
    Which corner ``v`` is cannot be predicted; no branch depends on it.
    """
    a = faces[(3 * f) & NON_NEGATIVE]
    b = faces[(3 * f + 1) & NON_NEGATIVE]
    c = faces[(3 * f + 2) & NON_NEGATIVE]
    after = wp.where(a == v, b, wp.where(b == v, c, a))
    before = wp.where(a == v, c, wp.where(b == v, a, b))
    degenerate = wp.where((a == b) or (b == c) or (a == c), 1, 0)
    return wp.vec3i(after, before, degenerate)


@wp.func
def corners_around(faces: wp.array(dtype=wp.int32), f: int, v: int) -> wp.vec3i:
    """``(after, before, degenerate)``: the corners following and preceding ``v`` in face ``f``.

    For a degenerate face (a repeated corner) ``degenerate`` is 1, ``after`` and ``before``
    are its distinct corners other than ``v`` and ``before`` is −1 (at most one is left;
    ``after`` is −1 too when all three corners are ``v``). The usual case is
    :func:`corners_around_fast`'s, branch-free: which corner ``v`` is cannot be predicted, and
    mispredicted branches dominated this function.
    """
    around = corners_around_fast(faces, f, v)
    if around[2] == 0:
        return around
    after = wp.int32(-1)
    before = wp.int32(-1)
    for k in range(3):
        u = faces[(3 * f + k) & NON_NEGATIVE]
        if u != v:
            if after < 0:
                after = u
            elif u != after:
                before = u
    return wp.vec3i(after, before, 1)


@wp.func
def sort6(x: vec6i) -> vec6i:
    """The six values sorted increasingly (a 12-comparator sorting network, branch-free)."""
    a0 = x[0]
    a1 = x[1]
    a2 = x[2]
    a3 = x[3]
    a4 = x[4]
    a5 = x[5]
    t = wp.min(a1, a2)
    a2 = wp.max(a1, a2)
    a1 = t
    t = wp.min(a4, a5)
    a5 = wp.max(a4, a5)
    a4 = t
    t = wp.min(a0, a2)
    a2 = wp.max(a0, a2)
    a0 = t
    t = wp.min(a3, a5)
    a5 = wp.max(a3, a5)
    a3 = t
    t = wp.min(a0, a1)
    a1 = wp.max(a0, a1)
    a0 = t
    t = wp.min(a3, a4)
    a4 = wp.max(a3, a4)
    a3 = t
    t = wp.min(a1, a4)
    a4 = wp.max(a1, a4)
    a1 = t
    t = wp.min(a0, a3)
    a3 = wp.max(a0, a3)
    a0 = t
    t = wp.min(a2, a5)
    a5 = wp.max(a2, a5)
    a2 = t
    t = wp.min(a1, a3)
    a3 = wp.max(a1, a3)
    a1 = t
    t = wp.min(a2, a4)
    a4 = wp.max(a2, a4)
    a2 = t
    t = wp.min(a2, a3)
    a3 = wp.max(a2, a3)
    a2 = t
    return vec6i(a0, a1, a2, a3, a4, a5)


@wp.func
def sorted_run_is_set(values: wp.array(dtype=wp.int32), start: int, count: int) -> bool:
    """Whether sorted ``values[start : start + count]`` has no repeat and equals what follows."""
    same = bool(True)  # noqa: UP018 (a dynamic Warp variable)
    for s in range(start, start + count):
        if values[s] != values[s + count]:
            same = False
        if s > start:
            if values[s] == values[s - 1]:
                same = False
    return same


@wp.func
def count_vertex_neighbors_general(
    faces: wp.array(dtype=wp.int32),
    star_faces: wp.array(dtype=wp.int32),
    v: int,
    lo: int,
    d: int,
    candidates_out: wp.array(dtype=wp.int32),
    ring_counts_out: wp.array(dtype=wp.int32),
    upper_counts_out: wp.array(dtype=wp.int32),
):
    """:func:`count_vertex_neighbors_kernel` for a vertex of any valence: the row in memory."""
    start = 2 * lo
    general = bool(False)  # noqa: UP018 (a dynamic Warp variable)
    for i in range(d):
        around = corners_around(faces, star_faces[lo + i] & NON_NEGATIVE, v)
        candidates_out[start + i] = around[0]
        candidates_out[start + d + i] = around[1]
        if around[2] != 0:
            general = True
    fast = bool(False)  # noqa: UP018 (a dynamic Warp variable)
    if not general:
        sort_range(candidates_out, start, start + d)
        sort_range(candidates_out, start + d, start + 2 * d)
        fast = sorted_run_is_set(candidates_out, start, d)
    if fast:
        upper = int(0)  # noqa: UP018 (a dynamic Warp variable)
        i = int(d - 1)
        while i >= 0:  # each neighbour twice, in place from the end
            u = candidates_out[start + i]
            if u > v:
                upper = upper + 1
            candidates_out[start + 2 * i] = u
            candidates_out[start + 2 * i + 1] = u
            i = i - 1
        ring_counts_out[v] = d
        upper_counts_out[v] = upper
    else:
        end = start + 2 * d
        sort_range(candidates_out, start, end)
        distinct = int(0)  # noqa: UP018 (a dynamic Warp variable)
        upper = int(0)  # noqa: UP018 (a dynamic Warp variable)
        previous = int(-1)  # noqa: UP018 (a dynamic Warp variable)
        for s in range(start, end):
            u = candidates_out[s]
            if u >= 0 and u != previous:
                distinct = distinct + 1
                if u > v:
                    upper = upper + 1
            previous = u
        ring_counts_out[v] = distinct
        upper_counts_out[v] = upper


@wp.kernel
def count_vertex_neighbors_kernel(
    element_offset: int,
    faces: wp.array(dtype=wp.int32),
    star_offsets: wp.array(dtype=wp.int32),
    star_faces: wp.array(dtype=wp.int32),
    candidates_out: wp.array(dtype=wp.int32),
    ring_counts_out: wp.array(dtype=wp.int32),
    upper_counts_out: wp.array(dtype=wp.int32),
):
    """One thread per vertex: sorted other corners of its faces, and how many are distinct.

    The ``2d`` candidates of vertex ``v`` (``d`` faces) fill ``candidates_out[2 *
    star_offsets[v] : 2 * star_offsets[v + 1]]``, sorted, ``-1`` standing for a missing corner
    of a degenerate face; ``ring_counts_out[v]`` is the number of distinct neighbours and
    ``upper_counts_out[v]`` the number of those greater than ``v``.

    Fast path (a vertex inside an oriented manifold): the corners after ``v`` in its faces
    (first half of the row) and those before it (second half) are each sorted; when they are
    the same set, that set is the 1-ring and the row becomes each value twice. Otherwise the
    whole row is sorted.
    """
    v = (element_offset + wp.tid()) & NON_NEGATIVE
    lo = star_offsets[v] & NON_NEGATIVE
    d = (star_offsets[v + 1] & NON_NEGATIVE) - lo
    start = 2 * lo
    if d == 6:  # the usual valence: sort in registers
        after = vec6i()
        before = vec6i()
        degenerate = int(0)  # noqa: UP018 (a dynamic Warp variable)
        for i in range(6):
            around = corners_around_fast(faces, star_faces[lo + i] & NON_NEGATIVE, v)
            after[i] = around[0]
            before[i] = around[1]
            degenerate = degenerate + around[2]
        if degenerate == 0:
            after = sort6(after)
            before = sort6(before)
            same = bool(True)  # noqa: UP018 (a dynamic Warp variable)
            upper = int(0)  # noqa: UP018 (a dynamic Warp variable)
            for i in range(6):
                if after[i] != before[i]:
                    same = False
                if i > 0:
                    if after[i] == after[i - 1]:
                        same = False
                if after[i] > v:
                    upper = upper + 1
            if same:  # each neighbour twice, already in order
                for i in range(6):
                    candidates_out[start + 2 * i] = after[i]
                    candidates_out[start + 2 * i + 1] = after[i]
                ring_counts_out[v] = 6
                upper_counts_out[v] = upper
                return
    count_vertex_neighbors_general(faces, star_faces, v, lo, d, candidates_out, ring_counts_out,
                                   upper_counts_out)


@wp.kernel
def write_vertex_neighbors_kernel(
    element_offset: int,
    star_offsets: wp.array(dtype=wp.int32),
    candidates: wp.array(dtype=wp.int32),
    ring_offsets: wp.array(dtype=wp.int32),
    edge_offsets: wp.array(dtype=wp.int32),
    ring_vertices_out: wp.array(dtype=wp.int32),
    edges_out: wp.array(dtype=wp.int32),
    edge_face_counts_out: wp.array(dtype=wp.int32),
):
    """One thread per vertex: write its 1-ring and the edges ``(v, u)``, ``u > v``, it owns.

    ``edges_out[2 * e]``, ``edges_out[2 * e + 1]`` are the ends of edge ``e`` and
    ``edge_face_counts_out[e]`` the number of faces that use it (how often ``u`` is a candidate).
    """
    v = (element_offset + wp.tid()) & NON_NEGATIVE
    r = int(ring_offsets[v] & NON_NEGATIVE)
    e = int(edge_offsets[v] & NON_NEGATIVE)
    end = 2 * (star_offsets[v + 1] & NON_NEGATIVE)
    s = int(2 * (star_offsets[v] & NON_NEGATIVE))
    while s < end:
        u = candidates[s]
        run = int(s + 1)
        while run < end:
            if candidates[run] == u:
                run = run + 1
            else:
                break
        if u >= 0:
            ring_vertices_out[r] = u
            r = r + 1
            if u > v:
                edges_out[2 * e] = v
                edges_out[2 * e + 1] = u
                edge_face_counts_out[e] = run - s
                e = e + 1
        s = run
