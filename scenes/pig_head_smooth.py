"""Lab code [10]: the head turns with a smooth falloff; matrix (left) vs rotation blend (right)."""

from __future__ import annotations

from _lab import HEAD_CENTER, HEAD_RADIUS, NECK_PIVOT, beside, load_pig, nod

from warpskin.deform.influence import InfluenceSphere
from warpskin.scene import Scene
from warpskin.timeline import Timeline


def build_scene(frames: int = 96, fps: float = 24.0, amplitude: float = 0.7, beta: float = 4.0,
                blend: str = "both") -> Scene:
    """f(x) = 1 − (‖x − c‖/r)^β inside the head sphere.

    Args:
        blend: ``"matrix"`` (the lab's f·R + (1 − f)·I), ``"rotation"`` (rotate by f·θ) or
            ``"both"``, two pigs side by side.
    """
    blends = ["matrix", "rotation"] if blend == "both" else [blend]
    scene = Scene("pig_head_smooth", timeline=Timeline(frames, fps),
                  description="Head nod with smooth falloff: matrix blend vs rotation blend.")
    for k, mode in enumerate(blends):
        head = InfluenceSphere(HEAD_CENTER, HEAD_RADIUS, nod(amplitude), (1.0, 0.0, 0.0),
                               NECK_PIVOT, falloff="smooth", beta=beta, blend=mode, name="head")
        offset = 0.0 if len(blends) == 1 else (k - 0.5) * 0.8
        scene.add(load_pig(), deformers=[head], name=f"pig_{mode}", transform=beside(offset))
    return scene
