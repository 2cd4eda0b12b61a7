"""A character's springs over one of its clips: the clip replaced by its simulated version."""

from __future__ import annotations

import dataclasses

from ..character import Character
from .simulate import simulate_animation

__all__ = ["simulate_clip"]


def simulate_clip(character: Character, clip: str | None = None, *, fps: float | None = None,
                  frames: int | None = None, substeps: int = 1, settle: float = 0.0,
                  device=None) -> Character:
    """A copy of ``character`` whose clip ``clip`` plays with its springs simulated.

    The clip's spring joints get per-frame rotation keys at the bake's frames (clip time
    ``k / fps``), so :meth:`Character.scene` and the motion-only writer bake the simulation
    unchanged. A character without springs is returned as is.

    Args:
        character: The character (``character.springs`` says what swings).
        clip: Clip name (the first by default; the rest pose for a file without clips).
        fps: Frames per second (the clip's own rate, else 24).
        frames: Frame count (default: the clip's duration).
        substeps: Steps per frame.
        settle: Seconds simulated on the first pose before frame 0.
        device: Warp device the simulation runs on.

    Raises:
        CharacterError: For an unknown clip or a bad fps / frame count.
        SpringError: For springs that cannot be simulated or bad options.
    """
    springs = character.springs
    if not springs:
        return character
    chosen = character.clip(clip)
    timeline = chosen.timeline(fps, frames)
    animation = simulate_animation(character.skeleton, chosen.animation, springs, timeline,
                                   substeps=substeps, settle=settle, device=device)
    simulated = dataclasses.replace(chosen, animation=animation,
                                    frame_rate=timeline.fps)
    clips = [simulated if c is chosen else c for c in character.clips] or [simulated]
    return dataclasses.replace(character, clips=clips)
