"""Quaternion arrays ``(..., 4)`` ``(x, y, z, w)`` on the host (numpy float64), broadcasting.

Thin batched forms of :mod:`warpskin.transforms` for motion work over many frames at once;
the products and slerp are :mod:`warpskin.animation`'s row-wise ones (one copy of each).
"""

from __future__ import annotations

import numpy as np

from ..animation import _quat_multiply_rows, _slerp_rows

__all__ = [
    "perpendicular",
    "qangle",
    "qconj",
    "qmul",
    "qrotate",
    "qslerp",
    "quat_exp",
    "quat_log",
    "rotation_between",
]


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products ``a ⊗ b`` (apply ``b`` first) of broadcastable ``(..., 4)`` arrays."""
    a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
    shape = a.shape
    return _quat_multiply_rows(a.reshape(-1, 4), b.reshape(-1, 4)).reshape(shape)


def qconj(q: np.ndarray) -> np.ndarray:
    """Conjugates (inverses of unit quaternions) of ``(..., 4)`` quaternions."""
    out = np.array(q, dtype=np.float64)
    out[..., :3] *= -1.0
    return out


def qrotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors ``v`` ``(..., 3)`` rotated by unit quaternions ``q`` ``(..., 4)`` (broadcast)."""
    q = np.asarray(q, np.float64)
    v = np.asarray(v, np.float64)
    x, y, z, w = q[..., 0:1], q[..., 1:2], q[..., 2:3], q[..., 3:4]
    vx, vy, vz = v[..., 0:1], v[..., 1:2], v[..., 2:3]
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    return np.concatenate([vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz),
                           vz + w * tz + (x * ty - y * tx)], axis=-1)


def qslerp(a: np.ndarray, b: np.ndarray, u) -> np.ndarray:
    """Shortest-arc slerp from unit ``a`` (``u = 0``) to unit ``b`` (``u = 1``), broadcast."""
    a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
    shape = a.shape
    u = np.broadcast_to(np.asarray(u, np.float64), shape[:-1]).reshape(-1)
    return _slerp_rows(a.reshape(-1, 4), b.reshape(-1, 4), u).reshape(shape)


def qangle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles (radians, ``[0, π]``) of the rotations taking unit ``a`` to unit ``b``."""
    dot = np.abs(np.einsum("...k,...k->...", np.asarray(a, float), np.asarray(b, float)))
    return 2.0 * np.arccos(np.minimum(dot, 1.0))


def perpendicular(u: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to ``u`` ``(3,)``.

    ``x × u`` normalized, or ``y × u`` when ``u`` is near the x axis: the device's
    ``kernels.ik.any_perpendicular``.
    """
    axis = np.cross([1.0, 0.0, 0.0], u)
    if np.linalg.norm(axis) < 1e-3 * max(float(np.linalg.norm(u)), 1e-300):
        axis = np.cross([0.0, 1.0, 0.0], u)
    return axis / np.linalg.norm(axis)


def rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The shortest-arc unit quaternion turning direction ``u`` ``(3,)`` onto ``v`` ``(3,)``.

    Identity when either is zero; a half turn about :func:`perpendicular` ``(u)`` when they
    are opposite. Turning ``v`` onto ``u`` gives the inverse rotation exactly (up to rounding).
    """
    u = np.asarray(u, np.float64)
    v = np.asarray(v, np.float64)
    nu, nv = np.linalg.norm(u), np.linalg.norm(v)
    if nu < 1e-12 or nv < 1e-12:
        return np.array([0.0, 0.0, 0.0, 1.0])
    u, v = u / nu, v / nv
    dot = float(np.dot(u, v))
    if dot < -1.0 + 1e-12:
        return np.append(perpendicular(u), 0.0)
    q = np.append(np.cross(u, v), 1.0 + dot)
    return q / np.linalg.norm(q)


def quat_exp(v) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` ``(x, y, z, w)`` of rotation vectors ``v`` ``(..., 3)``."""
    v = np.asarray(v, np.float64)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    # sin(a/2)/a, with its limit 1/2 at 0
    factor = np.where(angle > 1e-12, np.sin(0.5 * angle) / np.where(angle > 1e-12, angle, 1.0),
                      0.5)
    return np.concatenate([factor * v, np.cos(0.5 * angle)], axis=-1)


def quat_log(q) -> np.ndarray:
    """Rotation vectors ``(..., 3)`` (radians, angles in ``[0, π]``) of unit quaternions ``q``."""
    q = np.asarray(q, np.float64)
    q = np.where(q[..., 3:] < 0, -q, q)
    s = np.linalg.norm(q[..., :3], axis=-1, keepdims=True)
    factor = np.where(s > 1e-12, 2.0 * np.arctan2(s, q[..., 3:]) / np.where(s > 1e-12, s, 1.0),
                      2.0)
    return factor * q[..., :3]
