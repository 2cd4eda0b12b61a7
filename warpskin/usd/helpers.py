"""Helper prims (guide purpose): influence spheres and skeleton bones.

They show viewers what drives the mesh. Both are time-sampled every frame and live in the
mesh's coordinates under the object's placement.
"""

from __future__ import annotations

import numpy as np
from pxr import Sdf, Usd, UsdGeom, Vt

from ..deform.base import SphereHelper
from ..scene import prim_name
from ..transforms import translation_matrix
from .stage import set_transform, vec3f_array

__all__ = ["BoneCurvesWriter", "SphereHelperWriter", "bone_curve_points"]


class SphereHelperWriter:
    """Influence spheres as ``UsdGeom.Sphere`` prims with time-sampled transform and radius.

    Args:
        stage: The stage.
        parent: Path of the Scope/Xform the spheres go under.
        transform: ``(4, 4)`` placement of the mesh they belong to (column-vector).
        color: RGB display colour.
    """

    def __init__(
        self,
        stage: Usd.Stage,
        parent: Sdf.Path,
        *,
        transform: np.ndarray | None = None,
        color: tuple[float, float, float] = (1.0, 0.55, 0.1),
    ):
        self.stage = stage
        self.parent = parent
        self.transform = np.eye(4) if transform is None else np.asarray(transform, float)
        self.color = color
        self._spheres: dict[str, UsdGeom.Sphere] = {}

    def _sphere(self, name: str) -> UsdGeom.Sphere:
        sphere = self._spheres.get(name)
        if sphere is None:
            path = self.parent.AppendChild(prim_name(name))
            sphere = UsdGeom.Sphere.Define(self.stage, path)
            sphere.CreatePurposeAttr(UsdGeom.Tokens.guide)
            sphere.CreateDisplayColorAttr(Vt.Vec3fArray([self.color]))
            sphere.CreateDisplayOpacityAttr(Vt.FloatArray([0.3]))
            sphere.AddTransformOp()
            self._spheres[name] = sphere
        return sphere

    def write_frame(self, frame: float, helpers: list[SphereHelper]) -> None:
        """Time-sample centre (as the prim transform), radius and extent of each helper."""
        time = Usd.TimeCode(frame)
        for helper in helpers:
            sphere = self._sphere(helper.name)
            radius = float(helper.radius)
            matrix = self.transform @ translation_matrix(np.asarray(helper.center, float))
            set_transform(sphere, matrix, time)
            sphere.GetRadiusAttr().Set(radius, time)
            extent = np.array([[-radius] * 3, [radius] * 3], np.float32)
            sphere.GetExtentAttr().Set(vec3f_array(extent), time)


def bone_curve_points(joint_world: np.ndarray, joint_parent: np.ndarray) -> np.ndarray:
    """``(B, 2, 3)`` end points of the bone curves (parent joint, child joint), from world matrices.

    Not to be confused with ``warpskin.weights.bone_segments`` (the segments used to compute
    skin weights, with leaf bones extended): this is only what the bone curves draw.

    Args:
        joint_world: ``(J, 4, 4)`` world (mesh-space) joint transforms, column-vector (or
            ``(F, J, 4, 4)``: ``(F, B, 2, 3)`` for ``F`` frames).
        joint_parent: ``(J,)`` parent index per joint, −1 for a root.
    """
    parent = np.asarray(joint_parent)
    children = np.flatnonzero(parent >= 0)
    origins = np.asarray(joint_world)[..., :3, 3]
    return np.stack([origins[..., parent[children], :], origins[..., children, :]], axis=-2)


class BoneCurvesWriter:
    """Skeleton bones as linear ``UsdGeom.BasisCurves`` (one 2-point curve per bone).

    Args:
        stage: The stage.
        path: Prim path of the curves.
        bone_count: Number of bones ``B`` (joints that have a parent).
        width: Curve width in scene units.
        transform: ``(4, 4)`` placement of the skinned mesh (column-vector).
    """

    def __init__(
        self,
        stage: Usd.Stage,
        path: Sdf.Path,
        bone_count: int,
        *,
        width: float,
        transform: np.ndarray | None = None,
    ):
        self.curves = UsdGeom.BasisCurves.Define(stage, path)
        self.curves.CreateTypeAttr(UsdGeom.Tokens.linear)
        self.curves.CreatePurposeAttr(UsdGeom.Tokens.guide)
        counts = Vt.IntArray.FromNumpy(np.full(bone_count, 2, np.int32))
        self.curves.CreateCurveVertexCountsAttr(counts)
        self.curves.CreateWidthsAttr(Vt.FloatArray([float(width)]))
        self.curves.SetWidthsInterpolation(UsdGeom.Tokens.constant)
        self.curves.CreateDisplayColorAttr(Vt.Vec3fArray([(0.1, 0.8, 0.95)]))
        if transform is not None:
            set_transform(self.curves, transform)
        self.bone_count = bone_count
        self._points = self.curves.GetPointsAttr()
        self._extent = self.curves.GetExtentAttr()
        self._widths = self.curves.GetWidthsAttr().Get()

    def write_frame(self, frame: float, segments: np.ndarray) -> None:
        """Time-sample the bones' end points ``(B, 2, 3)`` and the extent."""
        time = Usd.TimeCode(frame)
        points = vec3f_array(np.asarray(segments).reshape(-1, 3), "bone end points")
        extent = UsdGeom.Curves.ComputeExtent(points, self._widths)
        with Sdf.ChangeBlock():  # one change notification for the two
            self._points.Set(points, time)
            self._extent.Set(extent, time)
