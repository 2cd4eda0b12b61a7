"""Scale figures of ``warpskin batch`` (docs/BATCH.md): one long take of the 100k dragon.

This file is also the scene it bakes (``build_scene``: the Stanford dragon, 100,250 vertices,
with a travelling wave along its normals and a slow twist). It bakes ``--frames`` frames
(default 2,000) once in a single process (``warpskin bake``) and then with ``warpskin batch``
on 1, 2 and 4 local workers, checks that every stitched take equals the single bake at every
``--check-every``-th frame, prints a table and deletes the outputs.

    .venv/bin/python tools/batch_scale.py [--frames 2000] [--workers 1 2 4] [--chunk-frames N]

The outputs go to a temporary folder on local disk (``--out`` to choose; removed at the end
unless ``--keep``). The machine's load (``uptime``) is printed before and after: on a shared
machine the figures are pessimistic.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DRAGON = ROOT.parent / "shared" / "data" / "meshes" / "dragon_100k.ply"


def build_scene(frames: int = 2000, fps: float = 30.0):
    """The 100k dragon with a travelling normal wave and a slow twist (scene for the figures)."""
    import numpy as np

    from warpskin import Mesh, Timeline
    from warpskin.deform.rigid import Twist
    from warpskin.deform.surface import Wave
    from warpskin.scene import Scene

    mesh = Mesh.load(DRAGON)
    lo, hi = mesh.points.min(axis=0), mesh.points.max(axis=0)
    size = float(np.linalg.norm(hi - lo))
    scene = Scene("dragon", timeline=Timeline(frames, fps),
                  description="Stanford dragon (100k) with a travelling wave and a twist.")
    scene.add(mesh, deformers=[
        Wave(0.004 * size, 20.0, direction="normal", travel_direction=(1.0, 0.0, 0.0),
             wavenumber=2.0 * np.pi * 4.0 / size, normals="rest"),
        Twist(lambda t: np.sin(2.0 * np.pi * t) / size, axis=(0.0, 1.0, 0.0),
              center=tuple((lo + hi) / 2.0)),
    ])
    return scene


def uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "uptime unavailable"


def run(cmd: list[str], env: dict[str, str]) -> tuple[float, subprocess.CompletedProcess]:
    start = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr}")
    return wall, done


def same_frames(take: Path, single: Path, frames: int, every: int) -> bool:
    from pxr import Usd, UsdGeom

    a, b = Usd.Stage.Open(str(take)), Usd.Stage.Open(str(single))
    mesh = next(p.GetPath() for p in b.Traverse() if p.IsA(UsdGeom.Mesh))
    pa = a.GetAttributeAtPath(mesh.AppendProperty("points"))
    pb = b.GetAttributeAtPath(mesh.AppendProperty("points"))
    na = a.GetAttributeAtPath(mesh.AppendProperty("normals"))
    nb = b.GetAttributeAtPath(mesh.AppendProperty("normals"))
    checks = sorted({*range(0, frames, every), frames - 1})
    return all(pa.Get(f) == pb.Get(f) and na.Get(f) == nb.Get(f) for f in checks)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--chunk-frames", type=int, help="frames per chunk (default: by size)")
    parser.add_argument("--check-every", type=int, default=50)
    parser.add_argument("--out", help="output folder (default: a temporary one in /tmp)")
    parser.add_argument("--keep", action="store_true", help="keep the outputs")
    args = parser.parse_args()
    if not DRAGON.is_file():
        sys.exit(f"missing {DRAGON}")
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="batch_scale_", dir="/tmp"))
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "WARP_CACHE_PATH": os.environ.get(
        "WARP_CACHE_PATH", str(ROOT / ".cache" / "warp"))}
    python = sys.executable
    scene_file = Path(__file__).resolve()
    print(f"load before: {uptime()}")
    print(f"{os.cpu_count()} cores; {args.frames} frames of the 100k dragon; outputs in {out}")
    rows = []
    work = 0.0
    try:
        single = out / "single.usdc"
        wall, done = run([python, "-m", "warpskin", "bake", str(scene_file), "-o", str(single),
                          "--frames", str(args.frames), "--no-progress"], env)
        print(done.stdout.strip())
        base = wall
        work = float(re.search(r"total ([0-9.]+) s", done.stdout).group(1))
        rows.append(("single process (warpskin bake)", wall, None, None, None, True))
        for workers in args.workers:
            folder = out / f"w{workers}"
            folder.mkdir()
            job = (f'[[job]]\nscene = "{scene_file}"\noutput = "dragon.usda"\n'
                   f'frames = {args.frames}\n')
            if args.chunk_frames:
                job += f"chunk_frames = {args.chunk_frames}\n"
            (folder / "jobs.toml").write_text(job)
            wall, done = run([python, "-m", "warpskin", "batch", str(folder / "jobs.toml"),
                              "--workers", str(workers), "--json", "--no-progress"], env)
            summary = json.loads(done.stdout)
            result = summary["jobs"][0]
            print(f"{workers} workers: wall {wall:.1f} s, batch {summary['seconds']:.1f} s, "
                  f"{result['chunks']} chunks, busy {result['busy_seconds']:.1f} s, setup "
                  f"{result['setup_seconds']:.1f} s, stitch {result['stitch_seconds']:.2f} s",
                  flush=True)
            ok = same_frames(folder / "dragon.usda", single, args.frames, args.check_every)
            rows.append((f"batch, {workers} worker{'s' if workers > 1 else ''}", wall,
                         summary["seconds"], result, workers, ok))
            if not args.keep:  # each take is ~5 GB: free the disk before the next one
                shutil.rmtree(folder)
    finally:
        print(f"load after: {uptime()}")
        if not args.keep:
            shutil.rmtree(out, ignore_errors=True)
    print()
    print("| run | wall s | speed-up | chunks | cluster start s | chunk setup s (mean) | "
          "per-chunk overhead s | identical |")
    print("|---|---|---|---|---|---|---|---|")
    for name, wall, batch_seconds, result, _workers, ok in rows:
        if result is None:
            print(f"| {name} | {wall:.1f} | 1.00 | - | - | - | - | reference |")
            continue
        chunks = result["chunks"]
        start = wall - batch_seconds
        setup = result["setup_seconds"] / max(chunks, 1)
        # what the chunks cost beyond the single bake's work, per chunk, in worker-seconds
        overhead = (result["busy_seconds"] - work) / max(chunks, 1)
        print(f"| {name} | {wall:.1f} | {base / wall:.2f} | {chunks} | {start:.1f} | "
              f"{setup:.2f} | {overhead:+.2f} | {'yes' if ok else 'NO'} |")


if __name__ == "__main__":
    main()
