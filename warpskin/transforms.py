"""Rotations and rigid transforms on the host (numpy float64).

Conventions (the same as Warp's ``transform_point``): column vectors, ``p' = M @ [p, 1]``,
translation in ``M[:3, 3]``. Quaternions are ``(x, y, z, w)`` as in Warp. Angles are radians.
USD's ``Gf.Matrix4d`` is row-vector; transposition happens once, in ``warpskin.usd``.
"""

from __future__ import annotations

import numpy as np

from .errors import TransformError

__all__ = [
    "axis_angle_matrix",
    "axis_angle_matrix4",
    "rotation_about",
    "translation_matrix",
    "scale_matrix",
    "compose",
    "trs_matrix",
    "decompose_trs",
    "quat_from_axis_angle",
    "quat_from_matrix",
    "matrix_from_quat",
    "quat_multiply",
    "quat_slerp",
    "transform_points",
    "is_rotation",
    "align_quat_signs",
    "quat_sign_continuous",
]


def _unit_axis(axis) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64)
    if axis.shape != (3,) or not np.isfinite(axis).all():
        raise TransformError(f"rotation axis must be 3 finite numbers, got {axis!r}")
    norm = np.linalg.norm(axis)
    if norm < 1e-12:
        raise TransformError("rotation axis must not be the zero vector")
    return axis / norm


