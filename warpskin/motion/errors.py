"""Errors of :mod:`warpskin.motion` (retargeting, clip layering)."""

from __future__ import annotations

from ..errors import WarpskinError

__all__ = ["MotionError"]


class MotionError(WarpskinError, ValueError):
    """A motion request that cannot be served: bad joint map, clip of another skeleton ..."""
