"""Foot locking: find a clip's foot contacts and pin the feet there with two-bone IK.

:func:`sample_poses` samples every frame of a clip on the device (one launch per frame of
the compiled clip, :func:`warpskin.device_frame.compile_clip`); :func:`detect_contacts` marks
the frames where a foot joint (an ankle) is both low — within ``height_tolerance`` of its
lowest height over the clip, along the up axis — and slow — its speed (3-D, central
differences) below ``speed_tolerance`` (defaults relative to the leg's bind-pose length
hip → knee → ankle: 0.1 leg length and 0.5 leg lengths per second); runs shorter than
``min_frames`` (3) are dropped. It is the one contact detector of :mod:`warpskin.motion`: the
retarget measures (``tools/motion_figures.py``) use it too. :func:`lock_feet` pins each
contact at the foot's mean position over the contact and solves every frame's legs in one
launch of the two-bone IK (:class:`~warpskin.motion.ik.TwoBoneIK`, feet keep their world
rotations), fading the pin in and out over ``blend_frames`` frames on each side so that
nothing pops. :func:`foot_sliding` measures sliding: the foot's horizontal travel during the
contacts of a contact set, in leg lengths.

:class:`CrowdFootLock` does the same for every instance of a :class:`~warpskin.crowd.
CrowdModel`, per frame on the device: contacts and pins are found once per clip on its pose
table; each frame, one launch samples every instance's pins at its clip time
(:func:`warpskin.kernels.ik.sample_crowd_pins_kernel`), one launch solves every leg of every
instance, one launch reruns FK.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from ..animation import SkeletonAnimation, _trs_matrices
from ..kernels import ik as ik_kernels
from ..launch import launch_elements
from ..skeleton import Skeleton, decompose_local
from ..transforms import quat_sign_continuous
from .errors import IKError
from .ik import FlatPoses, TwoBoneChain, TwoBoneIK
from .joints import up_index
from .sampling import ClipSamples, clip_from_samples

__all__ = [
    "CrowdFootLock",
    "FootContacts",
    "FootLockResult",
    "detect_contacts",
    "find_feet",
    "foot_sliding",
    "lock_feet",
    "pin_targets",
    "sample_poses",
]

_FOOT = re.compile(r"(foot|ankle)", re.IGNORECASE)
_SIDES = (re.compile(r"(^|[^a-z])(left|l)([^a-z]|$)|left", re.IGNORECASE),
          re.compile(r"(^|[^a-z])(right|r)([^a-z]|$)|right", re.IGNORECASE))


def find_feet(skeleton: Skeleton) -> list[str]:
    """The left and right foot joints (names with foot/ankle and a side; toes excluded).

    Raises:
        IKError: If a side has no foot joint (name the feet instead).
    """
    feet = []
    for side in _SIDES:
        found = [n for n in skeleton.names
                 if _FOOT.search(n) and side.search(n) and "toe" not in n.lower()]
        if not found:
            raise IKError(f"no foot joint found among {len(skeleton.names)} joints; "
                          "pass feet=[...] names")
        feet.append(min(found, key=lambda n: int(skeleton.depths[skeleton.index(n)])))
    return feet


@dataclass
class FootContacts:
    """Contacts of some foot joints over the frames of a clip.

    Attributes:
        feet: Foot joint names.
        chains: The legs (hip, knee, foot) solved to pin them.
        leg_length: ``(feet,)`` each leg's length in the bind pose (metres).
        contact: ``(F, feet)`` bool: the foot is planted.
        positions: ``(F, feet, 3)`` the feet's world positions (skeleton space).
        fps: Frames per second.
        up: Index of the up axis.
    """

    feet: list[str]
    chains: list[TwoBoneChain]
    leg_length: np.ndarray
    contact: np.ndarray
    positions: np.ndarray
    fps: float
    up: int

    def intervals(self, foot: int) -> list[tuple[int, int]]:
        """Contact runs of foot ``foot`` as ``(first frame, last frame + 1)``."""
        c = np.concatenate([[False], self.contact[:, foot], [False]]).astype(np.int8)
        edges = np.flatnonzero(np.diff(c))
        return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def detect_contacts(skeleton: Skeleton, world: np.ndarray, fps: float, *,
                    feet: Sequence[str] | None = None, up_axis: str = "Y",
                    height_tolerance: float | None = None, speed_tolerance: float | None = None,
                    min_frames: int = 3) -> FootContacts:
    """Frames where each foot is low and slow (the thresholds: module docstring).

    A frame is a contact of a foot when its height along the up axis is at most
    ``height_tolerance`` above the foot's lowest height over the frames, and its speed
    (``|np.gradient(position)| · fps``, metres per second) at most ``speed_tolerance``; runs
    of fewer than ``min_frames`` contact frames are dropped.

    Args:
        skeleton: The skeleton.
        world: ``(F, J, 4, 4)`` world transforms of every frame, or ``(F, J, 3)`` world joint
            positions (skeleton space, metres).
        fps: Frames per second of ``world``.
        feet: Foot joint names (default :func:`find_feet`).
        up_axis: ``"X"``, ``"Y"`` or ``"Z"``.
        height_tolerance: Metres above the foot's lowest height (default 0.1 leg length).
        speed_tolerance: Metres per second (default 0.5 leg length per second).
        min_frames: Shortest contact kept.
    """
    names = list(feet) if feet is not None else find_feet(skeleton)
    chains = [TwoBoneChain.from_end(skeleton, n) for n in names]
    up = up_index(up_axis)
    leg = np.array([c.length(skeleton) for c in chains])
    world = np.asarray(world)
    ends = [c.end for c in chains]
    pos = world[:, ends][..., :3, 3] if world.ndim == 4 else world[:, ends]
    height = pos[..., up]
    lowest = height.min(axis=0)
    velocity = np.gradient(pos, axis=0) * fps if len(pos) > 1 else np.zeros_like(pos)
    speed = np.linalg.norm(velocity, axis=-1)
    h_tol = 0.1 * leg if height_tolerance is None else np.full(len(names), height_tolerance)
    v_tol = 0.5 * leg if speed_tolerance is None else np.full(len(names), speed_tolerance)
    contact = (height <= lowest + h_tol) & (speed <= v_tol)
    found = FootContacts(names, chains, leg, contact, pos, float(fps), up)
    for k in range(len(names)):
        for a, b in found.intervals(k):
            if b - a < min_frames:
                contact[a:b, k] = False
    return found


def foot_sliding(contacts: FootContacts, positions: np.ndarray | None = None) -> np.ndarray:
    """Horizontal travel of each foot during its contacts, in leg lengths.

    Args:
        contacts: The contact frames.
        positions: ``(F, feet, 3)`` foot positions to measure (default the detected ones).

    Returns:
        ``(feet,)`` total horizontal distance moved between consecutive contact frames,
        divided by the leg length.
    """
    pos = contacts.positions if positions is None else np.asarray(positions)
    flat = np.delete(pos, contacts.up, axis=-1)
    out = np.zeros(len(contacts.feet))
    for k in range(len(contacts.feet)):
        for a, b in contacts.intervals(k):
            out[k] += np.linalg.norm(np.diff(flat[a:b, k], axis=0), axis=-1).sum()
    return out / contacts.leg_length


def pin_targets(contacts: FootContacts, blend_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Pins and their weights: ``(F, feet, 3)`` targets and ``(F, feet)`` weights in [0, 1].

    Each contact is pinned at the foot's mean position over it (weight 1); the weight ramps
    linearly to 0 over ``blend_frames`` frames before and after (target: the same pin).
    """
    frames, count = contacts.contact.shape
    targets = contacts.positions.copy()
    weights = np.zeros((frames, count))
    for k in range(count):
        for a, b in contacts.intervals(k):
            pin = contacts.positions[a:b, k].mean(axis=0)
            lo, hi = max(a - blend_frames, 0), min(b + blend_frames, frames)
            for f in range(lo, hi):
                ramp = 1.0 if a <= f < b else (
                    (f - a + blend_frames + 1) / (blend_frames + 1) if f < a
                    else (b + blend_frames - f) / (blend_frames + 1))
                if ramp > weights[f, k]:
                    weights[f, k] = ramp
                    targets[f, k] = pin
    return targets, weights


@dataclass
class FootLockResult:
    """What :func:`lock_feet` did.

    Attributes:
        local: ``(F, J, 4, 4)`` float64 local transforms with the feet pinned.
        contacts: The detected contacts (positions: before locking).
        positions_after: ``(F, feet, 3)`` foot positions after locking.
        sliding_before / sliding_after: ``(feet,)`` :func:`foot_sliding` in leg lengths.
        pin_error: ``(feet,)`` largest distance of a planted foot from its pin (metres).
        times: ``(F,)`` clip times (seconds).
    """

    local: np.ndarray
    contacts: FootContacts
    positions_after: np.ndarray
    sliding_before: np.ndarray
    sliding_after: np.ndarray
    pin_error: np.ndarray
    times: np.ndarray

    def clip(self, skeleton: Skeleton, name: str):
        """The locked motion as a :class:`~warpskin.character.Clip` (keys at every frame)."""
        frames, count = self.local.shape[:2]
        t, r, s = (a.reshape(frames, count, -1)
                   for a in decompose_local(self.local.reshape(-1, 4, 4)))
        samples = ClipSamples(skeleton, self.times, t, quat_sign_continuous(r), s)
        return clip_from_samples(name, samples, frame_rate=self.contacts.fps)


def sample_poses(animation: SkeletonAnimation, timeline, device) -> FlatPoses:
    """Every frame of ``timeline`` sampled on the device, one pose after the other.

    The clip is compiled once (:func:`warpskin.device_frame.compile_clip`: key tables; joints
    driven by Python functions baked at the timeline's frames, exact there) and sampled by
    one launch per frame into consecutive slices of the poses' local transforms.
    """
    from ..device_frame import compile_clip

    skeleton = animation.skeleton
    frames = list(timeline)
    count = skeleton.joint_count
    poses = FlatPoses.upload(skeleton, np.broadcast_to(skeleton.rest_local,
                                                       (len(frames), count, 4, 4)), device)
    clip = compile_clip(animation, timeline=timeline, device=device)
    clock = wp.array(np.array([animation.time_value(ft) for ft in frames], np.float32),
                     dtype=wp.float32, device=device)
    for f in range(len(frames)):
        clip.launch(clock[f:f + 1], poses.local[f * count:(f + 1) * count])
    return poses


def lock_feet(character, clip: Any = None, *, feet: Sequence[str] | None = None,
              fps: float | None = None, frames: int | None = None, blend_frames: int = 3,
              height_tolerance: float | None = None, speed_tolerance: float | None = None,
              device: wp.context.Device | str | None = None) -> FootLockResult:
    """Detect a clip's foot contacts and pin the feet during them (any Character and Clip).

    Args:
        character: A :class:`~warpskin.character.Character` (its skeleton and up axis).
        clip: A :class:`~warpskin.character.Clip`, a clip name, or None (the first clip).
        feet: Foot joint names (default :func:`find_feet`).
        fps: Sample rate (default the clip's own, else 24).
        frames: Frame count (default the whole clip).
        blend_frames: Frames over which a pin fades in and out.
        height_tolerance / speed_tolerance: See :func:`detect_contacts`.
        device: Warp device of the FK and IK launches.
    """
    chosen = character.clip(clip) if clip is None or isinstance(clip, str) else clip
    skeleton = character.skeleton
    device = wp.get_device(device)
    timeline = chosen.timeline(fps, frames)
    times = np.array([ft.seconds for ft in timeline])
    poses = sample_poses(chosen.animation, timeline, device)
    shape = (len(times), skeleton.joint_count, 4, 4)
    poses.forward()
    world = poses.world.numpy().astype(np.float64).reshape(shape)
    contacts = detect_contacts(skeleton, world, timeline.fps, feet=feet,
                               up_axis=character.up_axis, height_tolerance=height_tolerance,
                               speed_tolerance=speed_tolerance)
    targets, weights = pin_targets(contacts, blend_frames)
    solver = TwoBoneIK(skeleton, contacts.chains, joint_start=poses.joint_start, device=device)
    solver.targets.assign(targets.reshape(-1, 3).astype(np.float32))
    solver.weights.assign(weights.reshape(-1).astype(np.float32))
    solver.apply(poses.world, poses.local)
    poses.forward()
    locked = poses.local_numpy()
    after = poses.world.numpy().astype(np.float64).reshape(shape)[
        :, [c.end for c in contacts.chains]][..., :3, 3]
    planted = weights >= 1.0
    pin_error = np.array([np.linalg.norm(after[planted[:, k], k] - targets[planted[:, k], k],
                                         axis=-1).max(initial=0.0)
                          for k in range(len(contacts.feet))])
    return FootLockResult(locked, contacts, after, foot_sliding(contacts),
                          foot_sliding(contacts, after), pin_error, times)


