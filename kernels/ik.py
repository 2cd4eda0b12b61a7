"""Inverse kinematics on the device: analytic two-bone IK and look-at, one thread per chain.

Joints are addressed in one flat array (one skeleton, or many instances' joints end to end as
:class:`warpskin.crowd.CrowdModel` lays them out); every chain names its joints by their flat
index. The kernels read the posed world transforms (output of FK) and write new *local*
transforms of the joints they turn, in place in the pose's local array; FK then runs again.

Two-bone IK (legs, arms: upper ``a``, mid ``b``, end ``c``): with ``A, B, C`` the joints'
world positions, ``l1 = |B − A|``, ``l2 = |C − B|`` and the target ``T`` clamped to the reach
``[|l1 − l2|, l1 + l2]`` along ``A → T`` (an unreachable target straightens the limb toward
it), the new mid position ``B'`` lies in the plane of ``A``, ``T`` and the pole ``P`` on the
pole's side, by the law of cosines; ``a`` turns by the shortest rotation taking ``B − A`` to
``B' − A``, then ``b`` by the one taking the turned ``C`` to ``C'`` (as Unreal's and Maya's
two-bone solvers do). Joints between ``a`` and ``b`` or ``b`` and ``c`` keep their local
transforms; the end joint may keep its world rotation (a planted foot). Each thread writes only
its chain's joints: chains in one launch must not share joints.

Look-at turns a joint by the shortest rotation taking one of its local axes (an eye's or a
head's forward axis) onto the direction to a target, limited to a largest angle.

:func:`sample_crowd_pins_kernel` gives every crowd leg its foot-locking target and weight at
its instance's clip time (the pin tables of :class:`warpskin.motion.CrowdFootLock`).
"""

import warp as wp

from .crowd import clip_sample_position
from .skinning import affine_point, linear_part
from .springbone import matrix_or_identity  # a root's parent (-1): the identity, skeleton space

wp.set_module_options({"enable_backward": False})  # forward only: halves the compile time

#: Smallest length (metres) treated as a direction.
TINY = wp.constant(1.0e-9)


@wp.func
def matrix_position(m: wp.mat44) -> wp.vec3:
    """Translation column of an affine 4×4."""
    return wp.vec3(m[0, 3], m[1, 3], m[2, 3])


@wp.func
def affine_matrix(lin: wp.mat33, t: wp.vec3) -> wp.mat44:
    """The 4×4 ``[lin | t]`` with last row ``0 0 0 1``."""
    return wp.mat44(
        lin[0, 0], lin[0, 1], lin[0, 2], t[0],
        lin[1, 0], lin[1, 1], lin[1, 2], t[1],
        lin[2, 0], lin[2, 1], lin[2, 2], t[2],
        0.0, 0.0, 0.0, 1.0,
    )


@wp.func
def any_perpendicular(u: wp.vec3) -> wp.vec3:
    """A unit vector perpendicular to the unit vector ``u``."""
    axis = wp.cross(wp.vec3(1.0, 0.0, 0.0), u)
    if wp.length(axis) < 1.0e-3:
        axis = wp.cross(wp.vec3(0.0, 1.0, 0.0), u)
    return wp.normalize(axis)


@wp.func
def quat_between(u: wp.vec3, v: wp.vec3) -> wp.quat:
    """Shortest rotation taking the direction of ``u`` onto that of ``v`` (identity if one is 0)."""
    lu = wp.length(u)
    lv = wp.length(v)
    if lu < TINY or lv < TINY:
        return wp.quat_identity()
    a = u / lu
    b = v / lv
    d = wp.dot(a, b)
    if d < -0.999999:
        return wp.quat_from_axis_angle(any_perpendicular(a), wp.pi)
    c = wp.cross(a, b)
    return wp.normalize(wp.quat(c[0], c[1], c[2], 1.0 + d))


@wp.func
def rotate_about(m: wp.mat44, q: wp.quat, center: wp.vec3) -> wp.mat44:
    """``m`` turned by ``q`` about the world point ``center``: ``T(c) R T(−c) · m``."""
    r = wp.quat_to_matrix(q)
    return affine_matrix(r @ linear_part(m), center + r @ (matrix_position(m) - center))


