"""VRM spring bones (``VRMC_springBone`` 1.0, as ``@pixiv/three-vrm-springbone`` plays them).

A *link* is one simulated joint (a bone with a child: the tail). Links are stored chain by
chain (CSR ``chain_start``); a chain's links are consecutive parent → child joints. One thread
steps one chain, its links in order, because each link's parent transform is the link before
it, as updated in the same step. Colliders are placed once per step by their own kernel.

Per link ``k`` (joint ``j``, all in world space unless said; ``C`` the chain's center node
world transform, identity without one):

* bone position ``p = P · t_rest`` (``P`` the parent's world transform this step);
* bone length ``L = |p − child_prev|``: the child's world position as of the previous update
  (the reference re-measures it each update; the spec's pseudo-code keeps it fixed);
* ``next = C · (cur + (cur − prev)(1 − drag)) + axis_w · stiffness · dt + g_dir · g_power · dt``
  with ``axis_w`` the rest bone direction through ``P · local_rest`` (normalized);
* ``next = p + L · normalize(next − p)``; each collider pushes ``next`` out (or in, for the
  extended ``inside`` shapes) and re-projects it to length ``L`` from ``p``;
* ``prev_out = cur``, ``cur_out = C⁻¹ · next``; the joint's local rotation is
  ``q_rest · fromUnitVectors(axis, normalize((P · local_rest)⁻¹ · next))`` (three.js'
  ``setFromUnitVectors``), its local matrix ``T_rest · R(q) · S_rest``.

Radii (``hitRadius``, collider radii) are not scaled by world scale, as in the reference.
"""

import warp as wp

from .crowd import trs_matrix

#: Collider shapes (``collider_kind``).
SPHERE = wp.constant(0)
CAPSULE = wp.constant(1)
PLANE = wp.constant(2)


@wp.func
def quat_from_unit_vectors(a: wp.vec3, b: wp.vec3) -> wp.quat:
    """The rotation taking unit ``a`` to unit ``b`` (three.js ``Quaternion.setFromUnitVectors``)."""
    r = wp.dot(a, b) + 1.0
    q = wp.quat(0.0, 0.0, 0.0, 1.0)
    if r < 1.1920929e-7:  # opposite vectors: a half turn about an axis perpendicular to a
        if wp.abs(a[0]) > wp.abs(a[2]):
            q = wp.quat(-a[1], a[0], 0.0, 0.0)
        else:
            q = wp.quat(0.0, -a[2], a[1], 0.0)
    else:
        c = wp.cross(a, b)
        q = wp.quat(c[0], c[1], c[2], r)
    return wp.normalize(q)


@wp.func
def matrix_or_identity(matrices: wp.array(dtype=wp.mat44), index: int) -> wp.mat44:
    """``matrices[index]``, or the identity for ``index < 0``."""
    m = wp.identity(n=4, dtype=float)
    if index >= 0:
        m = matrices[index]
    return m


@wp.kernel
def place_colliders_kernel(
    element_offset: int,
    collider_joint: wp.array(dtype=wp.int32),
    collider_offset: wp.array(dtype=wp.vec3),
    collider_tail: wp.array(dtype=wp.vec3),
    collider_kind: wp.array(dtype=wp.int32),
    joint_world: wp.array(dtype=wp.mat44),
    collider_head_out: wp.array(dtype=wp.vec3),
    collider_axis_out: wp.array(dtype=wp.vec3),
):
    """One thread per collider: its world placement this step.

    Args:
        element_offset: First collider of this launch.
        collider_joint: ``(N,)`` joint carrying the collider.
        collider_offset: ``(N,)`` shape offset in the joint's frame.
        collider_tail: ``(N,)`` capsule tail (joint frame) or plane normal (joint frame).
        collider_kind: ``(N,)`` :data:`SPHERE`, :data:`CAPSULE` or :data:`PLANE`.
        joint_world: ``(J,)`` world transforms of the joints.
        collider_head_out: ``(N,)`` world position of the offset (sphere centre, capsule head,
            plane point).
        collider_axis_out: ``(N,)`` capsule: world tail minus head; plane: unit world normal
            (through the inverse transpose); sphere: zero.
    """
    i = element_offset + wp.tid()
    m = joint_world[collider_joint[i]]
    head = wp.transform_point(m, collider_offset[i])
    collider_head_out[i] = head
    kind = collider_kind[i]
    axis = wp.vec3(0.0)
    if kind == CAPSULE:
        axis = wp.transform_point(m, collider_tail[i]) - head
    elif kind == PLANE:
        linear = wp.mat33(m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2],
                          m[2, 0], m[2, 1], m[2, 2])
        axis = wp.normalize(wp.transpose(wp.inverse(linear)) @ collider_tail[i])
    collider_axis_out[i] = axis


