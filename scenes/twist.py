"""Lab code [7]: an angle that depends on the vertex position twists the pig about its length."""

from __future__ import annotations

import numpy as np
from _lab import PIG_UPRIGHT, load_pig

from warpskin.deform.rigid import Twist
from warpskin.scene import Scene
from warpskin.timeline import Timeline


def build_scene(frames: int = 96, fps: float = 24.0, max_angle: float = np.pi / 2) -> Scene:
    """Twist angle θ(x) = rate(t) · (x − c)·z: ±``max_angle`` at the pig's ends at the peak."""
    pig = load_pig()
    lo, hi = pig.bounds
    middle = 0.5 * (lo + hi)
    half_length = 0.5 * (hi[2] - lo[2])
    scene = Scene("twist", timeline=Timeline(frames, fps),
                  description="Twist about the pig's long axis (z), angle proportional to z.")

    def rate(t: float) -> float:  # radians per metre, swinging back and forth
        return max_angle / half_length * np.sin(2.0 * np.pi * t)

    scene.add(pig, deformers=[Twist(rate, (0.0, 0.0, 1.0), middle)], transform=PIG_UPRIGHT)
    return scene
