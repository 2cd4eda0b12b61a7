"""Differentiable pose → FK → skinning kernels, for ``wp.Tape`` (gradients through the frame).

The forward-only kernels of :mod:`warpskin.kernels.skeleton` and
:mod:`warpskin.kernels.skinning` cannot be differentiated as they are: FK walks the parent
chain in a ``while`` loop that mutates its matrix (Warp has no adjoint for it), and a skinning
thread per vertex reads shared joint matrices, so their adjoints would add into each joint's
gradient from many threads (floating-point atomics: order-dependent sums). These variants have
adjoints that Warp generates and that write each gradient entry from one thread only, in a
fixed order, so the gradients are deterministic and CPU and CUDA agree:

1. :func:`compose_pose_local_kernel` (thread per joint): ``local = T · R · S`` with the
   rotation ``R = normalize(q_base ⊗ (δ/2, 1))``: ``δ`` is a rotation vector in the joint's
   own frame, differentiated at any value (at ``δ = 0`` its derivative is the rotation's
   axis-angle derivative);
2. :func:`compose_world_batch_kernel` (one launch per batch of joints): ``world[j] =
   world[parent] · local[j]``; a batch holds joints whose parents are in earlier batches and no
   two of which share a parent, so each parent's gradient is added once per launch;
3. :func:`compose_skin_kernel` (thread per joint): ``skin = world · inverse_bind``;
4. :func:`blend_entry_points_kernel` (thread per joint, looping over its influences in CSR
   order): each influence's ``w · skin[j] · p``;
5. :func:`sum_entry_points_kernel` (thread per vertex): the sum over its ``K`` influences
   (stored at ``v · K + k``), LBS's skinned point.

DQS (rigid skinning matrices, as the forward kernels' ``*_rigid_*`` path) replaces 4–5 with
:func:`blend_entry_dual_quats_kernel` (thread per joint: its matrix's unit dual quaternion,
weighted per influence), :func:`sum_entry_dual_quats_kernel` (thread per vertex: the
influences flipped into the hemisphere of the most-weighted one, as UsdSkel does, summed) and
:func:`apply_dual_quats_kernel` (normalized and applied).

Warp differentiates a loop whose bounds are read at run time by replaying its body; a value
carried out of such a loop must be used linearly (stored, summed) for the adjoint to be right,
which is why every nonlinear step sits in its own loop-free kernel.

:func:`compute_target_residual_kernel` gives IK's residuals (position and orientation of a
joint against its target).
"""

import warp as wp

from .crowd import trs_matrix
from .ik import matrix_position
from .skinning import affine_point, dual_quat_point, linear_part

wp.set_module_options({"enable_backward": True})


@wp.kernel
def compose_pose_local_kernel(
    element_offset: int,
    joint_base_rotation: wp.array(dtype=wp.quat),
    joint_rotation_delta: wp.array(dtype=wp.vec3),
    joint_translation: wp.array(dtype=wp.vec3),
    joint_scale: wp.array(dtype=wp.vec3),
    joint_local_out: wp.array(dtype=wp.mat44),
):
    """One thread per joint: ``T · normalize(q_base ⊗ (δ/2, 1)) · S``.

    Args:
        element_offset: First joint of this launch.
        joint_base_rotation: ``(J,)`` unit quaternions the deltas turn from.
        joint_rotation_delta: ``(J,)`` rotation vectors ``δ`` in each joint's frame (radians).
        joint_translation: ``(J,)`` offsets from the parents (metres).
        joint_scale: ``(J,)`` scales.
        joint_local_out: ``(J,)`` local transforms.
    """
    j = element_offset + wp.tid()
    d = 0.5 * joint_rotation_delta[j]
    q = wp.normalize(joint_base_rotation[j] * wp.quat(d[0], d[1], d[2], 1.0))
    joint_local_out[j] = trs_matrix(joint_translation[j], q, joint_scale[j])


