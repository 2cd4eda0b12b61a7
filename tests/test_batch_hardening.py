"""``warpskin batch`` on the way out and in its summary: SIGTERM mid-chunk leaves no temporary
and starts no new chunk; the disk check measures the nearest existing folder; bake notes reach
the summary; the batch never imports the command line's modules."""

from __future__ import annotations

import ast
import os
import signal
import subprocess
import sys
import time
from collections import namedtuple
from pathlib import Path

import pytest

from warpskin.report import free_bytes

ROOT = Path(__file__).resolve().parents[1]

# A wave on the sphere whose every frame takes SLEEP seconds and is logged (pid, frame).
SLOW_SCENE = '''"""Test scene: a slow wave on the sphere, logging each frame it evaluates."""
import os
import time

from warpskin import Mesh, Timeline
from warpskin.deform.surface import Wave
from warpskin.scene import Scene
from warpskin.scenes import data_path


def build_scene(frames: int = 30, log: str = "", sleep: float = 1.0):
    mesh = Mesh.load(data_path("sphere.off"))

    def amplitude(t):
        frame = round(t * (frames - 1))
        with open(log, "a") as out:
            out.write(f"{time.time()} {frame}\\n")
        time.sleep(sleep)
        return 0.05 * (1.0 + t)

    scene = Scene("slow", timeline=Timeline(frames, 24.0))
    scene.add(mesh, deformers=[Wave(amplitude, 2.0, direction="normal")])
    return scene
'''


def env() -> dict[str, str]:
    return {**os.environ, "WARP_CACHE_PATH": os.environ.get(
        "WARP_CACHE_PATH", str(ROOT / ".cache" / "warp"))}


def hidden_files(folder: Path) -> list[Path]:
    """Temporary (hidden) files under ``folder``; resume records are not temporary."""
    return sorted(p for p in folder.rglob(".*") if p.is_file() and not p.name.endswith(
        ".batch.json"))


def logged_frames(log: Path) -> list[tuple[float, int]]:
    if not log.is_file():
        return []
    return [(float(t), int(f)) for t, f in (line.split() for line in log.read_text().split("\n")
                                            if line.strip())]


@pytest.mark.parametrize("chunk, sleep", [(10, 1.0), (3, 6.0), (2, 0.3)],
                         ids=["long", "killed", "short"])
