"""Test clips for warpskin.motion: the lab's pig skeleton walking and running (keyed at 30 fps).

The 0 A.D. pig's walk and run are not in the shared data; these stand in for them: the pig
faces −z, its root ``body`` moves along −z (0.5 m/s walking, 1.6 m/s running, with a bob), the
legs swing in a trot (±0.3 rad at 1 Hz walking, ±0.6 rad at 2 Hz running) and the head nods.
"""

from __future__ import annotations

import numpy as np

from warpskin.animation import JointTrack, RotationKeys, SkeletonAnimation
from warpskin.character import Character, Clip, SkinBinding
from warpskin.params import Keyframes
from warpskin.rigs import make_pig_rig

FPS = 30.0


def _axis_quats(axis, angles) -> np.ndarray:
    axis = np.asarray(axis, float)
    return np.concatenate([np.sin(angles / 2)[:, None] * axis, np.cos(angles / 2)[:, None]], 1)


def pig_clip(skeleton, name: str, *, duration: float, speed: float, swing: float,
             hertz: float, bob: float) -> Clip:
    times = np.arange(int(round(duration * FPS)) + 1) / FPS
    phase = 2 * np.pi * hertz * times
    rest = skeleton.rest_local[skeleton.index("body"), :3, 3]
    body = np.repeat(rest[None], len(times), axis=0)
    body[:, 2] -= speed * times
    body[:, 1] += bob * np.abs(np.sin(phase))
    x = (1.0, 0.0, 0.0)
    tracks = {"body": JointTrack(translation=Keyframes(times, body))}
    for leg, sign in (("leg_fl", 1), ("leg_rr", 1), ("leg_fr", -1), ("leg_rl", -1)):
        tracks[leg] = JointTrack(rotation=RotationKeys(times, _axis_quats(x, sign * swing
                                                                        * np.sin(phase))))
    tracks["head"] = JointTrack(rotation=RotationKeys(times, _axis_quats(x, 0.2 * swing
                                                                        * np.sin(2 * phase))))
    animation = SkeletonAnimation(skeleton, tracks, time_unit="seconds")
    return Clip(name, animation, float(times[-1]), frame_rate=FPS)


def pig_walk_run():
    """``(skeleton, walk (2 s), run (1 s))`` on one pig skeleton."""
    skeleton, _ = make_pig_rig()
    walk = pig_clip(skeleton, "walk", duration=2.0, speed=0.5, swing=0.3, hertz=1.0, bob=0.0)
    run = pig_clip(skeleton, "run", duration=1.0, speed=1.6, swing=0.6, hertz=2.0, bob=0.02)
    return skeleton, walk, run


def pig_character() -> Character:
    """The pig mesh (``data/pig.off``, automatic weights) with its walk and run clips."""
    from warpskin.mesh import Mesh
    from warpskin.scenes import data_path

    skeleton, walk, run = pig_walk_run()
    mesh = Mesh.load(data_path("pig.off"))
    return Character("pig", skeleton, [SkinBinding("pig", mesh)], [walk, run])


def world_positions(skeleton, clip, times) -> np.ndarray:
    """``(F, J, 3)`` joint positions: the clip's own sampler and the skeleton's FK."""
    return np.stack([skeleton.world_transforms(clip.animation.sample_local(float(t)))[:, :3, 3]
                     for t in times])
