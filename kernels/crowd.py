"""Crowds: many skinned characters evaluated by one launch per stage for all of them.

Every instance's joints are laid end to end in one global joint array (instance ``i`` owns
joints ``instance_joint_start[i] ..``) and every instance's vertices in one global vertex
array (instance ``i`` owns vertices ``instance_vertex_start[i] .. instance_vertex_start[i +
1]``). The rigs' static data (bind points, influences) is stored once per rig and shared by
its instances; joint indices in the influences are the rig's own, offset per instance.

A frame is three launches over all instances (four with DQS):

1. :func:`sample_crowd_pose_kernel` (one thread per global joint): the instance's clip time
   ``offset + speed · time`` (looped or clamped), sampled from the clip's table of joint
   poses (``S`` samples evenly spaced over the clip's duration: translations and scales
   lerped, rotations slerped, scales rounded to float16 as UsdSkel stores them) into a local
   matrix ``T · R · S``; the sampled quaternion's sign is a function of the clip time alone
   (continuous across the loop's wraps), so any frame can be evaluated without the ones before
   it (a chunk of a batch bake writes what a whole bake writes);
2. :func:`compute_crowd_joint_world_kernel` (one thread per global joint): forward kinematics
   up the instance's own parent chain, then the instance's root transform;
3. :func:`skin_crowd_lbs4_kernel` (one thread per run of global vertices): four-influence
   linear blend skinning with each vertex's instance's skinning matrices; or, when any rig
   skins with dual quaternions, :func:`warpskin.kernels.skinning.convert_skin_dual_quats_kernel`
   over every instance's skeleton-space skinning matrices, then
   :func:`skin_crowd_dqs4_kernel` (DQS instances in skeleton space, then their root transform;
   LBS instances as the LBS kernel), still one launch over all vertices.

Each thread writes only its own element; no atomics: results are deterministic.
"""

import warp as wp

from .indexing import NON_NEGATIVE
from .skinning import (
    affine_point,
    blend_dual_quat8,
    blend_stretch4,
    dual_quat8,
    dual_quat8_point,
    linear_part,
    transform_normal,
)

wp.set_module_options({"enable_backward": False})  # forward only: halves the compile time


@wp.func
def trs_matrix(t: wp.vec3, r: wp.quat, s: wp.vec3) -> wp.mat44:
    """Column-vector ``T · R · S``: scale, then rotate, then translate."""
    m = wp.quat_to_matrix(r)
    return wp.mat44(
        m[0, 0] * s[0], m[0, 1] * s[1], m[0, 2] * s[2], t[0],
        m[1, 0] * s[0], m[1, 1] * s[1], m[1, 2] * s[2], t[1],
        m[2, 0] * s[0], m[2, 1] * s[1], m[2, 2] * s[2], t[2],
        0.0, 0.0, 0.0, 1.0,
    )


@wp.func
def clip_sample_position(
    time: float, offset: float, speed: float, duration: float, loop: int, samples: int
) -> float:
    """Position in a clip's table (``0 .. S − 1``) of clip time ``offset + speed · time``.

    Looping clips wrap the clip time into ``[0, duration)``, others clamp it; a pose
    (``duration`` 0) is at 0.
    """
    position = wp.float32(0.0)
    if duration > 0.0:
        u = (offset + speed * time) / duration
        if loop != 0:
            u = u - wp.floor(u)
        else:
            u = wp.clamp(u, 0.0, 1.0)
        position = u * float(samples - 1)
    return position


