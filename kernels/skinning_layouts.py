"""LBS layout variants, measured against the default kernel by ``tools/lbs_layouts.py``.

Kept apart from :mod:`warpskin.kernels.skinning` so that the experiments do not add to the
compile time of the kernels every frame uses. ``docs/BENCHMARKS.md`` (GPU: LBS at 10M; CPU:
LBS layouts) records what each one gained; none beat the default 4×4 / int32 / float32 /
one-vertex-per-thread layout on the CPU by more than the noise.
"""

import warp as wp

from .indexing import NON_NEGATIVE
from .skinning import dual_quat8, dual_quat8_point, pivot_influence4

wp.set_module_options({"enable_backward": False})

#: A skinning matrix's top three rows (the last row of an affine 4×4 is never read): 48 bytes
#: per joint instead of 64, so each gathered matrix is 12 loads instead of 16.
mat34 = wp.types.matrix(shape=(3, 4), dtype=wp.float32)

#: Four joint indices as uint16 (8 bytes per vertex instead of 16), for rigs of up to 65,536
#: joints.
vec4us = wp.types.vector(length=4, dtype=wp.uint16)


@wp.kernel
def pack_skin_rows_kernel(
    element_offset: int,
    joint_skin: wp.array(dtype=wp.mat44),
    joint_rows_out: wp.array(dtype=mat34),
):
    """One thread per joint: the top three rows of each skinning matrix.

    Args:
        element_offset: First joint of this launch.
        joint_skin: ``(J,)`` skinning matrices.
        joint_rows_out: ``(J,)`` their rows 0–2.
    """
    j = element_offset + wp.tid()
    m = joint_skin[j]
    joint_rows_out[j] = mat34(
        m[0, 0], m[0, 1], m[0, 2], m[0, 3],
        m[1, 0], m[1, 1], m[1, 2], m[1, 3],
        m[2, 0], m[2, 1], m[2, 2], m[2, 3],
    )  # fmt: skip


@wp.func
def rows_point(m: mat34, p: wp.vec3) -> wp.vec3:
    """``L p + t`` of a 3×4 affine block."""
    return wp.vec3(
        m[0, 0] * p[0] + m[0, 1] * p[1] + m[0, 2] * p[2] + m[0, 3],
        m[1, 0] * p[0] + m[1, 1] * p[1] + m[1, 2] * p[2] + m[1, 3],
        m[2, 0] * p[0] + m[2, 1] * p[1] + m[2, 2] * p[2] + m[2, 3],
    )


@wp.kernel
def skin_points_lbs4_rows_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    joint_indices: wp.array(dtype=wp.vec4i),
    joint_weights: wp.array(dtype=wp.vec4),
    joint_rows: wp.array(dtype=mat34),
    points_out: wp.array(dtype=wp.vec3),
):
    """:func:`skin_points_lbs4_kernel` gathering 3×4 rows (:func:`pack_skin_rows_kernel`).

    Args:
        element_offset: First vertex of this launch.
        points: ``(V,)`` bind-pose positions (metres).
        joint_indices: ``(V,)`` the four joints of each vertex.
        joint_weights: ``(V,)`` their weights (rows sum to 1).
        joint_rows: ``(J,)`` top three rows of the skinning matrices.
        points_out: ``(V,)`` skinned positions.
    """
    i = (element_offset + wp.tid()) & NON_NEGATIVE
    idx = joint_indices[i]
    w = joint_weights[i]
    blend = (
        w[0] * joint_rows[idx[0] & NON_NEGATIVE] + w[1] * joint_rows[idx[1] & NON_NEGATIVE]
    ) + (w[2] * joint_rows[idx[2] & NON_NEGATIVE] + w[3] * joint_rows[idx[3] & NON_NEGATIVE])
    points_out[i] = rows_point(blend, points[i])


