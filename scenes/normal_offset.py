"""Lab code [5]: y = x + λ(t)·n on a sphere, a cube and the pig (normals from the 1-star)."""

from __future__ import annotations

import numpy as np
from _lab import beside, load_pig

from warpskin import Mesh
from warpskin.deform.surface import NormalOffset
from warpskin.scene import Scene
from warpskin.scenes import data_path
from warpskin.timeline import Timeline
from warpskin.transforms import scale_matrix, translation_matrix


def build_scene(frames: int = 96, fps: float = 24.0, distance: float = 0.05,
                normals: str = "current", weighting: str = "area") -> Scene:
    """λ(t) = distance · sin(2πt): each mesh inflates, then deflates.

    Args:
        normals: ``"current"`` (recomputed every frame) or ``"rest"``.
        weighting: Vertex-normal weighting: ``"uniform"``, ``"area"`` or ``"angle"``.
    """
    scene = Scene("normal_offset", timeline=Timeline(frames, fps),
                  description="Offset along vertex normals, λ(t) = d·sin(2πt), sphere/cube/pig.")

    def lam(t: float) -> float:
        return distance * np.sin(2.0 * np.pi * t)

    def offset():
        return [NormalOffset(lam, normals=normals, weighting=weighting)]

    sphere = Mesh.load(data_path("sphere.off"))
    cube = Mesh.load(data_path("cube_quad.off"))
    scene.add(sphere, deformers=offset(), transform=translation_matrix((-1.2, 0.0, 0.0)))
    # the cube (side 2) is drawn at a quarter of its size; λ acts in its own units
    scene.add(cube, deformers=offset(), name="cube",
              transform=translation_matrix((0.0, 0.0, 0.0)) @ scale_matrix(0.25))
    scene.add(load_pig(), deformers=offset(), name="pig", transform=beside(1.0))
    return scene
