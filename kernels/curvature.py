"""Discrete Gaussian and mean curvature per vertex (Meyer, Desbrun, Schröder, Barr 2003).

Each thread gathers over its vertex's 1-star: the angle sum, the mixed Voronoi area, the
cotangent Laplacian and an area-weighted normal. No atomics.
"""

import warp as wp

from .normals import corner_angle


@wp.func
def cotangent(p: wp.vec3, a: wp.vec3, b: wp.vec3) -> float:
    """Cotangent of the angle at ``p`` in triangle ``(p, a, b)`` (0 if degenerate)."""
    u = a - p
    v = b - p
    s = wp.length(wp.cross(u, v))
    if s > 0.0:
        return wp.dot(u, v) / s
    return 0.0


@wp.func
def mixed_area(p: wp.vec3, a: wp.vec3, b: wp.vec3) -> float:
    """Mixed Voronoi area of corner ``p`` of triangle ``(p, a, b)``.

    The Voronoi region inside the triangle when it is not obtuse; else half the triangle's
    area if the obtuse angle is at ``p`` and a quarter of it otherwise.
    """
    area = 0.5 * wp.length(wp.cross(a - p, b - p))
    if area <= 0.0:
        return 0.0
    obtuse_p = wp.dot(a - p, b - p) < 0.0
    obtuse_a = wp.dot(p - a, b - a) < 0.0
    obtuse_b = wp.dot(p - b, a - b) < 0.0
    if obtuse_p:
        return 0.5 * area
    if obtuse_a or obtuse_b:
        return 0.25 * area
    return 0.125 * (
        wp.length_sq(a - p) * cotangent(b, p, a) + wp.length_sq(b - p) * cotangent(a, b, p)
    )


@wp.kernel
def compute_vertex_curvature_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    faces: wp.array2d(dtype=wp.int32),
    star_offsets: wp.array(dtype=wp.int32),
    star_faces: wp.array(dtype=wp.int32),
    vertex_is_boundary: wp.array(dtype=wp.int32),
    gaussian_out: wp.array(dtype=wp.float32),
    mean_out: wp.array(dtype=wp.float32),
    area_out: wp.array(dtype=wp.float32),
    defect_out: wp.array(dtype=wp.float32),
):
    """One thread per vertex: angle defect, mixed area, K = defect / area and H.

    The defect is ``2π − Σθ`` inside and ``π − Σθ`` on a boundary. ``H`` is the component of
    the mean-curvature vector ``(1 / 4A) Σ_j (cot α_ij + cot β_ij)(x_i − x_j)`` along the
    area-weighted vertex normal: positive where the surface bends away from its normal
    (a sphere with outward normals has H = 1/r). A vertex in no face gets zeros.
    """
    i = element_offset + wp.tid()
    p = points[i]
    angle_sum = wp.float32(0.0)
    area = wp.float32(0.0)
    laplace = wp.vec3(0.0)
    normal = wp.vec3(0.0)
    for k in range(star_offsets[i], star_offsets[i + 1]):
        f = star_faces[k]
        # the two other corners (a, b) in the face's counter-clockwise order after i
        a = faces[f, 1]
        b = faces[f, 2]
        if faces[f, 1] == i:
            a = faces[f, 2]
            b = faces[f, 0]
        elif faces[f, 2] == i:
            a = faces[f, 0]
            b = faces[f, 1]
        pa = points[a]
        pb = points[b]
        angle_sum += corner_angle(p, pa, pb)
        area += mixed_area(p, pa, pb)
        # edge (i, a) is opposite corner b; edge (i, b) is opposite corner a
        laplace += cotangent(pb, p, pa) * (p - pa) + cotangent(pa, pb, p) * (p - pb)
        normal += wp.cross(pa - p, pb - p)
    count = star_offsets[i + 1] - star_offsets[i]
    defect = wp.float32(0.0)
    if count > 0:
        if vertex_is_boundary[i] != 0:
            defect = wp.pi - angle_sum
        else:
            defect = 2.0 * wp.pi - angle_sum
    gaussian = wp.float32(0.0)
    mean = wp.float32(0.0)
    if area > 0.0:
        gaussian = defect / area
        length = wp.length(normal)
        if length > 0.0:
            mean = wp.dot(laplace, normal / length) / (4.0 * area)
    gaussian_out[i] = gaussian
    mean_out[i] = mean
    area_out[i] = area
    defect_out[i] = defect
