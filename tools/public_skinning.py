"""Public skinning (checked, layout picked) against the bare per-frame launch (issue 18 item 1).

For LBS and DQS points and normals at ``--vertices`` (4 influences, ``--joints`` rigid joints
of the bench, coherent or random influences as tools/lbs_layouts.py makes them) it times
``warpskin.skinning.skin_points`` / ``skin_normals`` against ``launch_skin`` on the same
buffers, and ``skin_mesh`` against itself with its checks switched off. On CUDA each call is
also captured into a CUDA graph and replayed (the public calls copy nothing to the host, so
they capture). Medians of ``--repeat`` (CUDA: device events around ``--inner`` calls); the
load average is printed beside the figures.

    python tools/public_skinning.py --device cuda:0 --vertices 10000000
    python tools/public_skinning.py --device cpu --vertices 2621442 --threads 2
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lbs_layouts import Timer, add_timer_options, make_indices  # noqa: E402 - the peer tool's helpers


def _rig(wp, device, vertices, joints, pattern, seed=18):
    rng = np.random.default_rng(seed)
    idx, w, mats = make_indices(vertices, joints, pattern)  # the bench's rigid matrices
    points = rng.uniform(-1, 1, (vertices, 3)).astype(np.float32)
    normals = points / np.linalg.norm(points, axis=1, keepdims=True)
    return dict(
        points=wp.array(points, dtype=wp.vec3, device=device),
        normals=wp.array(normals, dtype=wp.vec3, device=device),
        indices=wp.array(idx.astype(np.int32), dtype=wp.int32, device=device),
        weights=wp.array(w.astype(np.float32), dtype=wp.float32, device=device),
        skin=wp.array(np.asarray(mats, np.float32), dtype=wp.mat44, device=device),
    )


def _cases(wp, rig):
    """``(name, bare, public)`` callables on shared buffers, and the output buffer."""
    from warpskin import skinning as sk

    p, n, idx, w, skin = (rig[k] for k in ("points", "normals", "indices", "weights", "skin"))
    vi, vw = sk.influence_views(idx, w)
    out = wp.empty_like(p)
    dq = sk.DualQuatBuffers.allocate(skin.shape[0], p.device)
    sk.convert_skin_dual_quats(skin, out=dq)
    rigid, aligned = dq.all_rigid(), dq.aligned()  # what a host-side choice would pick

    def lbs_bare():
        sk.launch_skin(p, vi, vw, skin, out, method="lbs")

    def lbs_public():
        sk.skin_points(p, idx, w, skin, method="lbs", out=out)

    def lbsn_bare():
        sk.launch_skin(n, vi, vw, skin, out, method="lbs", normals=True)

    def lbsn_public():
        sk.skin_normals(n, idx, w, skin, method="lbs", out=out)

    def dqs_bare():
        sk.convert_skin_dual_quats(skin, out=dq)
        sk.launch_skin(p, vi, vw, skin, out, method="dqs", dual_quats=dq, rigid=rigid,
                       aligned=aligned)

    def dqs_public():
        sk.convert_skin_dual_quats(skin, out=dq)
        sk.skin_points(p, idx, w, skin, method="dqs", dual_quats=dq, out=out)

    def dqsn_bare():
        sk.convert_skin_dual_quats(skin, out=dq)
        sk.launch_skin(n, vi, vw, skin, out, method="dqs", normals=True, dual_quats=dq)

    def dqsn_public():
        sk.convert_skin_dual_quats(skin, out=dq)
        sk.skin_normals(n, idx, w, skin, method="dqs", dual_quats=dq, out=out)

    def dqss_bare():
        sk.convert_skin_dual_quats(skin, out=dq)
        sk.launch_skin(p, vi, vw, skin, out, method="dqs", dual_quats=dq, rigid=False,
                       aligned=aligned)

    def dqss_public():
        sk.convert_skin_dual_quats(skin, out=dq)
        sk.skin_points(p, idx, w, skin, method="dqs", dual_quats=dq, rigid=False, out=out)

    return [
        ("LBS points", lbs_bare, lbs_public),
        ("LBS normals", lbsn_bare, lbsn_public),
        (f"DQS points (rigid={rigid}, aligned={aligned})", dqs_bare, dqs_public),
        ("DQS points with stretch (rigid=False)", dqss_bare, dqss_public),
        ("DQS normals", dqsn_bare, dqsn_public),
    ], out


def _skin_mesh_case(vertices, joints, device):
    """``skin_mesh`` of a chain rig, with and without its checks (monkeypatched off)."""
    from warpskin import skinning as sk
    from warpskin.mesh import Mesh
    from warpskin.skeleton import Skeleton
    from warpskin.weights import SkinWeights

    rng = np.random.default_rng(5)
    points = rng.uniform(-1, 1, (vertices, 3))
    mesh = Mesh(points, np.array([[0, 1, 2]], dtype=np.int32))
    names = [f"j{k}" for k in range(joints)]
    positions = np.stack([np.linspace(-1, 1, joints), np.zeros(joints), np.zeros(joints)], 1)
    skeleton = Skeleton.from_positions(names, [None, *names[:-1]], positions)
    idx, w, _ = make_indices(vertices, joints, "coherent")
    weights = SkinWeights(idx.astype(np.int32), w.astype(np.float32))
    local = skeleton.rest_local.copy()

    def public():
        sk.skin_mesh(mesh, skeleton, weights, local, device=device)

    def unchecked():
        saved = sk._check_joint_skin, sk._check_joint_indices, sk.check
        sk._check_joint_skin = sk._check_joint_indices = sk.check = lambda *a, **k: None
        try:
            sk.skin_mesh(mesh, skeleton, weights, local, device=device)
        finally:
            sk._check_joint_skin, sk._check_joint_indices, sk.check = saved

    return unchecked, public


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda:0")
    parser.add_argument("--vertices", type=int, default=10_000_000)
    parser.add_argument("--joints", type=int, default=64)
    parser.add_argument("--repeat", type=int, default=9)
    parser.add_argument("--pattern", choices=("coherent", "random"), default="coherent",
                        help="joints of neighbouring vertices (tools/lbs_layouts.py)")
    parser.add_argument("--inner", type=int, default=20, help="calls per CUDA timing")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--mesh-vertices", type=int, default=None,
                        help="skin_mesh size (default: --vertices)")
    add_timer_options(parser)
    parser.add_argument("--profile", action="store_true",
                        help="run each case once, bare then public (for ncu), and stop")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)

    import warp as wp

    wp.config.quiet = True
    wp.init()
    import warpskin.launch as launch

    launch.set_cpu_thread_count(args.threads)
    device = wp.get_device(args.device)
    timer = Timer(wp, device, args.repeat, args.stat, args.clock)
    load = os.getloadavg()
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    print(f"{device.name} ({device}), {args.vertices} vertices, J={args.joints} "
          f"({args.pattern}), {args.clock} clock, "
          f"{launch.cpu_thread_count()} CPU threads, {stamp}, load {load[0]:.2f} "
          f"{load[1]:.2f} {load[2]:.2f}", flush=True)
    rig = _rig(wp, device, args.vertices, args.joints, args.pattern)
    cases, out = _cases(wp, rig)
    rows = []
    if args.profile:
        for name, bare, public in cases:
            bare()
            public()
            wp.synchronize_device(device)
            print(f"profiled {name}: bare, then public", flush=True)
        return 0
    for name, bare, public in cases:
        bare()
        want = out.numpy().copy()
        public()
        same = bool(np.array_equal(out.numpy(), want))
        row = dict(case=name, bare_ms=timer.time(bare, args.inner) * 1e3,
                   public_ms=timer.time(public, args.inner) * 1e3, same_bits=same)
        if device.is_cuda:
            row["bare_graph_ms"] = timer.time_graph(bare, args.inner) * 1e3
            row["public_graph_ms"] = timer.time_graph(public, args.inner) * 1e3
        rows.append(row)
        graph = ("" if not device.is_cuda else
                 f"  graph {row['bare_graph_ms']:7.3f} / {row['public_graph_ms']:7.3f} ms "
                 f"({row['public_graph_ms'] / row['bare_graph_ms']:.3f}x)")
        print(f"{name:40s} bare {row['bare_ms']:8.3f} ms  public {row['public_ms']:8.3f} ms "
              f"({row['public_ms'] / row['bare_ms']:.3f}x){graph}  same bits {same}",
              flush=True)
    from warpskin import skinning as sk

    sk.check(device)
    del rig, cases, out
    unchecked, public = _skin_mesh_case(args.mesh_vertices or args.vertices, args.joints,
                                        device)
    row = dict(case="skin_mesh (unchecked vs checked)",
               bare_ms=timer.time(unchecked, 1) * 1e3, public_ms=timer.time(public, 1) * 1e3)
    rows.append(row)
    print(f"{row['case']:40s} bare {row['bare_ms']:8.3f} ms  public {row['public_ms']:8.3f} ms "
          f"({row['public_ms'] / row['bare_ms']:.3f}x)", flush=True)
    load_end = os.getloadavg()
    print(f"load at the end {load_end[0]:.2f} {load_end[1]:.2f} {load_end[2]:.2f}")
    if args.json is not None:
        args.json.write_text(json.dumps(dict(device=device.name, vertices=args.vertices,
                                             joints=args.joints, date=stamp, load=load,
                                             load_end=load_end, rows=rows), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
