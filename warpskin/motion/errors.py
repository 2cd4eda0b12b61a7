"""Errors of :mod:`warpskin.motion` (retargeting, clip layering, IK, foot locking)."""

from __future__ import annotations

from ..errors import SkeletonError, WarpskinError

__all__ = ["IKError", "MotionError"]


class MotionError(WarpskinError, ValueError):
    """A motion request that cannot be served: bad joint map, clip of another skeleton ..."""


class IKError(MotionError, SkeletonError):
    """An IK set-up that cannot be solved: unknown joints, a chain that is not a chain.

    A :class:`MotionError`, and a :class:`~warpskin.errors.SkeletonError` too (it names joints
    of a skeleton), so callers catching either see it.
    """
