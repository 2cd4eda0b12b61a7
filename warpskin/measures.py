"""Global measures of a triangle mesh: enclosed volume, surface area, mean radius.

Host functions in float64 numpy, used to quantify shrinkage (smoothing) and growth (offset).
Each takes a :class:`~warpskin.mesh.Mesh` and optional replacement points (numpy ``(V, 3)`` or
a ``wp.vec3`` array, copied to the host).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .errors import MeshError
from .mesh import Mesh

__all__ = ["enclosed_volume", "mean_radius", "surface_area"]


def _points(mesh: Mesh, points) -> np.ndarray:
    if points is None:
        return np.asarray(mesh.points, dtype=np.float64)
    array = points.numpy() if isinstance(points, wp.array) else np.asarray(points)
    array = np.asarray(array, dtype=np.float64)
    if array.shape != (mesh.vertex_count, 3):
        raise MeshError(f"points must have shape ({mesh.vertex_count}, 3), got {array.shape}")
    return array


def enclosed_volume(mesh: Mesh, points: np.ndarray | wp.array | None = None) -> float:
    """Signed volume enclosed by the surface, by the divergence theorem (m³).

    ``V = Σ_f (x_a · (x_b × x_c)) / 6`` over counter-clockwise triangles: positive for a closed
    surface with outward normals, independent of the origin only when the surface is closed.
    """
    p = _points(mesh, points)
    f = mesh.faces
    a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)


def surface_area(mesh: Mesh, points: np.ndarray | wp.array | None = None) -> float:
    """Total triangle area (m²)."""
    p = _points(mesh, points)
    f = mesh.faces
    cross = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    return float(0.5 * np.linalg.norm(cross, axis=1).sum())


def mean_radius(mesh: Mesh, points: np.ndarray | wp.array | None = None) -> float:
    """Mean distance of the vertices used by faces to their centroid (m)."""
    p = _points(mesh, points)
    used = np.zeros(mesh.vertex_count, dtype=bool)
    used[mesh.faces.ravel()] = True
    q = p[used]
    return float(np.linalg.norm(q - q.mean(axis=0), axis=1).mean())
