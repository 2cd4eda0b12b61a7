"""Lab code [9]: only the vertices inside a sphere around the head turn, rigidly (see the tear)."""

from __future__ import annotations

from _lab import HEAD_CENTER, HEAD_RADIUS, NECK_PIVOT, PIG_UPRIGHT, load_pig, nod

from warpskin.deform.influence import InfluenceSphere
from warpskin.scene import Scene
from warpskin.timeline import Timeline


def build_scene(frames: int = 96, fps: float = 24.0, amplitude: float = 0.5) -> Scene:
    pig = load_pig()
    scene = Scene("pig_head_rigid", timeline=Timeline(frames, fps),
                  description="Head nod: vertices inside the head sphere rotate rigidly.")
    head = InfluenceSphere(HEAD_CENTER, HEAD_RADIUS, nod(amplitude), (1.0, 0.0, 0.0), NECK_PIVOT,
                           falloff="rigid", name="head")
    scene.add(pig, deformers=[head], transform=PIG_UPRIGHT)
    return scene
