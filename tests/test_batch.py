"""``warpskin.batch`` on a real 2-worker LocalCluster: stitched takes equal single-process bakes,
resume, failures, a killed worker, rig jobs."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA, shared_file
from pxr import Usd, UsdGeom, UsdSkel

from warpskin.batch.engine import open_client, run_batch
from warpskin.batch.jobs import load_jobs
from warpskin.batch.resume import record_path
from warpskin.batch.stitch import chunk_folder
from warpskin.scenes import load_scene
from warpskin.usd.bake import bake_scene
from warpskin.usd.validate import validate_file

RIG = SHARED_DATA / "rigged" / "simple_skin.gltf"

# A scene on the 162-vertex sphere whose wave amplitude kills its own worker process (SIGKILL,
# no cleanup possible) the first time frame KILL is evaluated; the marker file remembers it.
KILL_SCENE = '''"""Test scene: a wave on the sphere that kills its worker once, at one frame."""
import os
import signal
import time
from pathlib import Path

from warpskin import Mesh, Timeline
from warpskin.deform.surface import Wave
from warpskin.scene import Scene
from warpskin.scenes import data_path


def build_scene(frames: int = 12, marker: str = "", kill: int = -1, gain: float = 0.05):
    mesh = Mesh.load(data_path("sphere.off"))

    def amplitude(t):
        frame = round(t * (frames - 1))
        if marker and frame == kill and not Path(marker).exists():
            Path(marker).write_text(str(os.getpid()))
            time.sleep(0.3)  # mid-chunk, and the worker's "chunk started" event has gone out
            os.kill(os.getpid(), signal.SIGKILL)
        return gain * (1.0 + t)

    scene = Scene("killer", timeline=Timeline(frames, 24.0))
    scene.add(mesh, deformers=[Wave(amplitude, 2.0, direction="normal")])
    return scene
'''


@pytest.fixture(scope="module")
def client():
    with open_client(workers=2) as dask_client:
        yield dask_client


def write_batch(folder: Path, text: str) -> Path:
    path = folder / "jobs.toml"
    path.write_text(text, encoding="utf-8")
    return path


def attribute_values(stage: Usd.Stage, time: float) -> dict[str, object]:
    """Every authored attribute value of the stage at ``time``, by attribute path."""
    values = {}
    for prim in stage.Traverse():
        for attribute in prim.GetAttributes():
            if attribute.HasAuthoredValue():
                values[str(attribute.GetPath())] = attribute.Get(time)
    return values


def time_samples(stage: Usd.Stage) -> dict[str, list[float]]:
    """The time samples of every attribute of the stage that has any, by attribute path."""
    samples = {}
    for prim in stage.Traverse():
        for attribute in prim.GetAttributes():
            times = attribute.GetTimeSamples()
            if times:
                samples[str(attribute.GetPath())] = list(times)
    return samples


def assert_same_time_samples(stitched: Usd.Stage, single: Usd.Stage) -> None:
    """The same attributes carry time samples, at the same times (no extra sample at a chunk
    boundary), on the stage and on its flattened layer."""
    want = time_samples(single)
    assert want
    flat = Usd.Stage.Open(stitched.Flatten())
    for stage in (stitched, flat):
        got = time_samples(stage)
        assert set(got) == set(want)
        for name, times in want.items():
            assert got[name] == times, f"{name}: {len(got[name])} samples, {len(times)} wanted"


def assert_same_take(stitched: Path, single: Path, frames: range, extra=()) -> None:
    """Every attribute of ``stitched`` equals ``single``'s, exactly, at every frame, with the
    same time samples (also after Flatten).

    At the ``extra`` times between frames (across chunk boundaries) values are interpolated;
    USD's value-clip interpolation of some types rounds differently (1e-8 on normals), so those
    compare to 1e-6.
    """
    a, b = Usd.Stage.Open(str(stitched)), Usd.Stage.Open(str(single))
    assert_same_time_samples(a, b)
    assert a.GetTimeCodesPerSecond() == b.GetTimeCodesPerSecond()
    assert (a.GetStartTimeCode(), a.GetEndTimeCode()) == (frames.start, frames.stop - 1)
    for time in frames:
        got, want = attribute_values(a, time), attribute_values(b, time)
        assert set(got) == set(want), time
        for name, value in want.items():
            assert got[name] == value, f"{name} at {time}"
    for time in extra:
        got, want = attribute_values(a, time), attribute_values(b, time)
        for name, value in want.items():
            if got[name] == value:
                continue
            np.testing.assert_allclose(np.asarray(got[name], dtype=float),
                                       np.asarray(value, dtype=float), atol=1e-6,
                                       err_msg=f"{name} at {time}")
    points = [p for p in want if p.endswith(".points")]
    assert points  # the comparison saw the point caches


def single_bake(tmp_path: Path, scene, name: str, **kwargs) -> Path:
    path = tmp_path / f"single_{name}.usda"
    bake_scene(scene, path, device="cpu", **kwargs)
    return path


def test_chunked_take_equals_a_single_process_bake(client, tmp_path):
    batch = write_batch(tmp_path, """
