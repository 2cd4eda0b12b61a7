"""Lab code [6]: the whole pig rotates; its angle, then its axis, then its centre vary with t."""

from __future__ import annotations

import numpy as np
from _lab import PIG_UPRIGHT, load_pig

from warpskin.deform.rigid import Rotate
from warpskin.params import Keyframes
from warpskin.scene import Scene
from warpskin.timeline import Timeline


def build_scene(frames: int = 96, fps: float = 24.0, turns: float = 1.0) -> Scene:
    pig = load_pig()
    lo, hi = pig.bounds
    middle = 0.5 * (lo + hi)
    snout = np.array([middle[0], middle[1], lo[2]])
    scene = Scene("global_rotation", timeline=Timeline(frames, fps),
                  description="Rotation of the whole pig: angle, axis and centre vary with t.")
    # Angle: `turns` full turns over the animation. Axis: +y for the first half, then it tilts
    # towards +x. Centre: the middle of the bounding box, sliding to the snout in the last third.
    angle = Keyframes([0.0, 1.0], [0.0, 2.0 * np.pi * turns])
    axis = Keyframes([0.0, 0.5, 1.0], [[0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    center = Keyframes([0.0, 0.66, 1.0], [middle, middle, snout])
    scene.add(pig, deformers=[Rotate(angle, axis, center)], transform=PIG_UPRIGHT)
    return scene
