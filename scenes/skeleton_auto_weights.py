"""The default scene: the pig with a 5-level skeleton, automatic weights, LBS beside DQS."""

from __future__ import annotations

import numpy as np
from _lab import PIG_UPRIGHT, auto_weights, beside, load_pig

from warpskin.deform.skin import Skinning
from warpskin.rigs import make_pig_rig
from warpskin.scene import Scene
from warpskin.timeline import Timeline


def weight_colors(weights, joint: int) -> np.ndarray:
    """``(V, 3)`` colours: blue where ``joint`` has no weight, red where it has all of it."""
    w = np.where(weights.joint_indices == joint, weights.joint_weights, 0.0).sum(axis=1)
    middle = 1.0 - np.abs(2.0 * w - 1.0)
    return np.column_stack([0.25 + 0.7 * w, 0.3 + 0.2 * middle, 0.95 - 0.7 * w])


def build_scene(frames: int = 96, fps: float = 24.0, method: str = "both", influences: int = 4,
                color_joint: str | None = "head", amplitude: float = 1.0,
                weights: str = "heat") -> Scene:
    """body → spine → head → snout → snout_tip, ears and legs; automatic weights.

    Args:
        method: ``"lbs"``, ``"dqs"`` or ``"both"`` (two pigs, LBS left, DQS right).
        influences: Joints per vertex (K, 1 to 8).
        color_joint: Joint whose weights colour the mesh (``displayColor``), or None.
        amplitude: Scales every joint angle of the animation.
        weights: ``"heat"`` (bone heat, default: closer to artists' weights, docs/WEIGHTS.md)
            or ``"distance"`` (inverse-square distance to the bones, the default until #12).
    """
    methods = ["lbs", "dqs"] if method == "both" else [method]
    scene = Scene("skeleton_auto_weights", timeline=Timeline(frames, fps),
                  description=f"Pig skinned by a joint hierarchy with automatic {weights} weights "
                              "(LBS, DQS).")
    for k, name in enumerate(methods):
        pig = load_pig()
        skeleton, animation = make_pig_rig(amplitude=amplitude)
        skin = auto_weights(pig, skeleton, weights, influences=influences)
        colors = (None if color_joint is None
                  else weight_colors(skin, skeleton.index(color_joint)))
        placement = PIG_UPRIGHT if len(methods) == 1 else beside((k - 0.5) * 0.8)
        scene.add(pig, skinning=Skinning(skeleton, animation, skin, method=name),
                  name=f"pig_{name}", transform=placement, display_color=colors)
    return scene
