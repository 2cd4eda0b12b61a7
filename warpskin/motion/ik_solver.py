"""General IK: damped least squares over any joints, Jacobians from Warp's autodiff.

:func:`solve_ik` moves a set of joints (default: every ancestor of a target joint) so that
target joints reach world positions and/or orientations (:class:`IKTarget`). Each iteration
runs FK on the device with the differentiable kernels (:class:`~warpskin.motion.gradients.
PoseModel`), computes the targets' residuals there
(:func:`warpskin.kernels.pose_grad.compute_target_residual_kernel`) and gets the Jacobian of
the residuals with respect to each joint's rotation vector from ``wp.Tape``, one backward pass
per residual row (three per position and three per orientation target); the damped
least-squares step ``Δ = Jᵀ (J Jᵀ + λ² I)⁻¹ (−r)`` is solved on the host in float64, with
Levenberg–Marquardt damping (``λ`` grows when a step would increase the error and shrinks
when it decreases it). Joint limits bound each joint's rotation vector relative to its rest
rotation (per axis, radians, in the joint's frame): a hinge is a box that is flat on two axes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from .. import transforms
from ..kernels import pose_grad as grad_kernels
from ..launch import launch_elements, single_threaded
from ..skeleton import Skeleton
from .errors import IKError
from .gradients import PoseModel
from .ik import _batched_local, _joint, per_pose
from .quats import qconj, qmul, quat_exp, quat_log

__all__ = ["IKResult", "IKTarget", "quat_exp", "quat_log", "solve_ik", "tiled_skeleton"]


@dataclass(frozen=True)
class IKTarget:
    """Where a joint should be: a world position, a world orientation, or both.

    Attributes:
        joint: Stored joint index or name.
        position: ``(3,)`` world position (metres, skeleton space), or None.
        rotation: ``(3, 3)`` world rotation matrix or ``(4,)`` quaternion, or None.
        position_weight: Weight of the position residual.
        rotation_weight: Weight of the orientation residual (metres per unit of
            ``sin θ``: 0.1 trades 1 cm against about 6 degrees).
    """

    joint: int | str
    position: Any = None
    rotation: Any = None
    position_weight: float = 1.0
    rotation_weight: float = 0.1


@dataclass
class IKResult:
    """What :func:`solve_ik` reached.

    Attributes:
        local: ``(J, 4, 4)`` (or ``(N, J, 4, 4)``) float64 local transforms.
        position_error: ``(T,)`` (or ``(N, T)``) distance of each target joint to its position
            (metres; 0 where none was asked).
        rotation_error: ``(T,)`` (or ``(N, T)``) angle to each target orientation (radians;
            0 where none).
        iterations: Iterations run (until the last pose converged).
    """

    local: np.ndarray
    position_error: np.ndarray
    rotation_error: np.ndarray
    iterations: int


def _rotation_matrix(value: Any) -> np.ndarray:
    r = np.asarray(value, np.float64)
    if r.shape == (4,):
        return transforms.matrix_from_quat(r)
    if r.shape != (3, 3):
        raise IKError(f"IK target rotation must be a quaternion or a 3x3 matrix, got {r.shape}")
    return r


class _Residuals:
    """Targets of ``n`` poses on the device (entry ``i · T + t``) and their residual buffers."""

    def __init__(self, skeleton: Skeleton, targets: Sequence[IKTarget], n: int, device):
        count = skeleton.joint_count
        joints, positions, rotations, weights = [], [], [], []
        for t in targets:
            joints.append(_joint(skeleton, t.joint))
            positions.append(np.zeros((n, 3)) if t.position is None
                             else per_pose(t.position, n, (3,), "IK target position"))
            if t.rotation is None:
                rotations.append(np.broadcast_to(np.eye(3), (n, 3, 3)))
            else:
                r = np.asarray(t.rotation, np.float64)
                quats = r.shape[-1:] == (4,)
                r = per_pose(r, n, (4,) if quats else (3, 3), "IK target rotation")
                rotations.append(np.stack([_rotation_matrix(x) for x in r]))
            weights.append((0.0 if t.position is None else float(t.position_weight),
                            0.0 if t.rotation is None else float(t.rotation_weight)))
        if len(set(joints)) < len(joints):
            raise IKError("two IK targets on one joint: give one target with both a position "
                          "and a rotation")  # one thread per joint keeps the adjoints exact
        self.targets = len(joints)
        self.poses = n
        self.count = n * self.targets
        self.joints = (np.array(joints, np.int64)[None] + count * np.arange(n)[:, None]).reshape(
            -1).astype(np.int32)
        self.positions = np.stack(positions, axis=1).reshape(-1, 3)
        self.rotations = np.stack(rotations, axis=1).reshape(-1, 3, 3)
        self.weights = np.tile(np.array(weights), (n, 1))
        self.device = device
        self.joint = wp.array(self.joints, dtype=wp.int32, device=device)
        self.position = wp.array(self.positions.astype(np.float32), dtype=wp.vec3, device=device)
        self.rotation = wp.array(self.rotations.astype(np.float32), dtype=wp.mat33, device=device)
        self.weight = wp.array(self.weights.astype(np.float32), dtype=wp.vec2, device=device)
        self.position_residual = wp.zeros(self.count, dtype=wp.vec3, device=device,
                                          requires_grad=True)
        self.rotation_residual = wp.zeros(self.count, dtype=wp.vec3, device=device,
                                          requires_grad=True)

    def record(self, model: PoseModel) -> np.ndarray:
        """Residuals of the model's last forward, appended to its tape: ``(n, 6T)`` float64.

        Row ``i`` holds pose ``i``'s position residuals (``3T``), then its orientation ones.
        """
        with single_threaded(), model.tape:
            launch_elements(grad_kernels.compute_target_residual_kernel, self.count,
                            inputs=[self.joint, self.position, self.rotation, self.weight,
                                    model.world],
                            outputs=[self.position_residual, self.rotation_residual],
                            device=self.device)
        shape = (self.poses, 3 * self.targets)
        return np.concatenate([self.position_residual.numpy().reshape(shape),
                               self.rotation_residual.numpy().reshape(shape)],
                              axis=1).astype(np.float64)

    def jacobian(self, model: PoseModel, active: list[int], joint_count: int) -> np.ndarray:
        """``(n, 6T, 3A)`` Jacobians of every pose's residuals over its active joints' rotations.

        One backward pass per residual row of one pose, seeded in every pose at once (the
        poses are independent, so the gradient of the sum is each pose's own).
        """
        n, t_count = self.poses, self.targets
        jac = np.zeros((n, 6 * t_count, 3 * len(active)))
        seed = np.zeros((self.count, 3), np.float32)
        for part, output in enumerate((self.position_residual, self.rotation_residual)):
            if not self.weights[:, part].any():  # rows of an unused part stay 0
                continue
            for t in range(t_count):
                for c in range(3):
                    seed[t::t_count, c] = 1.0
                    d, _ = model.gradients({output: seed})
                    seed[t::t_count, c] = 0.0
                    rows = d.reshape(n, joint_count, 3)[:, active, :].reshape(n, -1)
                    jac[:, part * 3 * t_count + 3 * t + c] = rows
        return jac

    def errors(self, world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(n, T)`` distances and angles to the targets (0 where a part was not asked)."""
        pos = np.linalg.norm(world[self.joints, :3, 3] - self.positions, axis=1)
        ang = np.empty(self.count)
        for k, j in enumerate(self.joints):
            lin = world[j, :3, :3] / np.linalg.norm(world[j, :3, :3], axis=0)
            rel = self.rotations[k].T @ lin
            ang[k] = np.arccos(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0))
        shape = (self.poses, self.targets)
        return (np.where(self.weights[:, 0] > 0, pos, 0.0).reshape(shape),
                np.where(self.weights[:, 1] > 0, ang, 0.0).reshape(shape))


