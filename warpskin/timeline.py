"""Frames, frames per second and the lab's normalized timer t ∈ [0, 1]."""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from .errors import ParamError

__all__ = ["MAX_FRAMES", "FrameTime", "Timeline"]

#: Most frames a bake takes (``--frames``, a batch job, a clip's default); more is taken for a
#: typo or a hostile file (a week at 60 fps is 36 million frames).
MAX_FRAMES = 10_000_000


@dataclass(frozen=True)
class FrameTime:
    """When a frame is evaluated.

    Attributes:
        frame: Frame index from 0 (also the USD time code).
        seconds: ``frame / fps``.
        t: Normalized time ``frame / (frame_count − 1)`` in ``[0, 1]`` (0 for a single frame).
    """

    frame: int
    seconds: float
    t: float


@dataclass(frozen=True)
class Timeline:
    """``frame_count`` frames at ``fps`` frames per second.

    Raises:
        ParamError: If ``frame_count`` is not a whole number >= 1 (``4.5``, ``"4"``, ``True``
            are refused; ``4.0`` is 4) or ``fps`` not a finite number > 0 (``"24"``, ``inf``,
            ``nan`` are refused).
    """

    frame_count: int = 48
    fps: float = 24.0

    def __post_init__(self) -> None:
        count, fps = self.frame_count, self.fps
        if not _is_number(count) or not float(count).is_integer():
            raise ParamError(f"frame count must be a whole number, got {count!r}")
        if int(count) < 1:
            raise ParamError(f"frame count must be >= 1, got {count}")
        if not _is_number(fps):
            raise ParamError(f"fps must be a number, got {fps!r}")
        if not (math.isfinite(float(fps)) and float(fps) > 0):
            raise ParamError(f"fps must be a finite number > 0, got {fps}")
        object.__setattr__(self, "frame_count", int(count))
        object.__setattr__(self, "fps", float(fps))

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.frame_count - 1) / self.fps

    def at(self, frame: int) -> FrameTime:
        """The :class:`FrameTime` of ``frame``."""
        last = max(self.frame_count - 1, 1)
        return FrameTime(frame=frame, seconds=frame / self.fps, t=frame / last)

    def at_t(self, t: float) -> FrameTime:
        """A :class:`FrameTime` at normalized time ``t``.

        ``seconds`` and ``t`` are exact (between frames when ``t`` falls between them);
        ``frame`` is the nearest whole frame, for labels and time codes.
        """
        frame = t * max(self.frame_count - 1, 1)
        return FrameTime(frame=int(round(frame)), seconds=frame / self.fps, t=float(t))

    def __iter__(self) -> Iterator[FrameTime]:
        return (self.at(frame) for frame in range(self.frame_count))

    def __len__(self) -> int:
        return self.frame_count


def _is_number(value) -> bool:
    """A real number (Python or numpy), not a bool, a string or None."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
