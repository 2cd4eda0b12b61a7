"""The one place warpskin launches per-element kernels.

Warp's CPU device runs a launch on a single thread, but the launch releases Python's GIL. For
per-element kernels (one thread per vertex or per face, each writing only its own outputs) the
element range can therefore be split over a small thread pool, in :data:`PIECES_PER_THREAD`
pieces per thread that the threads take in turn; every element is computed by the same code on
the same inputs, so the result is bit-identical to one launch.

Kernels launched through :func:`launch_elements` take ``element_offset: int`` as their first
parameter and compute element ``element_offset + wp.tid()``.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import threading
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor

import warp as wp

#: Below this many elements a CPU launch is not split (thread hand-off costs ~20 µs).
SPLIT_THRESHOLD = 16384

#: Pieces per thread of a split CPU launch, taken in turn by whichever thread is free: uneven
#: kernels (rays, rings of different sizes) and a core taken by another process then leave no
#: thread waiting on a slower one's fixed share.
PIECES_PER_THREAD = 4

_state = threading.local()
_pool: ThreadPoolExecutor | None = None
_pool_lock = threading.Lock()
_cpu_threads = int(os.environ.get("WARPSKIN_CPU_THREADS", "0")) or (os.cpu_count() or 1)
_cpu_threads = max(1, min(_cpu_threads, 64))
_loaded: set[tuple[int, str]] = set()


def cpu_thread_count() -> int:
    """Number of threads a CPU launch is split over (1 disables splitting)."""
    if getattr(_state, "single", 0):
        return 1
    return _cpu_threads


def set_cpu_thread_count(count: int) -> None:
    """Set how many threads a large CPU launch is split over.

    Args:
        count: Thread count, at least 1. Defaults to the machine's core count
            (or the ``WARPSKIN_CPU_THREADS`` environment variable).
    """
    global _cpu_threads, _pool
    if count < 1:
        raise ValueError(f"CPU thread count must be >= 1, got {count}")
    with _pool_lock:
        _cpu_threads = int(count)
        if _pool is not None:
            _pool.shutdown(wait=True)
            _pool = None


@contextlib.contextmanager
def single_threaded() -> Iterator[None]:
    """Within this block, launches from this thread are never split (e.g. during a capture)."""
    _state.single = getattr(_state, "single", 0) + 1
    try:
        yield
    finally:
        _state.single -= 1


def _cpu_capture_active() -> bool:
    """Whether a ``wp.ScopedCapture`` is recording (launches must then stay on this thread)."""
    try:
        from warp._src import context as warp_context  # private: no public query in Warp 1.19
    except ImportError:  # pragma: no cover - other Warp layouts
        return False
    return getattr(warp_context.runtime, "_apic_capture", None) is not None


@contextlib.contextmanager
def outside_capture(device: wp.context.Device) -> Iterator[None]:
    """Within this block, Warp work on ``device`` runs now, not into a capture in progress.

    For state a captured graph reads but must not reset at every replay (an error record
    initialized once): the capture is paused around the block and resumed after it.
    Outside a capture the block simply runs.
    """
    if not device.is_capturing:
        yield
        return
    from warp._src import context as warp_context  # private: no public pause in Warp 1.19

    graph = warp_context.capture_pause(device)
    try:
        yield
    finally:
        warp_context.capture_resume(graph, device)


def _get_pool() -> ThreadPoolExecutor:
    global _pool
    with _pool_lock:
        if _pool is None:
            _pool = ThreadPoolExecutor(max_workers=_cpu_threads, thread_name_prefix="warpskin")
        return _pool


def launch_elements(
    kernel: wp.Kernel,
    count: int,
    *,
    inputs: Sequence,
    outputs: Sequence = (),
    device: wp.context.Device | str | None = None,
) -> None:
    """Launch ``kernel`` over ``count`` independent elements.

    Args:
        kernel: A Warp kernel whose first parameter is ``element_offset: int``.
        count: Number of elements (threads) to run; 0 launches nothing.
        inputs: Kernel inputs after ``element_offset``.
        outputs: Kernel outputs (written only at the thread's own element).
        device: Warp device; defaults to Warp's current device.
    """
    if count <= 0:
        return
    device = wp.get_device(device)
    threads = cpu_thread_count() if device.is_cpu and not _cpu_capture_active() else 1
    key = (id(kernel), str(device))
    if threads <= 1 or count < SPLIT_THRESHOLD or key not in _loaded:
        # The first launch of a kernel on a device loads (and maybe compiles) its module: do it
        # on this thread so two workers never race to load the same module.
        wp.launch(kernel, dim=count, inputs=[0, *inputs], outputs=list(outputs), device=device)
        _loaded.add(key)
        return
    pieces = min(threads * PIECES_PER_THREAD, max(1, count // (SPLIT_THRESHOLD // 2)))
    bounds = [count * k // pieces for k in range(pieces + 1)]
    taken = itertools.count()  # next() on it is atomic under the GIL: each piece runs once

    def work() -> None:
        while (k := next(taken)) < pieces:
            start, stop = bounds[k], bounds[k + 1]
            wp.launch(kernel, dim=stop - start, inputs=[start, *inputs], outputs=list(outputs),
                      device=device)

    pool = _get_pool()
    futures = [pool.submit(work) for _ in range(min(threads, pieces) - 1)]
    work()
    for future in futures:
        future.result()
