"""Linear blend skinning (LBS) and dual quaternion skinning (DQS, Kavan et al. 2007).

Influences use the UsdSkel layout: ``(V, K)`` joint indices and weights per vertex, either as
2-D arrays (any ``K``) or, for ``K = 4``, as ``(V,)`` ``wp.vec4i`` / ``wp.vec4`` rows (the
``*4_kernel`` variants: one 16-byte load each and a fully unrolled blend). Skinning matrices
are ``world · inverse_bind`` (column vectors).

LBS blends the matrices first, ``M = Σ_k w_k M_k``, and transforms the point once.

DQS follows UsdSkel's ``dualQuaternion`` method: each matrix is split into a rigid part
``R, t`` (polar decomposition) and a stretch ``S = Rᵀ L`` (``L`` its 3×3 block); the stretches
are blended linearly and applied first, then the normalized blend of the rigid dual
quaternions, each flipped into the hemisphere of the most-weighted influence. When every
skinning matrix is rigid (``S = I``) the ``*_rigid_*`` kernels skip the stretch. The
four-influence DQS kernels read each joint's dual quaternion as one :data:`dual_quat8` and
normalize without a square root; their ``aligned`` flag (no two joints' quaternions with a
negative dot product, checked by the host) skips the pivot search, which cannot flip anything
then.
"""

import warp as wp

from .indexing import NON_NEGATIVE

wp.set_module_options({"enable_backward": False})  # forward only: halves the compile time

#: A joint's unit dual quaternion packed as ``(q_x, q_y, q_z, q_w, d_x, d_y, d_z, d_w)``: the
#: four-influence DQS kernels blend all eight numbers of a joint in one vector operation.
dual_quat8 = wp.types.vector(length=8, dtype=wp.float32)




@wp.func
def linear_part(m: wp.mat44) -> wp.mat33:
    """Upper-left 3×3 block of a 4×4 matrix."""
    return wp.mat33(m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2], m[2, 0], m[2, 1], m[2, 2])


@wp.func
def cofactor(m: wp.mat33) -> wp.mat33:
    """Cofactor matrix ``det(M) · M⁻ᵀ`` (defined for singular ``M`` too)."""
    c0 = wp.vec3(m[0, 0], m[1, 0], m[2, 0])
    c1 = wp.vec3(m[0, 1], m[1, 1], m[2, 1])
    c2 = wp.vec3(m[0, 2], m[1, 2], m[2, 2])
    return wp.matrix_from_cols(wp.cross(c1, c2), wp.cross(c2, c0), wp.cross(c0, c1))


@wp.func
def transform_normal(m: wp.mat33, n: wp.vec3) -> wp.vec3:
    """Unit normal ``normalize(M⁻ᵀ n)``, through the cofactor and the sign of ``det M``."""
    v = cofactor(m) @ n
    if wp.determinant(m) < 0.0:
        v = -v
    return wp.normalize(v)


@wp.func
def affine_point(m: wp.mat44, p: wp.vec3) -> wp.vec3:
    """``L p + t`` from the top three rows of an affine 4×4 (the last row is not read)."""
    return wp.vec3(
        m[0, 0] * p[0] + m[0, 1] * p[1] + m[0, 2] * p[2] + m[0, 3],
        m[1, 0] * p[0] + m[1, 1] * p[1] + m[1, 2] * p[2] + m[1, 3],
        m[2, 0] * p[0] + m[2, 1] * p[1] + m[2, 2] * p[2] + m[2, 3],
    )


@wp.func
def pivot_influence(
    i: int, joint_indices: wp.array2d(dtype=wp.int32), joint_weights: wp.array2d(dtype=wp.float32)
) -> int:
    """Joint of vertex ``i``'s largest weight (the first one on ties), as UsdSkel picks it."""
    best = joint_indices[i, 0]
    best_w = joint_weights[i, 0]
    for k in range(1, joint_weights.shape[1]):
        if joint_weights[i, k] > best_w:
            best_w = joint_weights[i, k]
            best = joint_indices[i, k]
    return best


