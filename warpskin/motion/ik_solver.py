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
from .gradients import PoseModel
from .ik import IKError, _joint

__all__ = ["IKResult", "IKTarget", "quat_exp", "quat_log", "solve_ik"]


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
        local: ``(J, 4, 4)`` float64 local transforms.
        position_error: ``(T,)`` distance of each target joint to its position (metres;
            0 where none was asked).
        rotation_error: ``(T,)`` angle to each target orientation (radians; 0 where none).
        iterations: Iterations run.
    """

    local: np.ndarray
    position_error: np.ndarray
    rotation_error: np.ndarray
    iterations: int


def quat_exp(v: Any) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` of the rotation vector ``v`` (radians)."""
    v = np.asarray(v, np.float64)
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.array([0.5 * v[0], 0.5 * v[1], 0.5 * v[2], 1.0]) / np.sqrt(
            1.0 + 0.25 * angle**2)
    return np.append(np.sin(0.5 * angle) * v / angle, np.cos(0.5 * angle))


def quat_log(q: Any) -> np.ndarray:
    """Rotation vector (radians, angle in ``[0, π]``) of the unit quaternion ``q``."""
    q = np.asarray(q, np.float64)
    q = q if q[3] >= 0 else -q
    s = float(np.linalg.norm(q[:3]))
    if s < 1e-12:
        return 2.0 * q[:3]
    return 2.0 * np.arctan2(s, q[3]) * q[:3] / s


def _rotation_matrix(value: Any) -> np.ndarray:
    r = np.asarray(value, np.float64)
    if r.shape == (4,):
        return transforms.matrix_from_quat(r)
    if r.shape != (3, 3):
        raise IKError(f"IK target rotation must be a quaternion or a 3x3 matrix, got {r.shape}")
    return r


def _conjugate(q: np.ndarray) -> np.ndarray:
    return np.array([-q[0], -q[1], -q[2], q[3]])


