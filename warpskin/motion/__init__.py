"""Animate, not only replay: retargeting and clip layering (h19a); IK and gradients (h19b).

Retargeting (:mod:`.retarget`, :mod:`.mapping`): :func:`retarget` plays a clip of one
character on another (other names, proportions, rest pose); :func:`auto_map` pairs joints by
name. Layering (:mod:`.layering`): :func:`crossfade`, :func:`sequence`, :func:`additive`,
:func:`warp` (also :meth:`warpskin.character.Clip.warped`). See ``docs/MOTION.md``.
"""

from .errors import MotionError
from .layering import additive, crossfade, sequence, sequence_clips, warp
from .mapping import JointMapping, auto_map, load_joint_map, map_joints
from .retarget import Retargeter, character_with_clip, retarget
from .sampling import ClipSamples, clip_from_samples, sample_clip, world_poses

__all__ = [
    "ClipSamples",
    "JointMapping",
    "MotionError",
    "Retargeter",
    "additive",
    "auto_map",
    "character_with_clip",
    "clip_from_samples",
    "crossfade",
    "load_joint_map",
    "map_joints",
    "retarget",
    "sample_clip",
    "sequence",
    "sequence_clips",
    "warp",
    "world_poses",
]

# -- IK, foot locking, gradients (h19b: motion/ik.py, motion/gradients.py) ----------------------
# h19b adds its imports and extends __all__ here.
