"""Automatic skinning weights from distances between vertices and bone segments.

A bone is a segment from a joint to one of its children (a leaf joint is a point, or a short
segment continuing its parent bone). A joint owns every segment that starts at it; its distance
to a vertex is the smallest distance to those segments.
"""

import warp as wp

#: Most influences per vertex the weight kernel can keep.
MAX_INFLUENCES = 8

FALLOFF_INVERSE_POWER = 0
FALLOFF_COMPACT = 1

vec8f = wp.types.vector(length=MAX_INFLUENCES, dtype=wp.float32)
vec8i = wp.types.vector(length=MAX_INFLUENCES, dtype=wp.int32)


@wp.func
def closest_point_on_segment(p: wp.vec3, a: wp.vec3, b: wp.vec3) -> wp.vec3:
    """The point of the segment ``[a, b]`` nearest to ``p`` (``a`` when ``a == b``)."""
    ab = b - a
    length_sq = wp.dot(ab, ab)
    s = wp.float32(0.0)
    if length_sq > 0.0:
        s = wp.clamp(wp.dot(p - a, ab) / length_sq, 0.0, 1.0)
    return a + s * ab


@wp.func
def distance_to_segment(p: wp.vec3, a: wp.vec3, b: wp.vec3) -> float:
    """Euclidean distance from ``p`` to the segment ``[a, b]`` (a point when ``a == b``)."""
    return wp.length(p - closest_point_on_segment(p, a, b))


@wp.func
def distance_to_joint_bones(
    p: wp.vec3,
    joint: int,
    joint_segment_offsets: wp.array(dtype=wp.int32),
    segment_start: wp.array(dtype=wp.vec3),
    segment_end: wp.array(dtype=wp.vec3),
) -> float:
    """Smallest distance from ``p`` to the segments of ``joint`` (a large value if it has none)."""
    d = wp.float32(1.0e30)
    for s in range(joint_segment_offsets[joint], joint_segment_offsets[joint + 1]):
        d = wp.min(d, distance_to_segment(p, segment_start[s], segment_end[s]))
    return d


@wp.func
def falloff_weight(
    d: float, d_min: float, radius: float, falloff: int, power: float, epsilon: float
) -> float:
    """Raw weight of a bone at distance ``d`` (``d_min``: the vertex's nearest bone distance).

    Inverse power: ``((d_min + ε) / (d + ε))^p``, i.e. the normalized distance ``d / d_min``
    raised to ``−p`` (1 for the nearest bone), zero beyond ``radius``.
    Compact: ``(1 − (d / radius)²)³`` inside ``radius``, zero outside (C² at the border).
    """
    if d > radius:
        return 0.0
    if falloff == FALLOFF_COMPACT:
        x = d / radius
        u = 1.0 - x * x
        return u * u * u
    return wp.pow((d_min + epsilon) / (d + epsilon), power)


@wp.kernel
def compute_bone_weights_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    joint_segment_offsets: wp.array(dtype=wp.int32),
    segment_start: wp.array(dtype=wp.vec3),
    segment_end: wp.array(dtype=wp.vec3),
    joint_radius: wp.array(dtype=wp.float32),
    falloff: int,
    power: float,
    epsilon: float,
    influence_count: int,
    joint_indices_out: wp.array2d(dtype=wp.int32),
    joint_weights_out: wp.array2d(dtype=wp.float32),
):
    """One thread per vertex: weigh every joint, keep the ``K`` largest, normalize to sum 1.

    The ``K`` best are kept sorted (largest first, the lower joint index first on ties) in
    registers while the joints are visited. A vertex no bone reaches gets its nearest joint
    with weight 1. Unused slots hold the first joint with weight 0.

    Args:
        element_offset: First vertex of this launch.
        points: ``(V,)`` vertex positions in bind pose (metres).
        joint_segment_offsets: ``(J + 1,)`` CSR offsets of each joint's segments.
        segment_start: ``(S,)`` segment start points (metres).
        segment_end: ``(S,)`` segment end points (metres).
        joint_radius: ``(J,)`` influence radius of each joint's bones (metres; 1e30 for none).
        falloff: ``FALLOFF_INVERSE_POWER`` or ``FALLOFF_COMPACT``.
        power: Exponent ``p`` of the inverse-power falloff.
        epsilon: Distance added to avoid dividing by zero on a bone (metres).
        influence_count: ``K``, 1 to ``MAX_INFLUENCES``.
        joint_indices_out: ``(V, K)`` joint index of each influence.
        joint_weights_out: ``(V, K)`` weight of each influence.
    """
    i = element_offset + wp.tid()
    p = points[i]
    joint_count = joint_radius.shape[0]
    k_count = influence_count

    d_min = wp.float32(1.0e30)
    nearest = wp.int32(0)
    for j in range(joint_count):
        d = distance_to_joint_bones(p, j, joint_segment_offsets, segment_start, segment_end)
        if d < d_min:
            d_min = d
            nearest = j

    best_w = vec8f()
    best_j = vec8i()
    for j in range(joint_count):
        if joint_segment_offsets[j + 1] > joint_segment_offsets[j]:
            d = distance_to_joint_bones(p, j, joint_segment_offsets, segment_start, segment_end)
            w = falloff_weight(d, d_min, joint_radius[j], falloff, power, epsilon)
            if w > best_w[k_count - 1]:
                k = k_count - 1
                while k > 0 and best_w[k - 1] < w:
                    best_w[k] = best_w[k - 1]
                    best_j[k] = best_j[k - 1]
                    k -= 1
                best_w[k] = w
                best_j[k] = j

    total = wp.float32(0.0)
    for k in range(k_count):
        total += best_w[k]
    if total <= 0.0:
        best_w = vec8f()
        best_w[0] = 1.0
        best_j[0] = nearest
        total = 1.0
    for k in range(k_count):
        w = best_w[k] / total
        joint_weights_out[i, k] = w
        if w > 0.0:
            joint_indices_out[i, k] = best_j[k]
        else:
            joint_indices_out[i, k] = best_j[0]


@wp.kernel
def compute_bone_distances_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    joint_segment_offsets: wp.array(dtype=wp.int32),
    segment_start: wp.array(dtype=wp.vec3),
    segment_end: wp.array(dtype=wp.vec3),
    distances_out: wp.array2d(dtype=wp.float32),
):
    """One thread per vertex: distance to every joint's bones (dense, for inspection only).

    Args:
        element_offset: First vertex of this launch.
        points: ``(V,)`` vertex positions (metres).
        joint_segment_offsets: ``(J + 1,)`` CSR offsets of each joint's segments.
        segment_start: ``(S,)`` segment start points.
        segment_end: ``(S,)`` segment end points.
        distances_out: ``(V, J)`` distances in metres (1e30 for a joint without segments).
    """
    i = element_offset + wp.tid()
    p = points[i]
    for j in range(distances_out.shape[1]):
        distances_out[i, j] = distance_to_joint_bones(
            p, j, joint_segment_offsets, segment_start, segment_end
        )