@wp.kernel
def compose_world_batch_kernel(
    element_offset: int,
    batch_joints: wp.array(dtype=wp.int32),
    joint_parent: wp.array(dtype=wp.int32),
    joint_local: wp.array(dtype=wp.mat44),
    joint_world_out: wp.array(dtype=wp.mat44),
):
    """One thread per joint of a batch: ``world = world[parent] · local`` (roots: ``local``).

    Args:
        element_offset: First entry of ``batch_joints`` of this launch.
        batch_joints: ``(B,)`` the batch's joints (parents in earlier batches, no two siblings).
        joint_parent: ``(J,)`` parent indices (``-1`` for roots).
        joint_local: ``(J,)`` local transforms.
        joint_world_out: ``(J,)`` world transforms (read at the parents, written at the batch).
    """
    j = batch_joints[element_offset + wp.tid()]
    p = joint_parent[j]
    if p < 0:
        joint_world_out[j] = joint_local[j]
    else:
        joint_world_out[j] = joint_world_out[p] @ joint_local[j]


@wp.kernel
def compose_skin_kernel(
    element_offset: int,
    joint_world: wp.array(dtype=wp.mat44),
    joint_inverse_bind: wp.array(dtype=wp.mat44),
    joint_skin_out: wp.array(dtype=wp.mat44),
):
    """One thread per joint: ``skin = world · inverse_bind``."""
    j = element_offset + wp.tid()
    joint_skin_out[j] = joint_world[j] @ joint_inverse_bind[j]


@wp.kernel
def blend_entry_points_kernel(
    element_offset: int,
    joint_entry_start: wp.array(dtype=wp.int32),
    joint_entries: wp.array(dtype=wp.int32),
    entry_weight: wp.array(dtype=wp.float32),
    entry_vertex: wp.array(dtype=wp.int32),
    points: wp.array(dtype=wp.vec3),
    joint_skin: wp.array(dtype=wp.mat44),
    entry_point_out: wp.array(dtype=wp.vec3),
):
    """One thread per joint: ``w_e · skin[j] · p_v`` for each of its influences ``e``.

    Args:
        element_offset: First joint of this launch.
        joint_entry_start: ``(J + 1,)`` CSR offsets into ``joint_entries``.
        joint_entries: ``(V·K,)`` influence entries (``v · K + k``) of each joint, ascending.
        entry_weight: ``(V·K,)`` weight of each influence.
        entry_vertex: ``(V·K,)`` vertex of each influence.
        points: ``(V,)`` bind-pose positions.
        joint_skin: ``(J,)`` skinning matrices.
        entry_point_out: ``(V·K,)`` weighted skinned position of each influence.
    """
    j = element_offset + wp.tid()
    m = joint_skin[j]
    for n in range(joint_entry_start[j], joint_entry_start[j + 1]):
        e = joint_entries[n]
        entry_point_out[e] = entry_weight[e] * affine_point(m, points[entry_vertex[e]])


