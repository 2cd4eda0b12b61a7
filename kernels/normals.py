"""Face and vertex normals, and displacements of points along normals or a direction.

Vertex normals gather over each vertex's 1-star, stored once per mesh as *fans*
(:func:`build_vertex_fans_kernel`): the corners around the vertex in counter-clockwise order,
so each neighbour's position is read once and each face's normal is the cross product of two
edges at the vertex. Every thread writes only its own vertex and no floating-point atomics
are used: results are identical run after run, and whatever the split of a launch over
threads.
"""

import warp as wp

from .indexing import NON_NEGATIVE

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


@wp.func
def star_corner_pair(faces: wp.array2d(dtype=wp.int32), face: int, vertex: int) -> wp.vec2i:
    """The two other corners ``(j, k)`` of ``face`` after ``vertex``, counter-clockwise."""
    a = faces[face, 0]
    b = faces[face, 1]
    c = faces[face, 2]
    if a == vertex:
        return wp.vec2i(b, c)
    if b == vertex:
        return wp.vec2i(c, a)
    return wp.vec2i(a, b)


@wp.func
def fill_fan_pairs(
    faces: wp.array2d(dtype=wp.int32),
    star_faces: wp.array(dtype=wp.int32),
    start: int,
    stop: int,
    i: int,
    pairs_out: wp.array(dtype=wp.vec3i),
):
    """Write ``(j, k, led)`` for the star entries ``start .. stop`` of vertex ``i``.

    ``(j, k)`` are the face's corners after ``i`` (counter-clockwise); ``led`` is 1 when
    another face of the star leads into this one (its ``k`` is this ``j``).
    """
    # while loops: they compile to tighter CPU loops than range() with a break
    e = start
    while e < stop:
        pair = star_corner_pair(faces, star_faces[e] & NON_NEGATIVE, i)
        pairs_out[e] = wp.vec3i(pair[0], pair[1], 0)
        e += 1
    e = start
    while e < stop:  # flag the faces another face of the star leads into (k' = j)
        j = pairs_out[e][0]
        e2 = start
        while e2 < stop:
            if pairs_out[e2][1] == j and e2 != e:
                pairs_out[e] = wp.vec3i(j, pairs_out[e][1], 1)
                e2 = stop
            e2 += 1
        e += 1


@wp.func
def next_fan_face(pairs: wp.array(dtype=wp.vec3i), start: int, stop: int, last: int) -> wp.vec2i:
    """The next face of the fan walk: ``(entry, 1 if it starts a new fan)``.

    An unused face starting at corner ``last`` continues the fan; otherwise a fan starts,
    preferably at a face no other face leads into (an open fan's end), else at the first
    unused face. Used faces have ``j = −1``.
    """
    if last >= 0:
        e = start
        while e < stop:
            if pairs[e][0] == last:
                return wp.vec2i(e, 0)
            e += 1
    chosen = wp.int32(-1)
    e = start
    while e < stop:
        entry = pairs[e]
        if entry[0] >= 0:
            if chosen < 0:
                chosen = e
            if entry[2] == 0:
                chosen = e
                e = stop
        e += 1
    return wp.vec2i(chosen, 1)


