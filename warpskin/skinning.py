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
  the most-weighted influence, normalized, and applied to ``p_s``. When every skinning matrix
  is rigid (orthonormal 3×3 block with ``det = +1``, within :data:`RIGID_TOLERANCE`) the
  stretch is the identity and a pure dual quaternion kernel runs instead (``rigid=None``
  reads per-joint flags the conversion kernel writes, on the host, per call).

Four influences per vertex (the common case) run specialised kernels that read each vertex's
indices and weights as one ``wp.vec4i`` / ``wp.vec4`` (zero-copy views of the ``(V, 4)``
arrays); any other ``K`` runs the general kernels. For four-influence DQS the host also checks
whether all joints' quaternions lie in one hemisphere (:func:`quats_aligned`); then no
influence can be flipped and the kernel skips the pivot search (same result).

:func:`launch_skin` is the per-frame entry (no checks, no allocation); :func:`skin_points` and
:func:`skin_normals` check their inputs, pick the layout and detect the fast paths.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import warp as wp

from .errors import SkeletonError
from .kernels import skinning as skinning_kernels
from .launch import launch_elements
from .mesh import Mesh, get_device
from .skeleton import Skeleton
from .weights import SkinWeights

__all__ = [
    "METHODS",
    "ALIGNED_MARGIN",
    "RIGID_TOLERANCE",
    "DualQuatBuffers",
    "check_method",
    "convert_skin_dual_quats",
    "influence_views",
    "launch_skin",
    "matrices_are_rigid",
    "quats_aligned",
    "skin_mesh",
    "skin_normals",
    "skin_points",
]

METHODS = ("lbs", "dqs")

#: Largest ``|LᵀL − I|`` entry (and ``|det L − 1|``) for which a skinning matrix counts as rigid.
#: Skipping a stretch ``S ≈ I + E/2`` then moves a point by at most ~``RIGID_TOLERANCE · |p|``.
RIGID_TOLERANCE = 1e-5


def matrices_are_rigid(matrices: np.ndarray, tol: float = RIGID_TOLERANCE) -> bool:
    """Whether every ``(J, 4, 4)`` (or ``(J, 3, 3)``) matrix has a rotation as its 3×3 block.

    Args:
        matrices: ``(J, 4, 4)`` or ``(J, 3, 3)`` host matrices (float32 or float64).
        tol: Largest accepted entry of ``|LᵀL − I|`` and ``|det L − 1|``.

    Returns:
        True when all blocks are orthonormal with determinant ``+1`` (no scale, shear or
        mirror); True for ``J = 0``.
    """
    lin = np.asarray(matrices)[:, :3, :3]
    if lin.shape[0] == 0:
        return True
    gram = np.matmul(lin.transpose(0, 2, 1), lin) - np.eye(3, dtype=lin.dtype)
    if not np.abs(gram).max() <= tol:  # also False for NaN
        return False
    return bool(np.abs(np.linalg.det(lin) - 1.0).max() <= tol)


#: Smallest pairwise quaternion dot product for which :func:`quats_aligned` is True.
ALIGNED_MARGIN = 1e-5