@wp.func
def pivot_influence4(idx: wp.vec4i, w: wp.vec4) -> int:
    """Joint of the largest of four weights (the first one on ties)."""
    best = idx[0]
    best_w = w[0]
    if w[1] > best_w:
        best_w = w[1]
        best = idx[1]
    if w[2] > best_w:
        best_w = w[2]
        best = idx[2]
    if w[3] > best_w:
        best = idx[3]
    return best


@wp.func
def dual_quat_point(real: wp.quat, dual: wp.quat, p: wp.vec3) -> wp.vec3:
    """Apply the blended dual quaternion ``(real, dual)`` (not yet normalized) to ``p``.

    With ``r = real / |real|`` and ``d = dual / |real|``: ``r p r* + 2 (r_w d_v − d_w r_v +
    r_v × d_v)``.
    """
    inv = 1.0 / wp.length(real)
    r = real * inv
    d = dual * inv
    rv = wp.vec3(r[0], r[1], r[2])
    dv = wp.vec3(d[0], d[1], d[2])
    t = 2.0 * (r[3] * dv - d[3] * rv + wp.cross(rv, dv))
    return wp.quat_rotate(r, p) + t


# -- LBS ------------------------------------------------------------------------------------------


@wp.kernel
def skin_points_lbs_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    joint_indices: wp.array2d(dtype=wp.int32),
    joint_weights: wp.array2d(dtype=wp.float32),
    joint_skin: wp.array(dtype=wp.mat44),
    points_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: ``p' = (Σ_k w_k M_k) p``, any ``K``.

    Args:
        element_offset: First vertex of this launch.
        points: ``(V,)`` bind-pose positions (metres).
        joint_indices: ``(V, K)`` joint of each influence.
        joint_weights: ``(V, K)`` weight of each influence (rows sum to 1).
        joint_skin: ``(J,)`` skinning matrices ``world · inverse_bind``.
        points_out: ``(V,)`` skinned positions.
    """
    i = element_offset + wp.tid()
    blend = wp.mat44(0.0)
    for k in range(joint_weights.shape[1]):
        blend += joint_weights[i, k] * joint_skin[joint_indices[i, k]]
    points_out[i] = affine_point(blend, points[i])


@wp.kernel
def skin_points_lbs4_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    joint_indices: wp.array(dtype=wp.vec4i),
    joint_weights: wp.array(dtype=wp.vec4),
    joint_skin: wp.array(dtype=wp.mat44),
    points_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: ``p' = (Σ_k w_k M_k) p`` with exactly four influences.

    Args:
        element_offset: First vertex of this launch.
        points: ``(V,)`` bind-pose positions (metres).
        joint_indices: ``(V,)`` the four joints of each vertex.
        joint_weights: ``(V,)`` their weights (rows sum to 1).
        joint_skin: ``(J,)`` skinning matrices ``world · inverse_bind``.
        points_out: ``(V,)`` skinned positions.
    """
    # Masks: indices here are never negative; saying so drops Warp's negative-index wrap.
    i = (element_offset + wp.tid()) & NON_NEGATIVE
    idx = joint_indices[i]
    w = joint_weights[i]
    blend = (
        w[0] * joint_skin[idx[0] & NON_NEGATIVE] + w[1] * joint_skin[idx[1] & NON_NEGATIVE]
    ) + (
        w[2] * joint_skin[idx[2] & NON_NEGATIVE] + w[3] * joint_skin[idx[3] & NON_NEGATIVE]
    )  # a tree: two short dependency chains
    points_out[i] = affine_point(blend, points[i])


