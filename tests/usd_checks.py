"""Shared test helpers: a tube mesh to skin, and OpenUSD's own skinning of a written rig.

Used by test_usd_skel.py, test_skel_scales.py and test_character.py to compare warpskin's baked
points with what UsdSkel (its skinning query) computes from the ``SkelRoot`` warpskin wrote.
"""

from __future__ import annotations

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel

from warpskin import Mesh


def tube(*, rings: int = 13, segments: int = 16, radius: float = 0.2,
         length: float = 2.0) -> Mesh:
    """An open tube along +y from y = 0 to ``length``, counter-clockwise seen from outside.

    Args:
        rings: Rings of vertices along the axis (≥ 2).
        segments: Vertices per ring (≥ 3).
        radius: Tube radius (scene units).
        length: Tube length along +y (scene units).

    Returns:
        A ``Mesh`` named ``"tube"`` with ``rings · segments`` points and
        ``2 · (rings − 1) · segments`` triangles.
    """
    angles = 2 * np.pi * np.arange(segments) / segments
    heights = np.linspace(0.0, length, rings)
    points = np.array([[radius * np.cos(a), h, -radius * np.sin(a)]
                       for h in heights for a in angles])
    faces = []
    for r in range(rings - 1):
        for s in range(segments):
            a, b = r * segments + s, r * segments + (s + 1) % segments
            c, d = a + segments, b + segments
            faces += [[a, b, d], [a, d, c]]
    return Mesh(points, np.array(faces), name="tube")


def usd_skinned_points(path, root_path: str, frames: int | None = None, *,
                       mesh: str = "mesh") -> np.ndarray:
    """``(frames, V, 3)`` points OpenUSD's own skinning computes from a written rig.

    Args:
        path: The USD file.
        root_path: Prim path of the ``SkelRoot``; its children ``mesh`` and ``skeleton`` are
            the skinned mesh and its skeleton (the layout warpskin writes).
        frames: Time codes ``0 .. frames − 1``; None: ``0`` to the stage's end time code.
        mesh: Name of the skinned mesh under the root (a shared rig's meshes are named after
            their objects: ``Torso``, ``Head`` ...).

    Returns:
        The skinned points of each frame, float64.
    """
    stage = Usd.Stage.Open(str(path))
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath(root_path))
    cache.Populate(root, Usd.PrimDefaultPredicate)
    prim = stage.GetPrimAtPath(f"{root_path}/{mesh}")
    query = cache.GetSkinningQuery(prim)
    skel_query = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath(f"{root_path}/skeleton")))
    if frames is None:
        frames = int(stage.GetEndTimeCode()) + 1
    out = []
    for frame in range(frames):
        transforms = skel_query.ComputeSkinningTransforms(frame)
        points = UsdGeom.Mesh(prim).GetPointsAttr().Get()
        assert query.ComputeSkinnedPoints(transforms, points, frame)
        out.append(np.asarray(points, dtype=np.float64))
    return np.stack(out)