class CrowdFootLock:
    """Foot locking for every instance of a crowd, one launch per stage per frame.

    Contacts are found once per played clip on its pose table (the crowd's own samples);
    each :meth:`step` poses the crowd, samples every instance's pins at its clip time, solves
    every leg of every instance in one two-bone IK launch, reruns FK and skins.

    Args:
        model: A :class:`~warpskin.crowd.CrowdModel` (LBS or DQS).
        feet: ``{rig name: foot joint names}`` (default :func:`find_feet` per rig).
        blend_frames: Table samples over which a pin fades in and out.
        up_axis: The crowd's up axis.
    """

    def __init__(self, model, *, feet: dict[str, Sequence[str]] | None = None,
                 blend_frames: int = 3, up_axis: str = "Y"):
        from ..crowd import sample_clip_table

        self.model = model
        crowd = model.crowd
        device = model.device
        rig_chains = {}
        for name, rig in crowd.rigs.items():
            names = (feet or {}).get(name) or find_feet(rig.skeleton)
            rig_chains[name] = [TwoBoneChain.from_end(rig.skeleton, n) for n in names]
            for chain in rig_chains[name]:
                if rig.skeleton.parents[chain.upper] < 0:  # its parent frame: the instance root
                    raise IKError(f"rig {name!r}: leg {rig.skeleton.names[chain.upper]!r} is "
                                  "the root joint; crowd IK needs legs below the root")
        # pin tables: one per played clip, rows (sample, foot), pins in skeleton space
        table_index, weights, pins = {}, [], []
        starts, samples, table_feet, durations, loops = [], [], [], [], []
        rows = 0
        for inst in crowd.instances:
            key = (inst.rig, inst.clip)
            if key in table_index:
                continue
            rig = crowd.rigs[inst.rig]
            clip = rig.clips[inst.clip]
            t, r, s = sample_clip_table(clip)
            local = np.empty((t.shape[0] * rig.joint_count, 4, 4))
            _trs_matrices(t.reshape(-1, 3), r.reshape(-1, 4), s.reshape(-1, 3), local)
            local = local.reshape(t.shape[0], rig.joint_count, 4, 4)
            world = np.stack([rig.skeleton.world_transforms(m) for m in local])
            rate = (t.shape[0] - 1) / clip.duration if clip.duration > 0 else 1.0
            names = [rig.skeleton.names[c.end] for c in rig_chains[inst.rig]]
            contacts = detect_contacts(rig.skeleton, world, rate, feet=names, up_axis=up_axis)
            target, weight = pin_targets(contacts, blend_frames)
            table_index[key] = len(starts)
            starts.append(rows)
            samples.append(t.shape[0])
            table_feet.append(len(names))
            durations.append(clip.duration)
            loops.append(int(clip.loop))
            pins.append(target.reshape(-1, 3))
            weights.append(weight.reshape(-1))
            rows += target.shape[0] * len(names)
        # every leg of every instance, flat
        joints, parents, chain_instance, chain_foot = [], [], [], []
        for i, inst in enumerate(crowd.instances):
            skel = crowd.rigs[inst.rig].skeleton
            base = int(model.joint_start[i])
            for k, c in enumerate(rig_chains[inst.rig]):
                joints.append([base + j for j in c.joints])
                parents.append([base + p if p >= 0 else -1 for p in c.parents(skel)])
                chain_instance.append(i)
                chain_foot.append(k)

        def dev(values, dtype):
            return wp.array(values, dtype=dtype, device=device)

        self.solver = TwoBoneIK.from_tables(np.array(joints, np.int32),
                                            np.array(parents, np.int32), device=device)
        self.chain_instance = dev(np.array(chain_instance, np.int32), wp.int32)
        self.chain_foot = dev(np.array(chain_foot, np.int32), wp.int32)
        self.instance_table = dev(np.array([table_index[(i.rig, i.clip)]
                                            for i in crowd.instances], np.int32), wp.int32)
        self.table_start = dev(np.array(starts, np.int32), wp.int32)
        self.table_samples = dev(np.array(samples, np.int32), wp.int32)
        self.table_feet = dev(np.array(table_feet, np.int32), wp.int32)
        self.table_duration = dev(np.array(durations, np.float32), wp.float32)
        self.table_loop = dev(np.array(loops, np.int32), wp.int32)
        self.pin_position = dev(np.concatenate(pins).astype(np.float32), wp.vec3)
        self.pin_weight = dev(np.concatenate(weights).astype(np.float32), wp.float32)

    def lock(self, seconds: float) -> None:
        """Pin the posed crowd's feet at crowd time ``seconds`` and rerun FK (3 launches)."""
        model = self.model
        launch_elements(
            ik_kernels.sample_crowd_pins_kernel, self.solver.count,
            inputs=[float(seconds), self.chain_instance, self.chain_foot, self.instance_table,
                    model.instance_clip_offset, model.instance_speed, model.instance_root,
                    self.table_start, self.table_samples, self.table_feet,
                    self.table_duration, self.table_loop, self.pin_position, self.pin_weight],
            outputs=[self.solver.targets, self.solver.weights],
            device=model.device,
        )
        self.solver.apply(model.joint_world, model.joint_local)
        model.update_world()

    def step(self, time) -> None:
        """Pose, lock the feet, skin: one frame of the whole crowd."""
        from ..timeline import FrameTime

        seconds = float(time.seconds if isinstance(time, FrameTime) else time)
        self.model.pose(seconds)
        self.lock(seconds)
        self.model.skin()
