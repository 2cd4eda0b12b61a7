"""The USD point cache: a mesh whose points, normals and extent are time-sampled per frame."""

from __future__ import annotations

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom

from ..mesh import Mesh
from .stage import define_mesh, set_transform, vec3f_array

__all__ = ["PointCacheWriter", "points_extent"]


def points_extent(points: np.ndarray) -> np.ndarray:
    """``(2, 3)`` float32 axis-aligned bounds (minimum, maximum corner) of ``(V, 3)`` points."""
    return np.stack([points.min(axis=0), points.max(axis=0)]).astype(np.float32)


class PointCacheWriter:
    """Writes one mesh as a point cache: topology once, points/normals/extent every frame.

    Args:
        stage: The stage being written.
        path: Prim path of the mesh.
        mesh: The rest mesh (topology and rest points, written without time samples).
        transform: ``(4, 4)`` placement on the prim (column-vector), or None.
        display_color: Optional ``(V, 3)`` colours (``displayColor`` primvar).
        invisible: Author ``visibility = invisible`` (a reference copy next to a rig).
        origin: Optional ``(3,)`` float64 point (the mesh's centre, for a mesh far from the
            origin): points are written relative to it (subtracted in float64, then stored as
            USD's float32) and it is authored as a double-precision ``xformOp:translate`` on
            the prim (after ``transform``), so float32 rounds to the mesh's size, not to its
            distance from the origin. Extents are in the prim's own (relative) space.
    """

    def __init__(
        self,
        stage: Usd.Stage,
        path: Sdf.Path | str,
        mesh: Mesh,
        *,
        transform: np.ndarray | None = None,
        display_color: np.ndarray | None = None,
        invisible: bool = False,
        origin: np.ndarray | None = None,
    ):
        self.mesh = mesh
        self.origin = None
        if origin is not None:
            self.origin = np.asarray(origin, dtype=np.float64).reshape(3)
            mesh = mesh.with_points(mesh.points - self.origin)
        self.usd_mesh = define_mesh(stage, path, mesh, display_color=display_color)
        self.usd_mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        if transform is not None:
            set_transform(self.usd_mesh, transform)
        if self.origin is not None:
            op = self.usd_mesh.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble)
            op.Set(Gf.Vec3d(*self.origin.tolist()))
        if invisible:
            self.usd_mesh.CreateVisibilityAttr(UsdGeom.Tokens.invisible)
        self._points = self.usd_mesh.GetPointsAttr()
        self._normals = self.usd_mesh.GetNormalsAttr()
        self._extent = self.usd_mesh.GetExtentAttr()

    @property
    def prim(self) -> Usd.Prim:
        return self.usd_mesh.GetPrim()

    def write_frame(self, frame: float, points: np.ndarray, normals: np.ndarray | None) -> None:
        """Time-sample ``points`` ``(V, 3)``, ``normals`` ``(V, 3)`` (if given) and the extent."""
        time = Usd.TimeCode(frame)
        if self.origin is not None:
            points = np.asarray(points, dtype=np.float64) - self.origin
        values = vec3f_array(points)
        normal_values = vec3f_array(normals) if normals is not None else None
        # USD's own extent of the Vt array (numpy's min over axis 0 of (V, 3) is 25× slower)
        extent = UsdGeom.PointBased.ComputeExtent(values)
        with Sdf.ChangeBlock():  # one change notification for the three (docs/BAKE.md)
            self._points.Set(values, time)
            if normal_values is not None:
                self._normals.Set(normal_values, time)
            self._extent.Set(extent, time)
