"""Motion: inverse kinematics, foot locking and gradients through the frame (h19b's part).

The integrator merges this list with the retargeting and clip-layering exports.
"""

from .footlock import (
    CrowdFootLock,
    FootContacts,
    FootLockResult,
    clip_from_locals,
    detect_contacts,
    find_feet,
    foot_sliding,
    lock_feet,
    pin_targets,
    sample_poses,
)
from .gradients import FitResult, PoseModel, fit_pose, fk_batches, pose_local
from .ik import (
    IKError,
    LookAt,
    TwoBoneChain,
    TwoBoneIK,
    look_at_reference,
    solve_look_at,
    solve_two_bone_ik,
    two_bone_ik_reference,
)
from .ik_solver import IKResult, IKTarget, quat_exp, quat_log, solve_ik, tiled_skeleton

__all__ = [
    "CrowdFootLock",
    "FootContacts",
    "FootLockResult",
    "clip_from_locals",
    "detect_contacts",
    "find_feet",
    "foot_sliding",
    "lock_feet",
    "pin_targets",
    "sample_poses",
    "FitResult",
    "IKError",
    "IKResult",
    "IKTarget",
    "LookAt",
    "PoseModel",
    "TwoBoneChain",
    "TwoBoneIK",
    "fit_pose",
    "fk_batches",
    "look_at_reference",
    "pose_local",
    "quat_exp",
    "quat_log",
    "solve_ik",
    "solve_look_at",
    "solve_two_bone_ik",
    "tiled_skeleton",
    "two_bone_ik_reference",
]
