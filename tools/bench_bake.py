"""Bake benchmark: the USD writer alone, bakes beside it, and peak memory against frame count.

Sections (``--what``, comma-separated; default ``writer,bake,rig``):

* ``writer`` — the point-cache writer alone (:class:`warpskin.usd.points.PointCacheWriter`,
  time samples of points, normals and extent, then the save) on precomputed distinct frames of
  the dragon's vertex count, to ``.usdc``: MB/s of points + normals (24 B a vertex a frame),
  with ``Vt`` arrays filled through a numpy view (:func:`warpskin.usd.stage.vec3f_array`) and,
  for comparison, with ``Vt.Vec3fArray.FromNumpy``.
* ``bake`` — ``bake_scene`` of the dragon turning (a point cache: the same bytes per frame) on
  ``--device``: wall time after setup against the writer's time for the same bytes (the
  issue's target: at most 1.2×).
* ``rig`` — frames/s of point-cache bakes of the shared human (``bcn_human.glb``, 3 meshes,
  54 joints) and of a 1M-vertex character (the human's meshes tiled 332 times into one
  skinned mesh, same skeleton and clip) on ``--device``, with the scene evaluator and with
  the device frame (:class:`warpskin.device_frame.DeviceFrame`: one graph launch per frame on
  CUDA), beside the writer's ceiling for that many vertices.
* ``rss`` — peak resident memory (``ru_maxrss`` of a fresh process) of bakes of the dragon
  (or ``--rss-scene human_1M``) of ``--rss-frames`` frames with the default 1 GB budget, and
  of one-file bakes (unbounded budget) up to ``--rss-single-max`` frames.

Every figure comes with the machine's load (``os.getloadavg``), the device and the date;
``--json PATH`` writes them all.

    python tools/bench_bake.py --device cpu --frames 60 --json out.json
    python tools/bench_bake.py --device cuda:0 --what writer,bake,rig
    python tools/bench_bake.py --what rss --rss-frames 100,1000,5000
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("WARPSKIN_SHARED_DATA") or ROOT.parent / "shared" / "data")
DRAGON = SHARED / "meshes" / "dragon_100k.ply"
HUMAN = SHARED / "rigged" / "bcn_human.glb"
BYTES_PER_VERTEX = 24  # points + normals, 3 float32 each


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def dragon_scene(frames: int):
    from warpskin import Mesh, Timeline
    from warpskin.deform.rigid import Rotate
    from warpskin.scene import Scene

    mesh = Mesh.load(DRAGON)
    scene = Scene("dragon", timeline=Timeline(frames, 24.0))
    scene.add(mesh, deformers=[Rotate(lambda t: np.pi * t, (0, 1, 0))], name="dragon")
    return scene


def writer_seconds(vertices: int, frames: int, folder: Path, *, from_numpy: bool = False,
                   repeats: int = 2, durable: bool = True) -> float:
    """Best-of-``repeats`` seconds to write and save ``frames`` distinct frames of a point cache.

    ``durable``: saved as every bake saves (:class:`warpskin.atomic.atomic_write_path`: a
    temporary, USD's save, fsync, rename), so the bytes are on disk when the clock stops, as
    they are when a bake returns; False: USD's save alone (the bytes may still be in the page
    cache).
    """
    from pxr import Usd, Vt

    import warpskin.usd.points as points_module
    from warpskin import Mesh
    from warpskin.atomic import atomic_write_path
    from warpskin.usd.points import PointCacheWriter

    rng = np.random.default_rng(0)
    base = rng.standard_normal((vertices, 3)).astype(np.float32)
    data = [base + np.float32(1e-3 * k) for k in range(frames)]  # distinct: no deduplication
    faces = np.arange(3 * (vertices // 3), dtype=np.int32).reshape(-1, 3)
    mesh = Mesh(base.astype(np.float64), faces)
    original = points_module.vec3f_array
    if from_numpy:
        points_module.vec3f_array = lambda v: Vt.Vec3fArray.FromNumpy(
            np.ascontiguousarray(v, dtype=np.float32))
    best = float("inf")
    try:
        for k in range(repeats):
            path = folder / f"writer_{k}.usdc"
            t0 = time.perf_counter()
            with atomic_write_path(path) if durable else nullcontext(path) as target:
                stage = Usd.Stage.CreateNew(str(target))
                writer = PointCacheWriter(stage, "/mesh", mesh)
                for f, values in enumerate(data):
                    writer.write_frame(f, values, values)
                stage.GetRootLayer().Save()
                del stage, writer
            best = min(best, time.perf_counter() - t0)
            path.unlink()
    finally:
        points_module.vec3f_array = original
    return best


def writer_breakdown(vertices: int, frames: int, folder: Path) -> dict:
    """Milliseconds per frame of each step of the writer (the profile of docs/BAKE.md)."""
    from pxr import Sdf, Usd, UsdGeom, Vt

    from warpskin.usd.stage import vec3f_array

    rng = np.random.default_rng(1)
    base = rng.standard_normal((vertices, 3)).astype(np.float32)
    data = [base + np.float32(1e-3 * k) for k in range(frames)]
    steps = dict.fromkeys(("FromNumpy (x2)", "view fill (x2)", "Set points+normals",
                           "Set in Sdf.ChangeBlock", "extent", "save"), 0.0)
    path = folder / "breakdown.usdc"
    stage = Usd.Stage.CreateNew(str(path))
    mesh = UsdGeom.Mesh.Define(stage, "/mesh")
    attrs = mesh.GetPointsAttr(), mesh.CreateNormalsAttr(), mesh.GetExtentAttr()
    other = UsdGeom.Mesh.Define(stage, "/other")
    blocked = other.GetPointsAttr(), other.CreateNormalsAttr()
    for f, values in enumerate(data):
        t0 = time.perf_counter()
        Vt.Vec3fArray.FromNumpy(values), Vt.Vec3fArray.FromNumpy(values)
        t1 = time.perf_counter()
        p, n = vec3f_array(values), vec3f_array(values)
        t2 = time.perf_counter()
        attrs[0].Set(p, f)
        attrs[1].Set(n, f)
        t3 = time.perf_counter()
        with Sdf.ChangeBlock():
            blocked[0].Set(p, f)
            blocked[1].Set(n, f)
        t4 = time.perf_counter()
        attrs[2].Set(UsdGeom.PointBased.ComputeExtent(p), f)
        t5 = time.perf_counter()
        for key, dt_ in zip(steps, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)):
            steps[key] += dt_
    other.GetPrim().SetActive(False)
    stage.RemovePrim("/other")
    t0 = time.perf_counter()
    stage.GetRootLayer().Save()
    steps["save"] = time.perf_counter() - t0
    del stage
    path.unlink()
    return {key: 1000 * value / frames for key, value in steps.items()}


def bench_writer(args, folder: Path) -> dict:
    vertices = 100_000
    frames = args.writer_frames
    megabytes = vertices * frames * BYTES_PER_VERTEX / 1e6
    out = {"vertices": vertices, "frames": frames, "megabytes": megabytes, "load": load()}
    for name, from_numpy in (("view", False), ("FromNumpy", True)):
        seconds = writer_seconds(vertices, frames, folder, from_numpy=from_numpy)
        out[name] = {"seconds": seconds, "MB_per_s": megabytes / seconds,
                     "ms_per_frame": 1000 * seconds / frames}
        print(f"writer ({name:9s}) {vertices} vertices x {frames} frames: "
              f"{megabytes / seconds:7.0f} MB/s, {1000 * seconds / frames:6.2f} ms/frame "
              f"(load {load()})")
    out["breakdown_ms_per_frame"] = writer_breakdown(vertices, frames, folder)
    print("writer steps, ms/frame: " + ", ".join(
        f"{key} {value:.3f}" for key, value in out["breakdown_ms_per_frame"].items()))
    return out


def timed_bake(scene, path: Path, device: str, **options) -> dict:
    from warpskin.usd.bake import bake_scene

    result = bake_scene(scene, path, device=device, format="points", **options)
    wall = result.total_seconds - result.setup_seconds
    return {"frames": result.frames, "vertices": result.vertices, "wall_seconds": wall,
            "frames_per_s": result.frames / wall, "setup_seconds": result.setup_seconds,
            "evaluate_ms_per_frame": 1000 * result.evaluate_seconds / result.frames,
            "write_ms_per_frame": 1000 * result.write_seconds / result.frames,
            "frame_source": result.frame_source, "file_size": result.file_size,
            "save_seconds": result.save_seconds,
            "load": load()}


def bench_bake(args, folder: Path) -> dict:
    """The dragon's bake against the writer alone: interleaved, best of ``args.repeats`` each."""
    frames = args.frames
    timed_bake(dragon_scene(3), folder / "warm.usdc", args.device)  # loads the kernels
    bake, writer, cached = None, float("inf"), float("inf")
    for _ in range(args.repeats):
        run = timed_bake(dragon_scene(frames), folder / "dragon.usdc", args.device)
        (folder / "dragon.usdc").unlink()
        if bake is None or run["wall_seconds"] < bake["wall_seconds"]:
            bake = run
        writer = min(writer, writer_seconds(run["vertices"], frames, folder, repeats=1))
        cached = min(cached, writer_seconds(run["vertices"], frames, folder, repeats=1,
                                            durable=False))
    bake["repeats"] = args.repeats
    bake["writer_seconds"] = writer
    bake["writer_seconds_without_fsync"] = cached
    bake["ratio_to_writer"] = bake["wall_seconds"] / writer
    print(f"bake dragon on {args.device}: {frames} frames in {bake['wall_seconds']:.2f} s "
          f"(evaluate {bake['evaluate_ms_per_frame']:.2f}, write {bake['write_ms_per_frame']:.2f}"
          f" ms/frame, save {bake['save_seconds']:.2f} s); writer alone, saved as a bake saves "
          f"(fsync, rename) {writer:.2f} s: {bake['ratio_to_writer']:.2f}x; without the fsync "
          f"{cached:.2f} s (load {load()})")
    return bake


