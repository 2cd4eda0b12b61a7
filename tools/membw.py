"""Measure this machine's memory bandwidth: the floor every memory-bound op is compared with.

The figure is a large array copy counted as read + write (a copy of ``n`` bytes moves ``2n``
bytes), the convention of STREAM's "copy". On the CPU the copy runs on 1 thread and on
``threads`` threads at once (numpy's ``copyto`` releases the GIL, so Python threads each copying
a slice run in parallel); on CUDA it is a device-to-device ``wp.copy``.

Usage::

    python tools/membw.py [--mib 256] [--repeat 7] [--threads 2] [--device cpu|cuda:0]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

__all__ = ["cpu_copy_bandwidth", "cuda_copy_bandwidth"]


def cpu_copy_bandwidth(
    *, mib: int = 256, repeat: int = 7, threads: int = 1
) -> float:
    """Median CPU copy bandwidth in GB/s (1e9 bytes/s), counting read + write.

    Args:
        mib: Size of the copied buffer in MiB (well above the last-level cache).
        repeat: Number of timed copies after one warm-up copy (the median is returned).
        threads: Number of threads copying disjoint slices at once.

    Returns:
        Bandwidth in GB/s, ``2 * bytes / seconds / 1e9``.
    """
    n = mib * (1 << 20) // 8
    src = np.ones(n, dtype=np.float64)
    dst = np.empty_like(src)
    bounds = [n * k // threads for k in range(threads + 1)]
    pool = ThreadPoolExecutor(max_workers=threads) if threads > 1 else None

    def part(k: int) -> None:
        np.copyto(dst[bounds[k] : bounds[k + 1]], src[bounds[k] : bounds[k + 1]])

    def copy() -> None:
        if pool is None:
            np.copyto(dst, src)
            return
        futures = [pool.submit(part, k) for k in range(1, threads)]
        part(0)
        for future in futures:
            future.result()

    try:
        copy()  # warm-up: faults the pages of dst in
        times = []
        for _ in range(max(1, repeat)):
            start = time.perf_counter()
            copy()
            times.append(time.perf_counter() - start)
    finally:
        if pool is not None:
            pool.shutdown()
    return 2.0 * src.nbytes / statistics.median(times) / 1e9


def cuda_copy_bandwidth(device: str = "cuda:0", *, mib: int = 1024, repeat: int = 20) -> float:
    """Median device-to-device ``wp.copy`` bandwidth in GB/s, counting read + write.

    Args:
        device: A CUDA Warp device.
        mib: Size of the copied buffer in MiB.
        repeat: Number of timed copies after a warm-up (the median is returned).

    Returns:
        Bandwidth in GB/s, ``2 * bytes / seconds / 1e9`` (CUDA events time each copy).
    """
    import warp as wp

    n = mib * (1 << 20) // 4
    times = []
    with wp.ScopedDevice(device):  # events are recorded on the current device's stream
        src = wp.ones(n, dtype=wp.float32)
        dst = wp.empty(n, dtype=wp.float32)
        wp.copy(dst, src)
        wp.synchronize_device()
        start = wp.Event(enable_timing=True)
        stop = wp.Event(enable_timing=True)
        for _ in range(max(1, repeat)):
            wp.record_event(start)
            wp.copy(dst, src)
            wp.record_event(stop)
            times.append(wp.get_event_elapsed_time(start, stop) / 1e3)  # synchronizes
    return 2.0 * n * 4 / statistics.median(times) / 1e9


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--mib", type=int, default=None, help="buffer size in MiB")
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    if args.device.startswith("cuda"):
        gbs = cuda_copy_bandwidth(args.device, mib=args.mib or 1024, repeat=args.repeat)
        print(f"{args.device}: device-to-device wp.copy {gbs:.0f} GB/s (read + write)")
        return 0
    mib = args.mib or 256
    one = cpu_copy_bandwidth(mib=mib, repeat=args.repeat, threads=1)
    print(f"cpu: numpy copy, 1 thread: {one:.1f} GB/s (read + write)")
    if args.threads > 1:
        many = cpu_copy_bandwidth(mib=mib, repeat=args.repeat, threads=args.threads)
        print(f"cpu: numpy copy, {args.threads} threads: {many:.1f} GB/s (read + write)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
