"""Joint tracks sampled on the device: keyframes, slerp keys and procedural oscillations.

A clip is compiled on the host (:mod:`warpskin.device_frame`) into flat tables: per joint and
channel (translation, rotation, scale) a mode and a range ``[start, start + count)`` of keys in
``key_times`` / ``key_values`` (``wp.vec4``: a quaternion, or ``(x, y, z, ·)``). The time is
read from a one-element device array, so a CUDA graph that contains these launches replays any
frame with no host work: :func:`advance_clock_kernel` turns a device-side frame counter into the
time value and steps it.

Modes (:data:`CONSTANT` ...): ``CONSTANT`` reads key ``start``; ``LINEAR`` interpolates the
keys linearly and ``SLERP`` by shortest-arc slerp (normalized lerp above a dot product of
0.9995), both held before the first and after the last key, as the host sampler does;
``AXIS_LINEAR`` turns about the joint's axis by an angle keyed linearly (``x`` of the keys);
``AXIS_OSCILLATE`` by ``offset + amplitude · sin(omega · time + phase)`` (key ``start`` holds
``(offset, amplitude, omega, phase)``). Scales are rounded through float16 as UsdSkel stores
them; a joint's ``relative`` flag applies the rotation after its rest rotation.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

CONSTANT = wp.constant(0)
LINEAR = wp.constant(1)
SLERP = wp.constant(2)
AXIS_LINEAR = wp.constant(3)
AXIS_OSCILLATE = wp.constant(4)

#: Columns of the ``(J, 10)`` int32 channel table: mode, start, count of translation,
#: rotation, scale, then the relative-rotation flag.
CHANNEL_COLUMNS = 10


@wp.kernel
def advance_clock_kernel(
    frame_count: int,
    time_per_frame: float,
    step: int,
    clock_frame: wp.array(dtype=wp.int32),
    clock_time_out: wp.array(dtype=wp.float32),
):
    """One thread: ``time = frame · time_per_frame``, then ``frame ← (frame + step) mod count``.

    Args:
        frame_count: Frames of the timeline (the counter wraps there).
        time_per_frame: Time value of one frame (seconds, or ``1 / (frames − 1)`` for ``t``).
        step: Frames to advance after reading (0 holds the frame).
        clock_frame: ``(1,)`` frame counter, read and advanced.
        clock_time_out: ``(1,)`` time value of the frame read.
    """
    f = clock_frame[0]
    clock_time_out[0] = float(f) * time_per_frame
    nxt = (f + step) % frame_count
    if nxt < 0:
        nxt += frame_count
    clock_frame[0] = nxt


@wp.func
def key_interval(key_times: wp.array(dtype=wp.float32), start: int, count: int, time: float):
    """``(k, u)``: key ``k`` of ``[start, start + count)`` and fraction ``u`` toward ``k + 1``.

    Held outside the keys: ``u = 0`` at the first key before it, at the last key after it.
    """
    last = start + count - 1
    if count == 1 or time <= key_times[start]:
        return start, 0.0
    if time >= key_times[last]:
        return last, 0.0
    lo = start  # key_times[lo] <= time < key_times[hi]
    hi = last
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if key_times[mid] <= time:
            lo = mid
        else:
            hi = mid
    t0 = key_times[lo]
    u = wp.clamp((time - t0) / (key_times[lo + 1] - t0), 0.0, 1.0)
    return lo, u


@wp.func
def slerp4(a: wp.vec4, b_in: wp.vec4, u: float) -> wp.vec4:
    """Shortest-arc slerp of unit quaternions stored as ``vec4`` (nlerp when nearly parallel)."""
    b = b_in
    d = wp.dot(a, b)
    if d < 0.0:
        b = -b
        d = -d
    if d > 0.9995:
        return wp.normalize((1.0 - u) * a + u * b)
    theta = wp.acos(wp.min(d, 1.0))
    s = wp.sin(theta)
    return (wp.sin((1.0 - u) * theta) / s) * a + (wp.sin(u * theta) / s) * b


@wp.func
def sample_channel(
    mode: int,
    start: int,
    count: int,
    axis: wp.vec3,
    time: float,
    key_times: wp.array(dtype=wp.float32),
    key_values: wp.array(dtype=wp.vec4),
) -> wp.vec4:
    """Value of one channel at ``time`` (see the module docstring for the modes)."""
    if mode == CONSTANT:
        return key_values[start]
    if mode == AXIS_OSCILLATE:
        p = key_values[start]
        angle = p[0] + p[1] * wp.sin(p[2] * time + p[3])
        s = wp.sin(0.5 * angle)
        return wp.vec4(axis[0] * s, axis[1] * s, axis[2] * s, wp.cos(0.5 * angle))
    k, u = key_interval(key_times, start, count, time)
    a = key_values[k]
    b = key_values[wp.min(k + 1, start + count - 1)]
    if mode == SLERP:
        if u == 0.0:
            return a
        return slerp4(a, b, u)
    value = a + u * (b - a)
    if mode == AXIS_LINEAR:
        s = wp.sin(0.5 * value[0])
        return wp.vec4(axis[0] * s, axis[1] * s, axis[2] * s, wp.cos(0.5 * value[0]))
    return value


@wp.func
def trs_matrix(t: wp.vec4, q_in: wp.vec4, s: wp.vec4) -> wp.mat44:
    """``T · R · S`` with ``q`` normalized here (column vectors; ``q = (x, y, z, w)``)."""
    q = wp.normalize(q_in)
    x = q[0]
    y = q[1]
    z = q[2]
    w = q[3]
    return wp.mat44(
        (1.0 - 2.0 * (y * y + z * z)) * s[0],
        2.0 * (x * y - z * w) * s[1],
        2.0 * (x * z + y * w) * s[2],
        t[0],
        2.0 * (x * y + z * w) * s[0],
        (1.0 - 2.0 * (x * x + z * z)) * s[1],
        2.0 * (y * z - x * w) * s[2],
        t[1],
        2.0 * (x * z - y * w) * s[0],
        2.0 * (y * z + x * w) * s[1],
        (1.0 - 2.0 * (x * x + y * y)) * s[2],
        t[2],
        0.0,
        0.0,
        0.0,
        1.0,
    )


@wp.func
def quat_multiply4(a: wp.vec4, b: wp.vec4) -> wp.vec4:
    """Hamilton product ``a ⊗ b`` of quaternions stored as ``(x, y, z, w)``."""
    av = wp.vec3(a[0], a[1], a[2])
    bv = wp.vec3(b[0], b[1], b[2])
    v = a[3] * bv + b[3] * av + wp.cross(av, bv)
    return wp.vec4(v[0], v[1], v[2], a[3] * b[3] - wp.dot(av, bv))


@wp.kernel
def sample_joint_tracks_kernel(
    element_offset: int,
    clock_time: wp.array(dtype=wp.float32),
    channels: wp.array2d(dtype=wp.int32),
    joint_axis: wp.array(dtype=wp.vec3),
    joint_rest_rotation: wp.array(dtype=wp.vec4),
    key_times: wp.array(dtype=wp.float32),
    key_values: wp.array(dtype=wp.vec4),
    joint_local_out: wp.array(dtype=wp.mat44),
):
    """One thread per joint: its local transform ``T · R · S`` at the device-side time.

    Args:
        element_offset: First joint of this launch.
        clock_time: ``(1,)`` time value the tracks see (``t`` or seconds).
        channels: ``(J, 10)`` mode, start, count of translation, rotation, scale; relative flag.
        joint_axis: ``(J,)`` unit rotation axis of the ``AXIS_*`` modes.
        joint_rest_rotation: ``(J,)`` rest rotation applied first when the relative flag is set.
        key_times: ``(K,)`` key times of every channel, each range increasing.
        key_values: ``(K,)`` key values (quaternion or ``(x, y, z, ·)``).
        joint_local_out: ``(J,)`` local transforms.
    """
    j = element_offset + wp.tid()
    time = clock_time[0]
    axis = joint_axis[j]
    t = sample_channel(
        channels[j, 0], channels[j, 1], channels[j, 2], axis, time, key_times, key_values
    )
    r = sample_channel(
        channels[j, 3], channels[j, 4], channels[j, 5], axis, time, key_times, key_values
    )
    s = sample_channel(
        channels[j, 6], channels[j, 7], channels[j, 8], axis, time, key_times, key_values
    )
    r = wp.normalize(r)
    if channels[j, 9] != 0:
        r = quat_multiply4(joint_rest_rotation[j], r)
    joint_local_out[j] = trs_matrix(t, r, s)  # the scale exact, as the host samples it
