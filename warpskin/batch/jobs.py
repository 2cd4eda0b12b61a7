"""Batch files: a TOML list of bake jobs, checked up front, and their expansion into chunks.

A batch file holds an optional ``[defaults]`` table (keys applied to every job) and one
``[[job]]`` table per bake::

    [defaults]
    fps = 30
    format = "points"

    [[job]]
    scene = "vertex_wave"              # bundled scene, scene file (.py) or rig file
    output = "out/wave.usdc"           # relative paths are relative to the batch file
    frames = 96                        # timeline length (default: the scene's or the clip's)

    [[job]]
    scene = "../shared/data/rigged/simple_skin.gltf"
    clip = "anim0"                     # rig files only
    output = "out/simple.usda"
    range = [0, 47]                    # first and last frame to bake (default: all)
    chunk_frames = 24                  # frames per chunk (default: chosen by size)

Every problem a user can make in the file (unknown key, missing scene, bad range, duplicate
output ...) raises :class:`BatchError` naming the file, the job and the value.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import WarpskinError
from ..timeline import MAX_FRAMES

__all__ = [
    "BATCH_KEYS",
    "JOB_KEYS",
    "BatchError",
    "Chunk",
    "Job",
    "MAX_FRAMES",
    "default_chunk_frames",
    "expand_chunks",
    "load_jobs",
    "parse_jobs",
]

#: Keys a ``[[job]]`` (or ``[defaults]``) table may hold, with what each means.
JOB_KEYS = {
    "name": "job name in the summary (default: the output's file name without extension)",
    "scene": "bundled scene name, scene file (.py) or rig file (.glb/.gltf/.bvh/.usd*)",
    "output": "output file, .usda/.usdc/.usd (chunked jobs: the value-clip manifest)",
    "clip": "animation clip of a rig file (default: its first)",
    "frames": "timeline length in frames (default: the scene's, or the clip's duration)",
    "fps": "frames per second (default: the scene's, or the clip's own rate)",
    "range": "[first, last] frames to bake, inclusive, at their own time codes (default: all)",
    "format": "points, skel or both (default: as warpskin bake)",
    "method": "skinning method, lbs or dqs",
    "weights": "rig files: the file's skin weights, or an automatic method (distance, heat)",
    "device": "Warp device the workers evaluate on (default cpu)",
    "chunk_frames": "frames per chunk (default: chosen from the bake's size)",
    "options": "table of options passed to the scene file's build_scene",
    "inputs": "extra files whose content invalidates finished chunks when it changes",
}
#: Top-level keys of a batch file.
BATCH_KEYS = ("defaults", "job")

_FORMATS = ("points", "skel", "both")
_METHODS = ("lbs", "dqs")
_SCENE_SUFFIX = ".py"


class BatchError(WarpskinError, ValueError):
    """A batch file that cannot be run as written (one line naming the file, job and value)."""


@dataclass(frozen=True)
class Job:
    """One bake of a batch, with every path resolved.

    Attributes:
        index: 1-based position in the batch file.
        name: Name in the summary.
        scene: Bundled scene name, or the absolute path of a scene or rig file.
        kind: ``"scene"`` (bundled name or .py file) or ``"rig"``.
        output: Absolute output path.
        clip: Clip of a rig file, or None for its first.
        frames: Timeline length, or None for the scene's (clip's) own.
        fps: Frames per second, or None for the scene's (clip's) own.
        first: First frame to bake.
        last: Last frame to bake, inclusive, or None for the timeline's last.
        format: ``"points"``, ``"skel"``, ``"both"`` or None (as ``warpskin bake``).
        method: ``"lbs"``, ``"dqs"`` or None (the scene's).
        weights: Weight source of rig jobs.
        device: Warp device name.
        chunk_frames: Frames per chunk, or None to choose by size.
        options: ``build_scene`` options of scene jobs.
        inputs: Extra files hashed into the job's inputs.
    """

    index: int
    name: str
    scene: str
    kind: str
    output: Path
    clip: str | None = None
    frames: int | None = None
    fps: float | None = None
    first: int = 0
    last: int | None = None
    format: str | None = None  # noqa: A003 - the CLI's name
    method: str | None = None
    weights: str = "file"
    device: str = "cpu"
    chunk_frames: int | None = None
    options: dict[str, Any] = field(default_factory=dict)
    inputs: tuple[Path, ...] = ()

    @property
    def label(self) -> str:
        """``job N (name)`` for messages."""
        return f"job {self.index} ({self.name})"


@dataclass(frozen=True)
class Chunk:
    """Frames ``first .. last`` (inclusive) of a job, baked by one task.

    ``stop`` is one past the last frame written: a chunk that is followed by another also
    writes that one's first frame, so that a viewer interpolating between the two chunks'
    frames (a time code between ``last`` and ``last + 1``) gets what one file would give.
    """

    first: int
    last: int
    stop: int

    @property
    def label(self) -> str:
        return f"{self.first}-{self.last}"


def load_jobs(path: str | os.PathLike) -> list[Job]:
    """Read and check the batch file at ``path``.

    Raises:
        BatchError: If the file is missing or not TOML, or any job is invalid.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise BatchError(f"{path}: no such batch file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise BatchError(f"{path}: cannot read: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise BatchError(f"{path}: not valid TOML: {exc}") from None
    return parse_jobs(data, base=path.resolve().parent, source=str(path))


def parse_jobs(data: dict[str, Any], *, base: Path, source: str = "batch") -> list[Job]:
    """Check a parsed batch file and resolve its jobs.

    Args:
        data: The TOML document as a dict.
        base: Folder relative paths are resolved against (the batch file's).
        source: Name of the file in messages.

    Raises:
        BatchError: For an unknown key, a missing scene, a bad range or value, no jobs, or two
            jobs writing the same output.
    """
    unknown = sorted(set(data) - set(BATCH_KEYS))
    if unknown:
        raise BatchError(f"{source}: unknown top-level key {unknown[0]!r}; expected [defaults] "
                         "and [[job]] tables")
    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict):
        raise BatchError(f"{source}: defaults must be a table ([defaults])")
    _check_keys(defaults, f"{source}: [defaults]")
    for key in ("name", "output"):
        if key in defaults:
            raise BatchError(f"{source}: [defaults]: {key!r} must differ per job")
    tables = data.get("job", [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise BatchError(f"{source}: jobs must be [[job]] tables")
    if not tables:
        raise BatchError(f"{source}: no [[job]] tables: nothing to bake")
    jobs = []
    outputs: dict[Path, Job] = {}
    names: dict[str, Job] = {}
    for index, table in enumerate(tables, start=1):
        job = _parse_job(index, {**defaults, **table}, base, source)
        if job.output in outputs:
            raise BatchError(f"{source}: {job.label}: output {job.output} is also written by "
                             f"{outputs[job.output].label}")
        if job.name in names:
            raise BatchError(f"{source}: {job.label}: name {job.name!r} is also used by "
                             f"{names[job.name].label}")
        outputs[job.output] = job
        names[job.name] = job
        jobs.append(job)
    return jobs


def _check_keys(table: dict[str, Any], where: str) -> None:
    for key in table:
        if key not in JOB_KEYS:
            raise BatchError(f"{where}: unknown key {key!r}; known keys: {', '.join(JOB_KEYS)}")


def _integer(value: Any, where: str, key: str, *, low: int, high: int = MAX_FRAMES) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise BatchError(f"{where}: {key} must be a whole number, got {value!r}")
    if not low <= value <= high:
        raise BatchError(f"{where}: {key} must be in {low}..{high}, got {value}")
    return value


def _choice(value: Any, where: str, key: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise BatchError(f"{where}: {key} must be one of {', '.join(choices)}, got {value!r}")
    return value


def _parse_job(index: int, table: dict[str, Any], base: Path, source: str) -> Job:
    from ..importers import is_rig_path
    from ..scenes import find_scene
    from ..usd.stage import USD_EXTENSIONS

    where = f"{source}: job {index}"
    _check_keys(table, where)
    for key in ("scene", "output"):
        if key not in table:
            raise BatchError(f"{where}: missing key {key!r}")
        if not isinstance(table[key], str) or not table[key]:
            raise BatchError(f"{where}: {key} must be a non-empty string, got {table[key]!r}")
    output = Path(table["output"])
    output = (output if output.is_absolute() else base / output).resolve()
    name = table.get("name", output.stem)
    if not isinstance(name, str) or not name:
        raise BatchError(f"{where}: name must be a non-empty string, got {name!r}")
    where = f"{source}: job {index} ({name})"
    if output.suffix.lower() not in USD_EXTENSIONS:
        raise BatchError(f"{where}: output {output} must end in .usda, .usdc or .usd")

    scene_text = table["scene"]
    scene_path = Path(scene_text)
    if not scene_path.is_absolute():
        scene_path = base / scene_path
    if is_rig_path(scene_text):
        if not scene_path.is_file():
            raise BatchError(f"{where}: rig file {scene_path} does not exist")
        kind, scene = "rig", str(scene_path.resolve())
    elif scene_path.suffix == _SCENE_SUFFIX or "/" in scene_text or os.sep in scene_text:
        if not scene_path.is_file():
            raise BatchError(f"{where}: scene file {scene_path} does not exist")
        kind, scene = "scene", str(scene_path.resolve())
    else:
        try:
            find_scene(scene_text)
        except WarpskinError as exc:
            raise BatchError(f"{where}: {exc}") from None
        kind, scene = "scene", scene_text

    frames = table.get("frames")
    if frames is not None:
        frames = _integer(frames, where, "frames", low=1)
    fps = table.get("fps")
    if fps is not None:
        if isinstance(fps, bool) or not isinstance(fps, int | float):
            raise BatchError(f"{where}: fps must be a number, got {fps!r}")
        if not (math.isfinite(fps) and fps > 0):
            raise BatchError(f"{where}: fps must be a finite number > 0, got {fps!r}")
        fps = float(fps)
    first, last = 0, None
    if "range" in table:
        span = table["range"]
        if not (isinstance(span, list) and len(span) == 2):
            raise BatchError(f"{where}: range must be [first, last], got {span!r}")
        first = _integer(span[0], where, "range's first frame", low=0)
        last = _integer(span[1], where, "range's last frame", low=0)
        if last < first:
            raise BatchError(f"{where}: range [{first}, {last}] ends before it starts")
        if frames is not None and last >= frames:
            raise BatchError(f"{where}: range [{first}, {last}] is outside the timeline's "
                             f"frames 0..{frames - 1}")
    fmt = table.get("format")
    if fmt is not None:
        fmt = _choice(fmt, where, "format", _FORMATS)
    method = table.get("method")
    if method is not None:
        method = _choice(method, where, "method", _METHODS)
    from ..character import WEIGHT_SOURCES

    weights = _choice(table.get("weights", "file"), where, "weights", tuple(WEIGHT_SOURCES))
    clip = table.get("clip")
    if kind != "rig":
        for key in ("clip", "weights"):
            if key in table:
                raise BatchError(f"{where}: {key} applies only to rig files, not {scene_text!r}")
    elif clip is not None and not isinstance(clip, str):
        raise BatchError(f"{where}: clip must be a string, got {clip!r}")
    options = table.get("options", {})
    if not isinstance(options, dict):
        raise BatchError(f"{where}: options must be a table, got {options!r}")
    if kind == "rig" and options:
        raise BatchError(f"{where}: options apply only to scene files")
    device = table.get("device", "cpu")
    if not isinstance(device, str) or not device:
        raise BatchError(f"{where}: device must be a string such as 'cpu', got {device!r}")
    chunk_frames = table.get("chunk_frames")
    if chunk_frames is not None:
        chunk_frames = _integer(chunk_frames, where, "chunk_frames", low=1)
    inputs = table.get("inputs", [])
    if not isinstance(inputs, list) or not all(isinstance(p, str) for p in inputs):
        raise BatchError(f"{where}: inputs must be a list of file names")
    resolved_inputs = []
    for item in inputs:
        p = Path(item) if Path(item).is_absolute() else base / item
        if not p.is_file():
            raise BatchError(f"{where}: input file {p} does not exist")
        resolved_inputs.append(p.resolve())
    return Job(
        index=index, name=name, scene=scene, kind=kind, output=output, clip=clip,
        frames=frames, fps=fps, first=first, last=last, format=fmt, method=method,
        weights=weights, device=device, chunk_frames=chunk_frames, options=dict(options),
        inputs=tuple(resolved_inputs),
    )


#: A chunk holds about this many bytes of samples by default (memory of one worker's stage).
CHUNK_BYTES = 256 * 10**6
#: Fewest frames a default chunk holds (fewer only when the job is shorter).
MIN_CHUNK_FRAMES = 32


def default_chunk_frames(frame_count: int, bytes_per_frame: int, workers: int) -> int:
    """Frames per chunk when the job does not say.

    Enough chunks to keep every worker busy (two per worker), none holding more than
    :data:`CHUNK_BYTES` of samples, and at least :data:`MIN_CHUNK_FRAMES` frames (a chunk
    costs a file and a task).
    """
    by_size = max(1, CHUNK_BYTES // max(int(bytes_per_frame), 1))
    spread = math.ceil(frame_count / max(2 * workers, 1))
    return max(1, min(by_size, max(MIN_CHUNK_FRAMES, spread)))


def expand_chunks(first: int, last: int, chunk_frames: int) -> list[Chunk]:
    """Split frames ``first .. last`` (inclusive) into chunks of ``chunk_frames`` frames.

    Each chunk but the last also writes the next chunk's first frame (see :class:`Chunk`).
    """
    chunks = []
    for start in range(first, last + 1, chunk_frames):
        end = min(start + chunk_frames - 1, last)
        chunks.append(Chunk(start, end, min(end + 2, last + 1)))
    return chunks