def quats_aligned(quats: np.ndarray, margin: float = ALIGNED_MARGIN) -> bool:
    """Whether every pair of ``(J, 4)`` quaternions has a dot product above ``margin``.

    Args:
        quats: ``(J, 4)`` host quaternions (unit length).
        margin: Required smallest dot product (guards against rounding near 0).

    The ``J × J`` dot products are formed a block of rows at a time (at most ~1M at once), so
    memory stays linear in ``J``.
    """
    q = np.asarray(quats, dtype=np.float32)
    rows = max(1, (1 << 20) // max(len(q), 1))
    return all((q[start : start + rows] @ q.T).min() > margin
               for start in range(0, len(q), rows))


def influence_views(joint_indices: wp.array, joint_weights: wp.array) -> tuple[wp.array, wp.array]:
    """The influences as the skinning kernels read them.

    Args:
        joint_indices: ``(V, K)`` int32 joint indices.
        joint_weights: ``(V, K)`` float32 weights.

    Returns:
        For contiguous ``K = 4`` arrays, zero-copy ``(V,)`` ``wp.vec4i`` / ``wp.vec4`` views
        (the specialised kernels' layout); otherwise the two arrays unchanged.
    """
    if (
        joint_indices.ndim == 2
        and joint_indices.shape[1] == 4
        and joint_indices.dtype == wp.int32
        and joint_weights.dtype == wp.float32
        and joint_indices.is_contiguous
        and joint_weights.is_contiguous
    ):
        return joint_indices.view(wp.vec4i), joint_weights.view(wp.vec4)
    return joint_indices, joint_weights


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
        stretch: ``(J,)`` ``wp.mat33`` stretch ``S = Rᵀ L`` (exactly ``I`` for rigid joints).
        rigid: ``(J,)`` int32, 1 where the joint's skinning matrix is rigid (within
            :data:`RIGID_TOLERANCE`).
        packed: ``(J,)`` :data:`warpskin.kernels.skinning.dual_quat8` ``(q, d)`` per joint,
            read by the four-influence kernels.
    """

    real: wp.array
    dual: wp.array
    stretch: wp.array
    rigid: wp.array
    packed: wp.array

    def all_rigid(self) -> bool:
        """Whether every joint is rigid (reads :attr:`rigid` on the host; on CUDA a copy)."""
        return bool(self.rigid.numpy().all())

    def aligned(self) -> bool:
        """Whether no two joints' quaternions have a negative dot product (host; CUDA copies).

        Then no influence is ever flipped into its pivot's hemisphere, and the kernels may skip
        the pivot search. A margin of :data:`ALIGNED_MARGIN` keeps float rounding from
        deciding.
        """
        return quats_aligned(self.real.numpy())

    @classmethod
    def allocate(
        cls, joint_count: int, device: wp.context.Device | str | None = None
    ) -> DualQuatBuffers:
        """Zeroed buffers for ``joint_count`` joints."""
        return cls(
            real=wp.zeros(joint_count, dtype=wp.quat, device=device),
            dual=wp.zeros(joint_count, dtype=wp.quat, device=device),
            stretch=wp.zeros(joint_count, dtype=wp.mat33, device=device),
            rigid=wp.zeros(joint_count, dtype=wp.int32, device=device),
            packed=wp.zeros(joint_count, dtype=skinning_kernels.dual_quat8, device=device),
        )


def convert_skin_dual_quats(
    joint_skin: wp.array, *, out: DualQuatBuffers | None = None
) -> DualQuatBuffers:
    """Split skinning matrices into unit dual quaternions and stretches (one thread per joint).

    Rigid matrices (:data:`RIGID_TOLERANCE`) skip the polar decomposition and are flagged in
    :attr:`DualQuatBuffers.rigid`.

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
        inputs=[joint_skin, RIGID_TOLERANCE],
        outputs=[out.real, out.dual, out.stretch, out.rigid, out.packed],
        device=joint_skin.device,
    )
    return out


#: Joint-index arrays already checked, with the matrix count they were checked against (once
#: per binding: an array is checked again only against another matrix count).
_checked_indices: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

#: Per argument of :func:`_as_array`: Warp dtype, numpy dtype, shape (None: any length) and
#: the shape as error messages name it.
_KINDS = {
    "values": (wp.vec3, np.float32, (None, 3), "(V, 3)"),
    "joint_indices": (wp.int32, np.int32, (None, None), "(V, K)"),
    "joint_weights": (wp.float32, np.float32, (None, None), "(V, K)"),
    "joint_skin": (wp.mat44, np.float32, (None, 4, 4), "(J, 4, 4)"),
}


def _as_array(name: str, value, device) -> wp.array:
    """``value`` as the ``wp.array`` the kernels expect; numpy arrays are uploaded to ``device``.

    Raises:
        SkeletonError: For anything else, or numpy arrays of the wrong shape, naming ``name``.
    """
    if isinstance(value, wp.array):
        return value
    dtype, host_dtype, shape, shape_text = _KINDS[name]
    if not isinstance(value, (np.ndarray, list, tuple)):
        raise SkeletonError(f"{name} must be a wp.array or a numpy {shape_text} array, got "
                            f"{type(value).__name__}")
    try:
        array = np.asarray(value, dtype=host_dtype)
    except (TypeError, ValueError) as exc:
        raise SkeletonError(f"{name} must be numeric {shape_text}: {exc}") from None
    if array.ndim != len(shape) or any(
            want is not None and got != want for got, want in zip(array.shape, shape)):
        raise SkeletonError(f"{name} must have shape {shape_text}, got {array.shape}")
    return wp.array(array, dtype=dtype, device=device)


def _check_joint_skin(joint_skin: wp.array) -> None:
    """Raise :class:`SkeletonError` when a skinning matrix is not finite (host copy of J)."""
    if joint_skin.ndim != 1 or joint_skin.dtype != wp.mat44:
        raise SkeletonError(f"joint_skin must be a (J,) wp.mat44 array, got {joint_skin.ndim}-D "
                            f"{getattr(joint_skin.dtype, '__name__', joint_skin.dtype)}")
    if joint_skin.shape[0] == 0:
        raise SkeletonError("no skinning matrices (joint_skin is empty)")
    finite = np.isfinite(joint_skin.numpy().reshape(joint_skin.shape[0], 16)).all(axis=1)
    if not finite.all():
        raise SkeletonError(f"skinning matrix {int(np.argmin(finite))} has a non-finite entry")


