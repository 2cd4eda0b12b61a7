"""``warpskin batch JOBS.toml``: many bakes and long takes on Dask, stitched with value clips."""

from __future__ import annotations

import argparse
import json
import sys
import time

ORDER = 2


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "batch",
        help="bake a batch of jobs (TOML) over Dask worker processes",
        description="Bake every job of a TOML batch file on Dask workers: an embedded "
        "LocalCluster (one worker process per core) or an existing cluster (--scheduler). Long "
        "jobs are baked in chunks and stitched with USD value clips; a re-run bakes only what "
        "is missing or changed. See docs/BATCH.md for the file's keys.",
    )
    parser.add_argument("jobs", metavar="JOBS.toml", help="batch file")
    parser.add_argument("--workers", type=int,
                        help="worker processes of the local cluster (default: one per core)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="submit to this Dask scheduler (tcp://host:8786) instead")
    parser.add_argument("--flatten", action="store_true",
                        help="write each chunked job as one flattened file, not value clips")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--no-progress", action="store_true", help="never show a progress bar")
    parser.set_defaults(func=run)


class ChunkProgress:
    """A one-line progress bar over chunks on stderr, shown only on a terminal."""

    def __init__(self, *, enabled: bool = True, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = enabled and self.stream.isatty()
        self.start = time.perf_counter()
        self.shown = False

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or total == 0:
            return
        width = 30
        filled = int(width * done / total)
        elapsed = time.perf_counter() - self.start
        self.stream.write(f"\rchunks [{'#' * filled}{'-' * (width - filled)}] {done}/{total} "
                          f"{elapsed:5.1f} s")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()


def run(args: argparse.Namespace) -> int:
    from ..batch.engine import _has_dashboard, open_client, run_batch, sweep_temporaries
    from ..batch.jobs import load_jobs
    from ..errors import WarpskinError

    if args.workers is not None and args.scheduler is not None:
        raise WarpskinError("--workers sizes the local cluster; drop it with --scheduler")
    if args.workers is not None and args.workers < 1:
        raise WarpskinError(f"--workers must be at least 1, got {args.workers}")
    jobs = load_jobs(args.jobs)
    progress = ChunkProgress(enabled=not args.no_progress and not args.json)
    try:
        with open_client(workers=args.workers, scheduler=args.scheduler) as client:
            if not args.json and getattr(client, "dashboard_link", None) and _has_dashboard(
                    client):
                print(f"dashboard: {client.dashboard_link}", file=sys.stderr)
            try:
                summary = run_batch(jobs, client, flatten=args.flatten, progress=progress)
            finally:
                progress.close()
    finally:  # the workers are gone: what a killed one was writing is stale
        sweep_temporaries(jobs)
    if args.json:
        print(json.dumps(summary.to_json(), indent=2))
        return 0 if summary.ok else 1
    for job in summary.jobs:
        if job.status == "failed":
            print(f"failed  {job.name}: {job.error}")
            continue
        chunks = (f"{job.chunks} chunk{'s' if job.chunks != 1 else ''}: {job.baked} baked, "
                  f"{job.skipped} skipped, {job.retried} retried")
        frames = f"{job.frames} frames, " if job.frames else ""
        print(f"{job.status:<7} {job.name}: {frames}{chunks} -> {job.output}")
        for note in job.notes:
            print(f"  note: {note}")
    t = summary.totals()
    print(f"{len(summary.jobs)} jobs on {summary.workers} workers in {summary.seconds:.1f} s: "
          f"{t['jobs_done']} done, {t['jobs_skipped']} skipped, {t['jobs_failed']} failed; "
          f"chunks {t['chunks_done']} done, {t['chunks_retried']} retried, "
          f"{t['chunks_failed']} failed, {t['chunks_skipped']} skipped")
    return 0 if summary.ok else 1