[[job]]
scene = "vertex_wave"
output = "out/wave.usda"
frames = 23
chunk_frames = 6

[[job]]
scene = "chain_skinning"
output = "out/chain.usdc"
frames = 10
chunk_frames = 4
format = "both"

[[job]]
scene = "twist"
output = "out/twist.usda"
frames = 9
range = [2, 8]
chunk_frames = 3
""")
    summary = run_batch(load_jobs(batch), client)
    assert summary.ok, summary.to_json()
    assert summary.totals()["chunks_done"] == 4 + 3 + 3  # twist's last chunk: one frame
    wave = tmp_path / "out" / "wave.usda"
    # frames between two chunks interpolate as in one file: chunks overlap by one frame
    assert_same_take(wave, single_bake(tmp_path, load_scene("vertex_wave", frames=23), "wave"),
                     range(23), extra=(5.5, 11.25, 17.75))
    chain = load_scene("chain_skinning", frames=10)
    assert_same_take(tmp_path / "out" / "chain.usdc",
                     single_bake(tmp_path, chain, "chain", format="both"), range(10), (3.5,))
    twist = load_scene("twist", frames=9)
    assert_same_take(tmp_path / "out" / "twist.usda",
                     single_bake(tmp_path, twist, "twist", frame_range=(2, 9)), range(2, 9))
    for take in ("wave.usda", "chain.usdc", "twist.usda"):
        assert validate_file(tmp_path / "out" / take) == []
    stage = Usd.Stage.Open(str(wave))
    clips = Usd.ClipsAPI(stage.GetDefaultPrim())
    assert list(clips.GetClipSets().explicitItems) == ["default"]
    assert [tuple(a) for a in clips.GetClipActive("default")] == [(0, 0), (6, 1), (12, 2),
                                                                  (18, 3)]
    assert len(clips.GetClipAssetPaths("default")) == 4
    assert not [p for p in chunk_folder(wave).iterdir() if p.name.startswith(".")]


def test_flatten_writes_one_file_with_the_same_frames(client, tmp_path):
    batch = write_batch(tmp_path, """
[[job]]
scene = "global_rotation"
output = "flat.usdc"
frames = 11
chunk_frames = 4
""")
    summary = run_batch(load_jobs(batch), client, flatten=True)
    assert summary.ok, summary.to_json()
    flat = tmp_path / "flat.usdc"
    stage = Usd.Stage.Open(str(flat))
    layer = stage.GetRootLayer()
    assert not list(layer.subLayerPaths)
    assert [u for u in stage.GetUsedLayers() if not u.anonymous] == [layer]
    assert not Usd.ClipsAPI(stage.GetDefaultPrim()).GetClipSets().explicitItems
    assert_same_take(flat, single_bake(tmp_path, load_scene("global_rotation", frames=11), "rot"),
                     range(11))
    assert validate_file(flat) == []


def test_rerun_skips_done_work_and_a_changed_input_rebakes(client, tmp_path):
    extra = tmp_path / "settings.txt"
    extra.write_text("one")
    text = """
[[job]]
scene = "vertex_wave"
output = "wave.usda"
frames = 12
chunk_frames = 5
inputs = ["settings.txt"]

