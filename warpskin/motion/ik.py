"""Analytic inverse kinematics on the device: two-bone limbs and look-at, batched.

A :class:`TwoBoneChain` names a limb's upper, mid and end joints (hip, knee, ankle; shoulder,
elbow, wrist). :class:`TwoBoneIK` solves many chains of many poses (instances, frames) in one
launch of :func:`warpskin.kernels.ik.solve_two_bone_ik_kernel` on posed world transforms and
rewrites the chains' local transforms; :func:`solve_two_bone_ik` is the host convenience
(upload, FK, solve, download). :func:`two_bone_ik_reference` is the same solver in numpy
float64, for tests and for checking a device.

The solver: with ``A, B, C`` the joints' world positions and bone lengths ``l1 = |B − A|``,
``l2 = |C − B|``, the target is clamped to the reach ``[|l1 − l2|, l1 + l2]`` along ``A → T``
(an unreachable target straightens the limb toward it); the mid joint goes into the plane of
``A``, ``T`` and the pole (default: the mid joint's current position, so the limb keeps its
bending plane), on the pole's side; the upper joint turns by the shortest rotation taking
``B − A`` to ``B' − A``, the mid joint by the one taking the turned end to ``C'``. A target at
the current end position therefore leaves the pose unchanged.

Look-at (:class:`LookAt`, :func:`solve_look_at`) turns one joint (head, eye) so that one of its
local axes points at a target, by the shortest rotation, limited to a largest angle.

Positions are in skeleton space (or crowd space for crowd poses), metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from ..kernels import ik as ik_kernels
from ..launch import launch_elements
from ..skeleton import FK_WALK_DEPTH, DeviceSkeleton, Skeleton
from ..transforms import axis_angle_matrix, matrix_from_quat
from .errors import IKError
from .joints import is_ancestor
from .quats import perpendicular, rotation_between

__all__ = [
    "IKError",
    "LookAt",
    "TwoBoneChain",
    "TwoBoneIK",
    "look_at_reference",
    "solve_look_at",
    "solve_two_bone_ik",
    "two_bone_ik_reference",
]


def _joint(skeleton: Skeleton, joint: int | str) -> int:
    if isinstance(joint, str):
        return skeleton.index(joint)
    j = int(joint)
    if not 0 <= j < skeleton.joint_count:
        raise IKError(f"joint index {j} out of range [0, {skeleton.joint_count})")
    return j


@dataclass(frozen=True)
class TwoBoneChain:
    """A limb: upper, mid and end joints (stored indices), each below the one before.

    Build one with :meth:`from_end` (the end joint's parent and grandparent) or
    :meth:`from_joints` (any three joints on one branch, twist joints between them allowed).
    """

    upper: int
    mid: int
    end: int

    @classmethod
    def from_joints(cls, skeleton: Skeleton, upper: int | str, mid: int | str,
                    end: int | str) -> TwoBoneChain:
        """The chain ``upper → mid → end``.

        Raises:
            IKError: If a joint is unknown or ``mid`` is not below ``upper`` and ``end`` below
                ``mid``.
        """
        a, b, c = (_joint(skeleton, j) for j in (upper, mid, end))
        if not (is_ancestor(skeleton.parents, a, b) and is_ancestor(skeleton.parents, b, c)):
            names = skeleton.names
            raise IKError(f"joints {names[a]!r}, {names[b]!r}, {names[c]!r} are not a chain "
                          "(each must be below the one before)")
        return cls(a, b, c)

    @classmethod
    def from_end(cls, skeleton: Skeleton, end: int | str) -> TwoBoneChain:
        """The chain ending at ``end``: its grandparent, parent and itself."""
        c = _joint(skeleton, end)
        b = int(skeleton.parents[c])
        a = int(skeleton.parents[b]) if b >= 0 else -1
        if a < 0:
            raise IKError(f"joint {skeleton.names[c]!r} has no grandparent: not a limb end")
        return cls(a, b, c)

    @property
    def joints(self) -> tuple[int, int, int]:
        return self.upper, self.mid, self.end

    def parents(self, skeleton: Skeleton) -> tuple[int, int, int]:
        """Stored parent index of each of the three joints (``-1`` for a root)."""
        return tuple(int(skeleton.parents[j]) for j in self.joints)

    def length(self, skeleton: Skeleton) -> float:
        """``l1 + l2`` in the bind pose (metres): the limb's reach."""
        pos = skeleton.bind_positions
        return float(np.linalg.norm(pos[self.mid] - pos[self.upper])
                     + np.linalg.norm(pos[self.end] - pos[self.mid]))


def _flat_chain_tables(skeleton: Skeleton, chains: Sequence[TwoBoneChain],
                       joint_start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(N·C, 3)`` flat joint and parent indices of every chain of every instance."""
    joints = np.array([c.joints for c in chains], dtype=np.int64).reshape(-1, 3)
    parents = np.array([c.parents(skeleton) for c in chains], dtype=np.int64).reshape(-1, 3)
    starts = np.asarray(joint_start, dtype=np.int64)[:, None, None]
    flat_joints = joints[None] + starts
    flat_parents = np.where(parents[None] >= 0, parents[None] + starts, -1)
    every = [j for c in chains for j in c.joints]
    if len(set(every)) < len(every):
        raise IKError("two-bone chains solved together must not share joints")
    return flat_joints.reshape(-1, 3).astype(np.int32), flat_parents.reshape(-1, 3).astype(
        np.int32)


class TwoBoneIK:
    """Two-bone chains of ``N`` poses of one skeleton, solved in one launch per call.

    Joints of pose ``i`` are flat entries ``joint_start[i] + j`` (one skeleton: ``N = 1``,
    ``joint_start = [0]``; a crowd: :attr:`warpskin.crowd.CrowdModel.joint_start`); chain
    ``k`` of pose ``i`` is entry ``i · C + k`` of the target, pole and weight arrays.

    Args:
        skeleton: The skeleton of every pose.
        chains: ``C`` chains (no two sharing a joint).
        joint_start: ``(N,)`` first flat joint of each pose (default ``[0]``).
        device: Warp device.
        keep_end_rotation: Keep each end joint's world rotation (a planted foot keeps its
            orientation).

    Attributes:
        targets: ``(N·C,)`` ``wp.vec3`` targets (write them, or pass arrays to :meth:`apply`).
        poles: ``(N·C,)`` ``wp.vec3`` pole positions (read when :meth:`apply` gets
            ``use_pole=True``).
        weights: ``(N·C,)`` ``wp.float32`` blends in ``[0, 1]`` (1 at construction).
    """

    def __init__(self, skeleton: Skeleton, chains: Sequence[TwoBoneChain], *,
                 joint_start: Any = None, device: wp.context.Device | str | None = None,
                 keep_end_rotation: bool = True):
        self.skeleton = skeleton
        self.chains = list(chains)
        if not self.chains:
            raise IKError("two-bone IK needs at least one chain")
        starts = np.zeros(1, np.int64) if joint_start is None else np.asarray(joint_start)
        joints, parents = _flat_chain_tables(skeleton, self.chains, starts)
        self._tables(joints, parents, wp.get_device(device), keep_end_rotation)

    @classmethod
    def from_tables(cls, chain_joints: np.ndarray, chain_parents: np.ndarray, *,
                    device: wp.context.Device | str | None = None,
                    keep_end_rotation: bool = True) -> TwoBoneIK:
        """Chains given as ``(C, 3)`` flat joint and parent indices (several rigs of a crowd).

        A parent ``-1`` means skeleton space (the identity): in a crowd, whose world
        transforms include each instance's root transform, upper joints must have parents.

        Raises:
            IKError: If two chains share a joint.
        """
        joints = np.asarray(chain_joints, np.int32).reshape(-1, 3)
        if len(np.unique(joints)) < joints.size:
            raise IKError("two-bone chains solved together must not share joints")
        self = cls.__new__(cls)
        self.skeleton = None
        self.chains = []
        self._tables(joints, np.asarray(chain_parents, np.int32).reshape(-1, 3),
                     wp.get_device(device), keep_end_rotation)
        return self

    def _tables(self, joints: np.ndarray, parents: np.ndarray, device,
                keep_end_rotation: bool) -> None:
        self.device = device
        self.count = joints.shape[0]
        self.chain_joints = wp.array(joints, dtype=wp.vec3i, device=device)
        self.chain_parents = wp.array(parents, dtype=wp.vec3i, device=device)
        self.targets = wp.zeros(self.count, dtype=wp.vec3, device=device)
        self.poles = wp.zeros(self.count, dtype=wp.vec3, device=device)
        self.weights = wp.ones(self.count, dtype=wp.float32, device=device)
        self.keep_end_rotation = bool(keep_end_rotation)

    def apply(self, joint_world: wp.array, joint_local: wp.array, *,
              targets: wp.array | None = None, weights: wp.array | None = None,
              poles: wp.array | None = None, use_pole: bool | None = None) -> None:
        """Solve every chain (one launch): rewrites the chains' entries of ``joint_local``.

        Args:
            joint_world: ``(JN,)`` ``wp.mat44`` posed world transforms (FK of ``joint_local``).
            joint_local: ``(JN,)`` ``wp.mat44`` local transforms, rewritten in place; run FK
                again afterwards.
            targets / weights / poles: Override :attr:`targets` / :attr:`weights` /
                :attr:`poles`.
            use_pole: Bend toward the poles (default: when ``poles`` is given); otherwise
                each limb keeps its current bending plane.
        """
        poles_used = self.poles if poles is None else poles
        use = (poles is not None) if use_pole is None else bool(use_pole)
        launch_elements(
            ik_kernels.solve_two_bone_ik_kernel, self.count,
            inputs=[self.chain_joints, self.chain_parents,
                    self.targets if targets is None else targets, poles_used,
                    self.weights if weights is None else weights, int(use),
                    int(self.keep_end_rotation), joint_world],
            outputs=[joint_local],
            device=self.device,
        )


def _batched_local(skeleton: Skeleton, local: Any) -> tuple[np.ndarray, bool]:
    values = np.asarray(local, dtype=np.float64)
    single = values.ndim == 3
    values = values[None] if single else values
    if values.shape[1:] != (skeleton.joint_count, 4, 4):
        raise IKError(f"local transforms must have shape (N, {skeleton.joint_count}, 4, 4) or "
                      f"({skeleton.joint_count}, 4, 4), got {np.shape(local)}")
    return values, single


@dataclass(eq=False)
class FlatPoses:
    """``N`` poses of one skeleton on a device, joints end to end.

    Pose ``i``'s joint ``j`` is entry ``i · J + j`` of one
    :class:`~warpskin.skeleton.DeviceSkeleton` of ``N · J`` joints, whose FK buffers the IK
    kernels read and write.
    """

    skeleton: Skeleton
    count: int
    joints: DeviceSkeleton

    @classmethod
    def upload(cls, skeleton: Skeleton, local: np.ndarray, device) -> FlatPoses:
        """``local``: ``(N, J, 4, 4)`` float64."""
        device = wp.get_device(device)
        n, j = local.shape[:2]
        starts = (np.arange(n) * j)[:, None]
        parents = np.where(skeleton.parents[None] >= 0, skeleton.parents[None] + starts, -1)
        inverse_bind = np.broadcast_to(skeleton.inverse_bind, (n, j, 4, 4))
        joints = DeviceSkeleton(
            device=device,
            parents=wp.array(parents.reshape(-1).astype(np.int32), dtype=wp.int32,
                             device=device),
            inverse_bind=wp.array(inverse_bind.reshape(-1, 4, 4).astype(np.float32),
                                  dtype=wp.mat44, device=device),
            local=wp.array(local.reshape(-1, 4, 4).astype(np.float32), dtype=wp.mat44,
                           device=device),
            world=wp.zeros(n * j, dtype=wp.mat44, device=device),
            skin=wp.zeros(n * j, dtype=wp.mat44, device=device),
            in_order=int(skeleton.depths.max()) > FK_WALK_DEPTH,  # as Skeleton.to_device
        )
        return cls(skeleton, n, joints)

    @property
    def local(self) -> wp.array:
        """``(N·J,)`` ``wp.mat44`` local transforms (FK's input)."""
        return self.joints.local

    @property
    def world(self) -> wp.array:
        """``(N·J,)`` ``wp.mat44`` world transforms of the last :meth:`forward`."""
        return self.joints.world

    @property
    def joint_start(self) -> np.ndarray:
        return np.arange(self.count, dtype=np.int64) * self.skeleton.joint_count

    def forward(self) -> None:
        """FK of :attr:`local` into :attr:`world` (one launch)."""
        self.joints.update()

    def local_numpy(self) -> np.ndarray:
        return self.local.numpy().astype(np.float64).reshape(self.count, -1, 4, 4)


def _posed(skeleton: Skeleton, local: Any, device) -> tuple[FlatPoses, bool]:
    """One or ``N`` poses uploaded with their FK run, and whether ``local`` was one pose."""
    values, single = _batched_local(skeleton, local)
    poses = FlatPoses.upload(skeleton, values, device)
    poses.forward()
    return poses, single


def per_pose(values: Any, n: int, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``values`` of ``shape`` (the same for every pose) or ``(n, *shape)`` as ``(n, *shape)``.

    Raises:
        IKError: Naming ``name`` and both shapes, for any other shape.
    """
    a = np.asarray(values, dtype=np.float64)
    if a.shape == shape:
        return np.broadcast_to(a, (n, *shape))
    if a.shape == (n, *shape):
        return a
    raise IKError(f"{name} must have shape {shape} or {(n, *shape)}, got {a.shape}")


def _per_chain(values: Any, n: int, count: int, name: str, width: int) -> np.ndarray:
    """``(count, width)`` or ``(n, count, width)`` values as ``(n · count, width)``."""
    return per_pose(values, n, (count, width), name).reshape(-1, width)


def solve_two_bone_ik(
    skeleton: Skeleton,
    local: Any,
    chains: Sequence[TwoBoneChain],
    targets: Any,
    *,
    poles: Any = None,
    weights: Any = None,
    keep_end_rotation: bool = True,
    device: wp.context.Device | str | None = None,
) -> np.ndarray:
    """Two-bone IK of one pose or a batch of poses (FK and IK on ``device``, one launch each).

    Args:
        skeleton: The skeleton.
        local: ``(J, 4, 4)`` or ``(N, J, 4, 4)`` local transforms (stored order).
        chains: ``C`` chains, no two sharing a joint.
        targets: ``(C, 3)`` or ``(N, C, 3)`` end-joint targets in skeleton space (metres).
        poles: Optional ``(C, 3)`` / ``(N, C, 3)`` pole positions (default: keep each limb's
            bending plane).
        weights: Optional ``(C,)`` / ``(N, C)`` blends in ``[0, 1]``.
        keep_end_rotation: Keep the end joints' world rotations.
        device: Warp device.

    Returns:
        float64 local transforms of the shape of ``local``, the chains' joints rewritten.
    """
    device = wp.get_device(device)
    poses, single = _posed(skeleton, local, device)
    n, c = poses.count, len(chains)
    solver = TwoBoneIK(skeleton, chains, joint_start=poses.joint_start, device=device,
                       keep_end_rotation=keep_end_rotation)
    wp.copy(solver.targets, wp.array(_per_chain(targets, n, c, "targets", 3).astype(np.float32),
                                     dtype=wp.vec3, device=device))
    if weights is not None:
        w = _per_chain(np.asarray(weights, np.float64)[..., None], n, c, "weights", 1)
        wp.copy(solver.weights, wp.array(w[:, 0].astype(np.float32), dtype=wp.float32,
                                         device=device))
    pole_array = None
    if poles is not None:
        pole_array = wp.array(_per_chain(poles, n, c, "poles", 3).astype(np.float32),
                              dtype=wp.vec3, device=device)
    solver.apply(poses.world, poses.local, poles=pole_array)
    out = poses.local_numpy()
    return out[0] if single else out


# -- numpy float64 reference -------------------------------------------------------------------


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``(3, 3)`` shortest rotation taking the direction of ``u`` onto that of ``v``."""
    return matrix_from_quat(rotation_between(u, v))


def _turned(m: np.ndarray, r: np.ndarray, center: np.ndarray) -> np.ndarray:
    out = m.copy()
    out[:3, :3] = r @ m[:3, :3]
    out[:3, 3] = center + r @ (m[:3, 3] - center)
    return out


def two_bone_ik_reference(skeleton: Skeleton, local: Any, chain: TwoBoneChain, target: Any,
                          *, pole: Any = None, weight: float = 1.0,
                          keep_end_rotation: bool = True) -> np.ndarray:
    """One chain of one pose solved on the host in float64 (the device solver's reference).

    Args:
        skeleton: The skeleton.
        local: ``(J, 4, 4)`` local transforms.
        chain: The chain.
        target: ``(3,)`` target of the end joint (skeleton space).
        pole: Optional ``(3,)`` pole position (default: the mid joint's position).
        weight: Blend in ``[0, 1]``.
        keep_end_rotation: Keep the end joint's world rotation.

    Returns:
        ``(J, 4, 4)`` float64 local transforms.
    """
    local = np.array(local, dtype=np.float64)
    world = skeleton.world_transforms(local)
    a, b, c = chain.joints
    pa, pb, pc = (world[p] if p >= 0 else np.eye(4) for p in chain.parents(skeleton))
    pos_a, pos_b, pos_c = world[a][:3, 3], world[b][:3, 3], world[c][:3, 3]
    goal = pos_c + np.clip(weight, 0.0, 1.0) * (np.asarray(target, np.float64) - pos_c)
    bend = pos_b if pole is None else np.asarray(pole, np.float64)
    l1, l2 = np.linalg.norm(pos_b - pos_a), np.linalg.norm(pos_c - pos_b)
    d = np.linalg.norm(goal - pos_a)
    direction = (goal - pos_a) / d if d > 1e-9 else _unit(pos_c - pos_a)
    reach = np.clip(d, abs(l1 - l2), l1 + l2)
    side = (bend - pos_a) - np.dot(bend - pos_a, direction) * direction
    if np.linalg.norm(side) < 1e-6 * (l1 + l2):
        side = (pos_b - pos_a) - np.dot(pos_b - pos_a, direction) * direction
    side = _unit(side) if np.linalg.norm(side) >= 1e-6 * (l1 + l2) else perpendicular(direction)
    deficit = (l1 + l2) - reach  # 1 - cos(angle at A) = (2 l2 - deficit) deficit / (2 l1 reach)
    versine = np.clip((2 * l2 - deficit) * deficit / (2 * l1 * reach), 0.0, 2.0)
    new_b = pos_a + l1 * ((1 - versine) * direction + np.sqrt(versine * (2 - versine)) * side)
    new_c = pos_a + reach * direction
    ra = _rotation_between(pos_b - pos_a, new_b - pos_a)
    rb = _rotation_between(pos_a + ra @ (pos_c - pos_a) - new_b, new_c - new_b)
    local[a] = np.linalg.inv(pa) @ _turned(world[a], ra, pos_a)
    local[b] = np.linalg.inv(_turned(pb, ra, pos_a)) @ _turned(_turned(world[b], ra, pos_a),
                                                               rb, new_b)
    if keep_end_rotation:
        new_wc = world[c].copy()
        new_wc[:3, 3] = new_c
        local[c] = np.linalg.inv(_turned(_turned(pc, ra, pos_a), rb, new_b)) @ new_wc
    return local


# -- look-at -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class LookAt:
    """A joint that aims one of its local axes at a target (a head's or an eye's forward axis).

    Attributes:
        joint: Stored joint index.
        axis: ``(3,)`` aiming axis in the joint's own frame.
        max_angle: Largest rotation away from the animated pose (radians).
    """

    joint: int
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    max_angle: float = float(np.pi)

    @classmethod
    def of(cls, skeleton: Skeleton, joint: int | str, axis: Any = (0.0, 0.0, 1.0),
           max_angle: float = float(np.pi)) -> LookAt:
        """A look-at of ``joint`` (name or index)."""
        a = np.asarray(axis, dtype=np.float64)
        if a.shape != (3,) or not np.linalg.norm(a) > 0:
            raise IKError(f"look-at axis must be a non-zero 3-vector, got {axis!r}")
        return cls(_joint(skeleton, joint), tuple(float(x) for x in a), float(max_angle))


def solve_look_at(skeleton: Skeleton, local: Any, looks: Sequence[LookAt], targets: Any, *,
                  weights: Any = None, device: wp.context.Device | str | None = None,
                  ) -> np.ndarray:
    """Turn each look-at joint toward its target (FK, then one launch over every look-at).

    Args:
        skeleton: The skeleton.
        local: ``(J, 4, 4)`` or ``(N, J, 4, 4)`` local transforms.
        looks: ``L`` look-ats; a joint below another one's is aimed from the pose before the
            other turned (solve them in two calls to chain them).
        targets: ``(L, 3)`` or ``(N, L, 3)`` points to look at (skeleton space).
        weights: Optional ``(L,)`` / ``(N, L)`` fractions of each rotation.
        device: Warp device.

    Returns:
        float64 local transforms of the shape of ``local``.
    """
    device = wp.get_device(device)
    poses, single = _posed(skeleton, local, device)
    n, count = poses.count, len(looks)
    starts = poses.joint_start[:, None]
    joints = np.array([lk.joint for lk in looks], np.int64)[None] + starts
    parents = np.array([skeleton.parents[lk.joint] for lk in looks], np.int64)[None]
    parents = np.where(parents >= 0, parents + starts, -1)
    axes = np.tile(np.array([lk.axis for lk in looks], np.float32), (n, 1))
    limits = np.tile(np.array([lk.max_angle for lk in looks], np.float32), n)
    w = np.ones((n, count)) if weights is None else np.broadcast_to(
        np.asarray(weights, np.float64), (n, count))

    def dev(values, dtype):
        return wp.array(values, dtype=dtype, device=device)

    launch_elements(
        ik_kernels.solve_look_at_kernel, n * count,
        inputs=[dev(joints.reshape(-1).astype(np.int32), wp.int32),
                dev(parents.reshape(-1).astype(np.int32), wp.int32), dev(axes, wp.vec3),
                dev(_per_chain(targets, n, count, "targets", 3).astype(np.float32), wp.vec3),
                dev(w.reshape(-1).astype(np.float32), wp.float32), dev(limits, wp.float32),
                poses.world],
        outputs=[poses.local],
        device=device,
    )
    out = poses.local_numpy()
    return out[0] if single else out


def look_at_reference(skeleton: Skeleton, local: Any, look: LookAt, target: Any, *,
                      weight: float = 1.0) -> np.ndarray:
    """One look-at of one pose on the host in float64 (the device solver's reference)."""
    local = np.array(local, dtype=np.float64)
    world = skeleton.world_transforms(local)
    j = look.joint
    origin = world[j][:3, 3]
    aim = world[j][:3, :3] @ np.asarray(look.axis, np.float64)
    to = np.asarray(target, np.float64) - origin
    axis = np.cross(aim, to)
    angle = np.arctan2(np.linalg.norm(axis), np.dot(aim, to))
    if np.linalg.norm(axis) < 1e-12:
        axis = perpendicular(_unit(aim))
    turn = axis_angle_matrix(axis, min(angle * np.clip(weight, 0.0, 1.0), look.max_angle))
    p = int(skeleton.parents[j])
    parent = world[p] if p >= 0 else np.eye(4)
    local[j] = np.linalg.inv(parent) @ _turned(world[j], turn, origin)
    return local