def axis_angle_matrix(axis, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` radians about ``axis`` (Rodrigues' formula).

    ``R = I + sin θ K + (1 − cos θ) K²`` with ``K`` the cross-product matrix of the unit axis.

    Args:
        axis: ``(3,)`` rotation axis, any non-zero length (normalized here).
        angle: Angle in radians, counter-clockwise looking down the axis.

    Returns:
        ``(3, 3)`` float64 rotation matrix.

    Raises:
        TransformError: If the axis is zero or not finite.
    """
    x, y, z = _unit_axis(axis)
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def axis_angle_matrix4(axis, angle: float) -> np.ndarray:
    """``(4, 4)`` homogeneous rotation of ``angle`` radians about ``axis`` through the origin."""
    m = np.eye(4)
    m[:3, :3] = axis_angle_matrix(axis, angle)
    return m


def translation_matrix(offset) -> np.ndarray:
    """``(4, 4)`` translation by ``offset`` ``(3,)``."""
    m = np.eye(4)
    m[:3, 3] = np.asarray(offset, dtype=np.float64)
    return m


def scale_matrix(scale) -> np.ndarray:
    """``(4, 4)`` scale by ``scale`` (a number or ``(3,)`` per-axis factors)."""
    m = np.eye(4)
    m[:3, :3] = np.diag(np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)))
    return m


def rotation_about(center, axis, angle: float) -> np.ndarray:
    """``(4, 4)`` rotation about the line through ``center`` along ``axis``.

    Maps ``x`` to ``R (x − c) + c``, i.e. ``T(c) · R · T(−c)``.
    """
    c = np.asarray(center, dtype=np.float64)
    m = axis_angle_matrix4(axis, angle)
    m[:3, 3] = c - m[:3, :3] @ c
    return m


def compose(*matrices: np.ndarray) -> np.ndarray:
    """Product ``M1 @ M2 @ ...``: the last matrix is applied to points first."""
    out = np.eye(4)
    for m in matrices:
        out = out @ np.asarray(m, dtype=np.float64)
    return out


def quat_from_axis_angle(axis, angle: float) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` of ``angle`` radians about ``axis``."""
    u = _unit_axis(axis)
    return np.append(u * np.sin(angle / 2.0), np.cos(angle / 2.0))


def matrix_from_quat(q) -> np.ndarray:
    """``(3, 3)`` rotation matrix of quaternion ``q = (x, y, z, w)`` (normalized here)."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_from_matrix(m) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)``, ``w ≥ 0``, of the rotation in ``m[:3, :3]``.

    Shepperd's method: picks the largest of ``w, x, y, z`` to divide by, so it is stable for
    every rotation, including half turns.
    """
    r = np.asarray(m, dtype=np.float64)[:3, :3]
    trace = np.trace(r)
    diag = np.diag(r)
    k = int(np.argmax([trace, *diag]))
    if k == 0:
        s = 2.0 * np.sqrt(max(1.0 + trace, 0.0))
        q = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1], s * s / 4.0]) / s
    else:
        i = k - 1
        j, m_ = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + r[i, i] - r[j, j] - r[m_, m_], 0.0))
        q = np.empty(4)
        q[i] = s / 4.0
        q[j] = (r[j, i] + r[i, j]) / s
        q[m_] = (r[m_, i] + r[i, m_]) / s
        q[3] = (r[m_, j] - r[j, m_]) / s
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` of ``(x, y, z, w)`` quaternions (apply ``b`` first)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def quat_slerp(a, b, u: float) -> np.ndarray:
    """Spherical linear interpolation from ``a`` (``u = 0``) to ``b`` (``u = 1``), shortest arc."""
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    dot = float(np.dot(a, b))
    if dot < 0.0:
        b, dot = -b, -dot
    if dot > 0.9995:  # nearly parallel: normalized lerp avoids dividing by sin(≈0)
        q = a + u * (b - a)
        return q / np.linalg.norm(q)
    theta = np.arccos(dot)
    return (np.sin((1 - u) * theta) * a + np.sin(u * theta) * b) / np.sin(theta)


def trs_matrix(translation=(0.0, 0.0, 0.0), rotation=(0.0, 0.0, 0.0, 1.0), scale=1.0) -> np.ndarray:
    """``(4, 4)`` matrix ``T · R · S`` from a translation, a quaternion and a scale."""
    m = np.eye(4)
    m[:3, :3] = matrix_from_quat(rotation) * np.broadcast_to(np.asarray(scale, float), (3,))
    m[:3, 3] = np.asarray(translation, dtype=np.float64)
    return m


def decompose_trs(m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split ``m = T · R · S`` (no shear) into translation, quaternion and scale.

    Returns translation ``(3,)``, quaternion ``(4,)`` and scale ``(3,)``.

    A negative determinant is carried by a negative scale on x.
    """
    m = np.asarray(m, dtype=np.float64)
    linear = m[:3, :3]
    scale = np.linalg.norm(linear, axis=0)
    if np.linalg.det(linear) < 0:
        scale[0] = -scale[0]
    rotation = linear / np.where(scale == 0, 1.0, scale)
    return m[:3, 3].copy(), quat_from_matrix(rotation), scale


def transform_points(m, points) -> np.ndarray:
    """Apply the ``(4, 4)`` matrix ``m`` to ``(N, 3)`` points (column-vector convention)."""
    m = np.asarray(m, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return p @ m[:3, :3].T + m[:3, 3]


def is_rotation(m, tol: float = 1e-6) -> bool:
    """Whether ``m[:3, :3]`` is a rotation: ``‖MᵀM − I‖ ≤ tol`` and ``det M = 1 ± tol``."""
    r = np.asarray(m, dtype=np.float64)[:3, :3]
    return bool(np.linalg.norm(r.T @ r - np.eye(3)) <= tol and abs(np.linalg.det(r) - 1) <= tol)


def align_quat_signs(quats, reference) -> np.ndarray:
    """Flip each quaternion onto its reference's hemisphere (``q`` and ``−q``: one rotation).

    Used to keep sampled rotations continuous from frame to frame, so interpolating viewers
    (and USD's own slerp between time samples) take the short way.

    Args:
        quats: ``(..., 4)`` quaternions ``(x, y, z, w)``.
        reference: ``(..., 4)`` quaternions of the same shape (e.g. the previous frame's).

    Returns:
        ``(..., 4)`` float64 copy of ``quats`` with ``dot(q, reference) ≥ 0`` for every row.
    """
    q = np.array(quats, dtype=np.float64)
    flip = np.einsum("...k,...k->...", q, np.asarray(reference, dtype=np.float64)) < 0
    q[flip] = -q[flip]
    return q


def quat_sign_continuous(quats) -> np.ndarray:
    """Make a sequence of quaternions sign-continuous along axis 0.

    Args:
        quats: ``(F, ..., 4)`` quaternions, frame first.

    Returns:
        ``(F, ..., 4)`` float64 copy where every frame is :func:`align_quat_signs`-ed to the
        frame before it.
    """
    q = np.array(quats, dtype=np.float64)
    if q.shape[0] < 2:
        return q
    # frame f is flipped when its dot with the (already aligned) frame f - 1 is negative: the
    # sign of frame f is the product of the raw dots' signs since the last zero dot (which
    # keeps the frame as it is), computed for all frames at once
    dots = np.einsum("f...k,f...k->f...", q[1:], q[:-1])
    negative = np.concatenate([np.zeros_like(dots[:1], dtype=np.int64),
                               np.cumsum(dots < 0, axis=0)])
    index = np.arange(q.shape[0]).reshape((-1,) + (1,) * (dots.ndim - 1))
    reset = np.concatenate([np.ones_like(dots[:1], dtype=bool), dots == 0])
    last_reset = np.maximum.accumulate(np.where(reset, index, 0), axis=0)
    parity = (negative - np.take_along_axis(negative, last_reset, axis=0)) % 2
    q[parity == 1] *= -1.0
    return q