@wp.kernel
def skin_normals_lbs_kernel(
    element_offset: int,
    normals: wp.array(dtype=wp.vec3),
    joint_indices: wp.array2d(dtype=wp.int32),
    joint_weights: wp.array2d(dtype=wp.float32),
    joint_skin: wp.array(dtype=wp.mat44),
    normals_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: ``n' = normalize((Σ_k w_k L_k)⁻ᵀ n)``, ``L_k`` the 3×3 blocks.

    Args:
        element_offset: First vertex of this launch.
        normals: ``(V,)`` bind-pose unit normals.
        joint_indices: ``(V, K)`` joint of each influence.
        joint_weights: ``(V, K)`` weight of each influence.
        joint_skin: ``(J,)`` skinning matrices.
        normals_out: ``(V,)`` skinned unit normals.
    """
    i = element_offset + wp.tid()
    blend = wp.mat33(0.0)
    for k in range(joint_weights.shape[1]):
        blend += joint_weights[i, k] * linear_part(joint_skin[joint_indices[i, k]])
    normals_out[i] = transform_normal(blend, normals[i])


@wp.kernel
def skin_normals_lbs4_kernel(
    element_offset: int,
    normals: wp.array(dtype=wp.vec3),
    joint_indices: wp.array(dtype=wp.vec4i),
    joint_weights: wp.array(dtype=wp.vec4),
    joint_skin: wp.array(dtype=wp.mat44),
    normals_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex, four influences: ``n' = normalize((Σ_k w_k L_k)⁻ᵀ n)``.

    Args:
        element_offset: First vertex of this launch.
        normals: ``(V,)`` bind-pose unit normals.
        joint_indices: ``(V,)`` the four joints of each vertex.
        joint_weights: ``(V,)`` their weights.
        joint_skin: ``(J,)`` skinning matrices.
        normals_out: ``(V,)`` skinned unit normals.
    """
    i = element_offset + wp.tid()
    idx = joint_indices[i]
    w = joint_weights[i]
    blend = (
        w[0] * linear_part(joint_skin[idx[0]])
        + w[1] * linear_part(joint_skin[idx[1]])
        + w[2] * linear_part(joint_skin[idx[2]])
        + w[3] * linear_part(joint_skin[idx[3]])
    )
    normals_out[i] = transform_normal(blend, normals[i])


# -- DQS: per-joint conversion ------------------------------------------------------------------


@wp.func
def rigid_error(lin: wp.mat33) -> float:
    """Largest entry of ``|LᵀL − I|``: 0 for a rotation or a mirror."""
    g = wp.transpose(lin) @ lin - wp.identity(n=3, dtype=float)
    return wp.max(wp.vec3(wp.max(wp.abs(g[0])), wp.max(wp.abs(g[1])), wp.max(wp.abs(g[2]))))


@wp.kernel
def convert_skin_dual_quats_kernel(
    element_offset: int,
    joint_skin: wp.array(dtype=wp.mat44),
    rigid_tolerance: float,
    joint_real_out: wp.array(dtype=wp.quat),
    joint_dual_out: wp.array(dtype=wp.quat),
    joint_stretch_out: wp.array(dtype=wp.mat33),
    joint_rigid_out: wp.array(dtype=wp.int32),
    joint_packed_out: wp.array(dtype=dual_quat8),
):
    """One thread per joint: split a skinning matrix into a unit dual quaternion and a stretch.

    ``L = R S`` with ``R`` the closest rotation (polar decomposition by SVD, ``det R = +1``) and
    ``S = Rᵀ L``; the dual quaternion ``(q, ½ t q)`` encodes ``p ↦ R p + t``. A rigid block
    (``max |LᵀL − I| ≤ rigid_tolerance`` and ``det L > 0``) skips the SVD: ``R = L``,
    ``S = I`` exactly, and the joint is flagged rigid.

    Args:
        element_offset: First joint of this launch.
        joint_skin: ``(J,)`` skinning matrices.
        rigid_tolerance: Largest ``|LᵀL − I|`` entry of a rigid block.
        joint_real_out: ``(J,)`` rotation quaternions ``q`` (x, y, z, w).
        joint_dual_out: ``(J,)`` dual parts ``½ (t, 0) ⊗ q``.
        joint_stretch_out: ``(J,)`` stretch ``S`` applied before the rigid part.
        joint_rigid_out: ``(J,)`` 1 where the block is rigid (``S = I``), else 0.
        joint_packed_out: ``(J,)`` ``(q, d)`` packed as :data:`dual_quat8`.
    """
    j = element_offset + wp.tid()
    m = joint_skin[j]
    lin = linear_part(m)
    if rigid_error(lin) <= rigid_tolerance and wp.determinant(lin) > 0.0:
        q = wp.normalize(wp.quat_from_matrix(lin))
        joint_stretch_out[j] = wp.identity(n=3, dtype=float)
        joint_rigid_out[j] = 1
    else:
        u = wp.mat33()
        sigma = wp.vec3()
        v = wp.mat33()
        wp.svd3(lin, u, sigma, v)
        r = u @ wp.transpose(v)
        if wp.determinant(r) < 0.0:
            u = wp.matrix_from_cols(
                wp.vec3(u[0, 0], u[1, 0], u[2, 0]),
                wp.vec3(u[0, 1], u[1, 1], u[2, 1]),
                -wp.vec3(u[0, 2], u[1, 2], u[2, 2]),
            )
            r = u @ wp.transpose(v)
        q = wp.normalize(wp.quat_from_matrix(r))
        joint_stretch_out[j] = wp.transpose(r) @ lin
        joint_rigid_out[j] = 0
    t = wp.quat(m[0, 3], m[1, 3], m[2, 3], 0.0)
    d = 0.5 * (t * q)
    joint_real_out[j] = q
    joint_dual_out[j] = d
    joint_packed_out[j] = dual_quat8(q[0], q[1], q[2], q[3], d[0], d[1], d[2], d[3])


# -- DQS: blends ----------------------------------------------------------------------------------


@wp.func
def blend_dual_quat(
    i: int,
    joint_indices: wp.array2d(dtype=wp.int32),
    joint_weights: wp.array2d(dtype=wp.float32),
    joint_real: wp.array(dtype=wp.quat),
    joint_dual: wp.array(dtype=wp.quat),
    joint_stretch: wp.array(dtype=wp.mat33),
):
    """Normalized weighted sum of vertex ``i``'s dual quaternions and blended stretch.

    Returns:
        ``(real, dual, stretch)``: unit rotation quaternion, dual part scaled by the same
        norm, and ``Σ w_k S_k``.
    """
    pivot = joint_real[pivot_influence(i, joint_indices, joint_weights)]
    real = wp.quat(0.0, 0.0, 0.0, 0.0)
    dual = wp.quat(0.0, 0.0, 0.0, 0.0)
    stretch = wp.mat33(0.0)
    for k in range(joint_weights.shape[1]):
        w = joint_weights[i, k]
        if w != 0.0:
            j = joint_indices[i, k]
            stretch += w * joint_stretch[j]
            q = joint_real[j]
            if wp.dot(q, pivot) < 0.0:
                w = -w
            real += w * q
            dual += w * joint_dual[j]
    norm = wp.length(real)
    return real / norm, dual / norm, stretch


@wp.func
def blend_rigid_dual_quat(
    i: int,
    joint_indices: wp.array2d(dtype=wp.int32),
    joint_weights: wp.array2d(dtype=wp.float32),
    joint_real: wp.array(dtype=wp.quat),
    joint_dual: wp.array(dtype=wp.quat),
):
    """Weighted, hemisphere-aligned sum ``(Σ ±w_k q_k, Σ ±w_k d_k)`` of vertex ``i``.

    Not normalized.
    """
    pivot = joint_real[pivot_influence(i, joint_indices, joint_weights)]
    real = wp.quat(0.0, 0.0, 0.0, 0.0)
    dual = wp.quat(0.0, 0.0, 0.0, 0.0)
    for k in range(joint_weights.shape[1]):
        j = joint_indices[i, k]
        q = joint_real[j]
        w = wp.where(wp.dot(q, pivot) < 0.0, -joint_weights[i, k], joint_weights[i, k])
        real += w * q
        dual += w * joint_dual[j]
    return real, dual


@wp.func
def blend_dual_quat8(idx: wp.vec4i, w: wp.vec4, joint_dq: wp.array(dtype=dual_quat8), aligned: int):
    """``Σ ±w_k (q_k, d_k)`` over four influences, not normalized.

    Each joint is flipped into the hemisphere of the most-weighted one (``q_k · q_pivot < 0``);
    ``aligned != 0`` promises that no pair of joints has a negative dot product, so no flip can
    happen and the pivot search is skipped (same result).
    """
    if aligned != 0:
        return (
            w[0] * joint_dq[idx[0]]
            + w[1] * joint_dq[idx[1]]
            + w[2] * joint_dq[idx[2]]
            + w[3] * joint_dq[idx[3]]
        )
    pivot = joint_dq[pivot_influence4(idx, w)]
    blend = dual_quat8(0.0)
    for k in range(4):
        d = joint_dq[idx[k]]
        side = d[0] * pivot[0] + d[1] * pivot[1] + d[2] * pivot[2] + d[3] * pivot[3]
        blend += wp.where(side < 0.0, -w[k], w[k]) * d
    return blend


@wp.func
def dual_quat8_point(b: dual_quat8, p: wp.vec3) -> wp.vec3:
    """Apply the blended dual quaternion ``b = (q, d)`` (any non-zero norm) to ``p``.

    With ``n² = |q|²``: ``p' = ((q_w² − q_v·q_v) p + 2 (q_v·p) q_v + 2 q_w (q_v × p)
    + 2 (q_w d_v − d_w q_v + q_v × d_v)) / n²``, i.e. the unit dual quaternion ``(q, d) / n``
    without a square root.
    """
    qv = wp.vec3(b[0], b[1], b[2])
    qw = b[3]
    dv = wp.vec3(b[4], b[5], b[6])
    vv = wp.dot(qv, qv)
    rotated = (qw * qw - vv) * p + (2.0 * wp.dot(qv, p)) * qv + (2.0 * qw) * wp.cross(qv, p)
    shift = 2.0 * (qw * dv - b[7] * qv + wp.cross(qv, dv))
    return (rotated + shift) / (vv + qw * qw)


@wp.func
def blend_stretch4(idx: wp.vec4i, w: wp.vec4, joint_stretch: wp.array(dtype=wp.mat33)) -> wp.mat33:
    """``Σ_k w_k S_k`` over four influences."""
    return (
        w[0] * joint_stretch[idx[0]]
        + w[1] * joint_stretch[idx[1]]
        + w[2] * joint_stretch[idx[2]]
        + w[3] * joint_stretch[idx[3]]
    )


@wp.func
def dqs_point(
    i: int,
    p: wp.vec3,
    joint_indices: wp.array2d(dtype=wp.int32),
    joint_weights: wp.array2d(dtype=wp.float32),
    joint_real: wp.array(dtype=wp.quat),
    joint_dual: wp.array(dtype=wp.quat),
    joint_stretch: wp.array(dtype=wp.mat33),
) -> wp.vec3:
    """Vertex ``i``'s point ``p`` skinned by DQS with stretch: ``R̂ (Σ w_k S_k p) + t̂``."""
    real, dual, stretch = blend_dual_quat(
        i, joint_indices, joint_weights, joint_real, joint_dual, joint_stretch
    )
    t = 2.0 * (dual * wp.quat_inverse(real))
    return wp.quat_rotate(real, stretch @ p) + wp.vec3(t[0], t[1], t[2])


# -- DQS: points ----------------------------------------------------------------------------------


@wp.kernel
def skin_points_dqs_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    joint_indices: wp.array2d(dtype=wp.int32),
    joint_weights: wp.array2d(dtype=wp.float32),
    joint_real: wp.array(dtype=wp.quat),
    joint_dual: wp.array(dtype=wp.quat),
    joint_stretch: wp.array(dtype=wp.mat33),
    points_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: ``p' = R̂ (Σ w_k S_k p) + t̂`` from the blended dual quaternion.

    Args:
        element_offset: First vertex of this launch.
        points: ``(V,)`` bind-pose positions (metres).
        joint_indices: ``(V, K)`` joint of each influence.
        joint_weights: ``(V, K)`` weight of each influence (rows sum to 1).
        joint_real: ``(J,)`` rotation quaternions from :func:`convert_skin_dual_quats_kernel`.
        joint_dual: ``(J,)`` dual parts.
        joint_stretch: ``(J,)`` stretch matrices.
        points_out: ``(V,)`` skinned positions.
    """
    i = element_offset + wp.tid()
    points_out[i] = dqs_point(
        i, points[i], joint_indices, joint_weights, joint_real, joint_dual, joint_stretch
    )


@wp.kernel
def skin_points_dqs4_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    joint_indices: wp.array(dtype=wp.vec4i),
    joint_weights: wp.array(dtype=wp.vec4),
    joint_dq: wp.array(dtype=dual_quat8),
    joint_stretch: wp.array(dtype=wp.mat33),
    aligned: int,
    points_out: wp.array(dtype=wp.vec3),
):
    """Four-influence :func:`skin_points_dqs_kernel` (stretch blended, then the dual quaternion).

    Args:
        element_offset: First vertex of this launch.
        points: ``(V,)`` bind-pose positions (metres).
        joint_indices: ``(V,)`` the four joints of each vertex.
        joint_weights: ``(V,)`` their weights (rows sum to 1).
        joint_dq: ``(J,)`` packed dual quaternions from :func:`convert_skin_dual_quats_kernel`.
        joint_stretch: ``(J,)`` stretch matrices.
        aligned: 1 if no two joints' rotation quaternions have a negative dot product.
        points_out: ``(V,)`` skinned positions.
    """
    i = element_offset + wp.tid()
    idx = joint_indices[i]
    w = joint_weights[i]
    stretched = blend_stretch4(idx, w, joint_stretch) @ points[i]
    points_out[i] = dual_quat8_point(blend_dual_quat8(idx, w, joint_dq, aligned), stretched)


@wp.kernel
def skin_points_dqs_rigid_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    joint_indices: wp.array2d(dtype=wp.int32),
    joint_weights: wp.array2d(dtype=wp.float32),
    joint_real: wp.array(dtype=wp.quat),
    joint_dual: wp.array(dtype=wp.quat),
    points_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex, rigid joints (every stretch ``S = I``): ``p' = R̂ p + t̂``.

    Args:
        element_offset: First vertex of this launch.
        points: ``(V,)`` bind-pose positions (metres).
        joint_indices: ``(V, K)`` joint of each influence.
        joint_weights: ``(V, K)`` weight of each influence (rows sum to 1).
        joint_real: ``(J,)`` rotation quaternions.
        joint_dual: ``(J,)`` dual parts.
        points_out: ``(V,)`` skinned positions.
    """
    i = element_offset + wp.tid()
    real, dual = blend_rigid_dual_quat(i, joint_indices, joint_weights, joint_real, joint_dual)
    points_out[i] = dual_quat_point(real, dual, points[i])


@wp.kernel
def skin_points_dqs_rigid4_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    joint_indices: wp.array(dtype=wp.vec4i),
    joint_weights: wp.array(dtype=wp.vec4),
    joint_dq: wp.array(dtype=dual_quat8),
    aligned: int,
    points_out: wp.array(dtype=wp.vec3),
):
    """Four influences, rigid joints: ``p' = R̂ p + t̂`` from the blended dual quaternion.

    Args:
        element_offset: First vertex of this launch.
        points: ``(V,)`` bind-pose positions (metres).
        joint_indices: ``(V,)`` the four joints of each vertex.
        joint_weights: ``(V,)`` their weights (rows sum to 1).
        joint_dq: ``(J,)`` packed dual quaternions.
        aligned: 1 if no two joints' rotation quaternions have a negative dot product.
        points_out: ``(V,)`` skinned positions.
    """
    i = element_offset + wp.tid()
    blend = blend_dual_quat8(joint_indices[i], joint_weights[i], joint_dq, aligned)
    points_out[i] = dual_quat8_point(blend, points[i])


