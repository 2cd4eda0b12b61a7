"""Lab code [3]: one vertex moves over time, then several, with classic periodic functions."""

from __future__ import annotations

import numpy as np
from _lab import PIG_UPRIGHT, load_pig

from warpskin.deform.surface import Wave
from warpskin.scene import Scene
from warpskin.timeline import Timeline


def build_scene(frames: int = 96, fps: float = 24.0, amplitude: float = 0.04) -> Scene:
    """The snout tip bobs (sin), the ear tips flap (square / triangle), the tail wags (sawtooth),
    and a small travelling wave runs along the body (sin of t and z)."""
    pig = load_pig()
    p = pig.points
    snout_tip = int(np.argmin(p[:, 2]))
    left_ear = np.flatnonzero(p[:, 0] > 0.24)
    right_ear = np.flatnonzero(p[:, 0] < -0.24)
    tail = np.flatnonzero(p[:, 2] > 0.47)
    scene = Scene("vertex_wave", timeline=Timeline(frames, fps),
                  description="Periodic motion of single vertices and vertex groups on the pig.")
    deformers = [
        Wave(3 * amplitude, 2.0, direction=(0.0, 1.0, 0.0), vertices=[snout_tip]),
        Wave(amplitude, 2.0, direction=(0.0, 1.0, 0.0), waveform="square", vertices=left_ear),
        Wave(amplitude, 2.0, direction=(0.0, 1.0, 0.0), waveform="triangle", vertices=right_ear),
        Wave(amplitude, 4.0, direction=(1.0, 0.0, 0.0), waveform="sawtooth", vertices=tail),
        # travelling wave along +z (snout to tail, k > 0 travels towards +u): 2 cycles over the
        # animation, wavelength one pig length
        Wave(0.2 * amplitude, 2.0, direction="normal", travel_direction=(0.0, 0.0, 1.0),
             wavenumber=2.0 * np.pi, normals="rest"),
    ]
    scene.add(pig, deformers=deformers, transform=PIG_UPRIGHT)
    return scene