@wp.kernel
def sample_crowd_pose_kernel(
    element_offset: int,
    time: float,
    joint_instance: wp.array(dtype=wp.int32),
    instance_joint_start: wp.array(dtype=wp.int32),
    instance_clip: wp.array(dtype=wp.int32),
    instance_clip_offset: wp.array(dtype=wp.float32),
    instance_speed: wp.array(dtype=wp.float32),
    clip_sample_start: wp.array(dtype=wp.int32),
    clip_sample_count: wp.array(dtype=wp.int32),
    clip_joint_count: wp.array(dtype=wp.int32),
    clip_duration: wp.array(dtype=wp.float32),
    clip_loop: wp.array(dtype=wp.int32),
    sample_translation: wp.array(dtype=wp.vec3),
    sample_rotation: wp.array(dtype=wp.quat),
    sample_scale: wp.array(dtype=wp.vec3),
    joint_local_out: wp.array(dtype=wp.mat44),
    joint_translation_out: wp.array(dtype=wp.vec3),
    joint_rotation_out: wp.array(dtype=wp.quat),
    joint_scale_out: wp.array(dtype=wp.vec3),
):
    """One thread per global joint: its instance's clip sampled at the instance's clip time.

    Args:
        element_offset: First global joint of this launch.
        time: Crowd time (seconds).
        joint_instance: ``(JN,)`` instance of each global joint.
        instance_joint_start: ``(N,)`` first global joint of each instance.
        instance_clip: ``(N,)`` clip of each instance.
        instance_clip_offset: ``(N,)`` clip time at crowd time 0 (clip time units).
        instance_speed: ``(N,)`` clip time units per second.
        clip_sample_start: ``(C,)`` first row of each clip's table (row = sample · J + joint).
        clip_sample_count: ``(C,)`` samples ``S ≥ 2``, at clip times ``k · duration / (S − 1)``.
        clip_joint_count: ``(C,)`` joints ``J`` of each clip's rig.
        clip_duration: ``(C,)`` clip length (clip time units; 0 for a pose).
        clip_loop: ``(C,)`` 1 to wrap clip time into ``[0, duration)``, 0 to clamp it.
        sample_translation: ``(R,)`` table translations.
        sample_rotation: ``(R,)`` table unit quaternions, sign-continuous along each joint.
        sample_scale: ``(R,)`` table scales.
        joint_local_out: ``(JN,)`` local matrices ``T · R · S``.
        joint_translation_out: ``(JN,)`` the sampled translations.
        joint_rotation_out: ``(JN,)`` the sampled rotations (negated on odd cycles of a looping
            clip whose last and first samples of the joint have a negative dot product).
        joint_scale_out: ``(JN,)`` the sampled scales (float16-rounded values).
    """
    g = (element_offset + wp.tid()) & NON_NEGATIVE
    i = joint_instance[g] & NON_NEGATIVE
    j = g - instance_joint_start[i]
    c = instance_clip[i] & NON_NEGATIVE
    samples = clip_sample_count[c]
    duration = clip_duration[c]
    count = clip_joint_count[c]
    position = clip_sample_position(time, instance_clip_offset[i], instance_speed[i], duration,
                                    clip_loop[c], samples)
    sign = wp.float32(1.0)
    if duration > 0.0 and clip_loop[c] != 0:
        cycles = wp.floor((instance_clip_offset[i] + instance_speed[i] * time) / duration)
        # the table is sign-continuous along its samples; where its last and first samples
        # of this joint lie in opposite hemispheres, every other cycle is negated, so the
        # sign depends only on the clip time and stays continuous across a wrap
        first = (clip_sample_start[c] + j) & NON_NEGATIVE
        last = (first + (samples - 1) * count) & NON_NEGATIVE
        if wp.dot(sample_rotation[first], sample_rotation[last]) < 0.0:
            if (int(cycles) & 1) != 0:
                sign = -1.0
    lo = wp.clamp(int(wp.floor(position)), 0, samples - 2)
    w = wp.clamp(position - float(lo), 0.0, 1.0)
    a = (clip_sample_start[c] + lo * count + j) & NON_NEGATIVE
    b = (a + count) & NON_NEGATIVE
    t = wp.lerp(sample_translation[a], sample_translation[b], w)
    r = sign * wp.normalize(wp.quat_slerp(sample_rotation[a], sample_rotation[b], w))
    s = wp.lerp(sample_scale[a], sample_scale[b], w)  # exact: never rounded to half3
    joint_translation_out[g] = t
    joint_rotation_out[g] = r
    joint_scale_out[g] = s
    joint_local_out[g] = trs_matrix(t, r, s)


