"""Face and vertex normals, and displacements of points along normals or a direction.

Vertex normals take two passes: one thread per face writes its (weighted) normal into an
``(F,)`` scratch array, then one thread per vertex gathers its 1-star's entries (CSR), in CSR
order. Every thread writes only its own element and no floating-point atomics are used:
results are identical run after run, and whatever the split of a launch over threads.
"""

import warp as wp

#: Vertex-normal weightings (the ``weighting`` argument of the kernels).
WEIGHTING_UNIFORM = wp.constant(0)
WEIGHTING_AREA = wp.constant(1)
WEIGHTING_ANGLE = wp.constant(2)

#: Waveforms of :func:`displace_wave_kernel`, each of period 2π with values in [−1, 1].
WAVE_SIN = wp.constant(0)
WAVE_COS = wp.constant(1)
WAVE_SQUARE = wp.constant(2)
WAVE_TRIANGLE = wp.constant(3)
WAVE_SAWTOOTH = wp.constant(4)


@wp.func
def safe_normalize(v: wp.vec3) -> wp.vec3:
    """``v / |v|``, or the zero vector when ``|v|`` is 0 (never NaN)."""
    length = wp.length(v)
    if length > 0.0:
        return v / length
    return wp.vec3(0.0)


@wp.func
def corner_angle(p: wp.vec3, a: wp.vec3, b: wp.vec3) -> float:
    """Interior angle at corner ``p`` of triangle ``(p, a, b)`` in radians (0 if degenerate)."""
    u = a - p
    v = b - p
    return wp.atan2(wp.length(wp.cross(u, v)), wp.dot(u, v))


@wp.kernel
def compute_face_normals_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    faces: wp.array2d(dtype=wp.int32),
    normals_out: wp.array(dtype=wp.vec3),
):
    """One thread per face: unit normal of the counter-clockwise triangle (zero if degenerate)."""
    f = element_offset + wp.tid()
    pa = points[faces[f, 0]]
    pb = points[faces[f, 1]]
    pc = points[faces[f, 2]]
    normals_out[f] = safe_normalize(wp.cross(pb - pa, pc - pa))


@wp.kernel
def compute_face_area_normals_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    faces: wp.array2d(dtype=wp.int32),
    normals_out: wp.array(dtype=wp.vec3),
):
    """One thread per face: the un-normalized cross product ``(b − a) × (c − a)``.

    Its length is twice the face's area (square metres), so summing it over a vertex's star
    is area weighting without a square root per face.
    """
    f = element_offset + wp.tid()
    pa = points[faces[f, 0]]
    normals_out[f] = wp.cross(points[faces[f, 1]] - pa, points[faces[f, 2]] - pa)


@wp.kernel
def compute_face_angle_normals_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    faces: wp.array2d(dtype=wp.int32),
    normals_out: wp.array(dtype=wp.vec3),
    angles_out: wp.array(dtype=wp.vec3),
):
    """One thread per face: unit normal (zero if degenerate) and the three corner angles.

    ``angles_out[f][c]`` is the interior angle (radians) at corner ``faces[f, c]``.
    """
    f = element_offset + wp.tid()
    pa = points[faces[f, 0]]
    pb = points[faces[f, 1]]
    pc = points[faces[f, 2]]
    normals_out[f] = safe_normalize(wp.cross(pb - pa, pc - pa))
    angles_out[f] = wp.vec3(
        corner_angle(pa, pb, pc), corner_angle(pb, pc, pa), corner_angle(pc, pa, pb)
    )


@wp.kernel
def sum_vertex_normals_kernel(
    element_offset: int,
    face_normals: wp.array(dtype=wp.vec3),
    star_offsets: wp.array(dtype=wp.int32),
    star_faces: wp.array(dtype=wp.int32),
    normals_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: normalized sum of its 1-star's ``face_normals`` (0 if none).

    The faces are summed in CSR order, so the result does not depend on the thread split.
    """
    i = element_offset + wp.tid()
    total = wp.vec3(0.0)
    k = star_offsets[i]
    stop = star_offsets[i + 1]
    while k < stop:  # a while loop compiles to a tighter CPU loop than range()
        total += face_normals[star_faces[k]]
        k += 1
    normals_out[i] = safe_normalize(total)


@wp.kernel
def sum_vertex_angle_normals_kernel(
    element_offset: int,
    faces: wp.array2d(dtype=wp.int32),
    face_normals: wp.array(dtype=wp.vec3),
    face_angles: wp.array(dtype=wp.vec3),
    star_offsets: wp.array(dtype=wp.int32),
    star_faces: wp.array(dtype=wp.int32),
    normals_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: normalized sum of unit face normals times the corner angle."""
    i = element_offset + wp.tid()
    total = wp.vec3(0.0)
    k = star_offsets[i]
    stop = star_offsets[i + 1]
    while k < stop:
        f = star_faces[k]
        angles = face_angles[f]
        angle = angles[2]
        if faces[f, 0] == i:
            angle = angles[0]
        elif faces[f, 1] == i:
            angle = angles[1]
        total += angle * face_normals[f]
        k += 1
    normals_out[i] = safe_normalize(total)


@wp.kernel
def offset_points_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    normals: wp.array(dtype=wp.vec3),
    distance: float,
    points_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: ``y = x + distance · n``."""
    i = element_offset + wp.tid()
    points_out[i] = points[i] + distance * normals[i]


@wp.func
def waveform_value(waveform: int, angle: float) -> float:
    """Periodic function of period 2π with values in [−1, 1]; ``angle`` in radians."""
    if waveform == WAVE_SIN:
        return wp.sin(angle)
    if waveform == WAVE_COS:
        return wp.cos(angle)
    cycles = angle / (2.0 * wp.pi)
    phase = cycles - wp.floor(cycles)  # in [0, 1)
    if waveform == WAVE_SQUARE:
        # +1 on the first half period (where sin > 0), −1 on the second
        if phase < 0.5:
            return 1.0
        return -1.0
    if waveform == WAVE_TRIANGLE:
        # 0 at phase 0, 1 at 1/4, 0 at 1/2, −1 at 3/4 (in phase with sin)
        shifted = phase + 0.25
        shifted = shifted - wp.floor(shifted)
        return 1.0 - 4.0 * wp.abs(shifted - 0.5)
    # sawtooth: rises from −1 to 1 over one period, 0 at phase 0
    shifted = phase + 0.5
    shifted = shifted - wp.floor(shifted)
    return 2.0 * shifted - 1.0


@wp.kernel
def displace_wave_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    rest_points: wp.array(dtype=wp.vec3),
    normals: wp.array(dtype=wp.vec3),
    vertex_weights: wp.array(dtype=wp.float32),
    direction: wp.vec3,
    along_normal: int,
    travel_direction: wp.vec3,
    wavenumber: float,
    amplitude: float,
    angle: float,
    waveform: int,
    points_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: ``y = x + w·A·f(angle + k·dot(x_rest, travel))·d``.

    ``d`` is ``normals[i]`` when ``along_normal`` is 1, else ``direction``; ``w`` the vertex's
    weight (0 leaves it in place).
    """
    i = element_offset + wp.tid()
    w = vertex_weights[i]
    x = points[i]
    if w == 0.0:
        points_out[i] = x
        return
    d = direction
    if along_normal != 0:
        d = normals[i]
    theta = angle + wavenumber * wp.dot(rest_points[i], travel_direction)
    points_out[i] = x + (w * amplitude * waveform_value(waveform, theta)) * d
