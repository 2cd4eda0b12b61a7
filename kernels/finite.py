"""Finiteness checks of per-frame results (a cheap reduction before anything is written).

Each thread scans one run of consecutive points and writes the index of the first point with a
NaN or infinite coordinate in its run, or ``-1``: the host then reads one int per run (a few
hundred to a few ten thousand), not three floats per point. Integer writes only, one per
thread, no atomics: the result does not depend on scheduling, nor on how a CPU launch is split.
"""

import warp as wp


@wp.kernel
def find_non_finite_points_kernel(
    element_offset: int,
    points: wp.array(dtype=wp.vec3),
    run: int,
    first_out: wp.array(dtype=wp.int32),
):
    """``first_out[b]``: first ``i`` in ``[b·run, (b+1)·run)`` with a non-finite point, or −1."""
    block = element_offset + wp.tid()
    start = block * run
    end = wp.min(start + run, points.shape[0])
    bad = int(0)  # noqa: UP018 - a mutable Warp int, not a constant
    i = start
    while i < end:  # a while loop with an early exit: the tightest CPU loop
        z = points[i] * 0.0  # 0 for a finite coordinate, NaN for NaN or ±inf
        if not (z[0] == 0.0 and z[1] == 0.0 and z[2] == 0.0):
            bad = 1
            break
        i += 1
    first_out[block] = wp.where(bad == 1, i, -1)