@wp.kernel
def compute_crowd_joint_world_kernel(
    element_offset: int,
    joint_parent: wp.array(dtype=wp.int32),
    joint_instance: wp.array(dtype=wp.int32),
    instance_root: wp.array(dtype=wp.mat44),
    joint_local: wp.array(dtype=wp.mat44),
    joint_inverse_bind: wp.array(dtype=wp.mat44),
    with_skeleton_skin: int,
    joint_world_out: wp.array(dtype=wp.mat44),
    joint_skin_out: wp.array(dtype=wp.mat44),
    joint_skeleton_skin_out: wp.array(dtype=wp.mat44),
):
    """One thread per global joint: ``world = root_i · local_root ⋯ local_j``, skin matrix.

    Args:
        element_offset: First global joint of this launch.
        joint_parent: ``(JN,)`` global parent index (``-1`` for an instance's root joints).
        joint_instance: ``(JN,)`` instance of each global joint.
        instance_root: ``(N,)`` placement of each instance (column vectors).
        joint_local: ``(JN,)`` local transforms.
        joint_inverse_bind: ``(JN,)`` inverse bind transforms (the rig's, per instance).
        with_skeleton_skin: 1 to also write ``joint_skeleton_skin_out`` (DQS crowds).
        joint_world_out: ``(JN,)`` world transforms, placement included.
        joint_skin_out: ``(JN,)`` skinning matrices ``world · inverse_bind``.
        joint_skeleton_skin_out: ``(JN,)`` skinning matrices without the placement
            (skeleton space, as UsdSkel skins); not written when ``with_skeleton_skin`` is 0.
    """
    g = (element_offset + wp.tid()) & NON_NEGATIVE
    m = joint_local[g]
    p = joint_parent[g]
    while p >= 0:
        m = joint_local[p] @ m
        p = joint_parent[p]
    if with_skeleton_skin != 0:
        joint_skeleton_skin_out[g] = m @ joint_inverse_bind[g]
    m = instance_root[joint_instance[g] & NON_NEGATIVE] @ m
    joint_world_out[g] = m
    joint_skin_out[g] = m @ joint_inverse_bind[g]


@wp.func
def find_instance(starts: wp.array(dtype=wp.int32), count: int, g: int) -> int:
    """The instance ``i`` with ``starts[i] ≤ g < starts[i + 1]`` (binary search, ``count`` ≥ 1)."""
    lo = wp.int32(0)
    hi = count  # invariant: starts[lo] <= g < starts[hi]
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if starts[mid] <= g:
            lo = mid
        else:
            hi = mid
    return lo


@wp.func
def blend_skin4(
    idx: wp.vec4i, base: int, w: wp.vec4, joint_skin: wp.array(dtype=wp.mat44)
) -> wp.mat44:
    """``Σ_k w_k M_k`` over the four joints ``base + idx[k]`` (a tree: two short chains)."""
    return (
        w[0] * joint_skin[(base + idx[0]) & NON_NEGATIVE]
        + w[1] * joint_skin[(base + idx[1]) & NON_NEGATIVE]
    ) + (
        w[2] * joint_skin[(base + idx[2]) & NON_NEGATIVE]
        + w[3] * joint_skin[(base + idx[3]) & NON_NEGATIVE]
    )