def test_sigterm_mid_chunk_leaves_no_temporary_and_starts_no_new_chunk(tmp_path, chunk, sleep):
    """One worker; chunks of 10 s (the closing worker stops at its next frame), of 6 s frames
    (beyond Dask's shutdown grace: the worker is killed mid-frame, after its teardown deleted
    the temporary; the CLI's sweep is tested on its own below) or of 0.6 s
    (more would start while the cluster closes). SIGTERM mid-chunk: exit 143, no temporary
    left, no frame of another chunk evaluated after the signal."""
    scene, log = tmp_path / "slow.py", tmp_path / "frames.log"
    scene.write_text(SLOW_SCENE)
    batch = tmp_path / "jobs.toml"
    batch.write_text(f"""
[[job]]
scene = "{scene}"
output = "out/slow.usda"
chunk_frames = {chunk}
options = {{ log = "{log}", sleep = {sleep} }}
""")
    process = subprocess.Popen(
        [sys.executable, "-m", "warpskin", "batch", str(batch), "--workers", "1",
         "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=env(), cwd=tmp_path)
    chunks = tmp_path / "out" / "slow.chunks"
    deadline = time.monotonic() + 90
    try:
        # until a chunk's temporary file exists and its second frame was just evaluated (mid-
        # chunk: one more frame at least to go, so no chunk is about to start)
        while not (chunks.is_dir() and hidden_files(chunks) and len(logged_frames(log)) >= 3
                   and logged_frames(log)[-1][1] % chunk == 1):
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "no chunk started"
            time.sleep(0.05)
        signalled = time.time()
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 143, err
    assert "Traceback" not in err
    assert hidden_files(tmp_path / "out") == []
    frames = logged_frames(log)
    running = max(f for t, f in frames if t <= signalled) // chunk
    later = [f for t, f in frames if t > signalled]
    # the running chunk may evaluate one more frame (and its next chunk's first, written for
    # interpolation) before it stops; no other chunk starts
    assert all(f // chunk == running or f == (running + 1) * chunk for f in later), (running,
                                                                                     later)


Usage = namedtuple("Usage", "total used free")


def test_free_space_is_measured_on_the_nearest_existing_folder(tmp_path, monkeypatch):
    asked = []

    def usage(path):
        asked.append(Path(path))
        return Usage(100, 50, 50)

    monkeypatch.setattr("shutil.disk_usage", usage)
    monkeypatch.chdir(ROOT)  # another file system would be measured if "." were asked
    output = tmp_path / "new" / "deeper" / "take.usda"
    folder, free = free_bytes(output)
    assert (folder, free) == (output.parent, 50)
    assert asked == [tmp_path]


def module_imports(path: Path, package: str) -> set[str]:
    """Absolute names of every module ``path`` imports (any level, relative ones resolved)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")
            if node.level:
                base = base[: len(base) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            names.add(module)
            names.update(f"{module}.{a.name}" for a in node.names)
    return names


@pytest.mark.parametrize("path", sorted((ROOT / "warpskin" / "batch").glob("*.py")),
                         ids=lambda p: p.name)
def test_the_batch_never_imports_the_command_line(path):
    imported = module_imports(path, "warpskin.batch")
    assert not [m for m in imported if m == "warpskin.cli" or m.startswith("warpskin.cli.")]


def test_bake_notes_reach_the_summary_and_the_disk_check_names_the_nearest_folder(
        tmp_path, monkeypatch, capsys):
    """One in-process batch (one worker): a skel job of a scene without skeleton reports the
    bake's note; a job into folders that do not exist yet is measured on ``tmp_path``."""
    from warpskin.batch.engine import open_client, run_batch
    from warpskin.batch.jobs import load_jobs

    batch = tmp_path / "jobs.toml"
    batch.write_text("""
[[job]]
name = "wave"
scene = "vertex_wave"
output = "wave.usdc"
frames = 3
format = "skel"

[[job]]
name = "far"
scene = "vertex_wave"
output = "new/deeper/far.usdc"
frames = 2000
""")
    real = __import__("shutil").disk_usage
    asked = []

    def usage(path):
        asked.append(Path(path))
        return real(path)._replace(free=100_000) if Path(path) == tmp_path else real(path)

    with open_client(workers=1) as client:
        monkeypatch.setattr("shutil.disk_usage", usage)
        summary = run_batch(load_jobs(batch), client)
    wave, far = summary.jobs
    assert wave.status == "done", wave.error
    assert any(note.endswith("no skeleton; written as a point cache") for note in wave.notes)
    assert far.status == "failed"
    # 2000 frames x 468 vertices x 25 B = 23.4 MB > 100 kB free in tmp_path
    assert f"2000 frames need about 23.4 MB, but {tmp_path / 'new' / 'deeper'} has only " \
           "100.0 kB free" in far.error
    assert tmp_path in asked


def test_the_sweep_removes_only_this_batchs_temporaries(tmp_path):
    """What a worker killed before it could clean up leaves (the CLI sweeps once the cluster
    is closed): the temporaries of the job's output, record, chunks and take layers go; the
    finished files, the record and other outputs' temporaries stay."""
    from warpskin.atomic import atomic_write_path
    from warpskin.batch.engine import sweep_temporaries
    from warpskin.batch.jobs import load_jobs
    from warpskin.batch.resume import record_path
    from warpskin.batch.stitch import chunk_folder

    batch = tmp_path / "jobs.toml"
    batch.write_text('[[job]]\nscene = "twist"\noutput = "out/walk.usda"\n')
    (job,) = load_jobs(batch)
    chunks = chunk_folder(job.output)
    chunks.mkdir(parents=True)
    keep = [job.output, record_path(job.output), chunks / "walk.000000-000009.abc.usdc",
            chunks / "walk.topology.abc.usda", tmp_path / "out" / "other.usda"]
    for path in keep:
        path.write_text("done")
    stale = []
    for target in (job.output, record_path(job.output), keep[2], keep[3]):
        writer = atomic_write_path(target)  # a temporary as a killed writer leaves it
        stale.append(writer.__enter__())
    foreign = atomic_write_path(keep[4]).__enter__()  # another output's: not this batch's
    assert all(p.is_file() for p in stale) and foreign.is_file()
    assert sorted(sweep_temporaries([job])) == sorted(stale)
    assert not any(p.exists() for p in stale)
    assert all(p.is_file() for p in keep) and foreign.is_file()


def test_workers_are_given_the_cache_folder_warp_adds_its_version_to(monkeypatch, tmp_path):
    """Handed the versioned folder itself, a worker compiled into <cache>/<version>/<version>."""
    import warp as wp

    from warpskin.batch.engine import _warp_cache_path

    monkeypatch.delenv("WARP_CACHE_PATH", raising=False)
    versioned = tmp_path / "warp" / wp.config.version
    monkeypatch.setattr(wp.config, "kernel_cache_dir", str(versioned))
    base = _warp_cache_path()
    assert base == str(tmp_path / "warp")
    # what a fresh worker resolves from it: Warp's rule, base + version
    assert os.path.join(os.path.realpath(base), wp.config.version) == os.path.realpath(versioned)
    monkeypatch.setenv("WARP_CACHE_PATH", str(tmp_path / "given"))
    assert _warp_cache_path() == str(tmp_path / "given")  # an explicit path is passed on
