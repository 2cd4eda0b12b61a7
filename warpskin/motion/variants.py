"""Variants of a skeleton: other names, bone lengths and rest rotations (retargeting tests).

``variant(cmu, rename=..., bone_scale={"LeftUpLeg": 1.3, ...}, rest_rotation={"LeftArm": q})``
is the CMU skeleton with longer thighs and a lowered arm: the "B" of the A → B → A round trip
in ``docs/MOTION.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from ..character import Character
from ..skeleton import Skeleton
from ..transforms import matrix_from_quat
from .errors import MotionError

__all__ = ["variant"]


def variant(character: Character, *, rename: Callable[[str], str] | Mapping[str, str] | None = None,
            bone_scale: Mapping[str, float] | None = None,
            rest_rotation: Mapping[str, object] | None = None,
            name: str | None = None) -> Character:
    """A mesh-less, clip-less copy of ``character``'s skeleton, renamed and re-proportioned.

    Args:
        character: The original.
        rename: New joint names: a function or a ``{old: new}`` dict (others kept).
        bone_scale: ``{joint: factor}`` multiplying the rest offsets of the joint's children
            and its End Site (the bones that start at it).
        rest_rotation: ``{joint: (x, y, z, w)}`` turning the joint's rest rotation
            (``q ⊗ q_rest``, in its parent's frame): an A-pose from a T-pose.
        name: Character name (default ``"<name>_variant"``).

    Raises:
        MotionError: For a joint name the skeleton lacks.
    """
    skel = character.skeleton
    for table in (bone_scale or {}, rest_rotation or {}):
        for joint in table:
            if joint not in skel.names:
                raise MotionError(f"variant: no joint named {joint!r}")
    rest = skel.rest_local.copy()
    scale = np.ones(skel.joint_count)
    for joint, factor in (bone_scale or {}).items():
        scale[skel.index(joint)] = float(factor)
    for j, p in enumerate(skel.parents):
        if p >= 0:
            rest[j, :3, 3] *= scale[p]
    for joint, q in (rest_rotation or {}).items():
        j = skel.index(joint)
        turn = np.eye(4)
        turn[:3, :3] = matrix_from_quat(q)
        rest[j] = _turn(rest[j], turn)
    if rename is None:
        new = list(skel.names)
    elif callable(rename):
        new = [rename(n) for n in skel.names]
    else:
        new = [rename.get(n, n) for n in skel.names]
    lookup = dict(zip(skel.names, new, strict=True))
    parents = [int(p) for p in skel.parents]
    out = Skeleton(new, parents, rest, single_root=len(skel.roots) == 1)
    sites = {lookup[n]: np.asarray(v, float) * scale[skel.index(n)]
             for n, v in character.end_sites.items()}
    return Character(name=name or f"{character.name}_variant", skeleton=out,
                     up_axis=character.up_axis, meters_per_unit=character.meters_per_unit,
                     end_sites=sites)


def _turn(local: np.ndarray, turn: np.ndarray) -> np.ndarray:
    """``local`` with its rotation turned by ``turn`` in the parent's frame (translation kept)."""
    out = local.copy()
    out[:3, :3] = turn[:3, :3] @ local[:3, :3]
    return out
