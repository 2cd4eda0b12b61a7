"""Dynamics benchmark: spring bones (10,000 chains of 8 joints) and jiggle (1M vertices) per step.

Spring bones, per step of every chain (two colliders each: a sphere and a capsule):

* ``warpskin SpringModel.step`` — :meth:`warpskin.dynamics.SpringModel.step` on the device
  skeleton (links posed, FK, colliders placed, one launch over every chain, FK);
* ``three-vrm-springbone (Node)`` — the reference implementation's
  ``VRMSpringBoneManager.update`` on the same rig built in three.js
  (``tools/js/springbone_bench.mjs``; one core, float64), when Node is present.

Jiggle, per step of every vertex:

* ``warpskin Jiggle.step`` — one launch (``--jiggle-substeps`` implicit steps inside);
* ``numpy`` — the same implicit Euler vectorized with numpy float32 on the host.

Figures: milliseconds per step (median of the timed steps) and elements per second, with the
machine, the load average before and after, and the ratios to the peers.

    python tools/bench_dynamics.py --device cpu --json out.json
    python tools/bench_dynamics.py --device cuda:0 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def chain_rig(chains: int, joints: int):
    """The benchmark rig: a root, per chain a base and ``joints + 1`` nodes 0.05 m apart."""
    from warpskin.dynamics import Collider, ColliderGroup, SpringChain, SpringSet
    from warpskin.skeleton import Skeleton
    from warpskin.transforms import translation_matrix

    names, parents, rest = ["root"], [-1], [np.eye(4)]
    springs, colliders, groups = [], [], []
    for c in range(chains):
        base = len(names)
        names.append(f"b{c}")
        parents.append(0)
        rest.append(translation_matrix(((c % 100) * 0.3, 1.0, (c // 100) * 0.3)))
        chain = []
        for j in range(joints + 1):
            chain.append(f"c{c}_{j}")
            parents.append(base if j == 0 else len(names) - 1)
            names.append(chain[-1])
            rest.append(translation_matrix((0, 0, -0.05) if j == 0 else (0, -0.05, 0)))
        colliders += [Collider(f"b{c}", "sphere", offset=(0, 0, 0.05), radius=0.08),
                      Collider(f"b{c}", "capsule", offset=(0, -0.3, 0.05), tail=(0, 0.1, 0.05),
                               radius=0.05)]
        groups.append(ColliderGroup([2 * c, 2 * c + 1]))
        springs.append(SpringChain(chain, stiffness=1.0, drag=0.4, gravity_power=0.5,
                                   hit_radius=0.02, collider_groups=[c]))
    skeleton = Skeleton(names, parents, np.stack(rest), single_root=True)
    return skeleton, SpringSet(springs, colliders, groups)


def timed(step, sync, count: int) -> float:
    """Median seconds of ``count`` calls of ``step(k)`` (after two warm-up calls)."""
    for k in range(2):
        step(k)
    sync()
    times = []
    for k in range(count):
        start = time.perf_counter()
        step(k + 2)
        sync()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def bench_springs(args, device, sync) -> list[dict]:
    import warp as wp

    from warpskin.dynamics import SpringModel
    from warpskin.transforms import translation_matrix

    skeleton, springs = chain_rig(args.chains, args.joints)
    model = SpringModel(skeleton, springs, device)
    dev = skeleton.to_device(device)
    states = [model.state(), model.state()]
    model.init(states[0], dev)
    roots = wp.array(np.stack([translation_matrix((0.3 * np.sin(f / 10), 0, 0.2 * np.sin(f / 7)))
                               for f in range(64)]).astype(np.float32), dtype=wp.mat44,
                     device=device)

    def step(k: int) -> None:
        wp.copy(dev.local, roots, dest_offset=0, src_offset=k % 64, count=1)
        model.step(states[k % 2], states[(k + 1) % 2], 1.0 / 60.0, dev)

    seconds = timed(step, sync, args.steps)
    links = model.link_count
    rows = [{"name": "warpskin SpringModel.step", "ms": 1e3 * seconds,
             "joints_per_s": links / seconds}]
    node = shutil.which("node")
    script = ROOT / "tools" / "js" / "springbone_bench.mjs"
    if node and (ROOT / "node_modules" / "@pixiv" / "three-vrm-springbone").is_dir():
        out = subprocess.run([node, str(script), str(args.chains), str(args.joints),
                              str(args.node_steps)], capture_output=True, text=True,
                             timeout=1800, check=True, cwd=ROOT)
        ms = json.loads(out.stdout.strip().splitlines()[-1])["ms_per_update"]
        rows.append({"name": "three-vrm-springbone 3.5.5 (Node, 1 core)", "ms": ms,
                     "joints_per_s": links / (ms / 1e3)})
    return rows


def bench_jiggle(args, device, sync) -> list[dict]:
    import warp as wp

    from warpskin.dynamics import Jiggle
    from warpskin.mesh import Mesh

    n = args.vertices
    rng = np.random.default_rng(7)
    rest = rng.normal(size=(n, 3)).astype(np.float32)
    jiggle = Jiggle(rng.uniform(0, 1, size=n), substeps=args.jiggle_substeps)
    jiggle.bind(Mesh(rest.astype(np.float64), np.array([[0, 1, 2]], np.int32)), device)
    targets = [wp.array(rest + 0.01 * k, dtype=wp.vec3, device=device) for k in range(4)]
    out = wp.empty(n, dtype=wp.vec3, device=device)
    jiggle.reset(targets[0], out)

    def step(k: int) -> None:
        jiggle.step(targets[k % 4], out, 1.0 / 60.0)

    seconds = timed(step, sync, args.steps)
    rows = [{"name": f"warpskin Jiggle.step ({args.jiggle_substeps} substeps)",
             "ms": 1e3 * seconds, "vertices_per_s": n / seconds}]
    k_, c_, h = jiggle.stiffness, jiggle.damping, 1.0 / 60.0 / args.jiggle_substeps
    x = rest.copy()
    v = np.zeros_like(x)
    w = jiggle.weights.astype(np.float32)[:, None]
    prev = rest.copy()
    host_targets = [rest + 0.01 * k for k in range(4)]

    def numpy_step(k: int) -> None:
        nonlocal x, v, prev
        s1 = host_targets[k % 4]
        u = (s1 - prev) / np.float32(1 / 60)
        denominator = np.float32(1 + h * c_ + h * h * k_)
        for m in range(args.jiggle_substeps):
            s = prev + (s1 - prev) * np.float32((m + 1) / args.jiggle_substeps)
            v = (v + np.float32(h * k_) * (s - x) + np.float32(h * c_) * u) / denominator
            x = x + np.float32(h) * v
        _ = s1 + w * (x - s1)
        prev = s1

    seconds = timed(numpy_step, lambda: None, max(3, args.steps // 4))
    rows.append({"name": "numpy float32 (host)", "ms": 1e3 * seconds,
                 "vertices_per_s": n / seconds})
    return rows


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--chains", type=int, default=10000)
    parser.add_argument("--joints", type=int, default=8)
    parser.add_argument("--vertices", type=int, default=1_000_000)
    parser.add_argument("--jiggle-substeps", type=int, default=1)
    parser.add_argument("--steps", type=int, default=20, help="timed steps per measurement")
    parser.add_argument("--node-steps", type=int, default=5, help="timed updates in Node")
    parser.add_argument("--json", help="write the results here")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    sys.path.insert(0, str(ROOT / "tools"))
    import warp as wp
    from bench_crowd import lscpu_model

    wp.config.quiet = True
    wp.init()
    device = wp.get_device(args.device)

    def sync():
        wp.synchronize_device(device)

    result = {"device": str(device), "device_name": device.name if device.is_cuda else
              lscpu_model(), "cpu_count": os.cpu_count(), "load_average_before": os.getloadavg(),
              "chains": args.chains, "joints_per_chain": args.joints, "vertices": args.vertices}
    result["springs"] = bench_springs(args, device, sync)
    result["jiggle"] = bench_jiggle(args, device, sync)
    result["load_average_after"] = os.getloadavg()
    for key in ("springs", "jiggle"):
        rows = result[key]
        for row in rows[1:]:
            row["warpskin_speedup"] = row["ms"] / rows[0]["ms"]
        for row in rows:
            print(f"{key:8} {row['name']:44} {row['ms']:10.2f} ms/step"
                  + (f"  (warpskin {row['warpskin_speedup']:.1f}x)" if "warpskin_speedup" in row
                     else ""))
    print(f"load average before {result['load_average_before']}, after "
          f"{result['load_average_after']}")
    if args.json:
        from warpskin.atomic import atomic_write_path

        with atomic_write_path(args.json) as tmp:
            Path(tmp).write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
