"""Gradients through the frame: skinned points as differentiable functions of the pose.

A :class:`PoseModel` runs a pose → FK → LBS on a device with the differentiable kernels of
:mod:`warpskin.kernels.pose_grad`, recorded on a ``wp.Tape``. The pose's parameters are, per
joint, a rotation vector ``δ`` (radians, in the joint's own frame) turning a base rotation —
``R = normalize(q_base ⊗ (δ/2, 1))``, any rotation below a half turn from the base — and a
translation (the root's is the character's placement). :meth:`PoseModel.gradients` gives
``∂L/∂δ`` and ``∂L/∂t`` for any ``∂L/∂points`` (and for any ``∂L/∂world``: IK residuals);
:meth:`PoseModel.jacobian_rows` gives rows of a Jacobian one backward pass each.

Every gradient entry is written by one thread in a fixed order (see the kernels' module):
deterministic, and the same on CPU and CUDA to float32 rounding.

:func:`fit_pose` fits a pose to target points (the mesh's own vertices at another pose, or a
handful of markers: what mocap solvers do) with L-BFGS or plain gradient descent on these
gradients.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import warp as wp

from .. import transforms
from ..animation import _trs_matrices
from ..errors import SkeletonError
from ..kernels import pose_grad as grad_kernels
from ..launch import launch_elements, single_threaded
from ..skeleton import Skeleton, decompose_local
from ..skinning import check_method, matrices_are_rigid
from ..weights import SkinWeights

__all__ = [
    "FitResult",
    "PoseModel",
    "fit_pose",
    "fk_batches",
    "pose_local",
]


def fk_batches(parents: np.ndarray) -> list[np.ndarray]:
    """Joints grouped for the differentiable FK: one launch per group.

    Each joint's parent is in an earlier group and no two joints of a group share a parent,
    so a launch's adjoint adds into each parent's gradient at most once.

    Args:
        parents: ``(J,)`` parent indices, parents before children (``-1`` for roots).

    Returns:
        The groups, ``int32`` joint indices each, in launch order.
    """
    batch = np.zeros(len(parents), dtype=np.int64)
    taken: dict[int, set[int]] = {}
    for j, p in enumerate(parents):
        if p < 0:
            continue
        b = batch[p] + 1
        used = taken.setdefault(int(p), set())
        while b in used:
            b += 1
        used.add(int(b))
        batch[j] = b
    return [np.flatnonzero(batch == b).astype(np.int32) for b in range(int(batch.max()) + 1)]


def pose_local(skeleton: Skeleton, base_rotation: Any, rotation_delta: Any,
               translation: Any, scale: Any) -> np.ndarray:
    """The parametrization on the host in float64: ``(J, 4, 4)`` local transforms.

    Args:
        skeleton: The skeleton (its joint count).
        base_rotation: ``(J, 4)`` quaternions ``(x, y, z, w)``.
        rotation_delta: ``(J, 3)`` rotation vectors in each joint's frame (radians).
        translation: ``(J, 3)`` offsets from the parents.
        scale: ``(J, 3)`` scales.
    """
    count = skeleton.joint_count
    out = np.empty((count, 4, 4))
    for j in range(count):
        d = 0.5 * np.asarray(rotation_delta[j], np.float64)
        q = transforms.quat_multiply(base_rotation[j], np.append(d, 1.0))
        out[j] = transforms.trs_matrix(translation[j], q / np.linalg.norm(q), scale[j])
    return out


def _concatenate_weights(bindings: Sequence[tuple[np.ndarray, SkinWeights]]):
    k = max(w.joint_indices.shape[1] for _, w in bindings)
    points, indices, weights = [], [], []
    for p, w in bindings:
        v, kk = w.joint_indices.shape
        idx = np.zeros((v, k), np.int32)
        val = np.zeros((v, k), np.float32)
        idx[:, :kk], val[:, :kk] = w.joint_indices, w.joint_weights
        points.append(np.asarray(p, np.float64))
        indices.append(idx)
        weights.append(val)
    return np.concatenate(points), np.concatenate(indices), np.concatenate(weights)


class PoseModel:
    """A differentiable pose → FK → LBS of one skeleton (and optionally its points) on a device.

    Args:
        skeleton: The skeleton.
        points: Optional ``(V, 3)`` bind-pose points in skeleton space (metres).
        weights: Their :class:`~warpskin.weights.SkinWeights` (required with ``points``).
        method: ``"lbs"`` or ``"dqs"`` (dual quaternions of rigid skinning matrices: poses
            that keep the bind scales; :meth:`set_pose` refuses others).
        device: Warp device.

    Attributes:
        rotation_delta / translation: ``(J,)`` ``wp.vec3`` parameters (``requires_grad``).
        base_rotation / scale: ``(J,)`` ``wp.quat`` / ``wp.vec3`` held fixed.
        world: ``(J,)`` ``wp.mat44`` world transforms of the last :meth:`forward`.
        points: ``(V,)`` ``wp.vec3`` skinned points of the last :meth:`forward`.
    """

    def __init__(self, skeleton: Skeleton, points: Any = None, weights: SkinWeights | None = None,
                 *, method: str = "lbs", device: wp.context.Device | str | None = None):
        self.skeleton = skeleton
        self.method = check_method(method)
        self.device = device = wp.get_device(device)
        count = skeleton.joint_count

        def dev(values, dtype, grad=False):
            return wp.array(values, dtype=dtype, device=device, requires_grad=grad)

        self.parents = dev(skeleton.parents, wp.int32)
        self.inverse_bind = dev(skeleton.inverse_bind.astype(np.float32), wp.mat44)
        groups = fk_batches(skeleton.parents)
        self._batch_joints = dev(np.concatenate(groups), wp.int32)
        self._batch_bounds = np.cumsum([0] + [len(g) for g in groups])
        self.base_rotation = wp.zeros(count, dtype=wp.quat, device=device)
        self.scale = wp.zeros(count, dtype=wp.vec3, device=device)
        self.rotation_delta = wp.zeros(count, dtype=wp.vec3, device=device, requires_grad=True)
        self.translation = wp.zeros(count, dtype=wp.vec3, device=device, requires_grad=True)
        self.local = wp.zeros(count, dtype=wp.mat44, device=device, requires_grad=True)
        self.world = wp.zeros(count, dtype=wp.mat44, device=device, requires_grad=True)
        self.skin = wp.zeros(count, dtype=wp.mat44, device=device, requires_grad=True)
        self.set_pose(skeleton.rest_local)
        self.vertex_count = 0
        self.points = wp.zeros(0, dtype=wp.vec3, device=device, requires_grad=True)
        if points is not None:
            if weights is None:
                raise SkeletonError("PoseModel: points need skin weights")
            self._bind_points(np.asarray(points, np.float64), weights, dev)
        self.tape: wp.Tape | None = None

    @classmethod
    def from_character(cls, character, *, method: str = "lbs", device=None) -> PoseModel:
        """All of a character's skinned meshes end to end (meshes without weights skipped)."""
        bound = [(b.mesh.points, b.weights) for b in character.meshes if b.weights is not None]
        if not bound:
            raise SkeletonError(f"{character.name}: no mesh with skin weights")
        points, indices, weights = _concatenate_weights(bound)
        return cls(character.skeleton, points, SkinWeights(indices, weights), method=method,
                   device=device)

    def _bind_points(self, points: np.ndarray, weights: SkinWeights, dev) -> None:
        idx, w = weights.joint_indices, weights.joint_weights
        if points.shape != (idx.shape[0], 3):
            raise SkeletonError(f"PoseModel: {points.shape} points for {idx.shape[0]} weight rows")
        if idx.size and (idx.min() < 0 or idx.max() >= self.skeleton.joint_count):
            raise SkeletonError(f"PoseModel: joint index {int(idx.max())} out of range "
                                f"[0, {self.skeleton.joint_count})")
        self.vertex_count, self.influences = idx.shape
        self._host_points, self._host_weights = points, weights
        flat = idx.reshape(-1)
        order = np.argsort(flat, kind="stable").astype(np.int32)
        start = np.searchsorted(flat[order], np.arange(self.skeleton.joint_count + 1))
        self._joint_entry_start = dev(start.astype(np.int32), wp.int32)
        self._joint_entries = dev(order, wp.int32)
        self._entry_weight = dev(w.reshape(-1).astype(np.float32), wp.float32)
        self._entry_vertex = dev(np.repeat(np.arange(self.vertex_count), self.influences)
                                 .astype(np.int32), wp.int32)
        self._bind = dev(points.astype(np.float32), wp.vec3)
        self._entry_point = wp.zeros(flat.size, dtype=wp.vec3, device=self.device,
                                     requires_grad=True)
        dq = flat.size if self.method == "dqs" else 0
        self._entry_real = wp.zeros(dq, dtype=wp.quat, device=self.device, requires_grad=True)
        self._entry_dual = wp.zeros(dq, dtype=wp.quat, device=self.device, requires_grad=True)
        dq_vertices = self.vertex_count if self.method == "dqs" else 0
        self._vertex_real = wp.zeros(dq_vertices, dtype=wp.quat, device=self.device,
                                     requires_grad=True)
        self._vertex_dual = wp.zeros(dq_vertices, dtype=wp.quat, device=self.device,
                                     requires_grad=True)
        pivot = np.argmax(w, axis=1) + np.arange(self.vertex_count) * self.influences
        self._vertex_pivot = dev(pivot.astype(np.int32), wp.int32)  # the first on ties
        self.points = wp.zeros(self.vertex_count, dtype=wp.vec3, device=self.device,
                               requires_grad=True)

    def rotation_scales(self) -> np.ndarray:
        """``(J,)`` how far the points move per radian of each joint (bind pose, metres).

        The square root of the Gauss–Newton diagonal of ``½ mean_v |p_v − target_v|²``,
        estimated as ``sqrt(mean_v (Σ_{k below j} w_vk)² |p_v − x_j|²)``: :func:`fit_pose`
        divides each rotation by it, so that a finger and the pelvis take comparable steps.
        """
        skel = self.skeleton
        if self.vertex_count == 0:
            return np.ones(skel.joint_count)
        below = np.zeros((skel.joint_count, skel.joint_count), bool)  # [a, j]: a is j or above
        for j in range(skel.joint_count):
            a = j
            while a >= 0:
                below[a, j] = True
                a = int(skel.parents[a])
        idx = self._host_weights.joint_indices
        w = self._host_weights.joint_weights.astype(np.float64)
        out = np.empty(skel.joint_count)
        for a in range(skel.joint_count):
            share = (w * below[a][idx]).sum(axis=1)
            lever = np.sum((self._host_points - skel.bind_positions[a]) ** 2, axis=1)
            out[a] = np.sqrt(np.mean(share**2 * lever))
        return out

    # -- parameters ------------------------------------------------------------------------
    def set_pose(self, local: Any) -> None:
        """Base rotations, translations and scales from ``(J, 4, 4)`` local transforms; δ = 0."""
        local = np.asarray(local, np.float64)
        if self.method == "dqs" and not matrices_are_rigid(self.skeleton.skinning_matrices(local)):
            raise SkeletonError("PoseModel: differentiable DQS needs rigid skinning matrices "
                                "(a pose keeping the bind scales)")
        t, r, s = decompose_local(local)
        self._base = r
        self._scale = s
        self.base_rotation.assign(r.astype(np.float32))
        self.scale.assign(s.astype(np.float32))
        self.set_parameters(np.zeros_like(t), t)

    def base_quaternions(self) -> np.ndarray:
        """``(J, 4)`` float64 base rotations (``(x, y, z, w)``) the deltas turn from."""
        return self._base.copy()

    def set_rotations(self, quaternions: Any) -> None:
        """New base rotations ``(J, 4)`` (unit quaternions), deltas 0; translations kept."""
        q = np.asarray(quaternions, np.float64).reshape(-1, 4)
        self._base = q.copy()
        self.base_rotation.assign(q.astype(np.float32))
        self.set_parameters(np.zeros_like(self._translation), self._translation)

    def local_with(self, quaternions: Any) -> np.ndarray:
        """``(J, 4, 4)`` float64 local transforms of rotations ``(J, 4)`` (model's t and s)."""
        q = np.asarray(quaternions, np.float64).reshape(-1, 4)
        out = np.empty((q.shape[0], 4, 4))
        _trs_matrices(self._translation, q / np.linalg.norm(q, axis=1, keepdims=True),
                      self._scale, out)
        return out

    def set_parameters(self, rotation_delta: Any, translation: Any) -> None:
        """Upload ``(J, 3)`` rotation vectors and translations."""
        self._delta = np.array(rotation_delta, np.float64).reshape(-1, 3)
        self._translation = np.array(translation, np.float64).reshape(-1, 3)
        self.rotation_delta.assign(self._delta.astype(np.float32))
        self.translation.assign(self._translation.astype(np.float32))

    def parameters(self) -> tuple[np.ndarray, np.ndarray]:
        """``(rotation_delta (J, 3), translation (J, 3))`` float64 (as last set)."""
        return self._delta.copy(), self._translation.copy()

    def local_transforms(self) -> np.ndarray:
        """``(J, 4, 4)`` float64 local transforms of the current parameters (host)."""
        return pose_local(self.skeleton, self._base, self._delta, self._translation, self._scale)

    # -- evaluation ------------------------------------------------------------------------
    def forward(self) -> None:
        """Pose → local → world (→ skin → points), recorded on a fresh :attr:`tape`."""
        count = self.skeleton.joint_count
        self.tape = wp.Tape()
        with single_threaded(), self.tape:
            launch_elements(grad_kernels.compose_pose_local_kernel, count,
                            inputs=[self.base_rotation, self.rotation_delta, self.translation,
                                    self.scale], outputs=[self.local], device=self.device)
            bounds = self._batch_bounds
            for a, b in zip(bounds[:-1], bounds[1:], strict=True):
                launch_elements(grad_kernels.compose_world_batch_kernel, int(b - a),
                                inputs=[self._batch_joints[int(a):int(b)], self.parents,
                                        self.local], outputs=[self.world], device=self.device)
            if self.vertex_count:
                launch_elements(grad_kernels.compose_skin_kernel, count,
                                inputs=[self.world, self.inverse_bind], outputs=[self.skin],
                                device=self.device)
                if self.method == "dqs":
                    self._skin_dqs()
                else:
                    self._skin_lbs()

    def _skin_lbs(self) -> None:
        k = grad_kernels
        launch_elements(k.blend_entry_points_kernel, self.skeleton.joint_count,
                        inputs=[self._joint_entry_start, self._joint_entries, self._entry_weight,
                                self._entry_vertex, self._bind, self.skin],
                        outputs=[self._entry_point], device=self.device)
        launch_elements(k.sum_entry_points_kernel, self.vertex_count,
                        inputs=[self.influences, self._entry_point], outputs=[self.points],
                        device=self.device)

    def _skin_dqs(self) -> None:
        k = grad_kernels
        launch_elements(k.blend_entry_dual_quats_kernel, self.skeleton.joint_count,
                        inputs=[self._joint_entry_start, self._joint_entries, self._entry_weight,
                                self.skin], outputs=[self._entry_real, self._entry_dual],
                        device=self.device)
        launch_elements(k.sum_entry_dual_quats_kernel, self.vertex_count,
                        inputs=[self.influences, self._vertex_pivot, self._entry_real,
                                self._entry_dual],
                        outputs=[self._vertex_real, self._vertex_dual], device=self.device)
        launch_elements(k.apply_dual_quats_kernel, self.vertex_count,
                        inputs=[self._vertex_real, self._vertex_dual, self._bind],
                        outputs=[self.points], device=self.device)

    def world_positions(self) -> wp.array:
        """``(J,)`` ``wp.vec3`` joint positions of the last :meth:`forward`, added to its tape."""
        if self.tape is None:
            raise SkeletonError("PoseModel.world_positions: call forward() first")
        out = wp.zeros(self.skeleton.joint_count, dtype=wp.vec3, device=self.device,
                       requires_grad=True)
        with single_threaded(), self.tape:
            launch_elements(grad_kernels.world_positions_kernel, self.skeleton.joint_count,
                            inputs=[self.world], outputs=[out], device=self.device)
        return out

    def points_numpy(self) -> np.ndarray:
        """``(V, 3)`` float64 skinned points of the last :meth:`forward`."""
        return self.points.numpy().astype(np.float64)

    def points_at(self, local: Any) -> np.ndarray:
        """``(V, 3)`` float64 skinned points of the pose ``local`` ``(J, 4, 4)``.

        :meth:`set_pose`, :meth:`forward`, :meth:`points_numpy`: the model is left at that
        pose (δ = 0), its tape recorded.
        """
        self.set_pose(local)
        self.forward()
        return self.points_numpy()

    def gradients(self, grads: dict[wp.array, Any]) -> tuple[np.ndarray, np.ndarray]:
        """Backward pass of the last :meth:`forward` for output adjoints ``grads``.

        Args:
            grads: ``{output array: its adjoint}`` (an array of the output's shape and dtype,
                or numpy values), e.g. ``{model.points: dL/dpoints (V, 3)}``.

        Returns:
            ``(dL/dδ (J, 3), dL/dt (J, 3))`` float64; the tape's adjoints are zeroed after.
        """
        if self.tape is None:
            raise SkeletonError("PoseModel.gradients: call forward() first")
        seeds = {}
        for array, value in grads.items():
            seeds[array] = value if isinstance(value, wp.array) else wp.array(
                np.asarray(value, np.float32), dtype=array.dtype, device=self.device)
        with single_threaded():
            self.tape.backward(grads=seeds)
        out = (self.rotation_delta.grad.numpy().astype(np.float64),
               self.translation.grad.numpy().astype(np.float64))
        self.tape.zero()
        return out

    def jacobian_rows(self, output: wp.array, rows: int) -> np.ndarray:
        """Jacobian of ``output`` (a ``wp.vec3`` array recorded by the tape) row by row.

        Args:
            output: ``(R,)`` ``wp.vec3`` array computed from :attr:`world` or :attr:`points`
                inside the tape.
            rows: ``R``.

        Returns:
            ``(3R, J, 6)`` float64: row ``3r + c`` holds ``∂output[r][c]`` over each joint's
            ``(δ, t)``. One backward pass per row.
        """
        jac = np.empty((3 * rows, self.skeleton.joint_count, 6))
        seed = np.zeros((rows, 3), np.float32)
        for r in range(rows):
            for c in range(3):
                seed[r, c] = 1.0
                d, t = self.gradients({output: seed})
                jac[3 * r + c, :, :3], jac[3 * r + c, :, 3:] = d, t
                seed[r, c] = 0.0
        return jac


