"""Any mesh skinned by a chain of N joints along its longest side (a snake-like wave); timings."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from warpskin import Mesh
from warpskin.animation import JointTrack, SkeletonAnimation, axis_angle_rotation
from warpskin.deform.skin import Skinning
from warpskin.rigs import cylinder_mesh
from warpskin.scene import Scene
from warpskin.scenes import data_path
from warpskin.skeleton import Skeleton
from warpskin.timeline import Timeline


def chain_skeleton(mesh: Mesh, joints: int) -> tuple[Skeleton, int]:
    """``joints`` joints evenly spaced on the bounding box's centre line along its longest axis."""
    lo, hi = mesh.bounds
    axis = int(np.argmax(hi - lo))
    center = 0.5 * (lo + hi)
    positions = np.repeat(center[None], joints, axis=0)
    positions[:, axis] = np.linspace(lo[axis], hi[axis], joints + 1)[:-1]
    names = [f"j{k:02d}" for k in range(joints)]
    parents = [None] + names[:-1]
    return Skeleton.from_positions(names, parents, positions), axis


def build_scene(frames: int = 240, fps: float = 24.0, mesh: str = "cow.off",
                vertices: int | None = None, joints: int = 16, method: str = "lbs",
                influences: int = 4, amplitude: float = 0.25) -> Scene:
    """Chain skinning of a mesh file or of a generated tube.

    Args:
        mesh: A bundled mesh name (``data/``) or a path to any mesh file.
        vertices: When given, skin a generated closed tube of about this many vertices instead.
        joints: Joints in the chain (J ≥ 2).
        method: ``"lbs"`` or ``"dqs"``.
        influences: Joints per vertex (K).
        amplitude: Peak angle of each joint, radians.
    """
    if vertices is not None:
        side = max(int(np.sqrt(vertices)), 3)
        model = cylinder_mesh(length=1.0, radius=0.1, sides=side, rings=max(vertices // side, 2))
        model.name = "tube"
    else:
        path = Path(mesh)
        model = Mesh.load(path if path.is_file() else data_path(mesh))
    skeleton, axis = chain_skeleton(model, int(joints))
    bend_axis = np.eye(3)[(axis + 1) % 3]
    tracks = {
        name: JointTrack(rotation=axis_angle_rotation(
            bend_axis, lambda t, k=k: amplitude * np.sin(2.0 * np.pi * (2.0 * t - k / joints))))
        for k, name in enumerate(skeleton.names) if k > 0
    }
    animation = SkeletonAnimation(skeleton, tracks)
    scene = Scene("chain_skinning", timeline=Timeline(frames, fps),
                  description=f"{model.vertex_count}-vertex mesh skinned by a "
                              f"{joints}-joint chain.")
    scene.add(model, name=model.name or "mesh",
              skinning=Skinning(skeleton, animation, method=method,
                                weight_options={"influences": influences, "warn": False}))
    return scene