@wp.kernel
def build_vertex_fans_kernel(
    element_offset: int,
    faces: wp.array2d(dtype=wp.int32),
    star_offsets: wp.array(dtype=wp.int32),
    star_faces: wp.array(dtype=wp.int32),
    pairs_out: wp.array(dtype=wp.vec3i),
    fan_lengths_out: wp.array(dtype=wp.int32),
    fan_scratch_out: wp.array(dtype=wp.int32),
):
    """One thread per vertex i: its 1-star as fans, each face ``(i, j, k)`` once.

    The encoding is a sequence of corners: ``−(j + 1)`` starts a fan at corner ``j``, a
    non-negative ``k`` closes the face ``(i, previous corner, k)`` and becomes the previous
    corner. Faces are chained so that each one starts where the last ended (one start per
    fan of a manifold vertex: a closed fan of ``n`` faces takes ``n + 1`` entries); any
    order would be correct, chaining only saves entries.

    The vertex's ``(j, k)`` corner pairs are first copied into ``pairs_out`` (its own star
    range), so the chaining searches read one contiguous ``vec2i`` per face instead of the
    face's three indices; a placed face's pair becomes ``(−1, −1)``, which no search matches.
    The encoding (at most ``2n`` entries for ``n`` faces) is written at
    ``fan_scratch_out[2 · star_offsets[i]]`` and its length at ``fan_lengths_out[i]``;
    :func:`compact_vertex_fans_kernel` then packs the rows.
    """
    i = element_offset + wp.tid()
    start = star_offsets[i] & NON_NEGATIVE
    stop = star_offsets[i + 1] & NON_NEGATIVE
    fill_fan_pairs(faces, star_faces, start, stop, i, pairs_out)
    base = 2 * start
    length = wp.int32(0)
    last = wp.int32(-1)
    placed = start
    while placed < stop:
        choice = next_fan_face(pairs_out, start, stop, last)
        chosen = choice[0]
        if choice[1] != 0:
            fan_scratch_out[base + length] = -(pairs_out[chosen][0] + 1)
            length += 1
        k = pairs_out[chosen][1]
        fan_scratch_out[base + length] = k
        length += 1
        pairs_out[chosen] = wp.vec3i(-1, -1, 1)
        last = k
        placed += 1
    fan_lengths_out[i] = length


@wp.kernel
def compact_vertex_fans_kernel(
    element_offset: int,
    star_offsets: wp.array(dtype=wp.int32),
    fan_scratch: wp.array(dtype=wp.int32),
    fan_offsets: wp.array(dtype=wp.int32),
    fan_corners_out: wp.array(dtype=wp.int32),
):
    """One thread per vertex: copy its fan row from the scratch (at ``2 · star_offsets[i]``)."""
    i = element_offset + wp.tid()
    src = 2 * (star_offsets[i] & NON_NEGATIVE)
    dst = fan_offsets[i] & NON_NEGATIVE
    count = fan_offsets[i + 1] - dst
    for m in range(count):
        fan_corners_out[dst + m] = fan_scratch[src + m]


@wp.func
def fan_face_normal(u: wp.vec3, v: wp.vec3, weighting: int) -> wp.vec3:
    """Weighted normal of the face spanned by edges ``u``, ``v`` at a vertex (in that order).

    ``"area"``: ``u × v`` (twice the area); ``"uniform"``: its unit vector; ``"angle"``: the
    unit vector times the angle between ``u`` and ``v`` (radians). Zero if degenerate.
    """
    cross = wp.cross(u, v)
    if weighting == WEIGHTING_AREA:
        return cross
    length = wp.length(cross)
    if length > 0.0:
        if weighting == WEIGHTING_UNIFORM:
            return cross / length
        return (wp.atan2(length, wp.dot(u, v)) / length) * cross
    return wp.vec3(0.0)