@wp.kernel
def sum_entry_points_kernel(
    element_offset: int,
    influences: int,
    entry_point: wp.array(dtype=wp.vec3),
    points_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: LBS's ``Σ_k w_k M_k p`` from its ``K`` entries ``v · K + k``."""
    v = element_offset + wp.tid()
    total = wp.vec3(0.0)
    for k in range(influences):
        total += entry_point[v * influences + k]
    points_out[v] = total


@wp.kernel
def compute_target_residual_kernel(
    element_offset: int,
    target_joint: wp.array(dtype=wp.int32),
    target_position: wp.array(dtype=wp.vec3),
    target_rotation: wp.array(dtype=wp.mat33),
    target_weight: wp.array(dtype=wp.vec2),
    joint_world: wp.array(dtype=wp.mat44),
    position_residual_out: wp.array(dtype=wp.vec3),
    rotation_residual_out: wp.array(dtype=wp.vec3),
):
    """One thread per IK target: weighted position and orientation errors of its joint.

    The orientation error is ``½ Σ_k x_k × t_k`` over the joint's world axes ``x_k``
    (normalized) and the target's ``t_k``: ``sin θ`` times the axis of the rotation from the
    joint's orientation to the target's (zero when they agree), a smooth residual.

    Args:
        element_offset: First target of this launch.
        target_joint: ``(T,)`` joint of each target.
        target_position: ``(T,)`` world positions (metres).
        target_rotation: ``(T,)`` world orientations (rotation matrices).
        target_weight: ``(T,)`` (position weight, orientation weight); 0 turns a part off.
        joint_world: ``(J,)`` world transforms.
        position_residual_out: ``(T,)`` ``w_p (position − target)``.
        rotation_residual_out: ``(T,)`` ``w_r ½ Σ_k t_k × x_k`` (metres-free).
    """
    k = element_offset + wp.tid()
    m = joint_world[target_joint[k]]
    w = target_weight[k]
    position_residual_out[k] = w[0] * (matrix_position(m) - target_position[k])
    t = target_rotation[k]
    r = wp.vec3(0.0)
    for axis in range(3):
        x = wp.normalize(wp.vec3(m[0, axis], m[1, axis], m[2, axis]))
        r += wp.cross(wp.vec3(t[0, axis], t[1, axis], t[2, axis]), x)
    rotation_residual_out[k] = (0.5 * w[1]) * r


@wp.kernel
def world_positions_kernel(
    element_offset: int,
    joint_world: wp.array(dtype=wp.mat44),
    joint_position_out: wp.array(dtype=wp.vec3),
):
    """One thread per joint: the translation column of its world transform."""
    j = element_offset + wp.tid()
    joint_position_out[j] = matrix_position(joint_world[j])


@wp.kernel
def blend_entry_dual_quats_kernel(
    element_offset: int,
    joint_entry_start: wp.array(dtype=wp.int32),
    joint_entries: wp.array(dtype=wp.int32),
    entry_weight: wp.array(dtype=wp.float32),
    joint_skin: wp.array(dtype=wp.mat44),
    entry_real_out: wp.array(dtype=wp.quat),
    entry_dual_out: wp.array(dtype=wp.quat),
):
    """One thread per joint: ``w_e (q, ½ (t, 0) ⊗ q)`` of its rigid skinning matrix per influence.

    Args:
        element_offset: First joint of this launch.
        joint_entry_start: ``(J + 1,)`` CSR offsets into ``joint_entries``.
        joint_entries: ``(V·K,)`` influence entries of each joint.
        entry_weight: ``(V·K,)`` weights.
        joint_skin: ``(J,)`` rigid skinning matrices (rotation and translation).
        entry_real_out / entry_dual_out: ``(V·K,)`` weighted real and dual parts.
    """
    j = element_offset + wp.tid()
    m = joint_skin[j]
    q = wp.normalize(wp.quat_from_matrix(linear_part(m)))
    d = 0.5 * (wp.quat(m[0, 3], m[1, 3], m[2, 3], 0.0) * q)
    for n in range(joint_entry_start[j], joint_entry_start[j + 1]):
        e = joint_entries[n]
        entry_real_out[e] = entry_weight[e] * q
        entry_dual_out[e] = entry_weight[e] * d


@wp.kernel
def sum_entry_dual_quats_kernel(
    element_offset: int,
    influences: int,
    vertex_pivot: wp.array(dtype=wp.int32),
    entry_real: wp.array(dtype=wp.quat),
    entry_dual: wp.array(dtype=wp.quat),
    vertex_real_out: wp.array(dtype=wp.quat),
    vertex_dual_out: wp.array(dtype=wp.quat),
):
    """One thread per vertex: the sum of its ``K`` weighted dual quaternions (``v · K + k``).

    Each is flipped into the hemisphere of the vertex's pivot entry (its most-weighted
    influence, chosen on the host). Only a sum: the normalization is
    :func:`apply_dual_quats_kernel`'s (Warp's adjoint of a dynamic loop is right for a
    result used linearly only).
    """
    v = element_offset + wp.tid()
    reference = entry_real[vertex_pivot[v]]
    real = wp.quat(0.0, 0.0, 0.0, 0.0)
    dual = wp.quat(0.0, 0.0, 0.0, 0.0)
    for k in range(influences):
        e = v * influences + k
        sign = wp.where(wp.dot(entry_real[e], reference) < 0.0, -1.0, 1.0)
        real += sign * entry_real[e]
        dual += sign * entry_dual[e]
    vertex_real_out[v] = real
    vertex_dual_out[v] = dual


@wp.kernel
def apply_dual_quats_kernel(
    element_offset: int,
    vertex_real: wp.array(dtype=wp.quat),
    vertex_dual: wp.array(dtype=wp.quat),
    points: wp.array(dtype=wp.vec3),
    points_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: the normalized blended dual quaternion applied to the bind point."""
    v = element_offset + wp.tid()
    points_out[v] = dual_quat_point(vertex_real[v], vertex_dual[v], points[v])
