"""Device-side checks of skinning inputs: an error record written by a kernel, read later.

The public skinning calls (:mod:`warpskin.skinning`) must never skin with a non-finite matrix or
an out-of-range joint index without an error, yet must not copy anything to the host per call
(a copy stalls the stream and breaks a CUDA graph capture). These kernels therefore only write
the first offending index into a one-int device array with ``wp.atomic_min`` (integer atomics:
the minimum does not depend on scheduling); the host reads that int where it waits anyway.
:data:`NO_ERROR` (the largest int32) means nothing was found.

Launch them unsplit (``warpskin.launch.single_threaded``): Warp's CPU atomics are not atomic
across the threads of a split CPU launch.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

#: Value of an error record with nothing recorded (the largest int32, so any index is smaller).
NO_ERROR = wp.constant(2147483647)


@wp.kernel
def check_joint_skin_kernel(
    element_offset: int,
    joint_skin: wp.array(dtype=wp.mat44),
    first_bad_out: wp.array(dtype=wp.int32),
):
    """One thread per joint: lower ``first_bad_out[0]`` to ``j`` if ``M_j`` is not finite.

    Args:
        element_offset: First joint of this launch.
        joint_skin: ``(J,)`` skinning matrices.
        first_bad_out: ``(1,)`` error record (:data:`NO_ERROR` when clean); only lowered.
    """
    j = element_offset + wp.tid()
    if not wp.isfinite(joint_skin[j]):
        wp.atomic_min(first_bad_out, 0, j)


@wp.kernel
def check_joint_indices_kernel(
    element_offset: int,
    joint_indices: wp.array2d(dtype=wp.int32),
    joint_count: int,
    first_bad_out: wp.array(dtype=wp.int32),
):
    """One thread per vertex: lower ``first_bad_out[0]`` to ``v·K + k`` for a bad index.

    The first influence ``k`` of vertex ``v`` outside ``[0, joint_count)`` is recorded.

    Args:
        element_offset: First vertex of this launch.
        joint_indices: ``(V, K)`` joint of each influence.
        joint_count: Number of skinning matrices ``J``.
        first_bad_out: ``(1,)`` error record (:data:`NO_ERROR` when clean); only lowered.
    """
    v = element_offset + wp.tid()
    count = joint_indices.shape[1]
    for k in range(count):
        j = joint_indices[v, k]
        if j < 0 or j >= joint_count:
            wp.atomic_min(first_bad_out, 0, v * count + k)
            break