def _check_joint_indices(joint_indices: wp.array, joint_count: int) -> None:
    """Raise unless every joint index is in ``[0, joint_count)``; once per array and count."""
    if _checked_indices.get(joint_indices) == joint_count:
        return
    idx = joint_indices.numpy()
    bad = (idx < 0) | (idx >= joint_count)
    if bad.any():
        v, k = np.argwhere(bad)[0]
        raise SkeletonError(f"vertex {v} influence {k}: joint index {idx[v, k]} out of range for "
                            f"{joint_count} skinning matrices")
    _checked_indices[joint_indices] = joint_count


def _check_influences(values: wp.array, joint_indices: wp.array, joint_weights: wp.array) -> None:
    v = values.shape[0]
    if joint_indices.ndim != 2 or joint_indices.shape != joint_weights.shape:
        raise SkeletonError(
            f"joint indices and weights must both be (V, K), got {joint_indices.shape} and "
            f"{joint_weights.shape}"
        )
    if joint_indices.shape[0] != v:
        raise SkeletonError(f"{joint_indices.shape[0]} influence rows for {v} vertices")


def _is_packed(joint_indices: wp.array) -> bool:
    return joint_indices.ndim == 1 and joint_indices.dtype == wp.vec4i


def launch_skin(
    values: wp.array,
    joint_indices: wp.array,
    joint_weights: wp.array,
    joint_skin: wp.array,
    out: wp.array,
    *,
    method: str,
    normals: bool = False,
    dual_quats: DualQuatBuffers | None = None,
    rigid: bool = False,
    aligned: bool = False,
) -> None:
    """Launch the skinning kernel that fits the inputs; no checks, no allocation (per frame).

    Args:
        values: ``(V,)`` ``wp.vec3`` bind-pose points (or unit normals when ``normals``).
        joint_indices: ``(V, K)`` int32 or, from :func:`influence_views`, ``(V,)`` ``wp.vec4i``.
        joint_weights: ``(V, K)`` float32 or ``(V,)`` ``wp.vec4`` (same layout as the indices).
        joint_skin: ``(J,)`` ``wp.mat44`` skinning matrices.
        out: ``(V,)`` ``wp.vec3`` output, not aliasing ``values``.
        method: ``"lbs"`` or ``"dqs"``.
        normals: Skin normals (inverse transpose, renormalized) instead of points.
        dual_quats: For DQS: buffers filled by :func:`convert_skin_dual_quats` from
            ``joint_skin``.
        rigid: For DQS points: every skinning matrix is rigid, so the stretch is skipped.
        aligned: For four-influence DQS points: :meth:`DualQuatBuffers.aligned` holds, so the
            pivot search is skipped.
    """
    packed = _is_packed(joint_indices)
    k = skinning_kernels
    dq = dual_quats
    if method == "lbs":
        if normals:
            kernel = k.skin_normals_lbs4_kernel if packed else k.skin_normals_lbs_kernel
        else:
            kernel = k.skin_points_lbs4_kernel if packed else k.skin_points_lbs_kernel
        inputs = [values, joint_indices, joint_weights, joint_skin]
    elif packed:
        if normals:
            kernel = k.skin_normals_dqs4_kernel
            inputs = [values, joint_indices, joint_weights, dq.packed, dq.stretch]
        elif rigid:
            kernel = k.skin_points_dqs_rigid4_kernel
            inputs = [values, joint_indices, joint_weights, dq.packed, int(aligned)]
        else:
            kernel = k.skin_points_dqs4_kernel
            inputs = [values, joint_indices, joint_weights, dq.packed, dq.stretch, int(aligned)]
    elif rigid and not normals:
        kernel = k.skin_points_dqs_rigid_kernel
        inputs = [values, joint_indices, joint_weights, dq.real, dq.dual]
    else:
        kernel = k.skin_normals_dqs_kernel if normals else k.skin_points_dqs_kernel
        inputs = [values, joint_indices, joint_weights, dq.real, dq.dual, dq.stretch]
    launch_elements(kernel, values.shape[0], inputs=inputs, outputs=[out], device=values.device)