@wp.kernel
def skin_crowd_lbs4_kernel(
    element_offset: int,
    run: int,
    vertex_count: int,
    instance_vertex_start: wp.array(dtype=wp.int32),
    instance_count: int,
    instance_rig_vertex_start: wp.array(dtype=wp.int32),
    instance_joint_start: wp.array(dtype=wp.int32),
    rig_points: wp.array(dtype=wp.vec3),
    rig_normals: wp.array(dtype=wp.vec3),
    rig_joint_indices: wp.array(dtype=wp.vec4i),
    rig_joint_weights: wp.array(dtype=wp.vec4),
    joint_skin: wp.array(dtype=wp.mat44),
    with_normals: int,
    points_out: wp.array(dtype=wp.vec3),
    normals_out: wp.array(dtype=wp.vec3),
):
    """One thread per run of ``run`` global vertices: LBS with each one's instance's matrices.

    ``p' = (Σ_k w_k M_k) p`` and, when ``with_normals`` is 1, ``n' = normalize((Σ_k w_k
    L_k)⁻ᵀ n)`` (``L_k`` the 3×3 blocks), as :mod:`warpskin.kernels.skinning`'s
    four-influence kernels. The first vertex's instance is found by binary search, the next
    ones by stepping on (``run`` 1 on CUDA keeps neighbouring threads on neighbouring
    vertices; a longer run on the CPU pays one search per run).

    Args:
        element_offset: First run of this launch.
        run: Vertices per thread (≥ 1); thread ``r`` skins ``r · run .. (r + 1) · run − 1``.
        vertex_count: ``VN``, vertices over all instances.
        instance_vertex_start: ``(N + 1,)`` first global vertex of each instance, then ``VN``.
        instance_count: ``N``.
        instance_rig_vertex_start: ``(N,)`` first row of the instance's rig in the rig arrays.
        instance_joint_start: ``(N,)`` first global joint of each instance.
        rig_points: ``(VR,)`` bind-pose points of every rig, end to end.
        rig_normals: ``(VR,)`` bind-pose unit normals (read only with normals).
        rig_joint_indices: ``(VR,)`` four joints per vertex, indices into the rig's joints.
        rig_joint_weights: ``(VR,)`` their weights (rows sum to 1; padding weights are 0).
        joint_skin: ``(JN,)`` skinning matrices of every instance.
        with_normals: 1 to also write ``normals_out``.
        points_out: ``(VN,)`` skinned points.
        normals_out: ``(VN,)`` skinned unit normals (not written when ``with_normals`` is 0).
    """
    g = ((element_offset + wp.tid()) * run) & NON_NEGATIVE
    stop = wp.min(g + run, vertex_count)
    i = find_instance(instance_vertex_start, instance_count, g) & NON_NEGATIVE
    next_start = instance_vertex_start[i + 1]
    shift = instance_rig_vertex_start[i] - instance_vertex_start[i]
    base = instance_joint_start[i]
    while g < stop:
        if g >= next_start:  # the run enters the next instance(s)
            while g >= next_start:
                i += 1
                next_start = instance_vertex_start[(i + 1) & NON_NEGATIVE]
            shift = instance_rig_vertex_start[i] - instance_vertex_start[i]
            base = instance_joint_start[i]
        v = (g + shift) & NON_NEGATIVE
        blend = blend_skin4(rig_joint_indices[v], base, rig_joint_weights[v], joint_skin)
        points_out[g] = affine_point(blend, rig_points[v])
        if with_normals != 0:
            normals_out[g] = transform_normal(linear_part(blend), rig_normals[v])
        g += 1


@wp.func
def offset_joints(idx: wp.vec4i, base: int) -> wp.vec4i:
    """An instance's four rig joint indices as global joint indices."""
    return wp.vec4i(
        (base + idx[0]) & NON_NEGATIVE,
        (base + idx[1]) & NON_NEGATIVE,
        (base + idx[2]) & NON_NEGATIVE,
        (base + idx[3]) & NON_NEGATIVE,
    )


@wp.func
def influences_rigid(jdx: wp.vec4i, w: wp.vec4, joint_rigid: wp.array(dtype=wp.int32)) -> int:
    """1 when every influence with a non-zero weight has a rigid skinning matrix (``S = I``)."""
    rigid = wp.int32(1)
    for k in range(4):
        if w[k] != 0.0 and joint_rigid[jdx[k]] == 0:
            rigid = 0
    return rigid