@wp.kernel
def dual_quat_flags_kernel(
    element_offset: int,
    joint_real: wp.array(dtype=wp.quat),
    joint_rigid: wp.array(dtype=wp.int32),
    aligned_margin: float,
    flags_out: wp.array(dtype=wp.int32),
):
    """One thread per joint: clear the "all rigid" and "aligned" flags that joint breaks.

    ``flags_out`` must hold ``(1, 1)`` before the launch; afterwards ``flags_out[0]`` is 1 iff
    every joint is rigid (``joint_rigid``) and ``flags_out[1]`` is 1 iff every pair of rotation
    quaternions has a dot product above ``aligned_margin`` (as
    :func:`warpskin.skinning.quats_aligned`). Integer ``atomic_min`` only: the result does not
    depend on scheduling.

    Args:
        element_offset: First joint of this launch.
        joint_real: ``(J,)`` rotation quaternions from :func:`convert_skin_dual_quats_kernel`.
        joint_rigid: ``(J,)`` its rigid flags.
        aligned_margin: Smallest accepted pairwise dot product.
        flags_out: ``(2,)`` ``(all rigid, aligned)``; only lowered.
    """
    j = element_offset + wp.tid()
    if joint_rigid[j] == 0:
        wp.atomic_min(flags_out, 0, 0)
    q = joint_real[j]
    for k in range(joint_real.shape[0]):
        if not (wp.dot(q, joint_real[k]) > aligned_margin):
            wp.atomic_min(flags_out, 1, 0)
            break