@wp.kernel
def skin_points_lbs4_rows_u16_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    joint_indices: wp.array(dtype=vec4us),
    joint_weights: wp.array(dtype=wp.vec4),
    joint_rows: wp.array(dtype=mat34),
    points_out: wp.array(dtype=wp.vec3),
):
    """:func:`skin_points_lbs4_rows_kernel` with uint16 joint indices (8 bytes per vertex).

    Args:
        element_offset: First vertex of this launch.
        points: ``(V,)`` bind-pose positions (metres).
        joint_indices: ``(V,)`` the four joints of each vertex as uint16.
        joint_weights: ``(V,)`` their weights (rows sum to 1).
        joint_rows: ``(J,)`` top three rows of the skinning matrices.
        points_out: ``(V,)`` skinned positions.
    """
    i = (element_offset + wp.tid()) & NON_NEGATIVE
    idx = joint_indices[i]
    w = joint_weights[i]
    blend = (w[0] * joint_rows[int(idx[0])] + w[1] * joint_rows[int(idx[1])]) + (
        w[2] * joint_rows[int(idx[2])] + w[3] * joint_rows[int(idx[3])]
    )
    points_out[i] = rows_point(blend, points[i])


@wp.kernel
def skin_points_lbs4_rows_block_kernel(
    element_offset: int,
    run: int,
    count: int,
    points: wp.array(dtype=wp.vec3),
    joint_indices: wp.array(dtype=wp.vec4i),
    joint_weights: wp.array(dtype=wp.vec4),
    joint_rows: wp.array(dtype=mat34),
    points_out: wp.array(dtype=wp.vec3),
):
    """:func:`skin_points_lbs4_rows_kernel` over a run of ``run`` vertices per thread (CPU).

    Thread ``k`` (counting from ``element_offset``) skins vertices ``k · run`` to
    ``(k + 1) · run`` (exclusive, capped at ``count``).

    Args:
        element_offset: First thread (run) of this launch.
        run: Vertices per thread.
        count: One past the last vertex of the whole launch.
        points: ``(V,)`` bind-pose positions (metres).
        joint_indices: ``(V,)`` the four joints of each vertex.
        joint_weights: ``(V,)`` their weights (rows sum to 1).
        joint_rows: ``(J,)`` top three rows of the skinning matrices.
        points_out: ``(V,)`` skinned positions.
    """
    first = ((element_offset + wp.tid()) * run) & NON_NEGATIVE
    last = wp.min(first + run, count)
    for i in range(first, last):
        idx = joint_indices[i]
        w = joint_weights[i]
        blend = (
            w[0] * joint_rows[idx[0] & NON_NEGATIVE] + w[1] * joint_rows[idx[1] & NON_NEGATIVE]
        ) + (
            w[2] * joint_rows[idx[2] & NON_NEGATIVE] + w[3] * joint_rows[idx[3] & NON_NEGATIVE]
        )
        points_out[i] = rows_point(blend, points[i])


#: Four weights as float16 (8 bytes per vertex instead of 16).
vec4h = wp.types.vector(length=4, dtype=wp.float16)


@wp.kernel
def skin_points_lbs4_half_weights_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    joint_indices: wp.array(dtype=wp.vec4i),
    joint_weights: wp.array(dtype=vec4h),
    joint_skin: wp.array(dtype=wp.mat44),
    points_out: wp.array(dtype=wp.vec3),
):
    """The default 4×4 LBS kernel reading float16 weights (widened to float32 per vertex).

    Args:
        element_offset: First vertex of this launch.
        points: ``(V,)`` bind-pose positions (metres).
        joint_indices: ``(V,)`` the four joints of each vertex.
        joint_weights: ``(V,)`` their weights as float16.
        joint_skin: ``(J,)`` skinning matrices.
        points_out: ``(V,)`` skinned positions.
    """
    i = (element_offset + wp.tid()) & NON_NEGATIVE
    idx = joint_indices[i]
    h = joint_weights[i]
    blend = (
        float(h[0]) * joint_skin[idx[0] & NON_NEGATIVE]
        + float(h[1]) * joint_skin[idx[1] & NON_NEGATIVE]
    ) + (
        float(h[2]) * joint_skin[idx[2] & NON_NEGATIVE]
        + float(h[3]) * joint_skin[idx[3] & NON_NEGATIVE]
    )
    p = points[i]
    points_out[i] = wp.vec3(
        blend[0, 0] * p[0] + blend[0, 1] * p[1] + blend[0, 2] * p[2] + blend[0, 3],
        blend[1, 0] * p[0] + blend[1, 1] * p[1] + blend[1, 2] * p[2] + blend[1, 3],
        blend[2, 0] * p[0] + blend[2, 1] * p[1] + blend[2, 2] * p[2] + blend[2, 3],
    )


