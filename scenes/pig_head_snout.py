"""Lab code [11]: nested influences, the snout wiggles inside the nodding head (4×4 composition)."""

from __future__ import annotations

import numpy as np
from _lab import (
    HEAD_CENTER,
    HEAD_RADIUS,
    NECK_PIVOT,
    PIG_UPRIGHT,
    SNOUT_CENTER,
    SNOUT_PIVOT,
    SNOUT_RADIUS,
    load_pig,
    nod,
)

from warpskin.deform.influence import InfluenceHierarchy, InfluenceSphere
from warpskin.scene import Scene
from warpskin.timeline import Timeline


def build_scene(frames: int = 96, fps: float = 24.0, falloff: str = "smooth") -> Scene:
    """y = R1(R2(x − c2) + c2 − c1) + c1: head (R1 about the neck), snout (R2) inside it."""
    pig = load_pig()
    scene = Scene("pig_head_snout", timeline=Timeline(frames, fps),
                  description="Head nods while the snout, a child influence, turns side to side.")
    head = InfluenceSphere(HEAD_CENTER, HEAD_RADIUS, nod(0.5), (1.0, 0.0, 0.0), NECK_PIVOT,
                           falloff=falloff, beta=4.0, name="head")
    snout = InfluenceSphere(SNOUT_CENTER, SNOUT_RADIUS,
                            lambda t: 0.6 * np.sin(6.0 * np.pi * t), (0.0, 1.0, 0.0), SNOUT_PIVOT,
                            falloff=falloff, beta=4.0, name="snout")
    scene.add(pig, deformers=[InfluenceHierarchy([head, snout], [-1, 0], name="head_snout")],
              transform=PIG_UPRIGHT)
    return scene
