"""Run a batch on Dask distributed: an embedded LocalCluster or an existing scheduler.

The client plans each job on a worker (the worker builds the scene and reports its frames and
size), expands it into chunks, submits one task per chunk that is not already done, records
each finished chunk in the job's resume record, and stitches a job once all its chunks are
there. Workers bake; the client only assembles. A worker that dies mid-chunk makes Dask run that
chunk again elsewhere (``distributed.scheduler.allowed-failures`` times); the summary counts it
as retried. A job whose scene raises is reported with its error; the other jobs go on.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
import re
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..atomic import TEMPORARY_PART
from ..errors import OutputError, WarpskinError
from ..report import require_free_space
from .jobs import Chunk, Job, default_chunk_frames, expand_chunks
from .resume import JobRecord, chunk_hash, job_hash, record_path
from .stitch import assemble_take, chunk_folder, chunk_path
from .tasks import (
    START_TOPIC,
    JobPlan,
    WarpSetup,
    bake_chunk,
    plan_job,
    remove_temporaries_of,
)

__all__ = ["BatchSummary", "JobSummary", "open_client", "run_batch", "sweep_temporaries"]


@dataclass
class JobSummary:
    """What happened to one job.

    Attributes:
        name: Job name.
        output: Output path.
        status: ``"done"`` (baked or finished now), ``"skipped"`` (already done: nothing to
            bake) or ``"failed"``.
        error: The first error, for a failed job.
        chunks: Chunks of the job (0 when it failed before planning or was skipped whole).
        baked: Chunks baked in this run.
        skipped: Chunks already done from the same inputs.
        retried: Chunks Dask ran again because a worker died while baking them.
        failed: Chunks that failed.
        frames: Frames of the take.
        seconds: Wall time from submitting the job to its output.
        busy_seconds: Worker time of the chunks baked in this run (setup included).
        setup_seconds: Of which building the scene, binding it and a first untimed step.
        stitch_seconds: Client time writing the take (topology, manifest, stage; flatten).
        files: Files the output reads (chunked jobs).
        notes: The bakes' notes (``BakeResult.notes``), each once, in the order they came.
    """

    name: str
    output: str
    status: str = "pending"
    error: str | None = None
    chunks: int = 0
    baked: int = 0
    skipped: int = 0
    retried: int = 0
    failed: int = 0
    frames: int = 0
    seconds: float = 0.0
    busy_seconds: float = 0.0
    setup_seconds: float = 0.0
    stitch_seconds: float = 0.0
    files: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


@dataclass
class BatchSummary:
    """A batch run: per-job summaries and totals over chunks."""

    jobs: list[JobSummary]
    workers: int
    seconds: float
    dashboard: str | None = None

    def totals(self) -> dict[str, int]:
        """Chunks baked, retried, failed, skipped, and jobs done, skipped, failed."""
        return {
            "chunks_done": sum(j.baked for j in self.jobs),
            "chunks_retried": sum(j.retried for j in self.jobs),
            "chunks_failed": sum(j.failed for j in self.jobs),
            "chunks_skipped": sum(j.skipped for j in self.jobs),
            "jobs_done": sum(j.status == "done" for j in self.jobs),
            "jobs_skipped": sum(j.status == "skipped" for j in self.jobs),
            "jobs_failed": sum(j.status == "failed" for j in self.jobs),
        }

    @property
    def ok(self) -> bool:
        return not any(j.status == "failed" for j in self.jobs)

    def to_json(self) -> dict:
        return {"workers": self.workers, "seconds": round(self.seconds, 3),
                "dashboard": self.dashboard, **self.totals(),
                "jobs": [asdict(j) for j in self.jobs]}


def _warp_cache_path() -> str | None:
    """The ``WARP_CACHE_PATH`` that gives a worker process this process's kernel cache.

    Warp adds its version to that folder, so without ``WARP_CACHE_PATH`` it is the parent of
    this process's (versioned) ``kernel_cache_dir``: handed the versioned folder itself, a
    worker compiled into ``<cache>/<version>/<version>`` instead of sharing the cache, and
    every later process warned about the stray folder.
    """
    path = os.environ.get("WARP_CACHE_PATH")
    if path:
        return path
    try:
        import warp as wp

        cache = wp.config.kernel_cache_dir
        version = wp.config.version
    except (ImportError, AttributeError):
        return None
    if cache and os.path.basename(os.path.normpath(cache)) == version:
        return os.path.dirname(os.path.normpath(cache))
    return cache


@contextlib.contextmanager
def open_client(*, workers: int | None = None, scheduler: str | None = None) -> Iterator:
    """A Dask ``Client``: to ``scheduler`` if given, else to an embedded ``LocalCluster``.

    The local cluster has ``workers`` worker processes (default: one per core) of one thread
    each, sharing this process's Warp kernel cache; each worker splits its CPU launches over
    ``cores // workers`` threads. On an existing cluster the workers keep their own cache
    (set ``WARP_CACHE_PATH`` there) and thread settings.

    Raises:
        WarpskinError: If the scheduler cannot be reached or ``workers`` is below 1.
    """
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise WarpskinError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        try:
            client.register_plugin(WarpSetup())
            yield client
        finally:
            client.close()
        return
    cores = os.cpu_count() or 1
    count = cores if workers is None else int(workers)
    if count < 1:
        raise WarpskinError(f"--workers must be at least 1, got {count}")
    cache = _warp_cache_path()
    if cache:
        os.environ.setdefault("WARP_CACHE_PATH", cache)  # inherited by the spawned workers
    dashboard = ":0" if importlib.util.find_spec("bokeh") is not None else None
    import dask

    # A worker holds only the chunk it bakes (no queue of its own): a worker that dies then
    # takes only that chunk with it, and idle workers are never starved by a busy one.
    with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
        cluster = LocalCluster(n_workers=count, threads_per_worker=1, processes=True,
                               dashboard_address=dashboard, silence_logs=logging.CRITICAL)
    try:
        client = Client(cluster)
        try:
            client.register_plugin(WarpSetup(cache, max(1, cores // count)))
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def _message(exc: BaseException) -> str:
    from distributed import KilledWorker

    if isinstance(exc, KilledWorker):
        return f"workers died while running it too many times ({exc})"
    if isinstance(exc, WarpskinError):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"


def _error(result) -> BaseException | None:
    """The exception of a task from ``as_completed(raise_errors=False)``'s result, if any.

    A failed task yields its ``(type, exception, traceback)``; a cancelled one the exception.
    """
    if isinstance(result, BaseException):
        return result
    if isinstance(result, tuple) and len(result) == 3 and isinstance(result[1], BaseException):
        return result[1]
    return None


def _count_retries(client, run_id: str, chunk_runs: dict[str, _JobRun]) -> None:
    """Count, per job, the chunks whose task started more than once in this run.

    Dask runs a task again when its worker dies mid-task; every start logged an event.
    """
    try:
        events = client.get_events(START_TOPIC)
    except Exception:  # noqa: BLE001 - a summary detail; never fail the batch over it
        return
    starts: dict[str, int] = {}
    for _, message in events:
        if isinstance(message, dict) and message.get("run") == run_id:
            starts[message.get("key")] = starts.get(message.get("key"), 0) + 1
    for key, run in chunk_runs.items():
        if starts.get(key, 0) > 1:
            run.summary.retried += 1


@dataclass
class _JobRun:
    job: Job
    summary: JobSummary
    digest: str
    record: JobRecord
    start: float
    plan: JobPlan | None = None
    chunks: list[Chunk] = field(default_factory=list)
    pending: int = 0
    files: dict[Chunk, Path] = field(default_factory=dict)


def run_batch(
    jobs: list[Job],
    client,
    *,
    flatten: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> BatchSummary:
    """Bake ``jobs`` on the Dask ``client``'s workers, resuming from finished chunks.

    Args:
        jobs: Jobs from :func:`~warpskin.batch.jobs.load_jobs`.
        client: A ``distributed.Client`` (see :func:`open_client`).
        flatten: Write each chunked job as one flattened file instead of a value-clip stage.
        progress: Called as ``progress(chunks_finished, chunks_known)`` as chunks finish.

    Returns:
        A :class:`BatchSummary`; failed jobs are in it, never raised.
    """
    from distributed import as_completed

    start = time.perf_counter()
    info = client.scheduler_info()
    workers = max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))
    runs: list[_JobRun] = []
    # key -> (kind, run, chunk, future) of every task submitted and not yet finished
    tasks: dict[str, tuple[str, _JobRun, Chunk | None, Any]] = {}
    # Results are fetched as tasks finish (with_results): a result left on a worker that dies
    # later would otherwise be computed again.
    queue = as_completed(with_results=True, raise_errors=False)
    counts = {"finished": 0, "known": 0}
    run_id = uuid.uuid4().hex
    chunk_runs: dict[str, _JobRun] = {}

    def report() -> None:
        if progress is not None:
            progress(counts["finished"], counts["known"])

    def fail(run: _JobRun, message: str) -> None:
        if run.summary.status != "failed":
            run.summary.status = "failed"
            run.summary.error = message

    for job in jobs:
        summary = JobSummary(job.name, str(job.output))
        try:
            digest = job_hash(job)
        except (OSError, WarpskinError) as exc:
            summary.status, summary.error = "failed", f"cannot read its inputs: {exc}"
            runs.append(_JobRun(job, summary, "", JobRecord(job.output), time.perf_counter()))
            continue
        run = _JobRun(job, summary, digest, JobRecord(job.output), time.perf_counter())
        runs.append(run)
        if run.record.assembled(digest, flatten):
            summary.status = "skipped"
            summary.chunks = summary.skipped = len(run.record.data["chunks"])
            summary.frames = int(run.record.data["assembled"].get("frames", 0))
            continue
        future = client.submit(plan_job, job, digest, key=f"plan-{job.index}-{digest[:12]}",
                               pure=False)
        tasks[future.key] = ("plan", run, None, future)
        queue.add(future)
    try:
        _collect(queue, tasks, client, workers, counts, fail, report, run_id, chunk_runs, flatten)
    except BaseException:  # SIGTERM, Ctrl-C: no chunk may start while the cluster closes
        _cancel(client, [future for *_, future in tasks.values()])
        raise
    _count_retries(client, run_id, chunk_runs)
    dashboard = client.dashboard_link if _has_dashboard(client) else None
    return BatchSummary([r.summary for r in runs], workers, time.perf_counter() - start,
                        dashboard)


def sweep_temporaries(jobs: list[Job]) -> list[Path]:
    """Delete the temporary files killed writers left for ``jobs``; returns them.

    Call it once the workers are gone (after :func:`open_client`'s block): a worker killed
    mid-chunk (SIGKILL after Dask's shutdown grace) cannot clean up. Removed: the
    ``atomic_write_path`` temporaries of each job's output and resume record beside it, and
    of its chunk files and take layers in its chunk folder (``.<stem>.…`` names).
    """
    removed: list[Path] = []
    for job in jobs:
        removed += remove_temporaries_of(job.output) + remove_temporaries_of(
            record_path(job.output))
        folder = chunk_folder(job.output)
        if folder.is_dir():
            layer = re.compile(rf"\.{re.escape(job.output.stem)}\..*\.{TEMPORARY_PART}\.usd[ac]?")
            for path in folder.iterdir():
                if layer.fullmatch(path.name):
                    path.unlink(missing_ok=True)
                    removed.append(path)
    return removed


def _cancel(client, futures: list) -> None:
    """Cancel ``futures`` (queued tasks never start; running ones are forgotten)."""
    with contextlib.suppress(Exception):  # on the way out: never hide the first error
        client.cancel(futures, force=True)


def _collect(queue, tasks, client, workers, counts, fail, report, run_id, chunk_runs,
             flatten) -> None:
    """Handle tasks as they finish (plans submit chunks; chunks are recorded; jobs stitched).

    A job is stitched as soon as all its chunks are there.
    """
    for future, result in queue:
        kind, run, chunk, _ = tasks.pop(future.key)
        # Forget the task's result on its worker: a result still wanted when its worker dies
        # would make Dask run the task (bake the chunk) again.
        future.release()
        error = _error(result)
        if kind == "plan":
            if error is not None:
                fail(run, _message(error))
                continue
            _submit_chunks(client, run, result, workers, tasks, queue, counts, fail, run_id)
        else:
            run.pending -= 1
            counts["finished"] += 1
            chunk_runs[future.key] = run
            if error is not None:
                run.summary.failed += 1
                fail(run, f"frames {chunk.label}: {_message(error)}")
            else:
                run.summary.baked += 1
                run.summary.busy_seconds += result.seconds
                run.summary.setup_seconds += result.setup_seconds
                run.summary.notes += [n for n in result.notes if n not in run.summary.notes]
                path = Path(result.path)
                run.files[chunk] = path
                run.record.mark_chunk(chunk, chunk_hash(run.digest, chunk), path)
        report()
        if run.plan is not None and run.pending == 0 and run.summary.status == "pending":
            _assemble(run, flatten, fail)


def _has_dashboard(client) -> bool:
    return importlib.util.find_spec("bokeh") is not None and bool(
        client.scheduler_info().get("services", {}).get("dashboard"))


def _submit_chunks(client, run: _JobRun, plan: JobPlan, workers, tasks, queue, counts,
                   fail, run_id: str) -> None:
    job = run.job
    run.plan = plan
    run.summary.frames = plan.last - plan.first + 1
    frames = run.summary.frames
    try:  # the nearest existing folder above the output: the bake creates the rest
        require_free_space(job.output, plan.bytes_per_frame * frames, f"{frames} frames")
    except OutputError as exc:
        fail(run, str(exc))
        return
    per_chunk = job.chunk_frames or default_chunk_frames(frames, plan.bytes_per_frame, workers)
    if not plan.chunkable:
        per_chunk = frames
    run.chunks = expand_chunks(plan.first, plan.last, per_chunk)
    run.summary.chunks = len(run.chunks)
    single = len(run.chunks) == 1
    try:
        job.output.parent.mkdir(parents=True, exist_ok=True)
        if not single:
            chunk_folder(job.output).mkdir(exist_ok=True)
    except OSError as exc:
        fail(run, f"cannot create the output folder: {exc}")
        return
    counts["known"] += len(run.chunks)
    for chunk in run.chunks:
        digest = chunk_hash(run.digest, chunk)
        path = job.output if single else chunk_path(job.output, chunk, digest)
        if not single and not run.record.chunk_done(chunk, digest) and path.is_file():
            # renamed into place by a worker after the client stopped listening (killed
            # client): the name carries the chunk's hash and the rename is atomic, so it is whole
            run.record.mark_chunk(chunk, digest, path)
        if run.record.chunk_done(chunk, digest):
            run.summary.skipped += 1
            run.files[chunk] = run.record.chunk_file(chunk)
            counts["finished"] += 1
            continue
        future = client.submit(bake_chunk, job, run.digest, chunk, str(path), run_id,
                               key=f"bake-{job.index}-{chunk.label}-{digest[:12]}", pure=False)
        tasks[future.key] = ("chunk", run, chunk, future)
        queue.add(future)
        run.pending += 1


def _assemble(run: _JobRun, flatten: bool, fail) -> None:
    job, plan = run.job, run.plan
    start = time.perf_counter()
    try:
        if len(run.chunks) == 1:
            files: list[Path] = []
        else:
            ordered = [(c, run.files[c]) for c in run.chunks]
            files = assemble_take(job.output, ordered, digest=run.digest,
                                  scene_name=plan.scene_name, fps=plan.fps, first=plan.first,
                                  last=plan.last, flatten=flatten)
        recorded = run.record.data["chunks"]  # forget chunks of an earlier chunking
        run.record.data["chunks"] = {c.label: recorded[c.label] for c in run.chunks
                                     if c.label in recorded}
        run.record.mark_assembled(run.digest, flatten, files, run.summary.frames)
    except Exception as exc:  # noqa: BLE001 - one job's failure must not stop the batch
        fail(run, f"stitching: {_message(exc)}")
        return
    run.summary.status = "done"
    run.summary.stitch_seconds = time.perf_counter() - start
    run.summary.files = [str(f) for f in files]
    run.summary.seconds = time.perf_counter() - run.start
