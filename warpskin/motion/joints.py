"""Skeleton questions the motion modules share: ancestry of joints, the up axis."""

from __future__ import annotations

import numpy as np

from .errors import MotionError

__all__ = ["UP_AXES", "is_ancestor", "up_index", "up_vector"]

#: Axis letter → coordinate index.
UP_AXES = {"X": 0, "Y": 1, "Z": 2}


def is_ancestor(parents, ancestor: int, joint: int) -> bool:
    """Whether joint ``ancestor`` is a strict ancestor of joint ``joint``.

    Args:
        parents: ``(J,)`` parent indices (``-1`` for roots).
        ancestor: Stored joint index.
        joint: Stored joint index.
    """
    p = int(parents[joint])
    while p >= 0:
        if p == ancestor:
            return True
        p = int(parents[p])
    return False


def up_index(up_axis: str) -> int:
    """Coordinate index (0, 1, 2) of an up axis ``"X"``, ``"Y"`` or ``"Z"`` (any case).

    Raises:
        MotionError: For another value.
    """
    axis = UP_AXES.get(str(up_axis).upper())
    if axis is None:
        raise MotionError(f"up_axis must be 'X', 'Y' or 'Z', got {up_axis!r}")
    return axis


def up_vector(up_axis: str) -> np.ndarray:
    """``(3,)`` unit vector of an up axis (see :func:`up_index`)."""
    return np.eye(3)[up_index(up_axis)]