@wp.kernel
def skin_points_lbs4_soa_kernel(
    element_offset: int,
    xs: wp.array(dtype=wp.float32),
    ys: wp.array(dtype=wp.float32),
    zs: wp.array(dtype=wp.float32),
    joint_indices: wp.array(dtype=wp.vec4i),
    joint_weights: wp.array(dtype=wp.vec4),
    joint_rows: wp.array(dtype=mat34),
    xs_out: wp.array(dtype=wp.float32),
    ys_out: wp.array(dtype=wp.float32),
    zs_out: wp.array(dtype=wp.float32),
):
    """3×4-rows LBS with structure-of-arrays positions (one float array per coordinate).

    Args:
        element_offset: First vertex of this launch.
        xs: ``(V,)`` bind-pose x (metres); ``ys``, ``zs`` likewise.
        ys: ``(V,)`` bind-pose y.
        zs: ``(V,)`` bind-pose z.
        joint_indices: ``(V,)`` the four joints of each vertex.
        joint_weights: ``(V,)`` their weights (rows sum to 1).
        joint_rows: ``(J,)`` top three rows of the skinning matrices.
        xs_out: ``(V,)`` skinned x; ``ys_out``, ``zs_out`` likewise.
        ys_out: ``(V,)`` skinned y.
        zs_out: ``(V,)`` skinned z.
    """
    i = (element_offset + wp.tid()) & NON_NEGATIVE
    idx = joint_indices[i]
    w = joint_weights[i]
    m = (
        w[0] * joint_rows[idx[0] & NON_NEGATIVE] + w[1] * joint_rows[idx[1] & NON_NEGATIVE]
    ) + (w[2] * joint_rows[idx[2] & NON_NEGATIVE] + w[3] * joint_rows[idx[3] & NON_NEGATIVE])
    x = xs[i]
    y = ys[i]
    z = zs[i]
    xs_out[i] = m[0, 0] * x + m[0, 1] * y + m[0, 2] * z + m[0, 3]
    ys_out[i] = m[1, 0] * x + m[1, 1] * y + m[1, 2] * z + m[1, 3]
    zs_out[i] = m[2, 0] * x + m[2, 1] * y + m[2, 2] * z + m[2, 3]


#: Joints staged in shared memory by :func:`skin_points_lbs4_shared_kernel` (rows beyond the
#: rig's joint count are zero-padded by the tile load).
SHARED_JOINTS = 64
SHARED_BLOCK = 256


