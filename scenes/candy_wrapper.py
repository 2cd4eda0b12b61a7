"""Candy wrapper: a cylinder twisted by two bones, LBS (collapses) beside DQS (keeps its volume)."""

from __future__ import annotations

import numpy as np

from warpskin.deform.skin import Skinning
from warpskin.rigs import make_candy_wrapper
from warpskin.scene import Scene
from warpskin.timeline import Timeline
from warpskin.transforms import translation_matrix


def build_scene(frames: int = 48, fps: float = 24.0, method: str = "both",
                twist: float = np.pi) -> Scene:
    """The second bone turns about the cylinder's axis by ``twist · t`` radians.

    Args:
        method: ``"lbs"``, ``"dqs"`` or ``"both"`` (LBS at y = +0.2, DQS at y = −0.2).
        twist: Final twist angle in radians (π: LBS pinches the middle to a point).
    """
    methods = ["lbs", "dqs"] if method == "both" else [method]
    scene = Scene("candy_wrapper", timeline=Timeline(frames, fps),
                  description="Two-bone cylinder twisted 0..180 degrees: LBS vs DQS.")
    for k, name in enumerate(methods):
        mesh, skeleton, animation = make_candy_wrapper(twist=twist)
        length = float(mesh.bounds[1][0] - mesh.bounds[0][0])
        skinning = Skinning(skeleton, animation, method=name,
                            weight_options={"leaf_length": length / 2.0})
        offset = 0.0 if len(methods) == 1 else 0.2 - 0.4 * k
        scene.add(mesh, skinning=skinning, name=f"cylinder_{name}",
                  transform=translation_matrix((-length / 2.0, offset, 0.0)))
    return scene
