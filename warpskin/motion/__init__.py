"""Animate, not only replay: retargeting, clip layering, IK, foot locking and gradients.

Retargeting (:mod:`.retarget`, :mod:`.mapping`): :func:`retarget` plays a clip of one
character on another (other names, proportions, rest pose); :func:`auto_map` pairs joints by
name. Layering (:mod:`.layering`): :func:`crossfade`, :func:`sequence`, :func:`additive`,
:func:`warp`. See ``docs/MOTION.md``, which leads and links the rest.

IK (:mod:`.ik`, :mod:`.ik_solver`): analytic two-bone IK and look-at batched in one launch,
a damped least-squares solver for any joints with Jacobians from ``wp.Tape``; foot locking
(:mod:`.footlock`: the one foot-contact detector and sliding measure); gradients of skinned
points through FK + LBS (:mod:`.gradients`). See ``docs/MOTION_IK.md``.

Shared pieces: :mod:`.sampling` (clips sampled at many times, clips from samples),
:mod:`.quats` (batched quaternions), :mod:`.joints` (ancestry, up axis), :mod:`.errors`
(:class:`MotionError`; :class:`IKError` is one, and a ``SkeletonError``).
"""

from .errors import IKError, MotionError
from .footlock import (
    CrowdFootLock,
    FootContacts,
    FootLockResult,
    detect_contacts,
    find_feet,
    foot_sliding,
    lock_feet,
    pin_targets,
    sample_poses,
)
from .gradients import FitResult, PoseModel, fit_pose, fk_batches, pose_local
from .ik import (
    LookAt,
    TwoBoneChain,
    TwoBoneIK,
    look_at_reference,
    solve_look_at,
    solve_two_bone_ik,
    two_bone_ik_reference,
)
from .ik_solver import IKResult, IKTarget, solve_ik, tiled_skeleton
from .layering import additive, crossfade, sequence, sequence_clips, warp
from .mapping import JointMapping, auto_map, load_joint_map, map_joints
from .quats import quat_exp, quat_log
from .retarget import Retargeter, character_with_clip, retarget
from .sampling import ClipSamples, clip_from_samples, sample_clip, world_poses

__all__ = [
    "ClipSamples",
    "CrowdFootLock",
    "FitResult",
    "FootContacts",
    "FootLockResult",
    "IKError",
    "IKResult",
    "IKTarget",
    "JointMapping",
    "LookAt",
    "MotionError",
    "PoseModel",
    "Retargeter",
    "TwoBoneChain",
    "TwoBoneIK",
    "additive",
    "auto_map",
    "character_with_clip",
    "clip_from_samples",
    "crossfade",
    "detect_contacts",
    "find_feet",
    "fit_pose",
    "fk_batches",
    "foot_sliding",
    "load_joint_map",
    "lock_feet",
    "look_at_reference",
    "map_joints",
    "pin_targets",
    "pose_local",
    "quat_exp",
    "quat_log",
    "retarget",
    "sample_clip",
    "sample_poses",
    "sequence",
    "sequence_clips",
    "solve_ik",
    "solve_look_at",
    "solve_two_bone_ik",
    "tiled_skeleton",
    "two_bone_ik_reference",
    "warp",
    "world_poses",
]
