"""``warpskin batch`` from the command line: a 20-job batch, bad batch files; ``warpskin bake``'s
new guards (non-finite fps, absurd frames, disk space) and its cleanup on SIGTERM."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pxr import Usd, UsdGeom

from warpskin.batch.jobs import default_chunk_frames, expand_chunks, load_jobs
from warpskin.cli import main
from warpskin.scenes import load_scene
from warpskin.usd.bake import bake_scene

ROOT = Path(__file__).resolve().parents[1]
PYTHON = sys.executable

#: Bundled scenes of the 20-job batch (each baked twice: 3 frames as points, 5 chunked frames).
SCENES = ("candy_wrapper", "chain_skinning", "global_rotation", "laplacian_smoothing",
          "normal_offset", "pig_front_bend", "pig_head_rigid", "pig_head_smooth",
          "pig_head_snout", "skeleton_auto_weights", "twist", "vertex_wave")


def env() -> dict[str, str]:
    return {**os.environ, "WARP_CACHE_PATH": os.environ.get(
        "WARP_CACHE_PATH", str(ROOT / ".cache" / "warp"))}


def mesh_points(stage: Usd.Stage, time: float) -> dict[str, object]:
    return {str(p.GetPath()): UsdGeom.Mesh(p).GetPointsAttr().Get(time)
            for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)}


def test_a_batch_of_25_jobs_matches_single_process_bakes(tmp_path):
    jobs = []
    for name in SCENES:
        jobs.append(f'[[job]]\nscene = "{name}"\noutput = "out/{name}_a.usdc"\nframes = 3\n'
                    f'format = "points"\n')
        jobs.append(f'[[job]]\nscene = "{name}"\noutput = "out/{name}_b.usda"\nframes = 5\n'
                    f'chunk_frames = 2\n')
    jobs.append('[[job]]\nname = "long"\nscene = "vertex_wave"\noutput = "out/long.usda"\n'
                'frames = 240\nchunk_frames = 30\n')
    batch = tmp_path / "jobs.toml"
    batch.write_text("\n".join(jobs), encoding="utf-8")
    run = subprocess.run([PYTHON, "-m", "warpskin", "batch", str(batch), "--workers", "2",
                          "--json"], capture_output=True, text=True, env=env(), timeout=300)
    summary = json.loads(run.stdout)
    assert run.returncode == 0, [(j["name"], j["error"]) for j in summary["jobs"] if j["error"]]
    assert len(summary["jobs"]) == 25 and summary["jobs_done"] == 25
    assert summary["chunks_done"] == 12 * (1 + 3) + 8 and summary["chunks_failed"] == 0
    for job in load_jobs(batch):
        scene = load_scene(job.scene, frames=job.frames)
        single = tmp_path / f"single_{job.name}.usdc"
        bake_scene(scene, single, device="cpu", format=job.format)
        a, b = Usd.Stage.Open(str(job.output)), Usd.Stage.Open(str(single))
        for frame in range(job.frames):
            assert mesh_points(a, frame) == mesh_points(b, frame), (job.name, frame)
    # a re-run bakes nothing
    again = subprocess.run([PYTHON, "-m", "warpskin", "batch", str(batch), "--workers", "1"],
                           capture_output=True, text=True, env=env(), timeout=300)
    assert again.returncode == 0, again.stderr
    assert "25 skipped, 0 failed; chunks 0 done" in again.stdout


@pytest.mark.parametrize("body, message", [
    ('[[job]]\nscene = "twist"\noutput = "a.usda"\nfsp = 24\n', "unknown key 'fsp'"),
    ('[[job]]\nscene = "no_such_scene"\noutput = "a.usda"\n', "no scene named 'no_such_scene'"),
    ('[[job]]\nscene = "missing.py"\noutput = "a.usda"\n', "missing.py does not exist"),
    ('[[job]]\nscene = "missing.glb"\noutput = "a.usda"\n', "rig file"),
    ('[[job]]\nscene = "twist"\noutput = "a.usda"\nrange = [5, 2]\n', "ends before it starts"),
    ('[[job]]\nscene = "twist"\noutput = "a.usda"\nframes = 4\nrange = [0, 4]\n',
     "outside the timeline's frames 0..3"),
    ('[[job]]\nscene = "twist"\noutput = "a.usda"\nfps = inf\n', "finite number > 0"),
    ('[[job]]\nscene = "twist"\noutput = "a.usda"\nframes = 99999999999999\n', "frames must"),
    ('[[job]]\nscene = "twist"\noutput = "a.obj"\n', "must end in .usda"),
    ('[[job]]\nscene = "twist"\noutput = "a.usda"\n[[job]]\nscene = "twist"\noutput = "a.usda"\n',
     "also written by job 1"),
    ('[[job]]\nscene = "twist"\noutput = "a.usda"\nclip = "walk"\n', "only to rig files"),
    ('[[job]]\nscene = "twist"\n', "missing key 'output'"),
    ('[defaults]\noutput = "a.usda"\n[[job]]\nscene = "twist"\n', "must differ per job"),
    ('[jobs]\n', "unknown top-level key 'jobs'"),
    ('', "no [[job]] tables"),
    ('[[job]\n', "not valid TOML"),
])
def test_bad_batch_files_exit_2_with_one_line(tmp_path, capsys, body, message):
    batch = tmp_path / "jobs.toml"
    batch.write_text(body, encoding="utf-8")
    assert main(["batch", str(batch)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"warpskin: error: {batch}")


def test_missing_batch_file_and_bad_worker_count(tmp_path, capsys):
    assert main(["batch", str(tmp_path / "nope.toml")]) == 2
    assert "no such batch file" in capsys.readouterr().err
    (tmp_path / "j.toml").write_text('[[job]]\nscene = "twist"\noutput = "a.usda"\n')
    assert main(["batch", str(tmp_path / "j.toml"), "--workers", "0"]) == 2
    assert "--workers must be at least 1" in capsys.readouterr().err


def test_chunks_cover_the_range_once_and_overlap_by_one_frame():
    chunks = expand_chunks(3, 12, 4)
    assert [(c.first, c.last, c.stop) for c in chunks] == [(3, 6, 8), (7, 10, 12), (11, 12, 13)]
    assert [(c.first, c.last, c.stop) for c in expand_chunks(0, 0, 10)] == [(0, 0, 1)]
    # 2,000 frames of a 100k-vertex point cache (2.5 MB a frame): ~102 frames a chunk by size
    assert default_chunk_frames(2000, 2_500_000, 2) == 102
    assert default_chunk_frames(48, 12_000, 2) == 32  # short jobs: few, not tiny, chunks
    assert default_chunk_frames(10_000, 12_000, 8) == 625  # long light take: 2 per worker


@pytest.mark.parametrize("args, message", [
    (["--fps", "inf"], "--fps must be a finite number > 0, got inf"),
    (["--fps", "nan"], "--fps must be a finite number > 0, got nan"),
    (["--fps", "-3"], "--fps must be a finite number > 0"),
    (["--frames", "99999999999999999999"], "--frames must be at most 10000000, got 9999"),
    (["--frames", "10000001"], "--frames must be at most 10000000"),
])
def test_bake_rejects_non_finite_fps_and_absurd_frames(tmp_path, capsys, args, message):
    out = tmp_path / "x.usda"
    assert main(["bake", "twist", "-o", str(out), "--no-progress", *args]) == 2
    assert message in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_bake_refuses_when_the_disk_cannot_hold_the_output(tmp_path, capsys, monkeypatch):
    real = shutil.disk_usage
    monkeypatch.setattr(shutil, "disk_usage",
                        lambda path: real(path)._replace(free=100_000))
    out = tmp_path / "x.usda"
    # 10 frames x 468 vertices x 82 B (text) = 383.8 kB > 100 kB free
    assert main(["bake", "twist", "-o", str(out), "--frames", "10", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "need about 383.8 kB" in err and "100.0 kB free" in err and str(tmp_path) in err
    assert not list(tmp_path.iterdir())
    assert main(["bake", "twist", "-o", str(tmp_path / "x.usdc"), "--frames", "3",
                 "--no-progress"]) == 0  # 3 x 468 x 25 B fits


def test_sigterm_during_a_bake_removes_the_temporary_file(tmp_path):
    out = tmp_path / "long.usdc"  # 100,000 frames: minutes of work, ~1.2 GB if it ran to the end
    process = subprocess.Popen(
        [PYTHON, "-m", "warpskin", "bake", "vertex_wave", "-o", str(out), "--frames",
         "100000", "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=env())
    deadline = time.monotonic() + 120
    while not list(tmp_path.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.05)  # until the bake's temporary file exists: frames are being written
    temporary = list(tmp_path.iterdir())  # over the memory budget: chunks in long.chunks/
    assert temporary and temporary[0].name.startswith((".long.", "long.chunks"))
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 143, err
    assert "warpskin: terminated" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []
