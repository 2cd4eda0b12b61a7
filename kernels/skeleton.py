"""Forward kinematics of a joint hierarchy: local transforms → world and skinning matrices.

Column-vector convention: ``world[j] = local[root] · … · local[parent(j)] · local[j]`` and
``skin[j] = world[j] · inverse_bind[j]`` (``p' = skin · [p, 1]``).
"""

import warp as wp


@wp.kernel
def compute_joint_world_kernel(
    element_offset: int,
    joint_parent: wp.array(dtype=wp.int32),
    joint_local: wp.array(dtype=wp.mat44),
    joint_inverse_bind: wp.array(dtype=wp.mat44),
    joint_world_out: wp.array(dtype=wp.mat44),
    joint_skin_out: wp.array(dtype=wp.mat44),
):
    """One thread per joint: compose the local transforms up the parent chain to the root.

    Args:
        element_offset: First joint of this launch.
        joint_parent: ``(J,)`` parent index of each joint, ``-1`` for a root.
        joint_local: ``(J,)`` local transform of each joint relative to its parent.
        joint_inverse_bind: ``(J,)`` inverse of each joint's bind (rest world) transform.
        joint_world_out: ``(J,)`` world transform of each joint.
        joint_skin_out: ``(J,)`` skinning matrix ``world · inverse_bind``.
    """
    j = element_offset + wp.tid()
    m = joint_local[j]
    p = joint_parent[j]
    while p >= 0:
        m = joint_local[p] @ m
        p = joint_parent[p]
    joint_world_out[j] = m
    joint_skin_out[j] = m @ joint_inverse_bind[j]


@wp.kernel
def compute_joint_world_in_order_kernel(
    joint_count: int,
    joint_parent: wp.array(dtype=wp.int32),
    joint_local: wp.array(dtype=wp.mat44),
    joint_inverse_bind: wp.array(dtype=wp.mat44),
    joint_world_out: wp.array(dtype=wp.mat44),
    joint_skin_out: wp.array(dtype=wp.mat44),
):
    """One thread for all joints, parents first: ``world[j] = world[parent] · local[j]``.

    Linear work in the joint count whatever the depth (the per-joint walk of
    :func:`compute_joint_world_kernel` does ``J × depth``); launched with ``dim=1``.

    Args:
        joint_count: Number of joints ``J``.
        joint_parent: ``(J,)`` parent index of each joint, ``-1`` for a root, smaller than the
            joint's own index.
        joint_local: ``(J,)`` local transform of each joint relative to its parent.
        joint_inverse_bind: ``(J,)`` inverse of each joint's bind (rest world) transform.
        joint_world_out: ``(J,)`` world transform of each joint.
        joint_skin_out: ``(J,)`` skinning matrix ``world · inverse_bind``.
    """
    for j in range(joint_count):
        m = joint_local[j]
        p = joint_parent[j]
        if p >= 0:
            m = joint_world_out[p] @ m
        joint_world_out[j] = m
        joint_skin_out[j] = m @ joint_inverse_bind[j]
