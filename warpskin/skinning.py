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
  stretch is the identity and the pure dual quaternion branch runs instead (``rigid=None``:
  the kernel reads the per-joint flags the conversion kernel writes, reduced on the device).

Four influences per vertex (the common case) run specialised kernels that read each vertex's
indices and weights as one ``wp.vec4i`` / ``wp.vec4`` (zero-copy views of the ``(V, 4)``
arrays); any other ``K`` runs the general kernels. For four-influence DQS a device reduction
also tells whether all joints' quaternions lie in one hemisphere (as :func:`quats_aligned`);
then no influence can be flipped and the kernel skips the pivot search (same result).

:func:`launch_skin` is the per-frame entry (no checks, no allocation); :func:`skin_points` and
:func:`skin_normals` check their inputs, pick the layout and detect the fast paths, all on the
device: no host copy per call, so they can be captured into a CUDA graph. Their checks
(finite matrices, joint indices in range) write an error record that the host reads where it
waits anyway: at once on the CPU (host memory), on CUDA at the first use of an index array
outside a capture and otherwise at :func:`check` (called by :func:`skin_mesh` and by the
bake's per-frame finiteness check). For DQS points the rigid and aligned shortcuts are flags
set on the device (:func:`update_dual_quat_flags`) that the kernel reads.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import warp as wp

from .errors import SkeletonError
from .kernels import checks as check_kernels
from .kernels import skinning as skinning_kernels
from .kernels.checks import NO_ERROR
from .launch import launch_elements, outside_capture, single_threaded
from .mesh import Mesh, get_device
from .skeleton import Skeleton
from .weights import SkinWeights

__all__ = [
    "METHODS",
    "ALIGNED_MARGIN",
    "RIGID_TOLERANCE",
    "DualQuatBuffers",
    "check",
    "check_method",
    "convert_skin_dual_quats",
    "influence_views",
    "launch_skin",
    "matrices_are_rigid",
    "quats_aligned",
    "skin_mesh",
    "skin_normals",
    "skin_points",
    "update_dual_quat_flags",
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
        flags: ``(2,)`` int32 ``(all rigid, aligned)`` as the public :func:`skin_points` sets
            them on the device (:func:`update_dual_quat_flags`) for the kernel to read.
    """

    real: wp.array
    dual: wp.array
    stretch: wp.array
    rigid: wp.array
    packed: wp.array
    flags: wp.array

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
            flags=wp.zeros(2, dtype=wp.int32, device=device),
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


#: Error records a device holds in one array (slot 0: the matrices; one per checked joint-index
#: array after it): allocated once, outside any capture, and read in one copy.
_RECORD_SLOTS = 1024


def _new_records(device: wp.context.Device, count: int) -> wp.array:
    """``(count,)`` int32 error records holding :data:`NO_ERROR`, set now even under a capture."""
    with outside_capture(device):
        return wp.full(count, NO_ERROR, dtype=wp.int32, device=device)


class _IndexCheck:
    """The device record of one joint-index array's range check against ``joint_count``."""

    def __init__(self, joint_indices: wp.array, joint_count: int, captured: bool,
                 first_bad: wp.array | None):
        self.indices = weakref.ref(joint_indices)
        self.joint_count = joint_count
        self.width = joint_indices.shape[1]
        #: Recorded into a capture: the kernel runs at each replay, so it is read at every check.
        self.captured = captured
        #: ``(1,)`` view of its slot: the smallest ``v·K + k`` of an out-of-range index (None
        #: when the indices were checked on the host, e.g. by :meth:`SkinWeights.check`).
        self.first_bad = first_bad


class _DeviceChecks:
    """A device's error records of the public skinning calls, read at :func:`check`."""

    def __init__(self, device: wp.context.Device):
        self.device = device
        #: ``(_RECORD_SLOTS,)`` the records; a slot is never reused (no reset can race a graph).
        self.records = _new_records(device, _RECORD_SLOTS)
        self._next_slot = 1
        #: ``(1,)`` smallest index of a non-finite skinning matrix since the last read.
        self.matrix_first_bad = self.records[0:1]
        #: On the CPU, a numpy view of :attr:`records` (reading it copies nothing).
        self.host_records = self.records.numpy() if device.is_cpu else None
        #: Whether a matrix check was launched since the last read (no read otherwise).
        self.matrix_pending = False
        #: Whether a matrix check was recorded into a capture (its replays write the record, so
        #: every :func:`check` reads it).
        self.matrix_captured = False
        #: Index checks whose record has not been read clean yet (captured ones stay).
        self.index_pending: list[_IndexCheck] = []

    def slot(self) -> wp.array:
        """A fresh ``(1,)`` record (past the array's slots: a separate one-int array)."""
        if self._next_slot >= _RECORD_SLOTS:
            return _new_records(self.device, 1)
        k = self._next_slot
        self._next_slot += 1
        return self.records[k:k + 1]


def update_dual_quat_flags(dual_quats: DualQuatBuffers) -> wp.array:
    """Set :attr:`DualQuatBuffers.flags` on the device from the rigid flags and quaternions.

    ``flags[0]`` becomes 1 iff every joint is rigid (:meth:`DualQuatBuffers.all_rigid`),
    ``flags[1]`` 1 iff :meth:`DualQuatBuffers.aligned` holds; no host copy (a fill and one
    launch of ``J`` threads, both capturable).

    Returns:
        The ``(2,)`` flags array.
    """
    flags = dual_quats.flags
    flags.fill_(1)
    device = flags.device
    with single_threaded():  # integer atomics: one CPU thread
        launch_elements(skinning_kernels.dual_quat_flags_kernel, dual_quats.real.shape[0],
                        inputs=[dual_quats.real, dual_quats.rigid, ALIGNED_MARGIN],
                        outputs=[flags], device=device)
    return flags


#: Per device, the error records of the public calls.
_device_checks: dict[str, _DeviceChecks] = {}

#: Joint-index arrays already checked (or, under capture, recorded), with their record: an
#: array is checked once per binding, again only against another matrix count.
_checked_indices: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _checks_of(device: wp.context.Device) -> _DeviceChecks:
    key = str(device)
    checks = _device_checks.get(key)
    if checks is None:
        checks = _device_checks[key] = _DeviceChecks(device)
    return checks


def _matrix_error(first_bad: int) -> SkeletonError:
    return SkeletonError(f"skinning matrix {first_bad} has a non-finite entry")


def _index_error(record: _IndexCheck, flat: int) -> SkeletonError:
    v, k = divmod(flat, record.width)
    indices = record.indices()
    value = "" if indices is None else f" {int(indices[v:v + 1].numpy()[0, k])}"
    return SkeletonError(f"vertex {v} influence {k}: joint index{value} out of range for "
                         f"{record.joint_count} skinning matrices")


def _read_matrix_record(checks: _DeviceChecks) -> None:
    """Raise for a recorded non-finite matrix, resetting the record (host waits for the device)."""
    record = checks.matrix_first_bad
    first_bad = int(checks.host_records[0] if checks.host_records is not None
                    else record.numpy()[0])
    checks.matrix_pending = False
    if first_bad != NO_ERROR:
        record.fill_(NO_ERROR)
        raise _matrix_error(first_bad)


def _read_index_record(checks: _DeviceChecks, record: _IndexCheck) -> None:
    flat = int(record.first_bad.numpy()[0])
    if flat != NO_ERROR:
        record.first_bad.fill_(NO_ERROR)
        indices = record.indices()
        if indices is not None:
            _checked_indices.pop(indices, None)  # checked again at its next use
        if record in checks.index_pending:
            checks.index_pending.remove(record)
        raise _index_error(record, flat)
    if not record.captured and record in checks.index_pending:
        checks.index_pending.remove(record)


def check(device: wp.context.Device | str | None = None) -> None:
    """Raise what the public skinning calls on ``device`` recorded since the last check.

    :func:`skin_points` and :func:`skin_normals` check their inputs on the device (a kernel
    writes the first offending index into a one-int record; nothing is copied per call, so a
    call can be captured into a CUDA graph). On the CPU, and on CUDA for a joint-index array's
    first use outside a capture, the record is read at once and the call itself raises. A
    non-finite matrix on CUDA is raised here, at the next point the host waits: this function,
    :func:`skin_mesh` (which reads its result anyway) and the bake's per-frame finiteness check
    call it. Waits for the device's stream when something is pending; free otherwise.

    Args:
        device: The Warp device (default: Warp's current device).

    Raises:
        SkeletonError: ``"skinning matrix J has a non-finite entry"`` or ``"vertex V influence
            K: joint index X out of range for J skinning matrices"`` (the first one recorded;
            the record is then cleared).
    """
    checks = _device_checks.get(str(wp.get_device(device)))
    if checks is None or checks.device.is_capturing:
        return
    if checks.matrix_pending or checks.matrix_captured:
        _read_matrix_record(checks)
    for record in list(checks.index_pending):
        _read_index_record(checks, record)


def _check_joint_skin(joint_skin: wp.array) -> None:
    """Check every skinning matrix for finiteness on the device (no host copy on CUDA).

    Raises:
        SkeletonError: For a wrong dtype or an empty array; on the CPU (outside a capture) for
            a non-finite matrix. On CUDA that error waits for :func:`check`.
    """
    if joint_skin.ndim != 1 or joint_skin.dtype != wp.mat44:
        raise SkeletonError(f"joint_skin must be a (J,) wp.mat44 array, got {joint_skin.ndim}-D "
                            f"{getattr(joint_skin.dtype, '__name__', joint_skin.dtype)}")
    if joint_skin.shape[0] == 0:
        raise SkeletonError("no skinning matrices (joint_skin is empty)")
    device = joint_skin.device
    checks = _checks_of(device)
    with single_threaded():
        launch_elements(check_kernels.check_joint_skin_kernel, joint_skin.shape[0],
                        inputs=[joint_skin], outputs=[checks.matrix_first_bad], device=device)
    checks.matrix_pending = True
    if device.is_capturing:
        checks.matrix_captured = True
    elif device.is_cpu:  # host memory: reading it costs nothing
        _read_matrix_record(checks)


def _checked_on_host(joint_indices: wp.array, joint_count: int) -> None:
    """Record ``joint_indices`` as checked against ``joint_count`` (its host copy was checked)."""
    _checked_indices[joint_indices] = _IndexCheck(joint_indices, joint_count, False, None)


def _check_joint_indices(joint_indices: wp.array, joint_count: int) -> None:
    """Check every joint index against ``[0, joint_count)`` on the device, once per array.

    Outside a capture the one-int record is read at once (the first call of a binding waits
    for the device, so an out-of-range index never reaches a skinning kernel); under a capture
    the check is recorded into the graph and read at :func:`check`.
    """
    record = _checked_indices.get(joint_indices)
    if record is not None and record.joint_count == joint_count:
        return
    device = joint_indices.device
    capturing = bool(device.is_capturing)  # CUDA answers with its (later emptied) dict
    checks = _checks_of(device)
    record = _IndexCheck(joint_indices, joint_count, capturing, checks.slot())
    with single_threaded():
        launch_elements(check_kernels.check_joint_indices_kernel, joint_indices.shape[0],
                        inputs=[joint_indices, joint_count], outputs=[record.first_bad],
                        device=device)
    checks.index_pending.append(record)
    _checked_indices[joint_indices] = record
    if not capturing:
        _read_index_record(checks, record)


def _check_influences(values: wp.array, joint_indices: wp.array, joint_weights: wp.array) -> None:
    v = values.shape[0]
    if joint_indices.ndim != 2 or joint_indices.shape != joint_weights.shape:
        raise SkeletonError(
            f"joint indices and weights must both be (V, K), got {joint_indices.shape} and "
            f"{joint_weights.shape}"
        )
    if joint_indices.shape[0] != v:
        raise SkeletonError(f"{joint_indices.shape[0]} influence rows for {v} vertices")


#: Per joint-index array, its weights array and the two as :func:`influence_views` gives them
#: (a view costs ~20 µs of Python per call).
_influence_views: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _views_of(joint_indices: wp.array, joint_weights: wp.array) -> tuple[wp.array, wp.array]:
    cached = _influence_views.get(joint_indices)
    if cached is not None and cached[0]() is joint_weights:
        return cached[1], cached[2]
    views = influence_views(joint_indices, joint_weights)
    _influence_views[joint_indices] = (weakref.ref(joint_weights), *views)
    return views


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
    indices, weights = _views_of(joint_indices, joint_weights)
    if method == "dqs":
        if dual_quats is None:
            dual_quats = convert_skin_dual_quats(joint_skin)
        if not normals:  # rigid and aligned decided on the device: no host copy
            flags = update_dual_quat_flags(dual_quats)
            rigid_mode = -1 if rigid is None else int(bool(rigid))
            k = skinning_kernels
            if _is_packed(indices):
                kernel = k.skin_points_dqs4_auto_kernel
                inputs = [values, indices, weights, dual_quats.packed, dual_quats.stretch]
            else:
                kernel = k.skin_points_dqs_auto_kernel
                inputs = [values, indices, weights, dual_quats.real, dual_quats.dual,
                          dual_quats.stretch]
            launch_elements(kernel, values.shape[0], inputs=[*inputs, flags, rigid_mode],
                            outputs=[out], device=values.device)
            return out
    launch_skin(
        values,
        indices,
        weights,
        joint_skin,
        out,
        method=method,
        normals=normals,
        dual_quats=dual_quats,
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
            skipped); None lets the kernel read it from the flags of ``dual_quats``, set on
            the device per call (:func:`update_dual_quat_flags`). Passing True for scaled
            joints drops their stretch.
        out: Optional ``(V,)`` ``wp.vec3`` output (must not alias ``points``).

    Numpy arrays of those shapes are accepted too (uploaded to the device of the first
    ``wp.array`` argument, else Warp's default device; allocating). Nothing is copied to the
    host per call, so a call can be captured into a CUDA graph: every joint index is checked
    against the number of matrices once per index array (and matrix count) by a kernel whose
    one-int record is read at once outside a capture; the matrices are checked for
    finiteness on every call by a kernel of ``J`` threads, read at once on the CPU and, on
    CUDA, at the next :func:`check` (:func:`skin_mesh` and the bake call it).

    Returns:
        ``(V,)`` skinned positions (``out`` when given).

    Raises:
        SkeletonError: For a joint index outside ``[0, J)``, a non-finite skinning matrix (on
            CUDA at :func:`check`), mismatched shapes, or an argument that is neither a
            ``wp.array`` nor a numpy array.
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
    _checked_on_host(indices, skeleton.joint_count)  # weights.check() above read every index
    points = mesh.to_device(device).points
    result = skin_points(points, indices, values, dev.skin, method=method).numpy()
    check(device)  # the host has waited for the result: read the device checks too
    return result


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