@wp.func
def solve_two_bone_positions(
    a: wp.vec3, b: wp.vec3, c: wp.vec3, target: wp.vec3, pole: wp.vec3
):
    """New mid and end positions ``(B', C')`` of a chain at ``a, b, c`` reaching for ``target``."""
    l1 = wp.length(b - a)
    l2 = wp.length(c - b)
    axis = target - a
    d = wp.length(axis)
    direction = any_perpendicular(wp.vec3(0.0, 0.0, 1.0))
    if d > TINY:
        direction = axis / d
    elif wp.length(c - a) > TINY:
        direction = wp.normalize(c - a)
    reach = wp.clamp(d, wp.abs(l1 - l2), l1 + l2)
    # bend side: the pole's component across the axis, else the current mid joint's
    side = (pole - a) - wp.dot(pole - a, direction) * direction
    if wp.length(side) < 1.0e-6 * (l1 + l2):
        side = (b - a) - wp.dot(b - a, direction) * direction
    if wp.length(side) < 1.0e-6 * (l1 + l2):
        side = any_perpendicular(direction)
    side = wp.normalize(side)
    # 1 - cos from the reach deficit e = l1 + l2 - reach: (2 l2 - e) e / (2 l1 reach); exactly
    # 0 for a clamped (straight) limb, and well conditioned near full reach
    versine = wp.float32(0.0)
    if reach > TINY and l1 > TINY:
        deficit = (l1 + l2) - reach
        versine = wp.clamp((2.0 * l2 - deficit) * deficit / (2.0 * l1 * reach), 0.0, 2.0)
    cos_a = 1.0 - versine
    sin_a = wp.sqrt(versine * (2.0 - versine))
    return a + l1 * (cos_a * direction + sin_a * side), a + reach * direction


@wp.kernel
def solve_two_bone_ik_kernel(
    element_offset: int,
    chain_joints: wp.array(dtype=wp.vec3i),
    chain_parents: wp.array(dtype=wp.vec3i),
    chain_target: wp.array(dtype=wp.vec3),
    chain_pole: wp.array(dtype=wp.vec3),
    chain_weight: wp.array(dtype=wp.float32),
    use_pole: int,
    keep_end_rotation: int,
    joint_world: wp.array(dtype=wp.mat44),
    joint_local_out: wp.array(dtype=wp.mat44),
):
    """One thread per chain: new local transforms of its upper, mid (and end) joints.

    Args:
        element_offset: First chain of this launch.
        chain_joints: ``(C,)`` flat indices of the upper, mid and end joints.
        chain_parents: ``(C,)`` flat indices of their parents (``-1``: skeleton space).
        chain_target: ``(C,)`` world position the end joint should reach (metres).
        chain_pole: ``(C,)`` world pole position: the mid joint bends toward it
            (read only when ``use_pole`` is 1).
        chain_weight: ``(C,)`` blend in ``[0, 1]``: the target used is ``C + w (T − C)``.
        use_pole: 1 to read ``chain_pole``; 0 to bend toward the mid joint's current position
            (the limb keeps its bending plane).
        keep_end_rotation: 1 to also rewrite the end joint's local transform so that its world
            rotation is unchanged.
        joint_world: ``(JN,)`` posed world transforms (FK of ``joint_local_out``).
        joint_local_out: ``(JN,)`` local transforms; entries of the chain's joints rewritten.
    """
    k = element_offset + wp.tid()
    ids = chain_joints[k]
    parents = chain_parents[k]
    wa = joint_world[ids[0]]
    wb = joint_world[ids[1]]
    wc = joint_world[ids[2]]
    pos_a = matrix_position(wa)
    pos_b = matrix_position(wb)
    pos_c = matrix_position(wc)
    w = wp.clamp(chain_weight[k], 0.0, 1.0)
    target = pos_c + w * (chain_target[k] - pos_c)
    pole = pos_b
    if use_pole != 0:
        pole = chain_pole[k]
    new_b, new_c = solve_two_bone_positions(pos_a, pos_b, pos_c, target, pole)
    qa = quat_between(pos_b - pos_a, new_b - pos_a)
    turned_c = pos_a + wp.quat_rotate(qa, pos_c - pos_a)
    qb = quat_between(turned_c - new_b, new_c - new_b)
    # a: its parent does not move
    new_wa = rotate_about(wa, qa, pos_a)
    joint_local_out[ids[0]] = wp.inverse(matrix_or_identity(joint_world, parents[0])) @ new_wa
    # b: its parent turned with a (it is a or below it)
    parent_b = rotate_about(matrix_or_identity(joint_world, parents[1]), qa, pos_a)
    new_wb = rotate_about(rotate_about(wb, qa, pos_a), qb, new_b)
    joint_local_out[ids[1]] = wp.inverse(parent_b) @ new_wb
    if keep_end_rotation != 0:
        parent_c = rotate_about(
            rotate_about(matrix_or_identity(joint_world, parents[2]), qa, pos_a), qb, new_b
        )
        new_wc = affine_matrix(linear_part(wc), new_c)
        joint_local_out[ids[2]] = wp.inverse(parent_c) @ new_wc


