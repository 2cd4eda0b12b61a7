"""Device code of the rigid, coordinate-dependent and influence-sphere deformers.

Every kernel here is per vertex: thread ``i`` reads ``points_in[i]`` (and per-vertex inputs at
``i``) and writes only ``points_out[i]``. Rotation axes arrive normalized from the host; angles
are radians, lengths metres. Matrices are column-vector 4×4 (``p' = M [p, 1]``).
"""

import warp as wp

#: Influence modes of :func:`blend_sphere_point` (the host uses the same numbers).
SPHERE_RIGID = wp.constant(0)
SPHERE_MATRIX_BLEND = wp.constant(1)
SPHERE_ROTATION_BLEND = wp.constant(2)


@wp.func
def rotate_about_axis(p: wp.vec3, axis: wp.vec3, pivot: wp.vec3, angle: float) -> wp.vec3:
    """``p`` rotated by ``angle`` about the line through ``pivot`` along the unit ``axis``."""
    v = p - pivot
    c = wp.cos(angle)
    s = wp.sin(angle)
    return pivot + v * c + wp.cross(axis, v) * s + axis * (wp.dot(axis, v) * (1.0 - c))


@wp.func
def blend_sphere_point(
    x_rest: wp.vec3,
    p: wp.vec3,
    center: wp.vec3,
    radius: float,
    beta: float,
    mode: int,
    matrix: wp.mat44,
    axis: wp.vec3,
    pivot: wp.vec3,
    angle: float,
) -> wp.vec3:
    """Apply one influence sphere's blended transform to ``p``; membership uses ``x_rest``.

    ``d = |x_rest − center|``. Outside (``d > radius``) ``p`` is returned unchanged. Inside:
    rigid mode applies ``matrix``; otherwise ``f = 1 − (d / radius)^beta`` and the matrix blend
    returns ``p + f (matrix p − p)`` while the rotation blend rotates ``p`` by ``f · angle``
    about ``axis`` through ``pivot`` (``matrix`` is that rotation by ``angle``).
    """
    d = wp.length(x_rest - center)
    if d > radius:
        return p
    if mode == SPHERE_RIGID:
        return wp.transform_point(matrix, p)
    f = 1.0 - wp.pow(d / radius, beta)
    if f <= 0.0:
        return p
    if mode == SPHERE_MATRIX_BLEND:
        q = wp.transform_point(matrix, p)
        return p + (q - p) * f
    return rotate_about_axis(p, axis, pivot, f * angle)


@wp.kernel
def transform_points_kernel(
    element_offset: int,
    points_in: wp.array(dtype=wp.vec3),
    matrix: wp.mat44,
    points_out: wp.array(dtype=wp.vec3),
):
    """One vertex: ``points_out[i] = matrix · [points_in[i], 1]``."""
    i = element_offset + wp.tid()
    points_out[i] = wp.transform_point(matrix, points_in[i])


@wp.kernel
def rotate_points_kernel(
    element_offset: int,
    points_in: wp.array(dtype=wp.vec3),
    angles: wp.array(dtype=float),
    axis: wp.vec3,
    pivot: wp.vec3,
    points_out: wp.array(dtype=wp.vec3),
):
    """One vertex: rotate ``points_in[i]`` by ``angles[i]`` about ``axis`` through ``pivot``."""
    i = element_offset + wp.tid()
    points_out[i] = rotate_about_axis(points_in[i], axis, pivot, angles[i])


@wp.kernel
def twist_points_kernel(
    element_offset: int,
    points_in: wp.array(dtype=wp.vec3),
    axis: wp.vec3,
    center: wp.vec3,
    rate: float,
    limited: int,
    coord_min: float,
    coord_max: float,
    points_out: wp.array(dtype=wp.vec3),
):
    """One vertex: rotate about ``axis`` through ``center`` by ``rate · s``.

    ``s = (p − center) · axis``, clamped to ``[coord_min, coord_max]`` when ``limited`` is 1.
    """
    i = element_offset + wp.tid()
    p = points_in[i]
    s = wp.dot(p - center, axis)
    if limited != 0:
        s = wp.clamp(s, coord_min, coord_max)
    points_out[i] = rotate_about_axis(p, axis, center, rate * s)


