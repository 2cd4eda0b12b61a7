"""LBS/DQS data layouts against the copy bandwidth: which limit binds, and what a layout buys.

For each joint count and index pattern (``coherent``: neighbouring vertices share their four
joints, as on real rigs; ``random``: four uniformly random joints per vertex), times the
4-influence kernels of ``kernels/skinning.py`` in these layouts:

* ``mat44``    — the default kernel (``skin_points_lbs4_kernel``), joint matrices as 4×4;
* ``rows``     — 3×4 rows per joint (48 B gathered instead of 64: 12 loads instead of 16);
* ``rows_u16`` — rows plus uint16 joint indices (8 B per vertex instead of 16);
* ``half_w``   — float16 weights (8 B per vertex instead of 16; changes the result ~1e-3);
* ``soa``      — rows with structure-of-arrays positions (x, y, z arrays);
* ``sorted``   — any of the above with each vertex's four influences sorted by joint index
  at bind time, so that the k-th gather of neighbouring threads hits the same matrix;
* ``block``    — (CPU only) rows with runs of vertices per thread;
* ``shared``   — the rows of all joints (J ≤ 64) staged once per block of 256 vertices in
  shared memory (a Warp tile), each thread gathering its four from there: 16-byte shared
  loads (12 per vertex) instead of 48 scalar global loads.

and DQS (``skin_points_dqs4_kernel`` through ``skin_points``, conversion included). Every
variant is checked against a float64 reference on a fixed subset of vertices. GPU timings use
CUDA events around 20 back-to-back launches (median of 7); ``graph`` rows replay the same
launches captured as one CUDA graph. ``% copy`` is the op's minimum bytes (56 B per vertex for
int32 indices, 48 B for uint16) over the time, against the measured device-to-device copy.

Usage::

    python tools/lbs_layouts.py --device cuda:0 [--vertices 10000000] [--joints 16,64]
    python tools/lbs_layouts.py --device cpu --vertices 2621442 --threads 2
    python tools/lbs_layouts.py --device cuda:0 --profile   # few launches each, for ncu
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

TOOLS = Path(__file__).resolve().parent
sys.path.insert(0, str(TOOLS))
sys.path.insert(0, str(TOOLS.parent))

import bench_peers as bp  # noqa: E402

CHECK_ROWS = 200_000


def make_indices(vertex_count: int, joint_count: int, pattern: str, seed: int = 8):
    """``(V, 4)`` int32 indices and float32 weights (``bench_peers.make_skin`` for coherent)."""
    skin = bp.make_skin(vertex_count, joint_count, seed)
    if pattern == "coherent":
        return skin.indices, skin.weights, skin.matrices
    rng = np.random.default_rng(seed)
    indices = rng.integers(0, joint_count, (vertex_count, 4)).astype(np.int32)
    while True:  # four distinct random joints per vertex: redraw rows with a repeat
        clash = (indices[:, :, None] == indices[:, None, :]).sum(axis=(1, 2)) > 4
        if not clash.any():
            return indices, skin.weights, skin.matrices
        indices[clash] = rng.integers(0, joint_count, (int(clash.sum()), 4))


def sort_influences(indices: np.ndarray, weights: np.ndarray):
    order = np.argsort(indices, axis=1, kind="stable")
    return np.take_along_axis(indices, order, 1), np.take_along_axis(weights, order, 1)


def reference(points, indices, weights, matrices, rows):
    p = points[rows].astype(np.float64)
    blend = np.einsum("vk,vkij->vij", weights[rows].astype(np.float64), matrices[indices[rows]])
    return np.einsum("vij,vj->vi", blend[:, :3, :3], p) + blend[:, :3, 3]


def add_timer_options(parser) -> None:
    """``--stat`` and ``--clock``: how :class:`Timer` summarizes its repeats."""
    parser.add_argument("--stat", choices=("median", "min"), default="median",
                        help="statistic of the repeats (min resists a loaded machine)")
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="CPU device: wall seconds or process CPU seconds (a loaded host)")


class Timer:
    def __init__(self, wp, device, repeat, stat="median", clock="wall"):
        self.wp, self.device, self.repeat = wp, wp.get_device(device), repeat
        self.stat = statistics.median if stat == "median" else min
        #: CPU timings: wall seconds, or the process's CPU seconds (every thread) for "cpu"
        self.clock = time.process_time if clock == "cpu" else time.perf_counter

    def time(self, run, inner=20):
        """Median seconds of one ``run`` (events around ``inner`` runs on CUDA)."""
        wp = self.wp
        run()
        wp.synchronize_device(self.device)
        samples = []
        for _ in range(self.repeat):
            if self.device.is_cuda:
                start = wp.Event(self.device, enable_timing=True)
                end = wp.Event(self.device, enable_timing=True)
                wp.record_event(start)
                for _ in range(inner):
                    run()
                wp.record_event(end)
                wp.synchronize_event(end)
                samples.append(wp.get_event_elapsed_time(start, end) / 1000.0 / inner)
            else:
                t0 = self.clock()
                run()
                samples.append(self.clock() - t0)
        return self.stat(samples)

    def time_graph(self, run, inner=20):
        wp = self.wp
        run()
        wp.synchronize_device(self.device)
        with wp.ScopedCapture(device=self.device) as capture:
            for _ in range(inner):
                run()
        graph = capture.graph
        return self.time(lambda: wp.capture_launch(graph), inner=1) / inner


def copy_bandwidth(wp, device, mib=1024):
    """Device-to-device ``wp.copy`` in GB/s counting bytes read plus written."""
    n = mib * (1 << 20) // 4
    src = wp.array(np.random.default_rng(0).random(n, dtype=np.float32), device=device)
    dst = wp.empty_like(src)
    seconds = Timer(wp, device, 7).time(lambda: wp.copy(dst, src), inner=10)
    return 2 * src.size * 4 / seconds / 1e9


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda:0")
    parser.add_argument("--vertices", type=int, default=10_000_000)
    parser.add_argument("--joints", default="16,64")
    parser.add_argument("--patterns", default="coherent,random")
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--profile", action="store_true", help="one launch each (ncu)")
    add_timer_options(parser)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)

    import warp as wp

    wp.config.quiet = True
    wp.init()
    from warpskin.kernels import skinning as sk
    from warpskin.kernels import skinning_layouts as lay

    import warpskin.launch as launch
    from warpskin.skinning import DualQuatBuffers, convert_skin_dual_quats, skin_points

    launch.set_cpu_thread_count(args.threads)
    device = wp.get_device(args.device)
    cpu = device.is_cpu
    timer = Timer(wp, device, args.repeat, args.stat, args.clock)
    bandwidth = None if args.profile else (
        copy_bandwidth(wp, device) if not cpu else None
    )
    if cpu and not args.profile:
        import membw

        bandwidth = membw.measure(256) if hasattr(membw, "measure") else None
    v = args.vertices
    rng = np.random.default_rng(1)
    points64 = rng.uniform(-1, 1, (v, 3))
    points = wp.array(points64.astype(np.float32), dtype=wp.vec3, device=device)
    out = wp.empty_like(points)
    rows_check = np.sort(rng.choice(v, min(v, CHECK_ROWS), replace=False))
    scale = float(np.linalg.norm(np.ptp(points64, axis=0)))
    results = []
    print(f"device {device} ({device.name}), V={v:,}, copy bandwidth "
          f"{bandwidth if bandwidth is None else round(bandwidth)} GB/s", flush=True)
    for joints in [int(j) for j in args.joints.split(",")]:
        for pattern in args.patterns.split(","):
            idx_np, w_np, mats = make_indices(v, joints, pattern)
            skin = wp.array(mats.astype(np.float32), dtype=wp.mat44, device=device)
            rows = wp.empty(joints, dtype=lay.mat34, device=device)
            launch.launch_elements(lay.pack_skin_rows_kernel, joints, inputs=[skin],
                                   outputs=[rows], device=device)
            ref = reference(points64, idx_np, w_np, mats, rows_check)
            for order in ("given", "sorted"):
                ii, ww = (idx_np, w_np) if order == "given" else sort_influences(idx_np, w_np)
                idx = wp.array(ii, dtype=wp.int32, device=device).view(wp.vec4i)
                wgt = wp.array(ww, dtype=wp.float32, device=device).view(wp.vec4)
                idx16 = wp.array(ii.astype(np.uint16), dtype=wp.uint16, device=device)
                idx16 = idx16.view(lay.vec4us)

                def lbs(kernel, ind, mat, points=points, wgt=wgt):
                    return lambda: launch.launch_elements(
                        kernel, v, inputs=[points, ind, wgt, mat], outputs=[out], device=device
                    )

                w16 = wp.array(ww.astype(np.float16), dtype=wp.float16, device=device)
                w16 = w16.view(lay.vec4h)
                soa_in = [wp.array(points64[:, c].astype(np.float32), device=device)
                          for c in range(3)]
                soa_out = [wp.empty_like(a) for a in soa_in]

                def soa(idx=idx, wgt=wgt, rows=rows, soa_in=soa_in, soa_out=soa_out):
                    launch.launch_elements(
                        lay.skin_points_lbs4_soa_kernel, v,
                        inputs=[*soa_in, idx, wgt, rows], outputs=soa_out, device=device)
                    # (the check below reads out: copy the columns there, untimed at check)

                flat = wp.array(mats[:, :3, :].reshape(joints, 12).astype(np.float32),
                                dtype=wp.float32, device=device)

                def shared(idx=idx, wgt=wgt, flat=flat):
                    block = lay.SHARED_BLOCK
                    wp.launch_tiled(lay.skin_points_lbs4_shared_kernel,
                                    dim=[(v + block - 1) // block],
                                    inputs=[points, idx, wgt, flat], outputs=[out],
                                    block_dim=block, device=device)

                variants = {
                    "mat44": (lbs(sk.skin_points_lbs4_kernel, idx, skin), 56),
                    "half_w": (lbs(lay.skin_points_lbs4_half_weights_kernel, idx, skin,
                                   wgt=w16), 48),
                    "soa": (soa, 56),
                    "rows": (lbs(lay.skin_points_lbs4_rows_kernel, idx, rows), 56),
                    "rows_u16": (lbs(lay.skin_points_lbs4_rows_u16_kernel, idx16, rows), 48),
                }
                if joints <= lay.SHARED_JOINTS:
                    variants["shared"] = (shared, 56)
                if cpu:
                    for run_len in (4, 16):
                        def block(run_len=run_len, wgt=wgt, idx=idx, rows=rows):
                            threads = (v + run_len - 1) // run_len
                            launch.launch_elements(
                                lay.skin_points_lbs4_rows_block_kernel, threads,
                                inputs=[run_len, v, points, idx, wgt, rows], outputs=[out],
                                device=device)
                        variants[f"block{run_len}"] = (block, 56)
                if order == "given":
                    dual = DualQuatBuffers.allocate(joints, device)
                    idx2 = wp.array(ii, dtype=wp.int32, device=device)
                    w2 = wp.array(ww, dtype=wp.float32, device=device)

                    def dqs(idx2=idx2, w2=w2, dual=dual, skin=skin):
                        convert_skin_dual_quats(skin, out=dual)
                        skin_points(points, idx2, w2, skin, method="dqs", dual_quats=dual,
                                    rigid=False, out=out)
                    variants["dqs"] = (dqs, 56)

                    def dqs_rigid(idx2=idx2, w2=w2, dual=dual, skin=skin):
                        convert_skin_dual_quats(skin, out=dual)
                        skin_points(points, idx2, w2, skin, method="dqs", dual_quats=dual,
                                    out=out)
                    variants["dqs_rigid"] = (dqs_rigid, 56)
                    if joints <= lay.SHARED_JOINTS and not cpu:
                        convert_skin_dual_quats(skin, out=dual)
                        packed = dual.packed.view(wp.float32).reshape((joints, 8))
                        aligned = int(dual.aligned())

                        def dqs_shared(idx=idx, wgt=wgt, dual=dual, skin=skin, packed=packed,
                                       aligned=aligned):
                            convert_skin_dual_quats(skin, out=dual)
                            block = lay.SHARED_BLOCK
                            wp.launch_tiled(lay.skin_points_dqs_rigid4_shared_kernel,
                                            dim=[(v + block - 1) // block],
                                            inputs=[points, idx, wgt, packed, aligned],
                                            outputs=[out], block_dim=block, device=device)
                        variants["dqs_shared"] = (dqs_shared, 56)
                for name, (run, floor) in variants.items():
                    out.fill_(np.nan)
                    run()
                    got = out.numpy()[rows_check].astype(np.float64)
                    if name == "soa":
                        got = np.stack([a.numpy()[rows_check] for a in soa_out], 1)
                    dqs_name = name.startswith("dqs")
                    err = float(np.abs(got - ref).max() / scale) if not dqs_name else None
                    if name in ("dqs", "dqs_rigid"):
                        err = float(np.isfinite(got).all() == 0)  # DQS differs from LBS: finite
                        dqs_got = got
                    elif dqs_name:  # the shared-memory DQS against the public one
                        err = float(np.abs(got - dqs_got).max() / scale)
                    if args.profile:  # the check launch above is the one ncu profiles
                        wp.synchronize_device(device)
                        row = dict(joints=joints, pattern=pattern, order=order, variant=name)
                        print(json.dumps(row), flush=True)
                        continue
                    seconds = timer.time(run)
                    graph = None if cpu else timer.time_graph(run)
                    pct = None if bandwidth is None else floor * v / seconds / 1e9 / bandwidth
                    pct56 = None if bandwidth is None else 56 * v / seconds / 1e9 / bandwidth
                    row = dict(joints=joints, pattern=pattern, order=order, variant=name,
                               ms=seconds * 1e3, graph_ms=None if graph is None else graph * 1e3,
                               pct_copy=pct, pct_copy_56=pct56, error=err)
                    results.append(row)
                    print(f"J={joints:3d} {pattern:8s} {order:6s} {name:12s} "
                          f"{seconds * 1e3:8.3f} ms"
                          + ("" if graph is None else f"  graph {graph * 1e3:7.3f} ms")
                          + ("" if pct is None else f"  {100 * pct:5.1f}% copy"
                             f" ({100 * pct56:5.1f}% at 56 B)")
                          + f"  err {err:.1e}", flush=True)
            del idx, wgt, idx16, w16, soa_in, soa_out, skin, rows, flat
    if args.json is not None:
        args.json.write_text(json.dumps(dict(device=device.name, vertices=v,
                                             bandwidth_gbs=bandwidth, rows=results), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