@wp.kernel
def skin_points_dqs_auto_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    joint_indices: wp.array2d(dtype=wp.int32),
    joint_weights: wp.array2d(dtype=wp.float32),
    joint_real: wp.array(dtype=wp.quat),
    joint_dual: wp.array(dtype=wp.quat),
    joint_stretch: wp.array(dtype=wp.mat33),
    flags: wp.array(dtype=wp.int32),
    rigid_mode: int,
    points_out: wp.array(dtype=wp.vec3),
):
    """:func:`skin_points_dqs_kernel` or, for rigid joints, :func:`skin_points_dqs_rigid_kernel`.

    The choice is read on the device (same bits as the kernel it stands for), so no host copy
    decides it and a captured graph takes the right one for every pose.

    Args:
        element_offset: First vertex of this launch.
        points: ``(V,)`` bind-pose positions (metres).
        joint_indices: ``(V, K)`` joint of each influence.
        joint_weights: ``(V, K)`` weight of each influence (rows sum to 1).
        joint_real: ``(J,)`` rotation quaternions.
        joint_dual: ``(J,)`` dual parts.
        joint_stretch: ``(J,)`` stretch matrices.
        flags: ``(2,)`` from :func:`dual_quat_flags_kernel`; ``flags[0]`` 1 if all rigid.
        rigid_mode: 1 rigid, 0 with stretch, −1 as ``flags[0]`` says.
        points_out: ``(V,)`` skinned positions.
    """
    i = element_offset + wp.tid()
    p = points[i]
    if rigid_mode == 1 or (rigid_mode == -1 and flags[0] != 0):
        real, dual = blend_rigid_dual_quat(i, joint_indices, joint_weights, joint_real, joint_dual)
        points_out[i] = dual_quat_point(real, dual, p)
    else:
        points_out[i] = dqs_point(
            i, p, joint_indices, joint_weights, joint_real, joint_dual, joint_stretch
        )