def tiled_skeleton(skeleton: Skeleton, count: int) -> Skeleton:
    """``count`` copies of ``skeleton`` end to end (joint ``i · J + j``; names ``<name>_<i>``)."""
    if count == 1:
        return skeleton
    j = skeleton.joint_count
    names = [f"{name}_{i}" for i in range(count) for name in skeleton.names]
    parents = np.concatenate([np.where(skeleton.parents >= 0, skeleton.parents + i * j, -1)
                              for i in range(count)])
    return Skeleton(names, parents.tolist(), np.tile(skeleton.rest_local, (count, 1, 1)),
                    single_root=False, bind_world=np.tile(skeleton.bind_world, (count, 1, 1)))


def _limit_table(skeleton: Skeleton, limits: Mapping[Any, Any] | None) -> dict[int, tuple]:
    table = {}
    for joint, bounds in (limits or {}).items():
        lower, upper = (np.asarray(b, np.float64).reshape(3) for b in bounds)
        if (lower > upper).any():
            raise IKError(f"joint limit of {joint!r}: lower {lower.tolist()} above upper "
                          f"{upper.tolist()}")
        table[_joint(skeleton, joint)] = (lower, upper)
    return table


def _active_joints(skeleton: Skeleton, target_joints: np.ndarray,
                   joints: Sequence | None) -> list[int]:
    if joints is not None:
        return sorted({_joint(skeleton, j) for j in joints})
    active: set[int] = set()
    for j in target_joints:
        p = int(skeleton.parents[j])
        while p >= 0:
            active.add(p)
            p = int(skeleton.parents[p])
    return sorted(active)


