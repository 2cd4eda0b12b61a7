"""Discrete Gaussian and mean curvature per vertex, computed by a Warp kernel.

Definitions (Meyer, Desbrun, Schröder & Barr, "Discrete differential-geometry operators for
triangulated 2-manifolds", 2003), for vertex ``i`` with interior angles ``θ_f`` in its faces:

* **mixed area** ``A_i``: the Voronoi area of ``i`` inside each non-obtuse face, half the face
  area for a face obtuse at ``i``, a quarter for a face obtuse elsewhere (the areas tile the
  surface exactly);
* **angle defect** ``δ_i = 2π − Σ θ_f`` inside, ``π − Σ θ_f`` on a boundary (the geodesic
  curvature of the boundary polygon at ``i``);
* **Gaussian curvature** ``K_i = δ_i / A_i`` (m⁻²);
* **mean curvature** ``H_i = n_i · (1 / 4A_i) Σ_j (cot α_ij + cot β_ij)(x_i − x_j)`` (m⁻¹), the
  cotangent Laplacian along the area-weighted normal ``n_i``; with counter-clockwise faces
  (outward normals) a convex surface has ``H > 0`` (a sphere of radius r: ``H = 1/r``).

Discrete Gauss–Bonnet: ``Σ_i δ_i = 2π χ`` for every *manifold* triangle mesh (no edge in
more than two faces, one fan of faces around each vertex) whose boundary vertices use
``π − Σθ`` — for a closed mesh it is the sum of the interior defects alone. On a non-manifold
mesh the sum is meaningless (:func:`curvature_statistics` says so). On a boundary ``K``
mixes surface and boundary curvature and ``H`` misses the boundary term: both are reported but
flagged in :attr:`Curvature.boundary`. A vertex in no face gets zeros.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from .kernels import curvature as kc
from .launch import launch_elements
from .mesh import Mesh, warn_unwelded
from .normals import check_orientation, resolve_device_points

__all__ = ["Curvature", "compute_curvature", "curvature_statistics"]


@dataclass(frozen=True)
class Curvature:
    """Per-vertex curvature of a mesh (host float64 copies).

    Attributes:
        gaussian: ``(V,)`` Gaussian curvature ``K`` (m⁻²).
        mean: ``(V,)`` mean curvature ``H`` (m⁻¹), positive where convex.
        area: ``(V,)`` mixed Voronoi area (m²).
        angle_defect: ``(V,)`` angle defect (radians), boundary vertices ``π − Σθ``.
        boundary: ``(V,)`` bool, True on a boundary (K there includes the boundary's turning).
        nonmanifold_edges: Edges in more than two faces.
        nonmanifold_vertices: Vertices with more than one fan (pieces touching at a point).
    """

    gaussian: np.ndarray
    mean: np.ndarray
    area: np.ndarray
    angle_defect: np.ndarray
    boundary: np.ndarray
    nonmanifold_edges: int = 0
    nonmanifold_vertices: int = 0

    @property
    def manifold(self) -> bool:
        """True when Gauss–Bonnet applies (no non-manifold edge or vertex)."""
        return self.nonmanifold_edges == 0 and self.nonmanifold_vertices == 0

    @property
    def total_gaussian(self) -> float:
        """``Σ δ_i`` in radians: ``2π χ`` by discrete Gauss–Bonnet."""
        return float(np.sum(self.angle_defect))


def _boundary_mask(mesh: Mesh, device: wp.context.Device) -> wp.array:
    def upload():
        flags = mesh.topology.boundary_vertices.astype(np.int32)
        return wp.array(flags, dtype=wp.int32, device=device)

    return mesh.cached(("vertex_is_boundary", str(device)), upload)


def compute_curvature(
    mesh: Mesh,
    points: wp.array | np.ndarray | None = None,
    *,
    device: wp.context.Device | str | None = None,
) -> Curvature:
    """Gaussian and mean curvature of every vertex.

    Args:
        mesh: The mesh (its topology gives the boundary vertices).
        points: Optional ``(V, 3)`` numpy or ``(V,)`` ``wp.vec3`` positions replacing the
            mesh's points (same connectivity).
        device: Warp device; Warp's default when None.

    Returns:
        A :class:`Curvature`.

    Raises:
        MeshError: If ``points`` has the wrong shape or device.
    """
    check_orientation(mesh, "mean curvature signs", stacklevel=3)
    warn_unwelded(mesh, "curvature", stacklevel=3)
    device_mesh, device_points, _ = resolve_device_points(mesh, points, device)
    dev = device_mesh.device
    v = device_mesh.vertex_count
    outputs = [wp.empty(v, dtype=wp.float32, device=dev) for _ in range(4)]
    launch_elements(
        kc.compute_vertex_curvature_kernel,
        v,
        inputs=[device_points, device_mesh.faces, device_mesh.star_offsets,
                device_mesh.star_faces, _boundary_mask(mesh, dev)],
        outputs=outputs,
        device=dev,
    )
    gaussian, mean, area, defect = (a.numpy().astype(np.float64) for a in outputs)
    topo = mesh.topology
    return Curvature(gaussian=gaussian, mean=mean, area=area, angle_defect=defect,
                     boundary=topo.boundary_vertices.copy(),
                     nonmanifold_edges=int(topo.nonmanifold_edges.shape[0]),
                     nonmanifold_vertices=int(np.count_nonzero(topo.nonmanifold_vertices)))


def curvature_statistics(curvature: Curvature) -> dict:
    """The ``warpskin info --curvature`` keys.

    Returns:
        ``{"gaussian_curvature": {min, mean, max}, "mean_curvature": {min, mean, max},
        "total_gaussian_curvature": Σδ, "boundary_vertices": n}``; the min/mean/max are over
        interior vertices in at least one face (all such vertices when every one is on a
        boundary). A non-manifold mesh adds ``"total_gaussian_curvature_note"``: the sum is
        meaningless there (Gauss–Bonnet holds for manifold meshes).
    """
    used = curvature.area > 0
    interior = used & ~curvature.boundary
    pick = interior if interior.any() else used

    def stats(values: np.ndarray) -> dict:
        chosen = values[pick] if pick.any() else np.zeros(1)
        return {"min": float(chosen.min()), "mean": float(chosen.mean()),
                "max": float(chosen.max())}

    result = {
        "gaussian_curvature": stats(curvature.gaussian),
        "mean_curvature": stats(curvature.mean),
        "total_gaussian_curvature": curvature.total_gaussian,
        "boundary_vertices": int(np.count_nonzero(curvature.boundary)),
    }
    if not curvature.manifold:
        result["total_gaussian_curvature_note"] = (
            f"meaningless: the mesh is not manifold ({curvature.nonmanifold_edges} edge(s) in "
            f"more than two faces, {curvature.nonmanifold_vertices} vertex(es) with several "
            "fans); Gauss–Bonnet holds for manifold meshes"
        )
    return result