@wp.kernel
def bend_points_kernel(
    element_offset: int,
    points_in: wp.array(dtype=wp.vec3),
    origin: wp.vec3,
    along: wp.vec3,
    toward: wp.vec3,
    axis: wp.vec3,
    curvature: float,
    length: float,
    points_out: wp.array(dtype=wp.vec3),
):
    """One vertex: bend the slab ``0 < s ≤ length`` onto an arc, carry ``s > length`` rigidly.

    ``s = (p − origin) · along`` (``along``, ``toward``, ``axis`` orthonormal, ``toward =
    axis × along``). With ``s_c = clamp(s, 0, length)`` and ``φ = curvature · s_c`` the image is
    ``origin + Rot(axis, φ)(p − origin − s_c along) + sin(φ)/κ · along + (1 − cos φ)/κ · toward``:
    the start plane's points are rotated about the line of curvature centres
    ``origin + toward / κ``. ``s ≤ 0`` is returned unchanged.
    """
    i = element_offset + wp.tid()
    p = points_in[i]
    d = p - origin
    s = wp.dot(d, along)
    if s <= 0.0:
        points_out[i] = p
        return
    sc = wp.min(s, length)
    phi = curvature * sc
    q = rotate_about_axis(d - along * sc, axis, wp.vec3(0.0, 0.0, 0.0), phi)
    # sin(φ)/κ and (1 − cos φ)/κ written as s_c·sin(φ)/φ and s_c·(1 − cos φ)/φ (stable as κ → 0)
    sin_term = sc
    cos_term = 0.0
    if wp.abs(phi) < 1.0e-3:
        phi2 = phi * phi
        sin_term = sc * (1.0 - phi2 / 6.0)
        cos_term = sc * phi * (0.5 - phi2 / 24.0)
    else:
        sin_term = sc * wp.sin(phi) / phi
        cos_term = sc * (1.0 - wp.cos(phi)) / phi
    points_out[i] = origin + q + along * sin_term + toward * cos_term


@wp.kernel
def blend_sphere_points_kernel(
    element_offset: int,
    points_in: wp.array(dtype=wp.vec3),
    center: wp.vec3,
    radius: float,
    beta: float,
    mode: int,
    matrix: wp.mat44,
    axis: wp.vec3,
    pivot: wp.vec3,
    angle: float,
    points_out: wp.array(dtype=wp.vec3),
):
    """One vertex: one influence sphere (see :func:`blend_sphere_point`)."""
    i = element_offset + wp.tid()
    x = points_in[i]
    points_out[i] = blend_sphere_point(
        x, x, center, radius, beta, mode, matrix, axis, pivot, angle
    )


@wp.kernel
def blend_sphere_hierarchy_kernel(
    element_offset: int,
    points_in: wp.array(dtype=wp.vec3),
    order: wp.array(dtype=int),
    centers: wp.array(dtype=wp.vec3),
    radii: wp.array(dtype=float),
    betas: wp.array(dtype=float),
    modes: wp.array(dtype=int),
    matrices: wp.array(dtype=wp.mat44),
    axes: wp.array(dtype=wp.vec3),
    pivots: wp.array(dtype=wp.vec3),
    angles: wp.array(dtype=float),
    points_out: wp.array(dtype=wp.vec3),
):
    """One vertex: apply the levels ``order[0], order[1], …`` in turn to ``x``.

    ``order`` is the host's post-order walk of the level tree (every level after all of its
    descendants), so ``y = … B_parent(x) · B_child(x) · x``: a child acts first and its
    ancestors carry the result. Every level's membership and falloff use the input point ``x``.
    """
    i = element_offset + wp.tid()
    x = points_in[i]
    p = x
    for k in range(order.shape[0]):
        j = order[k]
        p = blend_sphere_point(
            x, p, centers[j], radii[j], betas[j], modes[j], matrices[j], axes[j], pivots[j],
            angles[j],
        )
    points_out[i] = p