def solve_ik(
    skeleton: Skeleton,
    local: Any,
    targets: Sequence[IKTarget],
    *,
    joints: Sequence[int | str] | None = None,
    limits: Mapping[int | str, tuple[Any, Any]] | None = None,
    iterations: int = 50,
    damping: float = 1e-2,
    tolerance: float = 1e-6,
    device: wp.context.Device | str | None = None,
) -> IKResult:
    """Damped least-squares IK with Jacobians from ``wp.Tape`` over the device FK.

    ``N`` poses (instances, frames) are solved together: one FK and one residual launch over
    all of them per evaluation, one backward pass per residual row of one pose for all of
    them, and each pose's own damped step (its own ``λ``).

    Args:
        skeleton: The skeleton.
        local: ``(J, 4, 4)`` or ``(N, J, 4, 4)`` starting local transforms.
        targets: The :class:`IKTarget` s; a position may be ``(N, 3)`` and a rotation
            ``(N, 3, 3)`` / ``(N, 4)``: one per pose.
        joints: Joints allowed to turn (default: every ancestor of a target joint; a target
            joint's own rotation is included when it has an orientation target).
        limits: ``{joint: (lower (3,), upper (3,))}`` bounds of the rotation vector from the
            joint's rest rotation (radians, joint frame).
        iterations: Most iterations.
        damping: Initial ``λ`` (metres).
        tolerance: Stop a pose when every residual component is below this (float32 FK:
            about 1e-7 of the skeleton's size is noise).
        device: Warp device.

    Returns:
        An :class:`IKResult` (arrays with a leading ``N`` axis when ``local`` had one).
    """
    if not targets:
        raise IKError("solve_ik needs at least one target")
    device = wp.get_device(device)
    current, single = _batched_local(skeleton, local)
    n, count = current.shape[0], skeleton.joint_count
    model = PoseModel(tiled_skeleton(skeleton, n), device=device)
    model.set_pose(current.reshape(-1, 4, 4))  # translations and scales: fixed from here
    residuals = _Residuals(skeleton, targets, n, device)
    own = residuals.joints[:residuals.targets]
    active = _active_joints(skeleton, own, joints)
    if joints is None:
        own_weights = residuals.weights[:residuals.targets]
        active = sorted(set(active) | {int(j) for j, w in zip(own, own_weights, strict=True)
                                       if w[1] > 0})
    limit = _limit_table(skeleton, limits)
    limited = [a for a, j in enumerate(active) if j in limit]
    rest_q = skeleton.rest_trs()[1]
    lam = np.full(n, float(damping))
    quats = model.base_quaternions().reshape(n, count, 4)

    def evaluate(q):
        model.set_rotations(q.reshape(-1, 4))
        model.forward()
        return residuals.record(model)

    def turned(q, step):
        """``q`` ``(J, 4)`` with the active joints turned by ``step`` ``(3A,)``, limits applied."""
        out = q.copy()
        new = qmul(q[active], quat_exp(step.reshape(-1, 3)))
        for a in limited:
            j = active[a]
            lower, upper = limit[j]
            rho = np.clip(quat_log(qmul(qconj(rest_q[j]), new[a])),
                          lower, upper)
            new[a] = qmul(rest_q[j], quat_exp(rho))
        out[active] = new / np.linalg.norm(new, axis=1, keepdims=True)
        return out

    r = evaluate(quats)
    changed = np.zeros(n, dtype=bool)  # poses never stepped are returned as given
    done = 0
    for done in range(1, iterations + 1):
        moving = np.abs(r).max(axis=1) > tolerance
        if not moving.any():
            done -= 1
            break
        jac = residuals.jacobian(model, active, count)
        cost = np.einsum("ij,ij->i", r, r)
        rows = jac.shape[1]
        pending = moving.copy()
        trial = quats.copy()
        while pending.any():
            for i in np.flatnonzero(pending):
                system = jac[i] @ jac[i].T + lam[i] ** 2 * np.eye(rows)
                trial[i] = turned(quats[i], jac[i].T @ np.linalg.solve(system, -r[i]))
            r_trial = evaluate(trial)
            better = np.einsum("ij,ij->i", r_trial, r_trial) <= cost
            accept = pending & (better | (lam > 1e6))
            quats[accept] = trial[accept]
            r[accept] = r_trial[accept]
            changed |= accept
            lam[accept] = np.maximum(lam[accept] * 0.5, 1e-9)
            pending &= ~accept
            lam[pending] *= 10.0
            trial[pending] = quats[pending]
        # the last evaluation was of ``quats`` for every pose: the tape is at the new point
    solved = model.local_with(quats.reshape(-1, 4)).reshape(current.shape)
    current = np.where(changed[:, None, None, None], solved, current)
    world = np.stack([skeleton.world_transforms(pose) for pose in current]).reshape(-1, 4, 4)
    pos_err, rot_err = residuals.errors(world)
    if single:
        return IKResult(current[0], pos_err[0], rot_err[0], done)
    return IKResult(current, pos_err, rot_err, done)
