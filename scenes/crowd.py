"""A crowd: a grid of trotting pigs (or the shared human) at different phases, one launch each."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from _lab import PIG_UPRIGHT, load_pig

from warpskin.crowd import Crowd, CrowdClip, CrowdRig
from warpskin.errors import SceneError
from warpskin.rigs import make_pig_rig
from warpskin.timeline import Timeline
from warpskin.transforms import axis_angle_matrix4, translation_matrix

#: The shared human: ``$WARPSKIN_HUMAN``, else ``rigged/bcn_human.glb`` in
#: ``$WARPSKIN_SHARED_DATA`` or in ``../shared/data`` beside the checkout.
_SHARED = Path(os.environ.get("WARPSKIN_SHARED_DATA")
               or Path(__file__).resolve().parents[1].parent / "shared" / "data")
HUMAN = Path(os.environ.get("WARPSKIN_HUMAN") or _SHARED / "rigged" / "bcn_human.glb")
#: Golden-ratio phase steps: neighbours in the grid never move in step.
PHASE_STEP = 0.6180339887498949


def pig_rig(samples: int = 241) -> CrowdRig:
    """The lab's pig with its 17-joint rig; one looping clip ``trot`` over ``t ∈ [0, 1]``."""
    skeleton, animation = make_pig_rig()
    return CrowdRig("pig", skeleton, [load_pig()],
                    clips=[CrowdClip("trot", animation, 1.0, samples=samples)])


def human_rig(path: str | os.PathLike = HUMAN) -> CrowdRig:
    """The shared human (3 meshes, 54 joints, one clip), through ``warpskin.load_character``."""
    from warpskin.importers import load_character

    return CrowdRig.from_character(load_character(path), name="human")


def grid_transforms(rows: int, columns: int, spacing: float, base: np.ndarray,
                    turn: float = 0.35) -> list[np.ndarray]:
    """Placements on a ``rows × columns`` grid in the x–z plane, each turned a little about y."""
    out = []
    for r in range(rows):
        for c in range(columns):
            k = r * columns + c
            yaw = turn * np.sin(2.4 * k)  # a small, irregular heading per instance
            offset = translation_matrix((spacing * (c - (columns - 1) / 2), 0.0,
                                         spacing * (r - (rows - 1) / 2)))
            out.append(offset @ axis_angle_matrix4((0.0, 1.0, 0.0), yaw) @ base)
    return out


def build_scene(rows: int = 4, columns: int = 4, spacing: float | None = None,
                frames: int = 48, fps: float = 24.0, rig: str = "pig",
                loop_seconds: float = 2.0, human: str | None = None,
                method: str = "lbs") -> Crowd:
    """``rows × columns`` instances, each with its own phase, heading and place.

    Args:
        rows, columns: Grid size (``rows · columns`` instances).
        spacing: Metres between neighbours (1.0 for pigs, 2.0 for humans by default).
        frames, fps: The bake's timeline.
        rig: ``"pig"`` (the lab's pig, procedural trot) or ``"human"`` (the shared glTF human
            and its clip).
        loop_seconds: For pigs: seconds per trot cycle.
        human: Path of the human's glTF file (default :data:`HUMAN`).
        method: ``"lbs"`` (linear blend) or ``"dqs"`` (dual quaternion) skinning.
    """
    if rows < 1 or columns < 1:
        raise SceneError(f"crowd: rows and columns must be >= 1, got {rows} x {columns}")
    if rig == "pig":
        crowd_rig, base, speed = pig_rig(), PIG_UPRIGHT, 1.0 / float(loop_seconds)
        spacing = 1.0 if spacing is None else spacing
    elif rig == "human":
        crowd_rig, base, speed = human_rig(human or HUMAN), np.eye(4), 1.0
        spacing = 2.0 if spacing is None else spacing
    else:
        raise SceneError(f"crowd: unknown rig {rig!r}; expected 'pig' or 'human'")
    clip = next(iter(crowd_rig.clips.values()))
    placements = grid_transforms(rows, columns, float(spacing), base)
    instances = [(crowd_rig.name, clip.name, clip.duration * ((k * PHASE_STEP) % 1.0), m, speed)
                 for k, m in enumerate(placements)]
    return Crowd("crowd", [crowd_rig], instances, timeline=Timeline(frames, fps), method=method,
                 description=f"{len(instances)} {rig}s in one launch per stage, each at its own "
                 f"phase, heading and place (shared rig, a SkelAnimation per instance; "
                 f"{str(method).upper()}).")