@wp.kernel
def skin_points_lbs4_shared_kernel(
    points: wp.array(dtype=wp.vec3),
    joint_indices: wp.array(dtype=wp.vec4i),
    joint_weights: wp.array(dtype=wp.vec4),
    joint_rows: wp.array2d(dtype=wp.float32),
    points_out: wp.array(dtype=wp.vec3),
):
    """Four-influence LBS gathering the joints' 3×4 rows from shared memory (GPU experiment).

    Launched tiled (``wp.launch_tiled``, ``block_dim = SHARED_BLOCK``): each block loads the
    ``(J ≤ SHARED_JOINTS, 12)`` rows once into shared memory, then each thread blends its
    vertex's four rows from there instead of from L1.

    Args:
        points: ``(V,)`` bind-pose positions (metres).
        joint_indices: ``(V,)`` the four joints of each vertex (``< SHARED_JOINTS``).
        joint_weights: ``(V,)`` their weights (rows sum to 1).
        joint_rows: ``(J, 12)`` top three rows of each skinning matrix, row-major.
        points_out: ``(V,)`` skinned positions.
    """
    block, lane = wp.tid()
    rows = wp.tile_load(joint_rows, shape=(SHARED_JOINTS, 12), storage="shared")
    last = wp.min((block + 1) * SHARED_BLOCK, points.shape[0])
    # one vertex per lane on CUDA; the CPU runs a block on one lane, which takes them all
    for i in range(block * SHARED_BLOCK + lane, last, wp.block_dim()):
        idx = joint_indices[i]
        w = joint_weights[i]
        p = points[i]
        out = wp.vec3(0.0)
        for r in range(3):
            a = (w[0] * rows[idx[0], 4 * r] + w[1] * rows[idx[1], 4 * r]) + (
                w[2] * rows[idx[2], 4 * r] + w[3] * rows[idx[3], 4 * r]
            )
            b = (w[0] * rows[idx[0], 4 * r + 1] + w[1] * rows[idx[1], 4 * r + 1]) + (
                w[2] * rows[idx[2], 4 * r + 1] + w[3] * rows[idx[3], 4 * r + 1]
            )
            c = (w[0] * rows[idx[0], 4 * r + 2] + w[1] * rows[idx[1], 4 * r + 2]) + (
                w[2] * rows[idx[2], 4 * r + 2] + w[3] * rows[idx[3], 4 * r + 2]
            )
            d = (w[0] * rows[idx[0], 4 * r + 3] + w[1] * rows[idx[1], 4 * r + 3]) + (
                w[2] * rows[idx[2], 4 * r + 3] + w[3] * rows[idx[3], 4 * r + 3]
            )
            out[r] = a * p[0] + b * p[1] + c * p[2] + d
        points_out[i] = out


@wp.kernel
def skin_points_dqs_rigid4_shared_kernel(
    points: wp.array(dtype=wp.vec3),
    joint_indices: wp.array(dtype=wp.vec4i),
    joint_weights: wp.array(dtype=wp.vec4),
    joint_dq: wp.array2d(dtype=wp.float32),
    aligned: int,
    points_out: wp.array(dtype=wp.vec3),
):
    """Four-influence rigid DQS gathering the joints' dual quaternions from shared memory.

    :func:`warpskin.kernels.skinning.skin_points_dqs_rigid4_kernel` with each block of
    ``SHARED_BLOCK`` vertices staging the ``(J ≤ SHARED_JOINTS, 8)`` packed ``(q, d)`` once in
    shared memory (a GPU experiment of ``tools/lbs_layouts.py``, as the LBS ``shared`` one).

    Args:
        points: ``(V,)`` bind-pose positions (metres).
        joint_indices: ``(V,)`` the four joints of each vertex (``< SHARED_JOINTS``).
        joint_weights: ``(V,)`` their weights (rows sum to 1).
        joint_dq: ``(J, 8)`` ``(q, d)`` per joint (``DualQuatBuffers.packed`` as floats).
        aligned: 1 if no two joints' rotation quaternions have a negative dot product.
        points_out: ``(V,)`` skinned positions.
    """
    block, lane = wp.tid()
    dq = wp.tile_load(joint_dq, shape=(SHARED_JOINTS, 8), storage="shared")
    last = wp.min((block + 1) * SHARED_BLOCK, points.shape[0])
    for i in range(block * SHARED_BLOCK + lane, last, wp.block_dim()):
        idx = joint_indices[i]
        w = joint_weights[i]
        pivot = pivot_influence4(idx, w)
        blend = dual_quat8(0.0)
        for k in range(4):
            j = idx[k]
            d = dual_quat8(dq[j, 0], dq[j, 1], dq[j, 2], dq[j, 3], dq[j, 4], dq[j, 5], dq[j, 6],
                           dq[j, 7])
            weight = w[k]
            if aligned == 0:
                side = (d[0] * dq[pivot, 0] + d[1] * dq[pivot, 1] + d[2] * dq[pivot, 2]
                        + d[3] * dq[pivot, 3])
                weight = wp.where(side < 0.0, -weight, weight)
            blend += weight * d
        points_out[i] = dual_quat8_point(blend, points[i])