class _Residuals:
    """Targets on the device and their residual buffers."""

    def __init__(self, skeleton: Skeleton, targets: Sequence[IKTarget], device):
        rows = []
        for t in targets:
            j = _joint(skeleton, t.joint)
            pos = np.zeros(3) if t.position is None else np.asarray(t.position, np.float64)
            rot = np.eye(3) if t.rotation is None else _rotation_matrix(t.rotation)
            w = (0.0 if t.position is None else float(t.position_weight),
                 0.0 if t.rotation is None else float(t.rotation_weight))
            rows.append((j, pos, rot, w))
        self.joints = np.array([r[0] for r in rows], np.int32)
        if len(set(self.joints.tolist())) < len(rows):
            raise IKError("two IK targets on one joint: give one target with both a position "
                          "and a rotation")  # one thread per joint keeps the adjoints exact
        self.positions = np.array([r[1] for r in rows])
        self.rotations = np.array([r[2] for r in rows])
        self.weights = np.array([r[3] for r in rows])
        self.count = len(rows)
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
        """Residuals of the model's last forward, appended to its tape: ``(6T,)`` float64."""
        with single_threaded(), model.tape:
            launch_elements(grad_kernels.compute_target_residual_kernel, self.count,
                            inputs=[self.joint, self.position, self.rotation, self.weight,
                                    model.world],
                            outputs=[self.position_residual, self.rotation_residual],
                            device=self.device)
        return np.concatenate([self.position_residual.numpy().reshape(-1),
                               self.rotation_residual.numpy().reshape(-1)]).astype(np.float64)

    def errors(self, world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances and angles to the targets in float64 (0 where a part was not asked)."""
        pos = np.linalg.norm(world[self.joints, :3, 3] - self.positions, axis=1)
        ang = np.empty(self.count)
        for k, j in enumerate(self.joints):
            lin = world[j, :3, :3] / np.linalg.norm(world[j, :3, :3], axis=0)
            rel = self.rotations[k].T @ lin
            ang[k] = np.arccos(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0))
        return np.where(self.weights[:, 0] > 0, pos, 0.0), np.where(self.weights[:, 1] > 0,
                                                                     ang, 0.0)


def _limit_table(skeleton: Skeleton, limits: Mapping[Any, Any] | None) -> dict[int, tuple]:
    table = {}
    for joint, bounds in (limits or {}).items():
        lower, upper = (np.asarray(b, np.float64).reshape(3) for b in bounds)
        if (lower > upper).any():
            raise IKError(f"joint limit of {joint!r}: lower {lower.tolist()} above upper "
                          f"{upper.tolist()}")
        table[_joint(skeleton, joint)] = (lower, upper)
    return table


def _active_joints(skeleton: Skeleton, targets: _Residuals, joints: Sequence | None) -> list[int]:
    if joints is not None:
        return sorted({_joint(skeleton, j) for j in joints})
    active: set[int] = set()
    for j in targets.joints:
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

    Args:
        skeleton: The skeleton.
        local: ``(J, 4, 4)`` starting local transforms.
        targets: The :class:`IKTarget` s.
        joints: Joints allowed to turn (default: every ancestor of a target joint; a target
            joint's own rotation is included when it has an orientation target).
        limits: ``{joint: (lower (3,), upper (3,))}`` bounds of the rotation vector from the
            joint's rest rotation (radians, joint frame).
        iterations: Most iterations.
        damping: Initial ``λ`` (metres).
        tolerance: Stop when every residual component is below this (float32 FK: about
            1e-7 of the skeleton's size is noise).
        device: Warp device.
    """
    if not targets:
        raise IKError("solve_ik needs at least one target")
    device = wp.get_device(device)
    model = PoseModel(skeleton, device=device)
    residuals = _Residuals(skeleton, targets, device)
    active = _active_joints(skeleton, residuals, joints)
    if joints is None:
        active = sorted(set(active) | {int(j) for j, w in zip(residuals.joints,
                                                              residuals.weights, strict=True)
                                       if w[1] > 0})
    limit = _limit_table(skeleton, limits)
    rest_q = skeleton.rest_trs()[1]
    current = np.array(local, np.float64)
    lam = float(damping)

    def evaluate(pose):
        model.set_pose(pose)
        model.forward()
        return residuals.record(model)

    def turned(pose, step):
        out = pose.copy()
        for n, j in enumerate(active):
            t, q, s = transforms.decompose_trs(pose[j])
            q = transforms.quat_multiply(q, quat_exp(step[3 * n:3 * n + 3]))
            if j in limit:
                lower, upper = limit[j]
                rho = np.clip(quat_log(transforms.quat_multiply(_conjugate(rest_q[j]), q)),
                              lower, upper)
                q = transforms.quat_multiply(rest_q[j], quat_exp(rho))
            out[j] = transforms.trs_matrix(t, q, s)
        return out

    r = evaluate(current)
    done = 0
    for done in range(1, iterations + 1):
        if np.abs(r).max() <= tolerance:
            done -= 1
            break
        jac = np.zeros((6 * residuals.count, len(active) * 3))
        for part, output in enumerate((residuals.position_residual,
                                       residuals.rotation_residual)):
            if residuals.weights[:, part].any():  # rows of an unused part stay 0
                rows = model.jacobian_rows(output, residuals.count)[:, active, :3]
                jac[part * 3 * residuals.count:(part + 1) * 3 * residuals.count] = rows.reshape(
                    rows.shape[0], -1)
        cost = float(r @ r)
        while True:
            step = jac.T @ np.linalg.solve(jac @ jac.T + lam**2 * np.eye(jac.shape[0]), -r)
            trial = turned(current, step)
            r_trial = evaluate(trial)
            if float(r_trial @ r_trial) <= cost or lam > 1e6:
                current, r = trial, r_trial
                lam = max(lam * 0.5, 1e-9)
                break
            lam *= 10.0
    pos_err, rot_err = residuals.errors(skeleton.world_transforms(current))
    return IKResult(current, pos_err, rot_err, done)
