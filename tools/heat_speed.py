"""Bone-heat weights of the 100k dragon, 50 joints: wall and CPU seconds per stage, and the load.

The figure of docs/WEIGHTS.md ("Speed and the solver"), reproducible: the dragon
(``dragon_100k.ply`` from the shared data), the synthetic 50-joint skeleton of
``tools/weights_study.py``, K = 4, the default solver. One call first loads (and if needed
compiles) the kernels; then ``--repeats`` timed calls, each on a freshly loaded mesh (no cached
topology: what a user's first call costs once the kernel cache is warm) unless ``--reuse``.
Every row prints the 1-minute load average and the process CPU seconds beside the wall
seconds: on a shared machine the CPU seconds are the work, the wall seconds what the load left
of the cores.

    .venv/bin/python tools/heat_speed.py                   # 2 threads (the cores), 5 repeats
    .venv/bin/python tools/heat_speed.py --threads 1
    taskset -c 0,1 .venv/bin/python tools/heat_speed.py --json heat.json
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from weights_study import SHARED, _quiet, synthetic_skeleton  # noqa: E402 - the study's rig

STAGES = ("weld", "visibility", "laplacian", "factor", "solve", "fallback")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", type=Path, default=SHARED / "meshes" / "dragon_100k.ply")
    parser.add_argument("--joints", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=0, help="CPU launch threads (0: cores)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--reuse", action="store_true",
                        help="time every call on the same Mesh (its topology cached)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)

    _quiet()
    import warpskin.launch as launch
    from warpskin.heat import HeatReport, compute_heat_weights
    from warpskin.mesh import Mesh

    if args.threads:
        launch.set_cpu_thread_count(args.threads)
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    print(f"{args.mesh.name}, {args.joints} joints, device {args.device}, "
          f"{launch.cpu_thread_count()} launch threads, {os.cpu_count()} cores "
          f"({affinity} allowed), {stamp}, load {os.getloadavg()[0]:.2f}", flush=True)
    mesh = Mesh.load(args.mesh)
    skeleton = synthetic_skeleton(mesh, joints=args.joints)
    t, c = time.perf_counter(), time.process_time()
    compute_heat_weights(mesh, skeleton, device=args.device)  # kernels loaded (or compiled)
    print(f"first call (kernel load, this Mesh's topology): {time.perf_counter() - t:.2f} s "
          f"wall, {time.process_time() - c:.2f} s CPU", flush=True)
    rows = []
    for r in range(args.repeats):
        load = os.getloadavg()[0]
        target = mesh if args.reuse else Mesh.load(args.mesh)
        report = HeatReport()
        compute_heat_weights(target, skeleton, device=args.device, report=report)
        wall, cpu = report.seconds, report.cpu_seconds
        rows.append(dict(load=load, seconds=wall, cpu_seconds=cpu))
        print(f"run {r}: load {load:4.2f}  total {wall['total']:.2f} s wall "
              f"{cpu['total']:.2f} s CPU = "
              + " + ".join(f"{k} {wall[k]:.2f}/{cpu[k]:.2f}" for k in STAGES), flush=True)
    walls = [row["seconds"]["total"] for row in rows]
    cpus = [row["cpu_seconds"]["total"] for row in rows]
    loads = [row["load"] for row in rows]
    print(f"median {statistics.median(walls):.2f} s wall (min {min(walls):.2f}), "
          f"{statistics.median(cpus):.2f} s CPU (min {min(cpus):.2f}), "
          f"load {min(loads):.2f}-{max(loads):.2f}")
    if args.json is not None:
        args.json.write_text(json.dumps(dict(mesh=str(args.mesh), joints=args.joints,
                                             threads=launch.cpu_thread_count(), date=stamp,
                                             rows=rows), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
