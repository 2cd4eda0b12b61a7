"""Frames, frames per second and the lab's normalized timer t ∈ [0, 1]."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from .errors import ParamError

__all__ = ["FrameTime", "Timeline"]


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
        ParamError: If ``frame_count < 1`` or ``fps <= 0``.
    """

    frame_count: int = 48
    fps: float = 24.0

    def __post_init__(self) -> None:
        if int(self.frame_count) < 1:
            raise ParamError(f"frame count must be >= 1, got {self.frame_count}")
        if not float(self.fps) > 0:
            raise ParamError(f"fps must be > 0, got {self.fps}")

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