@wp.kernel
def skin_points_dqs4_auto_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    joint_indices: wp.array(dtype=wp.vec4i),
    joint_weights: wp.array(dtype=wp.vec4),
    joint_dq: wp.array(dtype=dual_quat8),
    joint_stretch: wp.array(dtype=wp.mat33),
    flags: wp.array(dtype=wp.int32),
    rigid_mode: int,
    points_out: wp.array(dtype=wp.vec3),
):
    """:func:`skin_points_dqs4_kernel` or :func:`skin_points_dqs_rigid4_kernel`, chosen on device.

    ``flags[1]`` (aligned) skips the pivot search as their ``aligned`` argument does.

    Args:
        element_offset: First vertex of this launch.
        points: ``(V,)`` bind-pose positions (metres).
        joint_indices: ``(V,)`` the four joints of each vertex.
        joint_weights: ``(V,)`` their weights (rows sum to 1).
        joint_dq: ``(J,)`` packed dual quaternions.
        joint_stretch: ``(J,)`` stretch matrices.
        flags: ``(2,)`` ``(all rigid, aligned)`` from :func:`dual_quat_flags_kernel`.
        rigid_mode: 1 rigid, 0 with stretch, −1 as ``flags[0]`` says.
        points_out: ``(V,)`` skinned positions.
    """
    i = element_offset + wp.tid()
    idx = joint_indices[i]
    w = joint_weights[i]
    p = points[i]
    if not (rigid_mode == 1 or (rigid_mode == -1 and flags[0] != 0)):
        p = blend_stretch4(idx, w, joint_stretch) @ p
    points_out[i] = dual_quat8_point(blend_dual_quat8(idx, w, joint_dq, flags[1]), p)


