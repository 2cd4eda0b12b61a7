"""Finiteness checks of per-frame results (a cheap reduction before anything is written).

Each thread scans one run of consecutive points and writes the index of the first point with a
NaN or infinite coordinate in its run, or ``-1``: the host then reads one int per run (a few
hundred), not one per point. Integer writes only, one per thread, no atomics: the result does
not depend on scheduling.
"""

import warp as wp


@wp.kernel
def find_non_finite_points_kernel(
    points: wp.array(dtype=wp.vec3),
    run: int,
    first_out: wp.array(dtype=wp.int32),
):
    """``first_out[b]``: first ``i`` in ``[b·run, (b+1)·run)`` with a non-finite point, or −1."""
    block = wp.tid()
    start = block * run
    end = wp.min(start + run, points.shape[0])
    found = int(-1)  # noqa: UP018 - a mutable Warp int, not a constant
    for i in range(start, end):
        if found < 0:
            p = points[i]
            if not (wp.isfinite(p[0]) and wp.isfinite(p[1]) and wp.isfinite(p[2])):
                found = i
    first_out[block] = found
