"""What runs on the Dask workers: set up Warp, plan a job, bake a chunk with the usual writers.

Workers keep the last scenes they built (and their finalized models) so that the chunks of one
job that land on the same worker bind the mesh once.
"""

from __future__ import annotations

import os
import re
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from distributed import WorkerPlugin

from ..atomic import TEMPORARY_PART
from ..errors import WarpskinError
from .jobs import Chunk, Job

__all__ = ["START_TOPIC", "ChunkResult", "JobPlan", "WarpSetup", "bake_chunk", "plan_job"]

#: Dask event topic a worker logs to when it starts baking a chunk (``{"run", "key"}``): the
#: client counts the starts of each task, so a chunk started again after its worker died is
#: known as retried (a task merely queued on that worker is not).
START_TOPIC = "warpskin-chunk-start"

class WarpSetup(WorkerPlugin):
    """Dask worker plugin: Warp's kernel cache, quiet log level, CPU device, CPU threads.

    Args:
        cache_path: Warp kernel cache folder shared by the workers (None: Warp's default or
            ``WARP_CACHE_PATH``).
        cpu_threads: Threads a large CPU launch is split over in each worker (None: keep).
    """

    name = "warpskin-warp-setup"

    def __init__(self, cache_path: str | None = None, cpu_threads: int | None = None):
        self.cache_path = cache_path
        self.cpu_threads = cpu_threads

    def setup(self, worker=None) -> None:
        _closing.clear()  # registered again (the plugin replaced): not closing
        if self.cache_path:
            os.environ["WARP_CACHE_PATH"] = self.cache_path
        import warp as wp

        if self.cache_path:
            wp.config.kernel_cache_dir = self.cache_path
        wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
        wp.config.quiet = True
        from ..devices import init_warp_quietly

        init_warp_quietly()
        wp.set_device("cpu")
        import warnings

        from ..report import show_warning

        warnings.showwarning = show_warning  # "warpskin: warning: ..." as the CLI prints them
        if self.cpu_threads:
            from ..launch import set_cpu_thread_count

            set_cpu_thread_count(self.cpu_threads)

    def teardown(self, worker=None) -> None:
        """The worker is closing: stop the chunk being baked, delete its temporary files.

        The bake stops at its next frame (the batch ended or was killed). Dask kills a worker
        whose task outlasts its shutdown grace: no cleanup could run then.
        """
        _closing.set()
        for path in list(_writing):
            remove_temporaries_of(path)


@dataclass(frozen=True)
class JobPlan:
    """What a worker learned by building a job's scene.

    Attributes:
        frame_count: Timeline length.
        fps: Frames per second.
        first: First frame to bake.
        last: Last frame to bake (inclusive).
        format: The format the job bakes.
        vertices: Vertices over all objects.
        bytes_per_frame: Estimated bytes of one frame in a chunk file (.usdc).
        scene_name: The scene's name (the stage's default prim).
        chunkable: False for scenes baked only whole (the job is then one chunk); every
            scene kind bakes frame ranges now, crowds included.
    """

    frame_count: int
    fps: float
    first: int
    last: int
    format: str
    vertices: int
    bytes_per_frame: int
    scene_name: str
    chunkable: bool = True


@dataclass(frozen=True)
class ChunkResult:
    """A baked chunk: its file and where and how fast it was made."""

    path: str
    frames: int
    seconds: float
    setup_seconds: float
    worker_pid: int
    notes: tuple[str, ...] = ()


#: Job hash -> (scene, {device name: model of that scene}); a model always belongs to the
#: scene object it is cached with (the writers read the scene's bound deformers).
_cache: OrderedDict[str, tuple[Any, dict[str, Any]]] = OrderedDict()
_KEEP = 2
#: A cached scene's bound deformers hold per-frame buffers: one chunk at a time per worker
#: process, even when a worker runs several threads.
_lock = threading.Lock()
#: Chunk files being baked in this worker process, and whether the worker is closing.
_writing: set[Path] = set()
_closing = threading.Event()


def remove_temporaries_of(path: Path) -> list[Path]:
    """Delete the temporary files of :class:`~warpskin.atomic.atomic_write_path` for ``path``.

    Those are ``.<stem>.<8 random characters><suffix>`` beside it; returns what was deleted.
    """
    pattern = re.compile(rf"\.{re.escape(path.stem)}\.{TEMPORARY_PART}{re.escape(path.suffix)}")
    removed = []
    if path.parent.is_dir():
        for candidate in path.parent.iterdir():
            if pattern.fullmatch(candidate.name):
                candidate.unlink(missing_ok=True)
                removed.append(candidate)
    return removed