@wp.kernel
def skin_crowd_dqs4_kernel(
    element_offset: int,
    run: int,
    vertex_count: int,
    instance_vertex_start: wp.array(dtype=wp.int32),
    instance_count: int,
    instance_rig_vertex_start: wp.array(dtype=wp.int32),
    instance_joint_start: wp.array(dtype=wp.int32),
    instance_dqs: wp.array(dtype=wp.int32),
    instance_root: wp.array(dtype=wp.mat44),
    instance_root_normal: wp.array(dtype=wp.mat33),
    rig_points: wp.array(dtype=wp.vec3),
    rig_normals: wp.array(dtype=wp.vec3),
    rig_joint_indices: wp.array(dtype=wp.vec4i),
    rig_joint_weights: wp.array(dtype=wp.vec4),
    joint_skin: wp.array(dtype=wp.mat44),
    joint_dq: wp.array(dtype=dual_quat8),
    joint_stretch: wp.array(dtype=wp.mat33),
    joint_rigid: wp.array(dtype=wp.int32),
    with_normals: int,
    points_out: wp.array(dtype=wp.vec3),
    normals_out: wp.array(dtype=wp.vec3),
):
    """One thread per run of ``run`` global vertices: DQS (or LBS) with its instance's joints.

    A vertex of a DQS instance (``instance_dqs[i] = 1``) is skinned in skeleton space as
    :func:`warpskin.kernels.skinning.skin_points_dqs4_kernel` does (stretch blended linearly,
    then the hemisphere-aligned blend of the joints' dual quaternions, pivot searched; the
    stretch is skipped when every weighted influence is rigid), then placed by the instance's
    root transform ``P``: ``p' = P · DQS(p)``, ``n' = normalize(P⁻ᵀ R̂ normalize((Σ w_k
    S_k)⁻ᵀ n))``: what UsdSkel computes for a SkelRoot placed by ``P``. A vertex of an LBS
    instance is skinned as :func:`skin_crowd_lbs4_kernel` does. Runs as in that kernel.

    Args:
        element_offset: First run of this launch.
        run: Vertices per thread (≥ 1).
        vertex_count: ``VN``, vertices over all instances.
        instance_vertex_start: ``(N + 1,)`` first global vertex of each instance, then ``VN``.
        instance_count: ``N``.
        instance_rig_vertex_start: ``(N,)`` first row of the instance's rig in the rig arrays.
        instance_joint_start: ``(N,)`` first global joint of each instance.
        instance_dqs: ``(N,)`` 1 for instances skinned with DQS, 0 for LBS.
        instance_root: ``(N,)`` placement ``P`` of each instance (column vectors).
        instance_root_normal: ``(N,)`` ``P⁻ᵀ`` (3×3 blocks), the placement of normals.
        rig_points: ``(VR,)`` bind-pose points of every rig, end to end.
        rig_normals: ``(VR,)`` bind-pose unit normals (read only with normals).
        rig_joint_indices: ``(VR,)`` four joints per vertex, indices into the rig's joints.
        rig_joint_weights: ``(VR,)`` their weights (rows sum to 1; padding weights are 0).
        joint_skin: ``(JN,)`` skinning matrices, placement included (LBS instances).
        joint_dq: ``(JN,)`` packed dual quaternions of the skeleton-space skinning matrices.
        joint_stretch: ``(JN,)`` their stretches ``S = Rᵀ L``.
        joint_rigid: ``(JN,)`` 1 where ``S = I`` exactly.
        with_normals: 1 to also write ``normals_out``.
        points_out: ``(VN,)`` skinned points (crowd space).
        normals_out: ``(VN,)`` skinned unit normals (not written when ``with_normals`` is 0).
    """
    g = ((element_offset + wp.tid()) * run) & NON_NEGATIVE
    stop = wp.min(g + run, vertex_count)
    i = find_instance(instance_vertex_start, instance_count, g) & NON_NEGATIVE
    next_start = instance_vertex_start[i + 1]
    shift = instance_rig_vertex_start[i] - instance_vertex_start[i]
    base = instance_joint_start[i]
    dqs = instance_dqs[i]
    while g < stop:
        if g >= next_start:  # the run enters the next instance(s)
            while g >= next_start:
                i += 1
                next_start = instance_vertex_start[(i + 1) & NON_NEGATIVE]
            shift = instance_rig_vertex_start[i] - instance_vertex_start[i]
            base = instance_joint_start[i]
            dqs = instance_dqs[i]
        v = (g + shift) & NON_NEGATIVE
        jdx = offset_joints(rig_joint_indices[v], base)
        w = rig_joint_weights[v]
        if dqs != 0:
            blend = blend_dual_quat8(jdx, w, joint_dq, 0)
            rigid = influences_rigid(jdx, w, joint_rigid)
            stretch = wp.identity(n=3, dtype=float)
            p = rig_points[v]
            if rigid == 0:
                stretch = blend_stretch4(jdx, w, joint_stretch)
                p = stretch @ p
            points_out[g] = affine_point(instance_root[i], dual_quat8_point(blend, p))
            if with_normals != 0:
                real = wp.normalize(wp.quat(blend[0], blend[1], blend[2], blend[3]))
                n = wp.quat_rotate(real, transform_normal(stretch, rig_normals[v]))
                normals_out[g] = wp.normalize(instance_root_normal[i] @ n)
        else:
            m = blend_skin4(jdx, 0, w, joint_skin)
            points_out[g] = affine_point(m, rig_points[v])
            if with_normals != 0:
                normals_out[g] = transform_normal(linear_part(m), rig_normals[v])
        g += 1
