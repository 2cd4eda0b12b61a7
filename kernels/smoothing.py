"""Laplacian smoothing: edge weights, one explicit step, and the implicit system's values.

Weights live on the 1-ring CSR (one per directed edge ``i → j``, entry ``k`` of
``ring_vertices``). Every kernel gathers over a vertex's own ring or star; no atomics.

The module is compiled without floating-point contraction (``fuse_fp=False``): each ``a·b + c``
is a rounded product then a rounded sum on every device, so a kernel gives the same bits on the
CPU and on CUDA, and the uniform kernel the same bits as the weighted one with unit weights
(CUDA would otherwise fuse the two kernels' final blends into different multiply-adds, 1 ulp
apart). The kernels are bound by memory traffic, not by the extra instructions.
"""

import warp as wp

from .curvature import cotangent
from .indexing import NON_NEGATIVE

wp.set_module_options({"fuse_fp": False})  # same bits on every device (see above)


@wp.kernel
def compute_cotan_weights_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    faces: wp.array2d(dtype=wp.int32),
    star_offsets: wp.array(dtype=wp.int32),
    star_faces: wp.array(dtype=wp.int32),
    ring_offsets: wp.array(dtype=wp.int32),
    ring_vertices: wp.array(dtype=wp.int32),
    clamp_negative: int,
    weights_out: wp.array(dtype=wp.float32),
):
    """One thread per vertex i: ``w_ij = (cot α_ij + cot β_ij) / 2`` for each ring entry j.

    ``α, β`` are the angles opposite edge ``(i, j)`` in its one or two faces. With
    ``clamp_negative`` a negative weight (the two opposite angles sum to more than π) is set
    to 0. The same arithmetic runs at ``i`` and at ``j``, so ``w_ij == w_ji`` exactly.
    """
    i = element_offset + wp.tid()
    p = points[i]
    for r in range(ring_offsets[i], ring_offsets[i + 1]):
        j = ring_vertices[r]
        w = wp.float32(0.0)
        for k in range(star_offsets[i], star_offsets[i + 1]):
            f = star_faces[k]
            a = faces[f, 0]
            b = faces[f, 1]
            c = faces[f, 2]
            if a == j or b == j or c == j:
                other = a + b + c - i - j
                w += 0.5 * cotangent(points[other], p, points[j])
        if clamp_negative != 0 and w < 0.0:
            w = 0.0
        weights_out[r] = w