[[job]]
scene = "normal_offset"
output = "offset.usdc"
frames = 3
"""
    batch = write_batch(tmp_path, text)
    first = run_batch(load_jobs(batch), client)
    assert first.ok and first.totals()["chunks_done"] == 3 + 1
    wave = tmp_path / "wave.usda"
    old_files = sorted(chunk_folder(wave).iterdir())
    stamps = {p: p.stat().st_mtime_ns for p in [*old_files, wave, tmp_path / "offset.usdc"]}

    again = run_batch(load_jobs(batch), client)
    assert again.totals() == {**again.totals(), "chunks_done": 0, "jobs_skipped": 2}
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())  # nothing rewritten

    extra.write_text("two")  # a changed input re-bakes that job only
    changed = run_batch(load_jobs(batch), client)
    assert changed.ok
    by_name = {j.name: j for j in changed.jobs}
    assert (by_name["wave"].baked, by_name["offset"].status) == (3, "skipped")
    new_files = sorted(chunk_folder(wave).iterdir())
    assert not set(old_files) & set(new_files)  # new hashes, old chunks removed after stitching
    record = json.loads(record_path(wave).read_text())
    assert len(record["chunks"]) == 3

    # Changing the chunking keeps the same take; missing chunk files are baked again.
    (next(p for p in new_files if p.name.endswith(".usdc"))).unlink()
    healed = run_batch(load_jobs(batch), client)
    assert {j.name: (j.baked, j.skipped) for j in healed.jobs}["wave"] == (1, 2)
    assert_same_take(wave, single_bake(tmp_path, load_scene("vertex_wave", frames=12), "w"),
                     range(12))

    # A client killed after a worker renamed its chunk into place but before it was recorded:
    # the chunk's file (its name carries the hash) is taken as done, not baked again.
    record_path(wave).unlink()
    lost = run_batch(load_jobs(batch), client)
    assert {j.name: (j.status, j.baked, j.skipped) for j in lost.jobs}["wave"] == ("done", 0, 3)


def test_a_failing_job_is_reported_and_keeps_the_old_output(client, tmp_path):
    scene = tmp_path / "flaky.py"
    scene.write_text('"""Test scene."""\nfrom warpskin.scenes import load_scene\n\n\n'
                     'def build_scene(broken: bool = False):\n'
                     '    if broken:\n        raise RuntimeError("no pig today")\n'
                     '    return load_scene("global_rotation", frames=4)\n')
    text = """
[[job]]
scene = "flaky.py"
output = "flaky.usda"
options = {{broken = {broken}}}

[[job]]
scene = "vertex_wave"
output = "wave.usdc"
frames = {frames}
chunk_frames = 4
"""
    batch = write_batch(tmp_path, text.format(broken="false", frames=8))
    assert run_batch(load_jobs(batch), client).ok
    before = (tmp_path / "flaky.usda").read_bytes()
    batch = write_batch(tmp_path, text.format(broken="true", frames=9))
    summary = run_batch(load_jobs(batch), client)
    assert not summary.ok
    flaky, wave = summary.jobs
    assert flaky.status == "failed" and "no pig today" in flaky.error
    assert wave.status == "done" and wave.baked == 3
    assert (tmp_path / "flaky.usda").read_bytes() == before  # the old output is untouched
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".flaky.") and
                not p.name.endswith(".batch.json")]


def test_a_killed_worker_costs_only_its_chunk(client, tmp_path):
    (tmp_path / "killer.py").write_text(KILL_SCENE)
    marker = tmp_path / "killed.txt"
    batch = write_batch(tmp_path, f"""
[[job]]
scene = "killer.py"
output = "take.usda"
chunk_frames = 3
options = {{marker = "{marker}", kill = 7}}
""")
    summary = run_batch(load_jobs(batch), client)
    assert summary.ok, summary.jobs[0].error
    assert marker.exists()  # a worker did die, at frame 7 (chunk 6-8)
    totals = summary.totals()
    counts = (totals["chunks_done"], totals["chunks_retried"], totals["chunks_failed"])
    assert counts == (4, 1, 0), summary.to_json()
    take = tmp_path / "take.usda"
    reference = load_scene(tmp_path / "killer.py", marker=str(marker), kill=7)
    assert_same_take(take, single_bake(tmp_path, reference, "killer"), range(12))
    # the killed worker's temporary chunk file is gone once the take is stitched
    assert not [p for p in chunk_folder(take).iterdir() if p.name.startswith(".")]
    client.wait_for_workers(2, timeout=60)  # the nanny restarted the killed worker
    assert int(marker.read_text()) not in client.run(os.getpid).values()


def test_rig_job_matches_the_character_bake(client, tmp_path):
    shared_file("rigged", RIG.name)  # skips locally, fails in CI
    from warpskin import load_character

    batch = write_batch(tmp_path, f"""
