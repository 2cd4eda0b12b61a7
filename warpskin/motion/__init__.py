"""Motion: inverse kinematics, foot locking and gradients through the frame (h19b's part).

The integrator merges this list with the retargeting and clip-layering exports.
"""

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

__all__ = [
    "IKError",
    "LookAt",
    "TwoBoneChain",
    "TwoBoneIK",
    "look_at_reference",
    "solve_look_at",
    "solve_two_bone_ik",
    "two_bone_ik_reference",
]