@wp.kernel
def smooth_points_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    ring_offsets: wp.array(dtype=wp.int32),
    ring_vertices: wp.array(dtype=wp.int32),
    ring_weights: wp.array(dtype=wp.float32),
    lam: float,
    points_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: ``y_i = (1 − λ)·x_i + λ·Σ_j w_ij x_j / Σ_j w_ij``.

    A vertex whose weights sum to 0 (isolated, or all weights clamped) keeps its position.
    """
    i = element_offset + wp.tid()
    x = points[i]
    total = wp.vec3(0.0)
    weight = wp.float32(0.0)
    r = ring_offsets[i]
    stop = ring_offsets[i + 1]
    while r < stop:  # a while loop compiles to a tighter CPU loop than range()
        w = ring_weights[r]
        total += w * points[ring_vertices[r]]
        weight += w
        r += 1
    if weight > 0.0:
        points_out[i] = (1.0 - lam) * x + (lam / weight) * total
    else:
        points_out[i] = x




@wp.kernel
def smooth_points_uniform_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    ring_offsets: wp.array(dtype=wp.int32),
    ring_vertices: wp.array(dtype=wp.int32),
    lam: float,
    vertices_per_thread: int,
    vertex_count: int,
    points_out: wp.array(dtype=wp.vec3),
):
    """One thread per run of ``vertices_per_thread`` vertices: ``y_i = (1 − λ)·x_i + λ·mean_j x_j``.

    :func:`smooth_points_kernel` with every weight 1, without reading the weights; the same
    arithmetic (``1·x`` and sums of ones are exact), so the same bits, whatever the run length.
    A run reads each ring offset once (the end of a row is the start of the next). An isolated
    vertex keeps its position.
    """
    i = (element_offset + wp.tid()) * vertices_per_thread
    end = wp.min(i + vertices_per_thread, vertex_count)
    keep = 1.0 - lam
    start = ring_offsets[i] & NON_NEGATIVE
    while i < end:  # while loops compile to tighter CPU loops than range()
        stop = ring_offsets[i + 1] & NON_NEGATIVE
        total = wp.vec3(0.0)
        r = start
        while r < stop:
            total += points[ring_vertices[r] & NON_NEGATIVE]
            r += 1
        if stop > start:
            points_out[i] = keep * points[i] + (lam / float(stop - start)) * total
        else:
            points_out[i] = points[i]
        start = stop
        i += 1


@wp.kernel
def fill_implicit_system_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    ring_offsets: wp.array(dtype=wp.int32),
    ring_weights: wp.array(dtype=wp.float32),
    lam: float,
    matrix_offsets: wp.array(dtype=wp.int32),
    matrix_columns: wp.array(dtype=wp.int32),
    values_out: wp.array(dtype=wp.mat33),
    inverse_diagonal_out: wp.array(dtype=wp.vec3),
    rhs_out: wp.array(dtype=wp.vec3),
):
    """One thread per row i of ``(D + λ(D − W))·y = D·x`` (``D = diag Σ_j w_ij``).

    The matrix row holds the ring of ``i`` plus the diagonal, sorted by column, so its
    off-diagonal entries follow the ring's order. Blocks are ``value · I₃``. A row with no
    weight becomes ``y_i = x_i``.
    """
    i = element_offset + wp.tid()
    d = wp.float32(0.0)
    for r in range(ring_offsets[i], ring_offsets[i + 1]):
        d += ring_weights[r]
    r = ring_offsets[i]
    diagonal = (1.0 + lam) * d
    rhs = d * points[i]
    if d <= 0.0:
        diagonal = 1.0
        rhs = points[i]
    for k in range(matrix_offsets[i], matrix_offsets[i + 1]):
        if matrix_columns[k] == i:
            values_out[k] = wp.identity(n=3, dtype=float) * diagonal
        else:
            values_out[k] = wp.identity(n=3, dtype=float) * (-lam * ring_weights[r])
            r += 1
    inverse_diagonal_out[i] = wp.vec3(1.0 / diagonal)
    rhs_out[i] = rhs


#: Entries per partial sum of the conjugate-gradient reductions (fixed: the summation order,
#: hence the result, does not depend on how a launch is split over threads).
REDUCTION_BLOCK = wp.constant(256)


@wp.kernel
def dot_blocks_kernel(
    element_offset: int,
    a: wp.array(dtype=wp.vec3),
    b: wp.array(dtype=wp.vec3),
    count: int,
    partials_out: wp.array(dtype=wp.float64),
):
    """One thread per block of :data:`REDUCTION_BLOCK` entries: ``Σ a_i · b_i`` in float64.

    Summed in index order; the host adds the partials in block order (no atomics).
    """
    block = element_offset + wp.tid()
    start = block * REDUCTION_BLOCK
    stop = wp.min(start + REDUCTION_BLOCK, count)
    total = wp.float64(0.0)
    i = start
    while i < stop:
        total += wp.float64(wp.dot(a[i], b[i]))
        i += 1
    partials_out[block] = total


@wp.kernel
def update_cg_solution_kernel(
    element_offset: int,
    alpha: float,
    direction: wp.array(dtype=wp.vec3),
    matrix_direction: wp.array(dtype=wp.vec3),
    inverse_diagonal: wp.array(dtype=wp.vec3),
    count: int,
    solution_out: wp.array(dtype=wp.vec3),
    residual_out: wp.array(dtype=wp.vec3),
    preconditioned_out: wp.array(dtype=wp.vec3),
    partials_out: wp.array(dtype=wp.vec2d),
):
    """One thread per block: a conjugate-gradient step and the partial sums it needs next.

    For each entry ``i`` of the block: ``x += α·p``, ``r −= α·A p``, ``z = M⁻¹ r`` (Jacobi,
    component-wise), then ``partials_out[block] = (Σ r·z, Σ r·r)`` in float64.
    """
    block = element_offset + wp.tid()
    start = block * REDUCTION_BLOCK
    stop = wp.min(start + REDUCTION_BLOCK, count)
    rz = wp.float64(0.0)
    rr = wp.float64(0.0)
    i = start
    while i < stop:
        solution_out[i] = solution_out[i] + alpha * direction[i]
        r = residual_out[i] - alpha * matrix_direction[i]
        residual_out[i] = r
        z = wp.cw_mul(inverse_diagonal[i], r)
        preconditioned_out[i] = z
        rz += wp.float64(wp.dot(r, z))
        rr += wp.float64(wp.dot(r, r))
        i += 1
    partials_out[block] = wp.vec2d(rz, rr)


@wp.kernel
def update_cg_direction_kernel(
    element_offset: int,
    beta: float,
    preconditioned: wp.array(dtype=wp.vec3),
    direction_out: wp.array(dtype=wp.vec3),
):
    """One thread per entry: the next search direction ``p = z + β·p``."""
    i = element_offset + wp.tid()
    direction_out[i] = preconditioned[i] + beta * direction_out[i]