[[job]]
scene = "{RIG}"
output = "rig.usda"
format = "both"
fps = 24
frames = 14
chunk_frames = 5
""")
    summary = run_batch(load_jobs(batch), client)
    assert summary.ok, summary.to_json()
    scene = load_character(RIG).scene(None, fps=24, frames=14)
    assert_same_take(tmp_path / "rig.usda", single_bake(tmp_path, scene, "rig", format="both"),
                     range(14), extra=(4.5, 9.5))
    assert validate_file(tmp_path / "rig.usda") == []


def test_cli_submits_to_an_existing_scheduler(client, tmp_path, capsys):
    from warpskin.cli import main

    batch = write_batch(tmp_path, """
[[job]]
scene = "pig_head_rigid"
output = "head.usda"
frames = 6
chunk_frames = 3
""")
    address = client.scheduler.address
    assert main(["batch", str(batch), "--scheduler", address, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["workers"], summary["jobs_done"], summary["chunks_done"]) == (2, 1, 2)
    assert_same_take(tmp_path / "head.usda",
                     single_bake(tmp_path, load_scene("pig_head_rigid", frames=6), "head"),
                     range(6))
    assert main(["batch", str(batch), "--scheduler", address, "--workers", "2"]) == 2
    assert "drop it with --scheduler" in capsys.readouterr().err


def test_a_chunked_crowd_take_equals_a_single_process_bake(client, tmp_path):
    """Crowds chunk like other takes (shared rigs in the topology layer, SkelAnimations and
    point caches in the chunks); here with DQS rigs and a range at absolute time codes."""
    batch = write_batch(tmp_path, """
[[job]]
scene = "crowd"
output = "crowd.usda"
frames = 9
range = [1, 8]
chunk_frames = 3
format = "both"
method = "dqs"
options = { rows = 1, columns = 2 }
""")
    summary = run_batch(load_jobs(batch), client)
    assert summary.ok, summary.jobs[0].error
    assert (summary.jobs[0].chunks, summary.jobs[0].baked) == (3, 3)
    crowd = load_scene("crowd", frames=9, rows=1, columns=2, method="dqs")
    single = single_bake(tmp_path, crowd, "crowd", format="both", frame_range=(1, 9))
    take = tmp_path / "crowd.usda"
    assert_same_take(take, single, range(1, 9), extra=(3.5, 6.5))
    stage = Usd.Stage.Open(str(take))
    assert any(name.endswith(".rotations") for name in attribute_values(stage, 2))
    assert len(Usd.ClipsAPI(stage.GetDefaultPrim()).GetClipAssetPaths("default")) == 3
    rig = stage.GetPrimAtPath("/crowd/rigs/pig")  # abstract: not in attribute_values
    methods = [UsdSkel.BindingAPI(p).GetSkinningMethodAttr().Get() for p in rig.GetAllChildren()
               if p.IsA(UsdGeom.Mesh)]
    assert rig.IsAbstract() and methods == ["dualQuaternion"]
    assert validate_file(take) == []


def test_a_worker_never_bakes_a_scene_with_another_scene_objects_model(tmp_path):
    """The worker cache keeps a model with the scene object it was bound from (a model of an
    evicted scene used with a rebuilt one wrote rigs from unbound deformers)."""
    from warpskin.batch.jobs import Chunk
    from warpskin.batch.tasks import bake_chunk, plan_job

    batch = write_batch(tmp_path, "".join(
        f'[[job]]\nscene = "chain_skinning"\noutput = "c{i}.usda"\nframes = {3 + i}\n'
        f'format = "both"\n' for i in range(3)))
    jobs = load_jobs(batch)
    digests = [f"test-cache-{i}" for i in range(3)]
    chunk = Chunk(0, 1, 2)
    bake_chunk(jobs[0], digests[0], chunk, str(tmp_path / "a.usdc"))
    plan_job(jobs[1], digests[1])
    plan_job(jobs[2], digests[2])  # evicts job 0's scene (the worker keeps two)
    bake_chunk(jobs[0], digests[0], chunk, str(tmp_path / "b.usdc"))
    a, b = Usd.Stage.Open(str(tmp_path / "a.usdc")), Usd.Stage.Open(str(tmp_path / "b.usdc"))
    assert attribute_values(a, 1) == attribute_values(b, 1)