@wp.kernel
def compute_vertex_normals_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    fan_offsets: wp.array(dtype=wp.int32),
    fan_corners: wp.array(dtype=wp.int32),
    weighting: int,
    normals_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: normalized weighted sum of its 1-star face normals (0 if none).

    Walks the vertex's fans (:func:`build_vertex_fans_kernel`): each corner point is read
    once, each face's normal is ``(p_j − p_i) × (p_k − p_i)`` for its corners after ``i``.
    The faces are summed in fan order, so the result does not depend on the thread split.
    """
    i = element_offset + wp.tid()
    p = points[i]
    total = wp.vec3(0.0)
    previous = wp.vec3(0.0)
    m = fan_offsets[i]
    stop = fan_offsets[i + 1]
    while m < stop:  # a while loop compiles to a tighter CPU loop than range()
        corner = fan_corners[m]
        if corner < 0:
            previous = points[-corner - 1] - p
        else:
            edge = points[corner] - p
            total += fan_face_normal(previous, edge, weighting)
            previous = edge
        m += 1
    normals_out[i] = safe_normalize(total)


@wp.kernel
def compute_vertex_normals_one_shot_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    faces: wp.array2d(dtype=wp.int32),
    star_offsets: wp.array(dtype=wp.int32),
    star_faces: wp.array(dtype=wp.int32),
    weighting: int,
    pairs_out: wp.array(dtype=wp.vec3i),
    normals_out: wp.array(dtype=wp.vec3),
):
    """One thread per vertex: its fans walked as they are chained, summed on the fly.

    The chaining of :func:`build_vertex_fans_kernel` and the sum of
    :func:`compute_vertex_normals_kernel` in one pass, without writing the encoding: the
    same faces in the same order with the same arithmetic, so the result is bit-identical
    to building the fans and walking them. ``pairs_out`` is scratch over the star entries.
    """
    i = element_offset + wp.tid()
    start = star_offsets[i] & NON_NEGATIVE
    stop = star_offsets[i + 1] & NON_NEGATIVE
    fill_fan_pairs(faces, star_faces, start, stop, i, pairs_out)
    p = points[i]
    total = wp.vec3(0.0)
    previous = wp.vec3(0.0)
    last = wp.int32(-1)
    placed = start
    while placed < stop:
        choice = next_fan_face(pairs_out, start, stop, last)
        chosen = choice[0]
        if choice[1] != 0:
            previous = points[pairs_out[chosen][0] & NON_NEGATIVE] - p
        k = pairs_out[chosen][1]
        edge = points[k & NON_NEGATIVE] - p
        total += fan_face_normal(previous, edge, weighting)
        previous = edge
        pairs_out[chosen] = wp.vec3i(-1, -1, 1)
        last = k
        placed += 1
    normals_out[i] = safe_normalize(total)


@wp.func
def outgoing_target(pair: wp.vec3i, vertex: int) -> int:
    """Where the face's edge out of ``vertex`` runs, from its corners ``pair`` after it.

    ``pair[0]`` (the next corner), unless the face repeats ``vertex`` there (then ``pair[1]``);
    −1 for a face whose three corners are ``vertex``.
    """
    t = pair[0]
    if t == vertex:
        t = pair[1]
        if t == vertex:
            t = -1
    return t


@wp.func
def count_repeated_targets(pairs: wp.array(dtype=wp.vec3i), start: int, stop: int,
                           vertex: int) -> int:
    """Distinct targets ``t`` that more than one star face runs an edge ``vertex → t`` to.

    An entry counts when exactly one earlier entry has its target (its second occurrence), so
    a target run by three faces counts once, as in :func:`check_vertex_orientation_kernel`.
    """
    repeated = wp.int32(0)
    e = start + 1
    while e < stop:
        t = outgoing_target(pairs[e], vertex)
        if t >= 0:
            earlier = wp.int32(0)
            e2 = start
            while e2 < e:
                if outgoing_target(pairs[e2], vertex) == t:
                    earlier += 1
                    if earlier > 1:
                        e2 = e
                e2 += 1
            if earlier == 1:
                repeated += 1
        e += 1
    return repeated


@wp.func
def fill_fan_pairs_counting_repeats(
    faces: wp.array2d(dtype=wp.int32),
    star_faces: wp.array(dtype=wp.int32),
    start: int,
    stop: int,
    i: int,
    pairs_out: wp.array(dtype=wp.vec3i),
) -> int:
    """:func:`fill_fan_pairs`, returning :func:`count_repeated_targets` of the star too.

    Without a face that repeats ``i`` every outgoing edge runs to the face's ``j``: the
    repeats are counted in the pass that flags the lead-ins (each entry against the entries
    before it); a star with such a face is counted by :func:`count_repeated_targets`.
    """
    degenerate = wp.int32(0)
    e = start
    while e < stop:
        pair = star_corner_pair(faces, star_faces[e] & NON_NEGATIVE, i)
        pairs_out[e] = wp.vec3i(pair[0], pair[1], 0)
        if pair[0] == i or pair[1] == i:
            degenerate = 1
        e += 1
    repeated = wp.int32(0)
    e = start
    while e < stop:
        j = pairs_out[e][0]
        led = wp.int32(0)
        earlier = wp.int32(0)
        e2 = start
        while e2 < e:  # entries before e: lead-ins and repeats of j
            before = pairs_out[e2]
            if before[1] == j:
                led = 1
            if before[0] == j:
                earlier += 1
            e2 += 1
        if earlier == 1:
            repeated += 1
        e2 = e + 1
        while e2 < stop and led == 0:  # entries after e: lead-ins only
            if pairs_out[e2][1] == j:
                led = 1
            e2 += 1
        if led != 0:
            pairs_out[e] = wp.vec3i(j, pairs_out[e][1], 1)
        e += 1
    if degenerate != 0:
        repeated = count_repeated_targets(pairs_out, start, stop, i)
    return repeated


@wp.func
def star_normals_cancel(
    points: wp.array(dtype=wp.vec3d),
    faces: wp.array2d(dtype=wp.int32),
    star_faces: wp.array(dtype=wp.int32),
    start: int,
    stop: int,
    i: int,
    cancel_tolerance: wp.float64,
) -> int:
    """Whether vertex i's float64 face cross products cancel (1) or not (0).

    The test of :func:`check_vertex_orientation_kernel`, with the same faces, order and
    arithmetic.
    """
    p = points[i]
    total = wp.vec3d()
    length = wp.float64(0.0)
    e = start
    while e < stop:
        pair = star_corner_pair(faces, star_faces[e] & NON_NEGATIVE, i)
        cross = wp.cross(points[pair[0] & NON_NEGATIVE] - p, points[pair[1] & NON_NEGATIVE] - p)
        total += cross
        length += wp.length(cross)
        e += 1
    if length > wp.float64(0.0) and wp.length(total) <= cancel_tolerance * length:
        return 1
    return 0


@wp.kernel
def compute_vertex_normals_oriented_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3d),
    faces: wp.array2d(dtype=wp.int32),
    star_offsets: wp.array(dtype=wp.int32),
    star_faces: wp.array(dtype=wp.int32),
    weighting: int,
    cancel_tolerance: wp.float64,
    pairs_out: wp.array(dtype=wp.vec3i),
    normals_out: wp.array(dtype=wp.vec3),
    orientation_out: wp.array(dtype=wp.int32),
):
    """One thread per vertex: the one-shot normal and the orientation counts in one pass.

    :func:`compute_vertex_normals_one_shot_kernel` and the counts of
    :func:`check_vertex_orientation_kernel`, reading the host mesh's float64 ``points``. The
    normal is computed from their float32 roundings (``wp.vec3(p)``, the same values as a
    float32 copy) with the same faces, order and arithmetic as
    :func:`compute_vertex_normals_one_shot_kernel`: bit-identical. ``orientation_out[i]`` is
    ``2 · repeated + cancelled``: the distinct repeated outgoing edges of vertex i
    (:func:`fill_fan_pairs_counting_repeats`) and 1 when its face normals cancel
    (:func:`star_normals_cancel`). The walk sums the float64 face cross products and the
    L1 norms ``|c|₁ ≥ |c|₂`` of each: ``|Σ c| > tolerance · Σ |c|₁`` proves the normals do
    not cancel without a square root per face; only other vertices (near-cancelling or
    degenerate ones) take the exact test. ``pairs_out`` is scratch over the star entries.
    """
    i = element_offset + wp.tid()
    start = star_offsets[i] & NON_NEGATIVE
    stop = star_offsets[i + 1] & NON_NEGATIVE
    repeated = fill_fan_pairs_counting_repeats(faces, star_faces, start, stop, i, pairs_out)
    p64 = points[i]
    p = wp.vec3(p64)
    total = wp.vec3(0.0)
    previous = wp.vec3(0.0)
    total64 = wp.vec3d()
    previous64 = wp.vec3d()
    bound64 = wp.float64(0.0)
    last = wp.int32(-1)
    placed = start
    while placed < stop:
        choice = next_fan_face(pairs_out, start, stop, last)
        chosen = choice[0] & NON_NEGATIVE
        if choice[1] != 0:
            q = points[pairs_out[chosen][0] & NON_NEGATIVE]
            previous = wp.vec3(q) - p
            previous64 = q - p64
        k = pairs_out[chosen][1]
        q = points[k & NON_NEGATIVE]
        edge = wp.vec3(q) - p
        edge64 = q - p64
        total += fan_face_normal(previous, edge, weighting)
        cross64 = wp.cross(previous64, edge64)
        total64 += cross64
        bound64 += wp.abs(cross64[0]) + wp.abs(cross64[1]) + wp.abs(cross64[2])
        previous = edge
        previous64 = edge64
        pairs_out[chosen] = wp.vec3i(-1, -1, 1)
        last = k
        placed += 1
    normals_out[i] = safe_normalize(total)
    cancelled = wp.int32(0)
    limit = cancel_tolerance * bound64
    if bound64 > wp.float64(0.0) and wp.dot(total64, total64) <= limit * limit:
        cancelled = star_normals_cancel(points, faces, star_faces, start, stop, i,
                                        cancel_tolerance)
    orientation_out[i] = 2 * repeated + cancelled


@wp.kernel
def check_vertex_orientation_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3d),
    faces: wp.array2d(dtype=wp.int32),
    star_offsets: wp.array(dtype=wp.int32),
    star_faces: wp.array(dtype=wp.int32),
    cancel_tolerance: wp.float64,
    targets_out: wp.array(dtype=wp.int32),
    repeated_out: wp.array(dtype=wp.int32),
    cancelled_out: wp.array(dtype=wp.int32),
):
    """One thread per vertex i: its repeated outgoing edges and whether its normals cancel.

    Each face has at most one edge ``i → t`` with ``t ≠ i`` (a face with ``i`` twice has one:
    ``i → x``); ``repeated_out[i]`` counts the distinct ``t`` run by more than one face of
    the star (inconsistent winding), so the sum over vertices is the number of misoriented
    directed edges. ``cancelled_out[i]`` is 1 when the float64 sum of the star's face cross
    products ``(p_j − p_i) × (p_k − p_i)`` (``j, k`` the corners after ``i``) has length at
    most ``cancel_tolerance`` times the sum of their lengths (and that sum is > 0). Faces are
    summed in star (face index) order.
    ``targets_out`` is scratch over the star entries.
    """
    i = element_offset + wp.tid()
    start = star_offsets[i] & NON_NEGATIVE
    stop = star_offsets[i + 1] & NON_NEGATIVE
    p = points[i]
    total = wp.vec3d()
    length = wp.float64(0.0)
    e = start
    while e < stop:
        f = star_faces[e] & NON_NEGATIVE
        pair = star_corner_pair(faces, f, i)
        targets_out[e] = outgoing_target(wp.vec3i(pair[0], pair[1], 0), i)
        cross = wp.cross(points[pair[0] & NON_NEGATIVE] - p, points[pair[1] & NON_NEGATIVE] - p)
        total += cross
        length += wp.length(cross)
        e += 1
    repeated = wp.int32(0)
    e = start
    while e < stop:
        t = targets_out[e]
        if t >= 0:
            first = wp.int32(1)
            e2 = start
            while e2 < e:
                if targets_out[e2] == t:
                    first = 0
                    e2 = e
                e2 += 1
            if first != 0:
                e2 = e + 1
                while e2 < stop:
                    if targets_out[e2] == t:
                        repeated += 1
                        e2 = stop
                    e2 += 1
        e += 1
    repeated_out[i] = repeated
    cancelled = wp.int32(0)
    if length > wp.float64(0.0) and wp.length(total) <= cancel_tolerance * length:
        cancelled = 1
    cancelled_out[i] = cancelled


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
    """One thread per vertex: ``y = x + w·A·f(angle − k·dot(x_rest, travel))·d``.

    The phase ``θ = ωτ + φ − k·(x·u)`` (``angle = ωτ + φ``) travels towards ``+u`` for
    ``k > 0``. ``d`` is ``normals[i]`` when ``along_normal`` is 1, else ``direction``; ``w``
    the vertex's weight (0 leaves it in place).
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
    theta = angle - wavenumber * wp.dot(rest_points[i], travel_direction)
    points_out[i] = x + (w * amplitude * waveform_value(waveform, theta)) * d