@dataclass
class FitResult:
    """What :func:`fit_pose` found.

    Attributes:
        local: ``(J, 4, 4)`` float64 local transforms of the fitted pose.
        rotation_delta / translation: ``(J, 3)`` the fitted parameters.
        max_error / rms_error: Largest / root-mean-square distance to the targets (metres).
        evaluations: Forward + backward passes made.
        history: Loss per evaluation.
    """

    local: np.ndarray
    rotation_delta: np.ndarray
    translation: np.ndarray
    max_error: float
    rms_error: float
    evaluations: int
    history: list[float] = field(default_factory=list)


def fit_pose(model: PoseModel, targets: Any, *, vertices: Any = None, iterations: int = 500,
             method: str = "lbfgs", learning_rate: float = 0.01,
             regularization: float = 0.0, tolerance: float = 0.0,
             precondition: bool = True) -> FitResult:
    """Fit the rotations of every joint and the roots' translations to target points.

    Minimizes ``½ mean_v |p_v − target_v|² + ½ λ Σ_j |δ_j|²`` over the model's parameters,
    from its current ones (``δ``: rotations from the base pose, so ``λ`` pulls toward it).

    Args:
        model: A :class:`PoseModel` with points.
        targets: ``(V, 3)`` target of every point, or ``(M, 3)`` for ``vertices``.
        vertices: Optional ``(M,)`` indices of the points that have targets (markers).
        iterations: Most evaluations (L-BFGS) or steps (gradient descent).
        method: ``"lbfgs"`` (scipy's L-BFGS-B on the tape's gradients) or ``"gradient"``
            (gradient descent with Adam steps of ``learning_rate`` radians / metres).
        regularization: ``λ`` (per radian²).
        tolerance: Stop once the largest distance is at most this (metres).
        precondition: Scale each joint's rotation by :meth:`PoseModel.rotation_scales`
            (the optimizer sees metres of point motion instead of radians).
    """
    if model.vertex_count == 0:
        raise SkeletonError("fit_pose: the model has no points")
    if method not in ("lbfgs", "gradient"):
        raise SkeletonError(f"fit_pose: unknown method {method!r}; expected 'lbfgs' or 'gradient'")
    chosen = np.arange(model.vertex_count) if vertices is None else np.asarray(vertices, int)
    goal = np.asarray(targets, np.float64)
    if goal.shape != (len(chosen), 3):
        raise SkeletonError(f"fit_pose: targets must have shape ({len(chosen)}, 3), "
                            f"got {goal.shape}")
    delta0, translation0 = model.parameters()
    roots = model.skeleton.parents < 0
    count = model.skeleton.joint_count
    # optimize y = δ · scale: steps comparable for every joint (a Jacobi preconditioner)
    scale = np.ones(count)
    if precondition:
        scale = model.rotation_scales()
        scale = np.maximum(scale, 0.1 * scale.max())
    history: list[float] = []
    state = {"best": None}

    def unpack(x):
        delta = x[: 3 * count].reshape(count, 3) / scale[:, None]
        translation = translation0.copy()
        translation[roots] = x[3 * count:].reshape(-1, 3)
        return delta, translation

    def evaluate(x):
        delta, translation = unpack(x)
        model.set_parameters(delta, translation)
        model.forward()
        residual = model.points_numpy()[chosen] - goal
        distance = np.linalg.norm(residual, axis=1)
        loss = 0.5 * float((residual**2).sum()) / len(chosen) + 0.5 * regularization * float(
            (delta**2).sum())
        seed = np.zeros((model.vertex_count, 3))
        seed[chosen] = residual / len(chosen)
        d_delta, d_translation = model.gradients({model.points: seed})
        grad = np.concatenate([((d_delta + regularization * delta) / scale[:, None]).reshape(-1),
                               d_translation[roots].reshape(-1)])
        history.append(loss)
        if state["best"] is None or distance.max() < state["best"][0]:
            state["best"] = (float(distance.max()), float(np.sqrt((distance**2).mean())),
                             x.copy())
        return loss, grad

    x0 = np.concatenate([(delta0 * scale[:, None]).reshape(-1), translation0[roots].reshape(-1)])
    if method == "lbfgs":
        from scipy.optimize import minimize

        class _Done(Exception):
            pass

        def fun(x):
            value = evaluate(x)
            if state["best"][0] <= tolerance:
                raise _Done
            return value

        try:
            minimize(fun, x0, jac=True, method="L-BFGS-B",
                     options={"maxfun": iterations, "maxiter": iterations, "ftol": 0.0,
                              "gtol": 0.0, "maxcor": 30})
        except _Done:
            pass
    else:
        x, m, v = x0.copy(), np.zeros_like(x0), np.zeros_like(x0)
        for step in range(1, iterations + 1):
            _, grad = evaluate(x)
            if state["best"][0] <= tolerance:
                break
            m = 0.9 * m + 0.1 * grad
            v = 0.999 * v + 0.001 * grad**2
            x -= learning_rate * (m / (1 - 0.9**step)) / (np.sqrt(v / (1 - 0.999**step)) + 1e-12)
    max_error, rms_error, best = state["best"]
    delta, translation = unpack(best)
    model.set_parameters(delta, translation)
    return FitResult(model.local_transforms(), delta, translation, max_error, rms_error,
                     len(history), history)