@wp.func
def push_out(
    tail: wp.vec3,
    hit_radius: float,
    kind: int,
    inside: int,
    head: wp.vec3,
    axis: wp.vec3,
    radius: float,
) -> wp.vec4:
    """Signed distance of a tail sphere to one collider and the push direction.

    Returns:
        ``(direction x, y, z, distance)``; the tail is inside the collider when the distance
        is negative, and moves by ``direction · (−distance)``.
    """
    if kind == PLANE:
        return wp.vec4(axis[0], axis[1], axis[2], wp.dot(tail - head, axis) - hit_radius)
    target = tail - head
    if kind == CAPSULE:
        length_sq = wp.dot(axis, axis)
        d = wp.dot(axis, target)
        if d > 0.0:  # else the head is the nearest point of the segment
            if length_sq <= d:
                target = target - axis
            else:
                target = target - axis * (d / length_sq)
    length = wp.length(target)
    distance = length - hit_radius - radius
    if inside != 0:
        distance = radius - hit_radius - length
    direction = target
    if distance < 0.0:
        direction = target / length
        if inside != 0:
            direction = -direction
    return wp.vec4(direction[0], direction[1], direction[2], distance)


@wp.kernel
def init_spring_chains_kernel(
    element_offset: int,
    chain_base: int,
    chain_start: wp.array(dtype=wp.int32),
    chain_parent: wp.array(dtype=wp.int32),
    chain_center: wp.array(dtype=wp.int32),
    link_joint: wp.array(dtype=wp.int32),
    link_rest_local: wp.array(dtype=wp.mat44),
    link_rest_rotation: wp.array(dtype=wp.quat),
    link_child_translation: wp.array(dtype=wp.vec3),
    joint_world: wp.array(dtype=wp.mat44),
    joint_local_out: wp.array(dtype=wp.mat44),
    tail_out: wp.array(dtype=wp.vec3),
    prev_tail_out: wp.array(dtype=wp.vec3),
    child_world_out: wp.array(dtype=wp.vec3),
    rotation_out: wp.array(dtype=wp.quat),
):
    """One thread per chain: the rest state (three-vrm's ``setInitState``) under the current pose.

    Every link takes its rest local transform; the tails are the children's positions.

    Args:
        element_offset: First chain of this launch (after ``chain_base``).
        chain_base: First chain of this stage (dependency level).
        chain_start: ``(C + 1,)`` CSR of links per chain.
        chain_parent: ``(C,)`` parent joint of the chain's first link (-1: world).
        chain_center: ``(C,)`` center joint (-1: world space).
        link_joint: ``(L,)`` joint simulated by each link.
        link_rest_local: ``(L,)`` the joint's rest local transform.
        link_rest_rotation: ``(L,)`` its rest local rotation.
        link_child_translation: ``(L,)`` the child's local translation (the tail, joint frame).
        joint_world: ``(J,)`` world transforms of the current pose (FK); the chains' joints
            are overwritten with their rest world transforms.
        joint_local_out: ``(J,)`` local transforms; the links' joints are set to rest.
        tail_out: ``(L,)`` tail positions in center space.
        prev_tail_out: ``(L,)`` previous tails (= tails: at rest, no velocity).
        child_world_out: ``(L,)`` world position of each link's child.
        rotation_out: ``(L,)`` local rotation of each link's joint.
    """
    c = chain_base + element_offset + wp.tid()
    parent = matrix_or_identity(joint_world, chain_parent[c])
    center_inv = wp.inverse(matrix_or_identity(joint_world, chain_center[c]))
    for k in range(chain_start[c], chain_start[c + 1]):
        j = link_joint[k]
        local = link_rest_local[k]
        world = parent @ local
        tail = wp.transform_point(world, link_child_translation[k])
        tail_out[k] = wp.transform_point(center_inv, tail)
        prev_tail_out[k] = wp.transform_point(center_inv, tail)
        child_world_out[k] = tail
        rotation_out[k] = link_rest_rotation[k]
        joint_local_out[j] = local
        joint_world[j] = world
        parent = world


@wp.kernel
def pose_spring_links_kernel(
    element_offset: int,
    link_joint: wp.array(dtype=wp.int32),
    link_rest_translation: wp.array(dtype=wp.vec3),
    link_rest_scale: wp.array(dtype=wp.vec3),
    rotation: wp.array(dtype=wp.quat),
    joint_local_out: wp.array(dtype=wp.mat44),
):
    """One thread per link: its joint's local transform from the simulated rotation.

    Run after the clip's pose is written and before FK, so that the spring joints keep the
    simulation's rotations (not the clip's) and their descendants follow.
    """
    k = element_offset + wp.tid()
    joint_local_out[link_joint[k]] = trs_matrix(
        link_rest_translation[k], rotation[k], link_rest_scale[k]
    )


