"""Lab code [8]: the front of the pig bends up and down, a local, position-dependent rotation."""

from __future__ import annotations

import numpy as np
from _lab import PIG_UPRIGHT, load_pig

from warpskin.deform.rigid import Bend
from warpskin.scene import Scene
from warpskin.timeline import Timeline


def build_scene(frames: int = 96, fps: float = 24.0, max_angle: float = 0.9) -> Scene:
    """Everything in front of the plane z = −0.05 bends about x over a 0.45 m slab."""
    pig = load_pig()
    scene = Scene("pig_front_bend", timeline=Timeline(frames, fps),
                  description="Bend of the pig's front part (z < -0.05) about the x axis.")
    bend = Bend(
        angle=lambda t: max_angle * np.sin(2.0 * np.pi * t),
        length=0.45,
        origin=(0.0, 0.03, -0.05),
        direction=(0.0, 0.0, -1.0),
        axis=(1.0, 0.0, 0.0),
    )
    scene.add(pig, deformers=[bend], transform=PIG_UPRIGHT)
    return scene