# -- DQS: normals ---------------------------------------------------------------------------------


@wp.kernel
def skin_normals_dqs_kernel(
    element_offset: int,
    normals: wp.array(dtype=wp.vec3),
    joint_indices: wp.array2d(dtype=wp.int32),
    joint_weights: wp.array2d(dtype=wp.float32),
    joint_real: wp.array(dtype=wp.quat),
    joint_dual: wp.array(dtype=wp.quat),
    joint_stretch: wp.array(dtype=wp.mat33),
    normals_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: ``n' = R̂ normalize((Σ w_k S_k)⁻ᵀ n)``.

    Args:
        element_offset: First vertex of this launch.
        normals: ``(V,)`` bind-pose unit normals.
        joint_indices: ``(V, K)`` joint of each influence.
        joint_weights: ``(V, K)`` weight of each influence.
        joint_real: ``(J,)`` rotation quaternions.
        joint_dual: ``(J,)`` dual parts.
        joint_stretch: ``(J,)`` stretch matrices.
        normals_out: ``(V,)`` skinned unit normals.
    """
    i = element_offset + wp.tid()
    real, dual, stretch = blend_dual_quat(
        i, joint_indices, joint_weights, joint_real, joint_dual, joint_stretch
    )
    normals_out[i] = wp.quat_rotate(real, transform_normal(stretch, normals[i]))


@wp.kernel
def skin_normals_dqs4_kernel(
    element_offset: int,
    normals: wp.array(dtype=wp.vec3),
    joint_indices: wp.array(dtype=wp.vec4i),
    joint_weights: wp.array(dtype=wp.vec4),
    joint_dq: wp.array(dtype=dual_quat8),
    joint_stretch: wp.array(dtype=wp.mat33),
    normals_out: wp.array(dtype=wp.vec3),
):
    """Four-influence :func:`skin_normals_dqs_kernel`.

    Args:
        element_offset: First vertex of this launch.
        normals: ``(V,)`` bind-pose unit normals.
        joint_indices: ``(V,)`` the four joints of each vertex.
        joint_weights: ``(V,)`` their weights.
        joint_dq: ``(J,)`` packed dual quaternions.
        joint_stretch: ``(J,)`` stretch matrices.
        normals_out: ``(V,)`` skinned unit normals.
    """
    i = element_offset + wp.tid()
    idx = joint_indices[i]
    w = joint_weights[i]
    b = blend_dual_quat8(idx, w, joint_dq, 0)
    real = wp.normalize(wp.quat(b[0], b[1], b[2], b[3]))
    normals_out[i] = wp.quat_rotate(
        real, transform_normal(blend_stretch4(idx, w, joint_stretch), normals[i])
    )
