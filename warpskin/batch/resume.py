"""Resume: which chunks of a job are already baked, recorded with the hash of their inputs.

Each job keeps a small JSON record beside its output (``.<output name>.batch.json``), rewritten
atomically by the client after every finished chunk::

    {"version": 1, "job": "<job hash>",
     "chunks": {"0-99": {"hash": "<chunk hash>", "file": "wave.chunks/...usdc", "size": 123}},
     "assembled": {"hash": "<job hash>", "flatten": false}}

A chunk counts as done when its record's hash equals the hash of its inputs now and its file
is there with the recorded size; anything else is baked again. The hash covers the job's
settings, the chunk's frames, the bytes of the scene or rig file (and of the ``_*.py`` helpers
beside a scene file), the files listed in the job's ``inputs`` and warpskin's version, so a
changed input re-bakes. Meshes a scene file reads on its own are not seen: list them in
``inputs``.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ..atomic import atomic_write_path
from .jobs import Chunk, Job

__all__ = ["JobRecord", "chunk_hash", "job_hash", "record_path"]

_VERSION = 1


def _file_digest(path: Path, digest) -> None:
    digest.update(str(path).encode())
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)


def job_hash(job: Job) -> str:
    """Hex SHA-256 of everything that decides a job's output (see the module notes)."""
    from .. import __version__
    from ..scenes import find_scene

    settings = asdict(job)
    for key in ("index", "name", "output", "chunk_frames", "inputs"):
        settings.pop(key)
    digest = hashlib.sha256()
    digest.update(json.dumps({"warpskin": __version__, "job": settings}, sort_keys=True,
                             default=str).encode())
    files = list(job.inputs)
    if job.kind == "rig":
        files.append(Path(job.scene))
    else:
        scene_file = find_scene(job.scene).resolve()
        files.append(scene_file)
        files.extend(sorted(scene_file.parent.glob("_*.py")))
    for path in files:
        _file_digest(path, digest)
    return digest.hexdigest()


def chunk_hash(job_digest: str, chunk: Chunk) -> str:
    """Hex SHA-256 of a chunk: its job's hash and its frames."""
    text = f"{job_digest}:{chunk.first}:{chunk.last}:{chunk.stop}"
    return hashlib.sha256(text.encode()).hexdigest()


def record_path(output: Path) -> Path:
    """Where the done-chunk record of the job writing ``output`` lives."""
    return output.parent / f".{output.name}.batch.json"


class JobRecord:
    """The done-chunk record of one job (see the module notes).

    Args:
        output: The job's output path (the record lives beside it).
    """

    def __init__(self, output: Path):
        self.output = output
        self.path = record_path(output)
        self.data: dict[str, Any] = {"version": _VERSION, "chunks": {}, "assembled": None}
        try:
            loaded = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            loaded = None  # no record yet, or a damaged one: everything is baked again
        if isinstance(loaded, dict) and loaded.get("version") == _VERSION:
            self.data["chunks"] = dict(loaded.get("chunks") or {})
            self.data["assembled"] = loaded.get("assembled")

    def _file(self, relative: str) -> Path:
        return self.output.parent / relative

    def chunk_done(self, chunk: Chunk, digest: str) -> bool:
        """True when ``chunk`` was baked from the same inputs and its file is intact."""
        entry = self.data["chunks"].get(chunk.label)
        if not isinstance(entry, dict) or entry.get("hash") != digest:
            return False
        file = self._file(str(entry.get("file", "")))
        try:
            return file.is_file() and file.stat().st_size == entry.get("size")
        except OSError:
            return False

    def chunk_file(self, chunk: Chunk) -> Path:
        """The file a done chunk was written to."""
        return self._file(self.data["chunks"][chunk.label]["file"])

    def mark_chunk(self, chunk: Chunk, digest: str, file: Path) -> None:
        """Record ``chunk`` as baked into ``file`` and save the record."""
        self.data["chunks"][chunk.label] = {
            "hash": digest,
            "file": os.path.relpath(file, self.output.parent),
            "size": file.stat().st_size,
        }
        self.save()

    def assembled(self, digest: str, flatten: bool) -> bool:
        """True when the output is assembled from inputs hashing to ``digest``, as asked.

        ``flatten`` must match too, and the output and every file it reads must be there.
        """
        entry = self.data.get("assembled")
        if not isinstance(entry, dict) or entry.get("hash") != digest:
            return False
        if bool(entry.get("flatten")) != flatten or not self.output.is_file():
            return False
        try:
            return self.output.stat().st_size == entry.get("size") and all(
                self._file(f).is_file() for f in entry.get("files", []))
        except OSError:
            return False

    def mark_assembled(self, digest: str, flatten: bool, files: list[Path], frames: int) -> None:
        """Record the output (``frames`` frames) as assembled from ``files`` and save."""
        self.data["assembled"] = {
            "hash": digest,
            "flatten": flatten,
            "frames": frames,
            "size": self.output.stat().st_size,
            "files": [os.path.relpath(f, self.output.parent) for f in files],
        }
        self.save()

    def save(self) -> None:
        with atomic_write_path(self.path) as tmp:
            tmp.write_text(json.dumps(self.data, indent=1, sort_keys=True), encoding="utf-8")
