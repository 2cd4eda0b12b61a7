"""Run spring bones over a clip: the clip drives the chain roots, the simulation the chains.

:class:`SpringSimulator` owns a :class:`~.model.SpringModel`, a device skeleton and two states
(they ping-pong). Each step samples the clip on the host at the step's time (every joint's
local transform, into a pinned buffer on CUDA), copies it to the device and runs
:meth:`SpringModel.step`. :func:`simulate_animation` runs a whole timeline and returns a new
:class:`~warpskin.animation.SkeletonAnimation` whose spring joints carry the simulated
rotations as per-frame :class:`~warpskin.animation.RotationKeys` (the other joints keep their
tracks): skinning, the UsdSkel rig (``--format skel``) and the device frame all play it
unchanged, and any frame range of a bake sees the same simulation.

Timing: frame ``k`` is clip time ``k / fps``. The state starts at rest under the clip's first
pose (optionally settled for ``settle`` seconds with that pose held); frame 0 shows that
state; each later frame takes ``substeps`` steps of ``dt = 1 / (fps · substeps)``, the clip
sampled at every substep's end.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from ..animation import JointTrack, RotationKeys, SkeletonAnimation
from ..mesh import get_device
from ..skeleton import Skeleton
from ..timeline import Timeline
from ..transforms import quat_sign_continuous
from .model import SpringModel
from .springs import SpringError, SpringSet

__all__ = ["SpringSimulator", "simulate_animation"]

#: Most substeps per frame ``--substeps`` accepts.
MAX_SUBSTEPS = 64
#: Longest ``--settle`` (seconds).
MAX_SETTLE = 600.0
#: Most rotation keys (frames × simulated joints) a simulation keeps (1.6 GB of float64).
MAX_KEYS = 50_000_000


class SpringSimulator:
    """Steps a skeleton's springs under an animation on a device.

    Args:
        skeleton: The skeleton.
        animation: Its clip (drives every joint; the spring joints' own rotations are
            replaced by the simulation).
        springs: The springs.
        device: Warp device.
    """

    def __init__(self, skeleton: Skeleton, animation: SkeletonAnimation, springs: SpringSet,
                 device=None):
        self.device = get_device(device)
        self.skeleton = skeleton
        self.animation = animation
        self.model = SpringModel(skeleton, springs, self.device)
        self.device_skeleton = skeleton.to_device(self.device)
        self.state, self._next = self.model.state(), self.model.state()
        count = skeleton.joint_count
        self._local64 = np.empty((count, 4, 4))
        if self.device.is_cpu:
            self._staging = self.device_skeleton.local
        else:
            self._staging = wp.empty(count, dtype=wp.mat44, device="cpu", pinned=True)
        self._staging_view = self._staging.numpy()

    def _pose(self, value: float) -> None:
        """Write the clip's pose at the tracks' time ``value`` into the device skeleton."""
        self.animation.sample_local(value, out=self._local64)
        if not self.device.is_cpu:
            wp.synchronize_device(self.device)  # the previous copy has read the pinned buffer
        self._staging_view[...] = self._local64
        if self._staging is not self.device_skeleton.local:
            wp.copy(self.device_skeleton.local, self._staging)

    def reset(self, value: float) -> None:
        """Rest state under the clip's pose at tracks' time ``value``."""
        self._pose(value)
        self.model.init(self.state, self.device_skeleton)

    def step(self, value: float, dt: float) -> None:
        """One step of ``dt`` seconds ending at tracks' time ``value``."""
        self._pose(value)
        self.model.step(self.state, self._next, dt, self.device_skeleton)
        self.state, self._next = self._next, self.state

    def rotations(self) -> np.ndarray:
        """``(L, 4)`` float64 local rotations of the simulated joints (``model.link_joints``)."""
        return self.state.rotation.numpy().astype(np.float64)

    def world(self) -> np.ndarray:
        """``(J, 4, 4)`` float64 world transforms of the last pose (simulated)."""
        return self.device_skeleton.world.numpy().astype(np.float64)


def _check_options(substeps: int, settle: float) -> None:
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) \
            or not 1 <= substeps <= MAX_SUBSTEPS:
        raise SpringError(f"substeps must be a whole number in 1..{MAX_SUBSTEPS}, got {substeps!r}")
    if not (math.isfinite(settle) and 0 <= settle <= MAX_SETTLE):
        raise SpringError(f"settle must be 0..{MAX_SETTLE:g} seconds, got {settle}")


def simulate_animation(
    skeleton: Skeleton,
    animation: SkeletonAnimation,
    springs: SpringSet,
    timeline: Timeline,
    *,
    substeps: int = 1,
    settle: float = 0.0,
    device=None,
    record_world: bool = False,
):
    """Simulate ``springs`` over every frame of ``timeline`` (see the module docstring).

    Args:
        skeleton: The skeleton.
        animation: The clip (``time_unit`` seconds or normalized t).
        springs: The springs.
        timeline: Frames and fps.
        substeps: Steps per frame (``dt = 1 / (fps · substeps)``).
        settle: Seconds simulated with the first pose held before frame 0.
        device: Warp device.
        record_world: Also return the ``(F, J, 4, 4)`` simulated world transforms.

    Returns:
        The simulated :class:`~warpskin.animation.SkeletonAnimation` (and the world
        transforms when ``record_world``).

    Raises:
        SpringError: For bad springs, ``substeps`` or ``settle``.
    """
    _check_options(substeps, settle)
    sim = SpringSimulator(skeleton, animation, springs, device)
    fps = timeline.fps
    frames = timeline.frame_count
    if frames * sim.model.link_count > MAX_KEYS:
        raise SpringError(f"{frames} frames of {sim.model.link_count} spring joints would keep "
                          f"more than {MAX_KEYS} rotation keys; bake fewer frames (--frames)")
    last = max(frames - 1, 1)

    def value(frame: float) -> float:  # the tracks' time of a (fractional) frame
        return frame / fps if animation.time_unit == "seconds" else frame / last

    dt = 1.0 / (fps * substeps)
    sim.reset(value(0))
    for _ in range(int(round(settle * fps * substeps))):
        sim.step(value(0), dt)
    rotations = np.empty((frames, sim.model.link_count, 4))
    worlds = np.empty((frames, skeleton.joint_count, 4, 4)) if record_world else None
    for frame in range(frames):
        if frame:
            for s in range(1, substeps + 1):
                sim.step(value(frame - 1 + s / substeps), dt)
        rotations[frame] = sim.rotations()
        if worlds is not None:
            worlds[frame] = sim.world()
    simulated = _with_rotations(animation, sim.model.link_joints, rotations,
                                [value(f) for f in range(frames)])
    return (simulated, worlds) if record_world else simulated


def _with_rotations(animation: SkeletonAnimation, joints: np.ndarray, rotations: np.ndarray,
                    times: list[float]) -> SkeletonAnimation:
    """``animation`` with the ``joints`` driven by per-frame rotation keys (rest T and S)."""
    skeleton = animation.skeleton
    names = skeleton.names
    tracks = {names[j]: track for j, track in animation.tracks.items()}
    rotations = quat_sign_continuous(rotations)
    for k, j in enumerate(joints):
        tracks[names[j]] = JointTrack(rotation=RotationKeys(times, rotations[:, k]))
    return SkeletonAnimation(skeleton, tracks, time_unit=animation.time_unit)
