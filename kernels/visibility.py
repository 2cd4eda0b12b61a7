"""Which bones a vertex can see: segment-to-bone visibility over a ``wp.Mesh`` (its BVH).

A bone is a segment from a joint to one of its children (``kernels/weights.py``); a joint owns
one or more. Vertex ``i`` *sees* a segment when the straight segment from the vertex to its
closest point on the bone crosses no triangle of the mesh. The test casts one ray, its ends
pulled in by ``offset`` (metres) so that the faces around the vertex itself (which pass
through its start) and a surface touching the bone do not count as hits.

Per vertex the kernel keeps the nearest visible joint (the smallest distance over the joint's
visible segments) and every joint within a relative ``tie_tolerance`` of it (Baran & Popović
share the heat source between equidistant bones). Segments are tried nearest first, so a
vertex casts one ray when its nearest bone is visible (plus one per tie candidate), not one
per bone. With at most :data:`DISTANCE_CACHE` segments each vertex's distances are computed
once and kept in a local vector (the ordered scan then compares cached values; more segments
recompute them per step, same values): rays, not distances, are then the cost. A ray only needs
a yes/no answer, so it is an any-hit query (it stops at the first face it meets).
"""

import warp as wp

from .weights import closest_point_on_segment

#: Most joints sharing a vertex's nearest visible distance that are kept (ties).
MAX_TIES = 4

#: Distance stored for a vertex that sees no bone (metres).
NO_DISTANCE = wp.constant(1.0e30)

vec_ties_i = wp.types.vector(length=MAX_TIES, dtype=wp.int32)

#: Most segments whose distances a vertex keeps in a local vector (more are recomputed).
DISTANCE_CACHE = 64

vec_distances = wp.types.vector(length=DISTANCE_CACHE, dtype=wp.float32)


@wp.func
def segment_unobstructed(mesh_id: wp.uint64, p: wp.vec3, q: wp.vec3, offset: float) -> bool:
    """True when the segment ``p → q`` minus ``offset`` at both ends crosses no triangle.

    A segment no longer than ``2 · offset`` (a vertex on or next to the bone) is unobstructed.
    """
    d = wp.length(q - p)
    if d <= 2.0 * offset:
        return True
    direction = (q - p) / d
    return not wp.mesh_query_ray_anyhit(mesh_id, p + direction * offset, direction,
                                        d - 2.0 * offset)


@wp.func
def segment_distance(p: wp.vec3, a: wp.vec3, b: wp.vec3) -> float:
    """Distance from ``p`` to its closest point on segment ``[a, b]`` (the kernel's one formula)."""
    return wp.length(closest_point_on_segment(p, a, b) - p)


@wp.kernel
def find_visible_bones_kernel(
    element_offset: int,
    mesh_id: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    segment_joint: wp.array(dtype=wp.int32),
    segment_start: wp.array(dtype=wp.vec3),
    segment_end: wp.array(dtype=wp.vec3),
    offset: float,
    tie_tolerance: float,
    tie_absolute: float,
    nearest_distance_out: wp.array(dtype=wp.float32),
    nearest_joints_out: wp.array2d(dtype=wp.int32),
):
    """One thread per vertex: its nearest visible joint and the joints tied with it.

    Segments are visited in increasing distance (ties by index; each step finds the next one
    by a scan, so no buffer is needed) and a ray is cast for each until one is unobstructed:
    that distance ``d`` is the best. The scan goes on while segments lie within
    ``d · (1 + tie_tolerance) + tie_absolute``; each further visible segment of another joint
    is a tie. Ties are kept nearest first; past ``MAX_TIES`` they are dropped.

    Args:
        element_offset: First vertex of this launch.
        mesh_id: The ``wp.Mesh`` rays are cast against (the same surface, metres).
        points: ``(V,)`` vertex positions (metres).
        segment_joint: ``(S,)`` the joint owning each segment.
        segment_start: ``(S,)`` segment start points (metres).
        segment_end: ``(S,)`` segment end points (metres).
        offset: Distance each end of a visibility ray is pulled in (metres, > 0).
        tie_tolerance: Relative distance within which joints tie.
        tie_absolute: Absolute distance within which joints tie (metres).
        nearest_distance_out: ``(V,)`` distance to the nearest visible joint (metres), or
            ``NO_DISTANCE`` when no bone is visible.
        nearest_joints_out: ``(V, MAX_TIES)`` the nearest visible joint and its ties, -1 in
            unused slots (all -1 when no bone is visible).
    """
    i = element_offset + wp.tid()
    p = points[i]
    segment_count = segment_joint.shape[0]
    best = wp.float32(NO_DISTANCE)
    bound = wp.float32(NO_DISTANCE)
    count = wp.int32(0)
    tie_j = vec_ties_i()
    last_d = wp.float32(-1.0)
    last_s = wp.int32(-1)
    cached = segment_count <= DISTANCE_CACHE
    distances = vec_distances()
    if cached:
        for s in range(segment_count):
            distances[s] = segment_distance(p, segment_start[s], segment_end[s])
    for _step in range(segment_count):
        # the next segment in (distance, index) order after (last_d, last_s)
        next_d = wp.float32(NO_DISTANCE)
        next_s = wp.int32(-1)
        for s in range(segment_count):
            d = wp.float32(0.0)
            if cached:
                d = distances[s]
            else:
                d = segment_distance(p, segment_start[s], segment_end[s])
            later = d > last_d or (d == last_d and s > last_s)
            if later and (d < next_d or next_s < 0):
                next_d = d
                next_s = s
        if next_s < 0 or next_d > bound:
            break
        last_d = next_d
        last_s = next_s
        j = segment_joint[next_s]
        seen = wp.int32(0)
        for k in range(count):
            if tie_j[k] == j:
                seen = 1
        if seen == 0:
            q = closest_point_on_segment(p, segment_start[next_s], segment_end[next_s])
            if segment_unobstructed(mesh_id, p, q, offset):
                if count == 0:
                    best = next_d
                    bound = best * (1.0 + tie_tolerance) + tie_absolute
                if count < MAX_TIES:
                    tie_j[count] = j
                    count += 1
    nearest_distance_out[i] = best
    for k in range(MAX_TIES):
        if k < count:
            nearest_joints_out[i, k] = tie_j[k]
        else:
            nearest_joints_out[i, k] = -1
