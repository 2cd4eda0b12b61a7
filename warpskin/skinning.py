"""Linear blend skinning (LBS) and dual quaternion skinning (DQS) on a Warp device.

Both read bind-pose points, ``(V, K)`` influences (:class:`warpskin.weights.SkinWeights`) and
``(J,)`` skinning matrices ``M_j = world_j · inverse_bind_j`` (from
:func:`warpskin.skeleton.compute_joint_world`).

* ``"lbs"``: ``p' = Σ_k w_k M_k p``; normals ``n' = normalize((Σ_k w_k L_k)⁻ᵀ n)``.
* ``"dqs"`` (Kavan et al. 2007), as UsdSkel's ``dualQuaternion`` method: each ``M_j`` is split
  into a rigid part (rotation ``R_j`` from the polar decomposition of its 3×3 block ``L_j``,
  translation ``t_j``) as a unit dual quaternion, and a stretch ``S_j = R_jᵀ L_j`` (identity for
  rigid matrices). Per vertex: ``p_s = Σ w_k S_k p`` (scale and shear blended linearly, as
  UsdSkel does), the dual quaternions are summed with weights, each flipped to the hemisphere of
  the most-weighted influence, normalized, and applied to ``p_s``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from .errors import SkeletonError
from .kernels import skinning as skinning_kernels
from .launch import launch_elements
from .mesh import Mesh
from .skeleton import Skeleton
from .weights import SkinWeights

__all__ = [
    "METHODS",
    "DualQuatBuffers",
    "check_method",
    "convert_skin_dual_quats",
    "skin_mesh",
    "skin_normals",
    "skin_points",
]

METHODS = ("lbs", "dqs")


def check_method(method: str) -> str:
    """Return ``method`` if it is ``"lbs"`` or ``"dqs"``, else raise :class:`SkeletonError`."""
    if method not in METHODS:
        raise SkeletonError(f"unknown skinning method {method!r}; expected 'lbs' or 'dqs'")
    return method


@dataclass(frozen=True, eq=False)
class DualQuatBuffers:
    """Per-joint DQS data on one device.

    Attributes:
        real: ``(J,)`` ``wp.quat`` rotation ``q`` (x, y, z, w).
        dual: ``(J,)`` ``wp.quat`` dual part ``½ (t, 0) ⊗ q``.
        stretch: ``(J,)`` ``wp.mat33`` stretch ``S = Rᵀ L``.
    """

    real: wp.array
    dual: wp.array
    stretch: wp.array

    @classmethod
    def allocate(
        cls, joint_count: int, device: wp.context.Device | str | None = None
    ) -> DualQuatBuffers:
        """Zeroed buffers for ``joint_count`` joints."""
        return cls(
            real=wp.zeros(joint_count, dtype=wp.quat, device=device),
            dual=wp.zeros(joint_count, dtype=wp.quat, device=device),
            stretch=wp.zeros(joint_count, dtype=wp.mat33, device=device),
        )


def convert_skin_dual_quats(
    joint_skin: wp.array, *, out: DualQuatBuffers | None = None
) -> DualQuatBuffers:
    """Split skinning matrices into unit dual quaternions and stretches (one thread per joint).

    Args:
        joint_skin: ``(J,)`` ``wp.mat44`` skinning matrices.
        out: Optional buffers to fill.

    Returns:
        The :class:`DualQuatBuffers` (``out`` when given).
    """
    count = joint_skin.shape[0]
    if out is None:
        out = DualQuatBuffers.allocate(count, joint_skin.device)
    launch_elements(
        skinning_kernels.convert_skin_dual_quats_kernel,
        count,
        inputs=[joint_skin],
        outputs=[out.real, out.dual, out.stretch],
        device=joint_skin.device,
    )
    return out


def _check_influences(values: wp.array, joint_indices: wp.array, joint_weights: wp.array) -> None:
    v = values.shape[0]
    if joint_indices.ndim != 2 or joint_indices.shape != joint_weights.shape:
        raise SkeletonError(
            f"joint indices and weights must both be (V, K), got {joint_indices.shape} and "
            f"{joint_weights.shape}"
        )
    if joint_indices.shape[0] != v:
        raise SkeletonError(f"{joint_indices.shape[0]} influence rows for {v} vertices")


def skin_points(
    points: wp.array,
    joint_indices: wp.array,
    joint_weights: wp.array,
    joint_skin: wp.array,
    *,
    method: str = "lbs",
    dual_quats: DualQuatBuffers | None = None,
    out: wp.array | None = None,
) -> wp.array:
    """Skin bind-pose points with LBS or DQS (one thread per vertex).

    Args:
        points: ``(V,)`` ``wp.vec3`` bind-pose positions.
        joint_indices: ``(V, K)`` int32 influences.
        joint_weights: ``(V, K)`` float32 weights.
        joint_skin: ``(J,)`` ``wp.mat44`` skinning matrices.
        method: ``"lbs"`` or ``"dqs"``.
        dual_quats: For DQS, buffers already filled by :func:`convert_skin_dual_quats` from
            ``joint_skin``; computed here (allocating) when None.
        out: Optional ``(V,)`` ``wp.vec3`` output (must not alias ``points``).

    Returns:
        ``(V,)`` skinned positions (``out`` when given).
    """
    check_method(method)
    _check_influences(points, joint_indices, joint_weights)
    device = points.device
    if out is None:
        out = wp.empty_like(points)
    if method == "lbs":
        launch_elements(
            skinning_kernels.skin_points_lbs_kernel,
            points.shape[0],
            inputs=[points, joint_indices, joint_weights, joint_skin],
            outputs=[out],
            device=device,
        )
        return out
    if dual_quats is None:
        dual_quats = convert_skin_dual_quats(joint_skin)
    launch_elements(
        skinning_kernels.skin_points_dqs_kernel,
        points.shape[0],
        inputs=[
            points,
            joint_indices,
            joint_weights,
            dual_quats.real,
            dual_quats.dual,
            dual_quats.stretch,
        ],
        outputs=[out],
        device=device,
    )
    return out


def skin_normals(
    normals: wp.array,
    joint_indices: wp.array,
    joint_weights: wp.array,
    joint_skin: wp.array,
    *,
    method: str = "lbs",
    dual_quats: DualQuatBuffers | None = None,
    out: wp.array | None = None,
) -> wp.array:
    """Skin bind-pose unit normals (inverse transpose of the blended 3×3, renormalized).

    Arguments as :func:`skin_points`, with ``normals`` ``(V,)`` ``wp.vec3`` unit vectors.
    For DQS the blended rotation is applied to ``normalize((Σ w_k S_k)⁻ᵀ n)``.
    """
    check_method(method)
    _check_influences(normals, joint_indices, joint_weights)
    device = normals.device
    if out is None:
        out = wp.empty_like(normals)
    if method == "lbs":
        launch_elements(
            skinning_kernels.skin_normals_lbs_kernel,
            normals.shape[0],
            inputs=[normals, joint_indices, joint_weights, joint_skin],
            outputs=[out],
            device=device,
        )
        return out
    if dual_quats is None:
        dual_quats = convert_skin_dual_quats(joint_skin)
    launch_elements(
        skinning_kernels.skin_normals_dqs_kernel,
        normals.shape[0],
        inputs=[
            normals,
            joint_indices,
            joint_weights,
            dual_quats.real,
            dual_quats.dual,
            dual_quats.stretch,
        ],
        outputs=[out],
        device=device,
    )
    return out


def skin_mesh(
    mesh: Mesh,
    skeleton: Skeleton,
    weights: SkinWeights,
    local: np.ndarray,
    *,
    method: str = "lbs",
    device: wp.context.Device | str | None = None,
) -> np.ndarray:
    """One-shot convenience: pose ``mesh`` with ``(J, 4, 4)`` local transforms; host result.

    Uploads everything, runs FK and skinning on ``device`` (allocating), returns ``(V, 3)``
    float32 positions.
    """
    check_method(method)
    weights.check(mesh.vertex_count, skeleton.joint_count)
    device = wp.get_device(device)
    dev = skeleton.to_device(device)
    local = np.asarray(local, dtype=np.float64)
    if local.shape != (skeleton.joint_count, 4, 4):
        raise SkeletonError(
            f"expected local transforms of shape ({skeleton.joint_count}, 4, 4), got {local.shape}"
        )
    dev.local.assign(local.astype(np.float32))
    dev.update()
    indices, values = weights.to_device(device)
    points = mesh.to_device(device).points
    return skin_points(points, indices, values, dev.skin, method=method).numpy()