def _skin(
    values: wp.array,
    joint_indices: wp.array,
    joint_weights: wp.array,
    joint_skin: wp.array,
    *,
    method: str,
    normals: bool,
    dual_quats: DualQuatBuffers | None,
    rigid: bool | None,
    out: wp.array | None,
) -> wp.array:
    check_method(method)
    device = values.device if isinstance(values, wp.array) else None
    for candidate in (joint_indices, joint_weights, joint_skin):
        if device is None and isinstance(candidate, wp.array):
            device = candidate.device
    values = _as_array("values", values, device)
    joint_indices = _as_array("joint_indices", joint_indices, values.device)
    joint_weights = _as_array("joint_weights", joint_weights, values.device)
    joint_skin = _as_array("joint_skin", joint_skin, values.device)
    _check_influences(values, joint_indices, joint_weights)
    _check_joint_skin(joint_skin)
    _check_joint_indices(joint_indices, joint_skin.shape[0])
    if out is None:
        out = wp.empty_like(values)
    aligned = False
    indices, weights = influence_views(joint_indices, joint_weights)
    if method == "dqs":
        if dual_quats is None:
            dual_quats = convert_skin_dual_quats(joint_skin)
        if rigid is None and not normals:
            rigid = dual_quats.all_rigid()
        aligned = _is_packed(indices) and not normals and dual_quats.aligned()
    launch_skin(
        values,
        indices,
        weights,
        joint_skin,
        out,
        method=method,
        normals=normals,
        dual_quats=dual_quats,
        rigid=bool(rigid),
        aligned=aligned,
    )
    return out


def skin_points(
    points: wp.array,
    joint_indices: wp.array,
    joint_weights: wp.array,
    joint_skin: wp.array,
    *,
    method: str = "lbs",
    dual_quats: DualQuatBuffers | None = None,
    rigid: bool | None = None,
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
        rigid: For DQS: whether every skinning matrix is rigid (the stretch blend is then
            skipped); None reads the flags of ``dual_quats`` on the host
            (:meth:`DualQuatBuffers.all_rigid`; on CUDA a copy of ``J`` ints). Passing True
            for scaled joints drops their stretch.
        out: Optional ``(V,)`` ``wp.vec3`` output (must not alias ``points``).

    Numpy arrays of those shapes are accepted too (uploaded to the device of the first
    ``wp.array`` argument, else Warp's default device; allocating). Every joint index is
    checked against the number of matrices once per index array (and matrix count), the
    matrices for finiteness on every call (a host copy of ``J`` matrices).

    Returns:
        ``(V,)`` skinned positions (``out`` when given).

    Raises:
        SkeletonError: For a joint index outside ``[0, J)``, a non-finite skinning matrix,
            mismatched shapes, or an argument that is neither a ``wp.array`` nor a numpy array.
    """
    return _skin(
        points,
        joint_indices,
        joint_weights,
        joint_skin,
        method=method,
        normals=False,
        dual_quats=dual_quats,
        rigid=rigid,
        out=out,
    )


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
    return _skin(
        normals,
        joint_indices,
        joint_weights,
        joint_skin,
        method=method,
        normals=True,
        dual_quats=dual_quats,
        rigid=None,
        out=out,
    )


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
    device = get_device(device)
    dev = skeleton.to_device(device)
    local = np.asarray(local, dtype=np.float64)
    if local.shape != (skeleton.joint_count, 4, 4):
        raise SkeletonError(
            f"expected local transforms of shape ({skeleton.joint_count}, 4, 4), got {local.shape}"
        )
    finite = np.isfinite(local.reshape(len(local), 16)).all(axis=1)
    if not finite.all():
        raise SkeletonError(f"local transform {int(np.argmin(finite))} has a non-finite entry")
    dev.local.assign(local.astype(np.float32))
    dev.update()
    indices, values = weights.to_device(device)
    points = mesh.to_device(device).points
    return skin_points(points, indices, values, dev.skin, method=method).numpy()


def sort_influences(joint_indices: np.ndarray, joint_weights: np.ndarray):
    """Each vertex's influences in increasing joint order (a bind-time layout for the GPU).

    On a real rig neighbouring vertices share joints; sorted, the ``k``-th matrix gathered by
    neighbouring GPU threads is then the same one, so a warp's loads coalesce into one
    (``docs/BENCHMARKS.md``, LBS at 10M). LBS is unchanged but for the order of its four-term
    sum (float rounding); DQS's pivot (the largest weight, the first on ties) can differ only
    on exactly tied weights.

    Args:
        joint_indices: ``(V, K)`` joint indices.
        joint_weights: ``(V, K)`` weights.

    Returns:
        ``(indices, weights)`` reordered copies (same dtypes).
    """
    indices = np.asarray(joint_indices)
    order = np.argsort(indices, axis=1, kind="stable")
    return (
        np.take_along_axis(indices, order, axis=1),
        np.take_along_axis(np.asarray(joint_weights), order, axis=1),
    )