def human_scene(frames: int):
    from warpskin.importers import load_character

    character = load_character(HUMAN)
    return character, character.scene(None, frames=frames)


def tiled_scene(frames: int, copies: int):
    """The human's meshes concatenated and tiled ``copies`` times: one skinned mesh."""
    from warpskin import Mesh
    from warpskin.deform.skin import Skinning
    from warpskin.scene import Scene
    from warpskin.weights import SkinWeights

    _, human = human_scene(frames)
    objects = human.objects
    k = max(o.skinning.weights.influence_count for o in objects)
    points, faces, indices, weights = [], [], [], []
    offset = 0
    diagonal = max(o.mesh.diagonal for o in objects)
    for c in range(copies):
        shift = np.array([0.6 * diagonal * (c % 20), 0.0, 0.6 * diagonal * (c // 20)])
        for obj in objects:
            mesh, w = obj.mesh, obj.skinning.weights
            points.append(mesh.points + shift)
            faces.append(mesh.faces + offset)
            pad = k - w.influence_count
            indices.append(np.pad(w.joint_indices, ((0, 0), (0, pad))))
            weights.append(np.pad(w.joint_weights, ((0, 0), (0, pad))))
            offset += mesh.vertex_count
    mesh = Mesh(np.concatenate(points), np.concatenate(faces), name="crowd_mesh")
    first = objects[0].skinning
    skinning = Skinning(first.skeleton, first.animation,
                        SkinWeights(np.concatenate(indices), np.concatenate(weights)),
                        method=first.method)
    scene = Scene("tiled_human", timeline=human.timeline, up_axis=human.up_axis,
                  meters_per_unit=human.meters_per_unit)
    scene.add(mesh, skinning=skinning, name="tiled")
    return scene


def bench_rig(args, folder: Path) -> dict:
    out = {}
    cases = [("human", lambda: human_scene(args.rig_frames)[1], args.rig_frames),
             ("human_1M", lambda: tiled_scene(args.big_frames, args.copies), args.big_frames)]
    for name, make, frames in cases:
        scene = make()
        vertices = scene.vertex_count
        writer = writer_seconds(vertices, frames, folder, repeats=1)
        row = {"vertices": vertices, "frames": frames, "writer_frames_per_s": frames / writer}
        for source in ("scene", "device"):
            timed_bake(make(), folder / "warm.usdc", args.device, frame_source=source)
            row[source] = timed_bake(make(), folder / f"{name}.usdc", args.device,
                                     frame_source=source)
            (folder / f"{name}.usdc").unlink()
            print(f"{name} ({vertices} vertices, {frames} frames) on {args.device}, "
                  f"{source:6s} source: {row[source]['frames_per_s']:7.1f} frames/s "
                  f"(evaluate {row[source]['evaluate_ms_per_frame']:.2f}, write "
                  f"{row[source]['write_ms_per_frame']:.2f} ms/frame); writer ceiling "
                  f"{row['writer_frames_per_s']:.1f} frames/s (load {load()})")
        out[name] = row
    return out


def rss_child(frames: int, budget: int | None, path: str, scene_name: str, copies: int) -> None:
    """Bake ``scene_name`` in this (fresh) process; print its peak RSS in MB as JSON."""
    import warp as wp

    wp.config.quiet = True
    from warpskin.usd.bake import bake_scene

    scene = dragon_scene(frames) if scene_name == "dragon" else tiled_scene(frames, copies)
    result = bake_scene(scene, path, device="cpu", memory_budget=budget, format="points")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux
    size = result.file_size
    print(json.dumps({"frames": frames, "peak_rss_mb": peak, "chunks": result.chunks,
                      "bytes": size, "seconds": result.total_seconds}))


def bench_rss(args, folder: Path) -> list[dict]:
    rows = []
    runs = [(n, None) for n in args.rss_frames]
    runs += [(n, 10**15) for n in args.rss_frames if n <= args.rss_single_max]
    for frames, budget in runs:
        out = folder / f"rss_{frames}.usdc"
        command = [sys.executable, __file__, "--rss-child", str(frames), "--rss-path", str(out),
                   "--rss-scene", args.rss_scene, "--copies", str(args.copies)]
        if budget is not None:
            command += ["--rss-budget", str(budget)]
        before = load()
        done = subprocess.run(command, capture_output=True, text=True, check=True)
        row = json.loads(done.stdout.strip().splitlines()[-1])
        row["budget"] = "unbounded (one file)" if budget else "default (1 GB)"
        row["load"] = f"{before} -> {load()}"
        rows.append(row)
        print(f"rss {args.rss_scene} {frames:5d} frames, budget {row['budget']}: peak "
              f"{row['peak_rss_mb']:6.0f} MB, {row['chunks']} chunk(s), "
              f"{row['bytes'] / 1e6:.0f} MB written, {row['seconds']:.0f} s (load {row['load']})")
        for leftover in folder.glob("rss_*"):
            if leftover.is_dir():
                for f in leftover.iterdir():
                    f.unlink()
                leftover.rmdir()
            else:
                leftover.unlink()
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--what", default="writer,bake,rig",
                        help="comma-separated sections: writer, bake, rig, rss")
    parser.add_argument("--frames", type=int, default=60, help="dragon bake frames")
    parser.add_argument("--repeats", type=int, default=3,
                        help="dragon bake and writer runs, interleaved; the best of each")
    parser.add_argument("--writer-frames", type=int, default=60)
    parser.add_argument("--rig-frames", type=int, default=100, help="human bake frames")
    parser.add_argument("--big-frames", type=int, default=10, help="1M character frames")
    parser.add_argument("--copies", type=int, default=332, help="tiles of the 1M character")
    parser.add_argument("--rss-frames", type=lambda s: [int(x) for x in s.split(",")],
                        default=[100, 1000], help="frame counts of the rss section")
    parser.add_argument("--rss-single-max", type=int, default=1000,
                        help="largest frame count also baked as one file (unbounded budget)")
    parser.add_argument("--rss-scene", choices=("dragon", "human_1M"), default="dragon",
                        help="the scene of the rss section")
    parser.add_argument("--folder", help="scratch folder (default: a temporary one)")
    parser.add_argument("--json", help="write the figures here")
    parser.add_argument("--rss-child", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--rss-budget", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--rss-path", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    if args.rss_child is not None:
        rss_child(args.rss_child, args.rss_budget, args.rss_path, args.rss_scene, args.copies)
        return 0
    import warp as wp

    wp.config.quiet = True
    wp.init()
    from warpskin.devices import get_device

    get_device(args.device)
    results: dict = {"date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
                     "device": args.device, "cores": os.cpu_count(), "load_before": load(),
                     "command": "python tools/bench_bake.py " + " ".join(sys.argv[1:])}
    sections = {"writer": bench_writer, "bake": bench_bake, "rig": bench_rig, "rss": bench_rss}
    with tempfile.TemporaryDirectory(dir=args.folder) as scratch:
        for name in args.what.split(","):
            results[name] = sections[name](args, Path(scratch))
    results["load_after"] = load()
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