def _stop_when_closing(done: int, total: int) -> None:
    """A bake's progress callback: end the bake (its temporary file removed) once closing."""
    if _closing.is_set():
        raise WarpskinError("the worker is closing")


def build_job_scene(job: Job):
    """The job's :class:`~warpskin.scene.Scene` (its timeline set from the job).

    Raises:
        WarpskinError: If the scene or rig cannot be built as the job asks.
    """
    from ..scenes import load_scene, scene_options
    from ..timeline import Timeline

    if job.kind == "rig":
        from ..importers import load_character

        character = load_character(job.scene)
        if character.springs:  # as `warpskin bake`: the file's springs, simulated from frame 0
            from ..dynamics import simulate_clip

            character = simulate_clip(character, job.clip, fps=job.fps, frames=job.frames)
        return character.scene(
            job.clip, fps=job.fps, frames=job.frames, method=job.method,  # None: the file's
            weights=job.weights,
        )
    options = dict(job.options)
    if job.method is not None:
        if "method" not in scene_options(job.scene):
            raise WarpskinError(f"scene {job.scene!r} has no skinning method option; drop method")
        options["method"] = job.method
    scene = load_scene(job.scene, **options)
    if job.frames is not None or job.fps is not None:
        scene.timeline = Timeline(
            job.frames if job.frames is not None else scene.timeline.frame_count,
            job.fps if job.fps is not None else scene.timeline.fps,
        )
    return scene


def _cached(job: Job, key: str) -> tuple[Any, dict[str, Any]]:
    """The worker's ``(scene, models)`` of a job, building the scene on first use."""
    entry = _cache.get(key)
    if entry is None:
        entry = (build_job_scene(job), {})
        _cache[key] = entry
        while len(_cache) > _KEEP:
            _cache.popitem(last=False)
    _cache.move_to_end(key)
    return entry


def plan_job(job: Job, key: str) -> JobPlan:
    """Build ``job``'s scene on a worker and report its size and frames.

    Args:
        job: The job.
        key: The job's input hash (the worker's scene cache key).

    Raises:
        WarpskinError: If the scene cannot be built, or the job's range is outside its timeline.
    """
    from ..usd.bake import choose_format, estimate_frame_bytes

    with _lock:
        scene, _ = _cached(job, key)
    count = scene.timeline.frame_count
    last = job.last if job.last is not None else count - 1
    if not job.first <= last < count:
        raise WarpskinError(
            f"range [{job.first}, {last}] is outside the timeline's frames 0..{count - 1}")
    fmt = choose_format(scene, job.format)  # crowds too: chunked like any take
    frame_bytes = estimate_frame_bytes(scene, fmt, ".usdc")
    return JobPlan(
        frame_count=count,
        fps=float(scene.timeline.fps),
        first=job.first,
        last=last,
        format=fmt,
        vertices=scene.vertex_count,
        bytes_per_frame=frame_bytes,
        scene_name=scene.name,
    )


def _log_start(run_id: str) -> None:
    try:
        from distributed import get_worker

        worker = get_worker()
    except ValueError:  # not on a Dask worker (called directly)
        return
    worker.log_event(START_TOPIC, {"run": run_id, "key": worker.get_current_task()})


def bake_chunk(job: Job, key: str, chunk: Chunk, path: str, run_id: str | None = None
               ) -> ChunkResult:
    """Bake frames ``chunk.first .. chunk.stop − 1`` of ``job`` into ``path`` (atomically).

    Args:
        job: The job.
        key: The job's input hash (the worker's scene cache key).
        chunk: The frames.
        path: The chunk file to write.
        run_id: The batch run, logged with this start (:data:`START_TOPIC`).

    Raises:
        WarpskinError: If the scene cannot be built or the file cannot be written.
    """
    from ..usd.bake import UNBOUNDED, bake_scene

    if run_id is not None:
        _log_start(run_id)
    with _lock:
        start = time.perf_counter()
        scene, models = _cached(job, key)
        model = models.get(job.device)
        if model is None:
            from ..devices import get_device

            model = scene.finalize(get_device(job.device))
            models[job.device] = model
        setup = time.perf_counter() - start
        _writing.add(Path(path))
        try:
            # one file: the batch sizes its chunks itself (CHUNK_BYTES or the job's
            # chunk_frames)
            result = bake_scene(scene, Path(path), device=model.device, format=job.format,
                                model=model, frame_range=(chunk.first, chunk.stop),
                                progress=_stop_when_closing, memory_budget=UNBOUNDED)
        finally:
            _writing.discard(Path(path))
    return ChunkResult(
        path=str(result.path),
        frames=result.frames,
        seconds=time.perf_counter() - start,
        setup_seconds=setup + result.setup_seconds,
        worker_pid=os.getpid(),
        notes=tuple(result.notes),
    )
