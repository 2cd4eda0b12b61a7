"""Crowd benchmark: N instances of the shared human (or the pig) in one launch per stage.

Compares, per frame of N characters:

* ``warpskin crowd`` — :meth:`warpskin.crowd.CrowdModel.step`: pose sampling, FK and LBS for
  all instances (three launches), with and without skinned normals;
* ``warpskin crowd skin only`` — the one LBS launch over all instances' vertices;
* ``python loop`` — a Python loop over N single characters, each mesh a
  :class:`warpskin.deform.skin.Skinning` (host pose sampling, FK and LBS launches per mesh);
* ``PyTorch batched LBS`` — the same skinning matrices (from the crowd's FK) blended by
  PyTorch over all instances at once (``(N, V)`` gather and blend, no FK, no sampling).

Figures: milliseconds per frame (median of the timed frames), frames per second and skinned
vertices per second. Needs warp, numpy, usd-core (warpskin's importer), torch and warpskin;
the human is ``--human PATH`` or ``$WARPSKIN_HUMAN`` (default ``rigged/bcn_human.glb`` in
``$WARPSKIN_SHARED_DATA`` or in ``../shared/data`` beside the checkout); without it (or without
the glTF importer) the pig is used and the JSON says so.

    python tools/bench_crowd.py --device cpu --instances 1000 --json out.json
    python tools/bench_crowd.py --device cuda:0 --instances 1000 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_HUMAN = (Path(os.environ.get("WARPSKIN_SHARED_DATA") or ROOT.parent / "shared" / "data")
                 / "rigged" / "bcn_human.glb")


def lscpu_model() -> str:
    try:
        text = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return platform.processor() or "unknown CPU"
    for line in text.splitlines():
        if line.startswith("Model name:"):
            return line.split(":", 1)[1].strip()
    return "unknown CPU"


def load_rig(kind: str, human: Path):
    """``(CrowdRig, what)``: the human when asked and available, else the pig."""
    sys.path.insert(0, str(ROOT / "scenes"))
    from crowd import human_rig, pig_rig  # scenes/crowd.py

    if kind == "human":
        try:
            return human_rig(human), f"shared human {human.name}"
        except Exception as exc:  # noqa: BLE001 - missing file or importer: say so, use the pig
            print(f"human unavailable ({type(exc).__name__}: {exc}); using the pig",
                  file=sys.stderr)
    return pig_rig(), "pig (pig.off, 17 joints)"


def make_crowd(rig, count: int, spacing: float = 1.5):
    from warpskin.crowd import Crowd
    from warpskin.transforms import translation_matrix

    clip = next(iter(rig.clips.values()))
    side = int(np.ceil(np.sqrt(count)))
    instances = [(rig.name, clip.name, clip.duration * ((k * 0.6180339887) % 1.0),
                  translation_matrix((spacing * (k % side), 0.0, spacing * (k // side))))
                 for k in range(count)]
    return Crowd("bench", [rig], instances, normals=True), clip


def timed(run, sync, frames: int) -> float:
    """Median seconds of ``frames`` calls of ``run(frame)`` (one untimed warm-up call)."""
    run(0)
    sync()
    samples = []
    for f in range(1, frames + 1):
        start = time.perf_counter()
        run(f)
        sync()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)


def bench(args) -> dict:
    import warp as wp

    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    wp.init()
    import warpskin.launch as launch

    if args.threads:
        launch.set_cpu_thread_count(args.threads)
    device = wp.get_device(args.device)

    def sync():
        wp.synchronize_device(device)

    rig, what = load_rig(args.rig, Path(args.human))
    crowd, clip = make_crowd(rig, args.instances)
    start = time.perf_counter()
    model = crowd.finalize(device)
    setup_s = time.perf_counter() - start
    fps = 30.0
    vertices = model.vertex_count
    rows = []

    def row(name: str, seconds: float, note: str = "", vertex_count: int = vertices) -> None:
        rows.append({"case": name, "ms_per_frame": 1e3 * seconds, "fps": 1.0 / seconds,
                     "vertices_per_s": vertex_count / seconds, "note": note})
        print(f"{name:34s} {1e3 * seconds:9.2f} ms/frame {1.0 / seconds:9.1f} fps "
              f"{vertex_count / seconds / 1e6:9.1f} M vertices/s {note}", flush=True)

    row("warpskin crowd (points + normals)", timed(lambda f: model.step(f / fps), sync,
                                                   args.frames), "3 launches")
    crowd.normals = False  # the same buffers; the kernel skips the normals
    row("warpskin crowd (points)", timed(lambda f: model.step(f / fps), sync, args.frames),
        "3 launches")
    row("warpskin crowd skin only", timed(lambda f: model.skin(), sync, args.frames),
        "1 LBS launch")
    model.step(0.5)
    sync()
    reference = model.all_points()

    result = {
        "rig": what,
        "instances": args.instances,
        "vertices_per_instance": rig.vertex_count,
        "joints_per_instance": rig.joint_count,
        "vertices": vertices,
        "joints": model.joint_count,
        "clip": {"name": clip.name, "duration": clip.duration, "samples": clip.sample_count()},
        "device": str(device),
        "device_name": device.name if not device.is_cpu else lscpu_model(),
        "cpu": lscpu_model(),
        "cpu_threads": launch.cpu_thread_count(),
        "load_average_before": os.getloadavg(),
        "setup_seconds": setup_s,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "warp": wp.__version__,
        "rows": rows,
    }
    try:
        torch_rows = bench_torch(model, device, args, reference)
    except Exception as exc:  # noqa: BLE001 - e.g. a CPU-only torch beside a GPU: report, go on
        print(f"PyTorch rows failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        result["torch_error"] = f"{type(exc).__name__}: {exc}"
        torch_rows = []
    for torch_row in torch_rows:
        row(*torch_row)
    loop_count = min(args.loop_instances or args.instances, args.instances)
    loop_seconds = bench_loop(crowd, device, loop_count, args.loop_frames, sync)
    scale = args.instances / loop_count
    row("python loop of single characters", loop_seconds * scale,
        f"{loop_count} characters timed" + ("" if scale == 1 else f", scaled ×{scale:g}"))
    result["load_average_after"] = os.getloadavg()
    return result


def bench_torch(model, device, args, reference) -> list[tuple[str, float, str]]:
    """``(name, seconds, note)`` rows of PyTorch's batched LBS with the crowd's matrices.

    Two formulations over all ``N`` instances at once: SMPL's dense ``(V, J)`` weight matrix
    times the ``(N, J, 12)`` matrices (one GEMM), and a four-influence gather
    (``index_select``) and blend. Both then apply the blended ``3 × 4`` to the bind points.
    """
    try:
        import torch
    except ImportError:
        print("torch not installed: no PyTorch rows", file=sys.stderr)
        return []
    if device.is_cpu:
        torch.set_num_threads(args.threads or os.cpu_count() or 1)
        dev = torch.device("cpu")
    else:
        dev = torch.device(f"cuda:{device.ordinal}")
    n = model.instance_count
    v = model.rig_points.shape[0]
    j = model.joint_count // n
    skin = model.joint_skin.numpy().reshape(n, j, 4, 4)[:, :, :3, :].reshape(n, j, 12)
    m = torch.from_numpy(np.ascontiguousarray(skin)).to(dev)
    indices = model.rig_joint_indices.numpy().astype(np.int64)
    weights = model.rig_joint_weights.numpy()
    dense = np.zeros((v, j), np.float32)
    np.add.at(dense, (np.arange(v)[:, None], indices), weights)
    wd = torch.from_numpy(dense).to(dev)
    idx = torch.from_numpy(indices).to(dev)
    w = torch.from_numpy(weights).to(dev)
    p = torch.from_numpy(model.rig_points.numpy()).to(dev)
    box = {}

    def apply(blend):
        t = blend.view(n, v, 3, 4)
        return (t[..., :3] * p[None, :, None, :]).sum(-1) + t[..., 3]

    def run_dense(_f):
        with torch.no_grad():
            box["y"] = apply(torch.matmul(wd, m))  # (V, J) @ (N, J, 12) -> (N, V, 12)

    def run_gather(_f):
        with torch.no_grad():
            blend = w[None, :, 0, None] * torch.index_select(m, 1, idx[:, 0])
            for k in range(1, 4):
                blend += w[None, :, k, None] * torch.index_select(m, 1, idx[:, k])
            box["y"] = apply(blend)

    def sync():
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)

    threads = f"{torch.get_num_threads()} threads" if dev.type == "cpu" else "GPU"
    rows = []
    for name, run, what in (("PyTorch batched LBS, dense W", run_dense,
                             "SMPL-style (V, J) weights @ (N, J, 12), one GEMM"),
                            ("PyTorch batched LBS, gather", run_gather,
                             "4 index_select gathers + blend")):
        seconds = timed(run, sync, args.frames)
        error = float(np.abs(box["y"].reshape(-1, 3).cpu().numpy() - reference).max())
        rows.append((name, seconds, f"{what}, {threads}; max |Δ| vs crowd {error:.1e} m"))
    return rows


def bench_loop(crowd, device, count: int, frames: int, sync) -> float:
    """Median seconds per frame of a Python loop over ``count`` single characters."""
    import warp as wp

    from warpskin.deform.skin import Skinning
    from warpskin.timeline import FrameTime

    characters = []
    for inst in crowd.instances[:count]:
        rig = crowd.rigs[inst.rig]
        clip = rig.clips[inst.clip]
        parts = []
        for part in rig.parts:
            skinning = Skinning(rig.skeleton, clip.animation, part.weights)
            skinning.bind(part.mesh, device)
            rest = part.mesh.to_device(device).points
            parts.append((skinning, rest, wp.empty_like(rest)))
        characters.append((inst, clip, parts))

    def run(f):
        seconds = f / 30.0
        for inst, clip, parts in characters:
            clip_time = (inst.offset + inst.speed * seconds) % max(clip.duration, 1e-9)
            time_value = FrameTime(frame=f, seconds=clip_time, t=clip_time)
            for skinning, rest, out in parts:
                skinning.apply(rest, out, time_value)

    return timed(run, sync, frames)


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", help="cpu or cuda:0")
    parser.add_argument("--instances", type=int, default=1000)
    parser.add_argument("--frames", type=int, default=20, help="timed frames per case")
    parser.add_argument("--rig", choices=("human", "pig"), default="human")
    parser.add_argument("--human", default=os.environ.get("WARPSKIN_HUMAN", str(DEFAULT_HUMAN)),
                        help="the human's glTF file (default $WARPSKIN_HUMAN or the shared one)")
    parser.add_argument("--loop-instances", type=int, default=0,
                        help="characters in the Python loop case (default all; fewer are "
                        "timed and scaled up linearly)")
    parser.add_argument("--loop-frames", type=int, default=3)
    parser.add_argument("--threads", type=int, default=0, help="CPU threads (default: cores)")
    parser.add_argument("--json", help="write the figures as JSON here")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    result = bench(args)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