@wp.kernel
def solve_look_at_kernel(
    element_offset: int,
    look_joint: wp.array(dtype=wp.int32),
    look_parent: wp.array(dtype=wp.int32),
    look_axis: wp.array(dtype=wp.vec3),
    look_target: wp.array(dtype=wp.vec3),
    look_weight: wp.array(dtype=wp.float32),
    look_max_angle: wp.array(dtype=wp.float32),
    joint_world: wp.array(dtype=wp.mat44),
    joint_local_out: wp.array(dtype=wp.mat44),
):
    """One thread per look-at: turn a joint so that its local ``axis`` points at the target.

    Args:
        element_offset: First look-at of this launch.
        look_joint: ``(L,)`` flat index of the turned joint.
        look_parent: ``(L,)`` flat index of its parent (``-1``: skeleton space).
        look_axis: ``(L,)`` the joint's aiming axis in its own frame (need not be unit).
        look_target: ``(L,)`` world point to look at (metres).
        look_weight: ``(L,)`` fraction of the rotation applied, in ``[0, 1]``.
        look_max_angle: ``(L,)`` largest rotation (radians) away from the current pose.
        joint_world: ``(JN,)`` posed world transforms.
        joint_local_out: ``(JN,)`` local transforms; the turned joints' entries rewritten.
    """
    k = element_offset + wp.tid()
    j = look_joint[k]
    wj = joint_world[j]
    origin = matrix_position(wj)
    aim = linear_part(wj) @ look_axis[k]
    q = quat_between(aim, look_target[k] - origin)  # w >= 0: angle in [0, pi]
    sin_half = wp.length(wp.vec3(q[0], q[1], q[2]))
    angle = 2.0 * wp.atan2(sin_half, q[3])
    limited = wp.min(angle * wp.clamp(look_weight[k], 0.0, 1.0), look_max_angle[k])
    turn = wp.quat_identity()
    if sin_half > TINY:
        axis = wp.vec3(q[0], q[1], q[2]) / sin_half
        turn = wp.quat_from_axis_angle(axis, limited)
    turned = rotate_about(wj, turn, origin)
    joint_local_out[j] = wp.inverse(matrix_or_identity(joint_world, look_parent[k])) @ turned


@wp.kernel
def sample_crowd_pins_kernel(
    element_offset: int,
    time: float,
    chain_instance: wp.array(dtype=wp.int32),
    chain_foot: wp.array(dtype=wp.int32),
    instance_table: wp.array(dtype=wp.int32),
    instance_clip_offset: wp.array(dtype=wp.float32),
    instance_speed: wp.array(dtype=wp.float32),
    instance_root: wp.array(dtype=wp.mat44),
    table_start: wp.array(dtype=wp.int32),
    table_samples: wp.array(dtype=wp.int32),
    table_feet: wp.array(dtype=wp.int32),
    table_duration: wp.array(dtype=wp.float32),
    table_loop: wp.array(dtype=wp.int32),
    pin_position: wp.array(dtype=wp.vec3),
    pin_weight: wp.array(dtype=wp.float32),
    chain_target_out: wp.array(dtype=wp.vec3),
    chain_weight_out: wp.array(dtype=wp.float32),
):
    """One thread per crowd leg: its foot's pin and weight at the instance's clip time.

    Pin tables are sampled like the crowd's pose tables (same clip times, lerped between
    samples); pins are in skeleton space and placed by the instance's root transform.

    Args:
        element_offset: First leg of this launch.
        time: Crowd time (seconds).
        chain_instance: ``(C,)`` instance of each leg.
        chain_foot: ``(C,)`` the leg's foot number within its rig.
        instance_table: ``(N,)`` pin table of each instance's clip.
        instance_clip_offset / instance_speed: ``(N,)`` as the crowd's.
        instance_root: ``(N,)`` placement of each instance.
        table_start: ``(T,)`` first row of each table (row = sample · feet + foot).
        table_samples: ``(T,)`` samples ``S ≥ 2``.
        table_feet: ``(T,)`` feet per sample.
        table_duration / table_loop: ``(T,)`` the clip's duration and looping.
        pin_position: ``(R,)`` pins (skeleton space, metres).
        pin_weight: ``(R,)`` pin weights in ``[0, 1]`` (0: the foot is free).
        chain_target_out: ``(C,)`` the legs' targets (crowd space).
        chain_weight_out: ``(C,)`` their weights.
    """
    k = element_offset + wp.tid()
    i = chain_instance[k]
    c = instance_table[i]
    samples = table_samples[c]
    feet = table_feet[c]
    position = clip_sample_position(time, instance_clip_offset[i], instance_speed[i],
                                    table_duration[c], table_loop[c], samples)
    lo = wp.clamp(int(wp.floor(position)), 0, samples - 2)
    w = wp.clamp(position - float(lo), 0.0, 1.0)
    a = table_start[c] + lo * feet + chain_foot[k]
    b = a + feet
    pin = wp.lerp(pin_position[a], pin_position[b], w)
    chain_target_out[k] = affine_point(instance_root[i], pin)
    chain_weight_out[k] = wp.lerp(pin_weight[a], pin_weight[b], w)