@wp.kernel
def step_spring_chains_kernel(
    element_offset: int,
    chain_base: int,
    dt: float,
    chain_start: wp.array(dtype=wp.int32),
    chain_parent: wp.array(dtype=wp.int32),
    chain_center: wp.array(dtype=wp.int32),
    link_joint: wp.array(dtype=wp.int32),
    link_rest_local: wp.array(dtype=wp.mat44),
    link_rest_rotation: wp.array(dtype=wp.quat),
    link_rest_translation: wp.array(dtype=wp.vec3),
    link_rest_scale: wp.array(dtype=wp.vec3),
    link_axis: wp.array(dtype=wp.vec3),
    link_child_translation: wp.array(dtype=wp.vec3),
    link_params: wp.array(dtype=wp.vec4),
    link_gravity: wp.array(dtype=wp.vec3),
    link_collider_start: wp.array(dtype=wp.int32),
    link_colliders: wp.array(dtype=wp.int32),
    collider_kind: wp.array(dtype=wp.int32),
    collider_inside: wp.array(dtype=wp.int32),
    collider_radius: wp.array(dtype=float),
    collider_head: wp.array(dtype=wp.vec3),
    collider_axis: wp.array(dtype=wp.vec3),
    tail_in: wp.array(dtype=wp.vec3),
    prev_tail_in: wp.array(dtype=wp.vec3),
    child_world_in: wp.array(dtype=wp.vec3),
    joint_world: wp.array(dtype=wp.mat44),
    joint_local_out: wp.array(dtype=wp.mat44),
    tail_out: wp.array(dtype=wp.vec3),
    prev_tail_out: wp.array(dtype=wp.vec3),
    child_world_out: wp.array(dtype=wp.vec3),
    rotation_out: wp.array(dtype=wp.quat),
):
    """One thread per chain: one verlet step of its links, in order (see the module docstring).

    Args:
        element_offset: First chain of this launch (after ``chain_base``).
        chain_base: First chain of this stage (dependency level).
        dt: Time step (seconds).
        chain_start, chain_parent, chain_center, link_joint, link_rest_local,
            link_rest_rotation, link_child_translation: As in
            :func:`init_spring_chains_kernel`.
        link_rest_translation: ``(L,)`` rest local translation of the link's joint.
        link_rest_scale: ``(L,)`` rest local scale of the link's joint.
        link_axis: ``(L,)`` unit rest bone direction (the child's translation, normalized).
        link_params: ``(L,)`` ``(stiffness, drag, gravity power, hit radius)``.
        link_gravity: ``(L,)`` gravity direction (world, as given: not normalized).
        link_collider_start: ``(L + 1,)`` CSR of colliders per link (group order kept).
        link_colliders: Collider indices.
        collider_kind, collider_inside, collider_radius: Per collider shape data.
        collider_head, collider_axis: Per collider placement (:func:`place_colliders_kernel`).
        tail_in, prev_tail_in, child_world_in: The state before the step.
        joint_world: ``(J,)`` world transforms (FK of the pose); the links' joints are
            overwritten with their simulated world transforms.
        joint_local_out: ``(J,)`` local transforms; the links' joints get their new ones.
        tail_out, prev_tail_out, child_world_out, rotation_out: The state after the step.
    """
    c = chain_base + element_offset + wp.tid()
    parent = matrix_or_identity(joint_world, chain_parent[c])
    center = matrix_or_identity(joint_world, chain_center[c])
    center_inv = wp.inverse(center)
    for k in range(chain_start[c], chain_start[c + 1]):
        params = link_params[k]
        rest_world = parent @ link_rest_local[k]
        position = wp.transform_point(parent, link_rest_translation[k])
        length = wp.length(position - child_world_in[k])
        axis_world = wp.normalize(wp.transform_vector(rest_world, link_axis[k]))
        current = tail_in[k]
        inertia = current + (current - prev_tail_in[k]) * (1.0 - params[1])
        next_tail = (
            wp.transform_point(center, inertia)
            + axis_world * (params[0] * dt)
            + link_gravity[k] * (params[2] * dt)
        )
        next_tail = position + wp.normalize(next_tail - position) * length
        for n in range(link_collider_start[k], link_collider_start[k + 1]):
            i = link_colliders[n]
            hit = push_out(next_tail, params[3], collider_kind[i], collider_inside[i],
                           collider_head[i], collider_axis[i], collider_radius[i])
            if hit[3] < 0.0:
                next_tail = next_tail - wp.vec3(hit[0], hit[1], hit[2]) * hit[3]
                offset = next_tail - position
                next_tail = position + offset * (length / wp.length(offset))
        prev_tail_out[k] = current
        tail_out[k] = wp.transform_point(center_inv, next_tail)
        direction = wp.normalize(wp.transform_point(wp.inverse(rest_world), next_tail))
        q = link_rest_rotation[k] * quat_from_unit_vectors(link_axis[k], direction)
        rotation_out[k] = q
        local = trs_matrix(link_rest_translation[k], q, link_rest_scale[k])
        world = parent @ local
        j = link_joint[k]
        joint_local_out[j] = local
        joint_world[j] = world
        child_world_out[k] = wp.transform_point(world, link_child_translation[k])
        parent = world
