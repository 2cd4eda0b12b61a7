"""Time warpskin beside the peers a user would otherwise pick: same process, same data.

Every implementation is first checked against a float64 numpy reference (the check run doubles
as the warm-up), then timed: the median of ``--repeat`` runs (fewer, but at least 3, for a case
whose runs exceed ``--budget`` seconds in all). The table gives median ms, million vertices per
second, the ratio to the fastest peer that passed its check (``> 1``: faster than that peer) and
the fraction of the memory-bandwidth floor (the minimum bytes the op must read and write,
divided by the time and by the machine's measured copy bandwidth, see ``tools/membw.py``).

Warp's CPU device runs one launch on one thread; warpskin splits per-element launches over
``--threads`` threads (``warpskin.launch``). The ``warpskin 1t`` rows run the same calls
unsplit, for a thread-for-thread comparison with the single-threaded peers.

Usage::

    python tools/bench.py [--device cpu|cuda:0] [--sizes 10k,160k,650k,2.6M,dragon]
        [--ops normals,laplacian,lbs,dqs,adjacency,frame,usd] [--repeat N] [--write-docs]
"""

from __future__ import annotations

import argparse
import datetime as dt
import gc
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

TOOLS = Path(__file__).resolve().parent
ROOT = TOOLS.parent
sys.path.insert(0, str(TOOLS))

import bench_peers as bp  # noqa: E402
import membw  # noqa: E402
from bench_peers import Case, Unavailable  # noqa: E402

ALL_OPS = ("adjacency", "normals", "laplacian", "lbs", "dqs", "frame", "usd")
DEFAULT_SIZES = "10k,160k,650k,2.6M,dragon"
DOCS = ROOT / "docs" / "BENCHMARKS.md"
USD_FRAMES = 100
USD_MAX_VERTICES = 200_000  # 100 frames of points + normals: 24 B per vertex per frame on disk
HOST_ONLY_OPS = ("usd",)  # pxr on the host whatever the device
POINT_TOL = 1e-5  # largest point error accepted, relative to the bounding-box diagonal
UNIT_TOL = 1e-3  # largest absolute error accepted on a unit normal


# --------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------


@dataclass
class Row:
    """One timed implementation of one op on one mesh."""

    op: str
    mesh: str
    vertices: int
    impl: str
    threads: str
    median_s: float
    repeats: int
    error: float | None
    passed: bool
    floor_bytes: float | None
    is_warpskin: bool
    ratio: float | None = None


def _sync_of(device: str) -> Callable[[], None] | None:
    if device == "cpu":
        return None
    import warp as wp

    return lambda: wp.synchronize_device(device)


def _time_once(case: Case) -> float:
    if case.setup is not None:
        case.setup()
    start = time.perf_counter()
    case.run()
    if case.sync is not None:
        case.sync()
    return time.perf_counter() - start


def time_cases(cases: list[Case], repeat: int, budget_s: float) -> list[tuple[float, int]]:
    """Median seconds of each case's ``run`` (setup untimed) and its number of timed runs.

    The cases are timed round-robin (one run of each in turn), so that a change in the load of
    a shared machine hits every implementation alike. A case stops after ``repeat`` runs, or
    after 3 once its runs add up to more than ``budget_s`` seconds.
    """
    times: list[list[float]] = [[] for _ in cases]

    def active(k: int) -> bool:
        n = len(times[k])
        return n < repeat and not (sum(times[k]) > budget_s and n >= 3)

    while any(active(k) for k in range(len(cases))):
        for k, case in enumerate(cases):
            if active(k):
                times[k].append(_time_once(case))
    return [(statistics.median(t), len(t)) for t in times]


def check_case(
    case: Case, reference, kind: str, scale: float, rows: np.ndarray | None
) -> tuple[float, bool]:
    """Run ``case`` once and compare its output with ``reference``.

    Args:
        case: The implementation.
        reference: The float64 reference (a ``(offsets, values)`` pair for ``"exact"``, a
            ``(points, normals)`` pair for ``"frame"``, else an ``(N, 3)`` array).
        kind: ``"exact"`` (integer CSR arrays must be equal), ``"unit"`` (unit vectors,
            absolute error ≤ :data:`UNIT_TOL`), ``"points"`` (error relative to the mesh size
            ``scale`` ≤ :data:`POINT_TOL`) or ``"frame"`` (points and normals).
        scale: The mesh's bounding-box diagonal (metres).
        rows: Vertices the reference holds (None: all), e.g. a sample of a large mesh.

    Returns:
        ``(error, passed)``.
    """
    if case.setup is not None:
        case.setup()
    case.run()
    if case.sync is not None:
        case.sync()
    out = case.result()
    if kind == "frame":
        points, normals = (np.asarray(a, np.float64).reshape(-1, 3) for a in out)
        if rows is not None:
            points, normals = points[rows], normals[rows]
        perr = float(np.abs(points - reference[0]).max()) / scale
        nerr = float(np.abs(normals - reference[1]).max())
        return max(perr, nerr), perr <= POINT_TOL and nerr <= UNIT_TOL
    if kind == "exact":
        offsets, values = (np.asarray(a) for a in out)
        same = np.array_equal(offsets, reference[0]) and np.array_equal(values, reference[1])
        return (0.0 if same else 1.0), same
    out = np.asarray(out, dtype=np.float64).reshape(-1, 3)
    if rows is not None:
        out = out[rows]
    if out.shape != reference.shape:
        return float("inf"), False
    err = float(np.abs(out - reference).max())
    if kind == "points":
        err /= scale
        return err, err <= POINT_TOL
    return err, err <= UNIT_TOL


# --------------------------------------------------------------------------------------------
# warpskin's cases (adapters over the public API; warpskin is imported lazily)
# --------------------------------------------------------------------------------------------


class WarpskinOps:
    """Builds warpskin's cases for one mesh on one device."""

    def __init__(self, mesh: bp.MeshData, device: str, threads: int):
        import warp as wp

        import warpskin.launch as launch

        self.wp = wp
        self.launch = launch
        self.data = mesh
        self.device = device
        self.cpu = device == "cpu"
        self.threads = threads if self.cpu else 1
        self._mesh = None
        self._dm = None
        self._points = None

    # shared inputs
    @property
    def mesh(self):
        if self._mesh is None:
            from warpskin.mesh import Mesh

            self._mesh = Mesh(self.data.points64, self.data.faces, name="bench")
        return self._mesh

    @property
    def device_mesh(self):
        if self._dm is None:
            self._dm = self.mesh.to_device(self.device)
        return self._dm

    @property
    def points(self):
        if self._points is None:
            self._points = self.wp.array(self.data.points, dtype=self.wp.vec3, device=self.device)
        return self._points

    def _pair(self, run: Callable[[], object], result: Callable[[], object], note: str = "",
              setup=None) -> list[Case]:
        """The split (``threads``) case and, on the CPU, the same call on one thread."""
        sync = _sync_of(self.device)
        label = "warpskin" if self.cpu else f"warpskin ({self.device})"
        cases = [Case(label, str(self.threads) if self.cpu else "GPU", run, result, setup=setup,
                      sync=sync, note=note, is_warpskin=True)]
        if self.cpu and self.threads > 1:
            single = self.launch.single_threaded

            def run_single():
                with single():
                    run()

            cases.append(Case("warpskin 1t", "1", run_single, result, setup=setup, sync=sync,
                              is_warpskin=True))
        return cases

    # ops
    def adjacency(self) -> list[Case]:
        from warpskin.topology import build_topology

        faces, v, device = self.data.faces, self.data.vertex_count, self.device
        box: dict = {}

        def run():
            box["t"] = build_topology(faces, v, device=device)

        label = "warpskin build_topology" + ("" if self.cpu else f" ({device})")
        threads = str(self.threads) if self.cpu else "GPU"

        def result():
            return box["t"].ring_offsets, box["t"].ring_vertices

        cases = [Case(label, threads, run, result, is_warpskin=True,
                      note="adjacency: warpskin build_topology builds the 1-star, edges and 1-ring "
                      "together (Warp kernels; each CPU thread counts its own range of faces "
                      "with integer atomics, merged in a fixed order) and returns host arrays; "
                      "faces host → device and CSR device → host copies included")]
        if self.cpu and self.threads > 1:  # thread for thread beside scipy's one thread
            single = self.launch.single_threaded

            def run_single():
                with single():
                    run()

            cases.append(Case("warpskin 1t", "1", run_single, result, is_warpskin=True))
        return cases

    def normals(self) -> list[Case]:
        from warpskin.normals import launch_vertex_normals

        dm, points = self.device_mesh, self.points
        out = self.wp.empty_like(points)
        cases = self._pair(lambda: launch_vertex_normals(dm, points, out, weighting="area"),
                           lambda: out.numpy())
        return cases + self._one_shot_normals()

    def _one_shot_normals(self) -> list[Case]:
        """``vertex_normals(Mesh(points, faces))`` from scratch: the call a user makes first."""
        from warpskin.mesh import Mesh
        from warpskin.normals import vertex_normals

        data, device, box = self.data, self.device, {}

        def run():
            box["n"] = vertex_normals(Mesh(data.points64, data.faces), device=device)

        label = "warpskin one-shot" + ("" if self.cpu else f" ({device})")
        cases = [Case(label, str(self.threads) if self.cpu else "GPU", run, lambda: box["n"],
                      sync=_sync_of(device), is_warpskin=True,
                      note="one-shot: Mesh(points, faces) + vertex_normals from scratch "
                      "(validation, 1-star, one kernel chaining the fans, summing the normals "
                      "and counting the orientation warnings' edges and vertices, copy back)")]
        if self.cpu and self.threads > 1:  # thread for thread against numpy's single thread
            launch, threads = self.launch, self.threads

            def run_single():  # the star build and the copies use cpu_thread_count() threads
                launch.set_cpu_thread_count(1)
                try:
                    run()
                finally:
                    launch.set_cpu_thread_count(threads)

            cases.append(Case("warpskin one-shot 1t", "1", run_single, lambda: box["n"],
                              is_warpskin=True))
        return cases

    def laplacian(self) -> list[Case]:
        from warpskin.smoothing import LaplacianSmoother

        smoother = LaplacianSmoother(self.device_mesh, method="uniform")
        points = self.points
        out = self.wp.empty_like(points)
        return self._pair(
            lambda: smoother.smooth(points, out, lam=bp.LAMBDA, iterations=1, warn=False),
            lambda: out.numpy())

    def skinning(self, skin: bp.SkinData, method: str) -> list[Case]:
        return _warpskin_skinning_cases(self, skin, method)

    def frame(self, skin: bp.SkinData) -> list[Case]:
        return _warpskin_frame_cases(self, skin)

    def usd(self, path: Path, frames: int) -> list[Case]:
        from warpskin.usd import PointCacheWriter, create_stage

        mesh = self.mesh
        frames_of = bp.RotatingFrames(
            self.data.points,
            bp.reference_normals(self.data.points64, self.data.faces).astype(np.float32))

        def run():
            if path.exists():
                path.unlink()
            stage, _ = create_stage(path, default_prim="bench", fps=24.0, start=0,
                                    end=frames - 1)
            writer = PointCacheWriter(stage, "/bench/mesh", mesh)
            for f in range(frames):
                writer.write_frame(f, *frames_of.make(f))
            stage.GetRootLayer().Save()

        def result():
            from pxr import Usd, UsdGeom

            stage = Usd.Stage.Open(str(path))
            attr = UsdGeom.Mesh(stage.GetPrimAtPath("/bench/mesh")).GetPointsAttr()
            return np.asarray(attr.Get(frames - 1), np.float64)

        return [Case("warpskin PointCacheWriter", "1", run, result, is_warpskin=True,
                     output_path=path)]


def _warpskin_skinning_cases(ops: WarpskinOps, skin: bp.SkinData, method: str) -> list[Case]:
    """LBS / DQS through ``warpskin.skinning.skin_points`` with preallocated buffers.

    DQS includes the per-joint matrix → dual quaternion conversion
    (``convert_skin_dual_quats``), as OpenUSD's ``SkinPoints`` converts inside its call.
    """
    from warpskin.skinning import DualQuatBuffers, convert_skin_dual_quats, skin_points

    wp, device = ops.wp, ops.device
    indices = wp.array(skin.indices, dtype=wp.int32, device=device)
    weights = wp.array(skin.weights, dtype=wp.float32, device=device)
    matrices = wp.array(skin.matrices32, dtype=wp.mat44, device=device)
    points = ops.points
    out = wp.empty_like(points)
    if method == "lbs":
        def run():
            skin_points(points, indices, weights, matrices, method="lbs", out=out)
    else:
        dual = DualQuatBuffers.allocate(skin.joint_count, device)

        def run():
            convert_skin_dual_quats(matrices, out=dual)
            skin_points(points, indices, weights, matrices, method="dqs", dual_quats=dual, out=out)

    cases = ops._pair(run, lambda: out.numpy())
    if ops.cpu:
        return cases
    # CUDA graph of the same launch(es): replay costs one graph launch, no Python per kernel
    run()
    wp.synchronize_device(device)
    with wp.ScopedCapture(device=device) as capture:
        run()
    graph = capture.graph
    cases.append(Case(f"warpskin graph ({device})", "GPU", lambda: wp.capture_launch(graph),
                      lambda: out.numpy(), sync=_sync_of(device), is_warpskin=True,
                      note=f"{method} (graph): the same launch captured as a CUDA graph and "
                      "replayed"))
    return cases


def _warpskin_frame_cases(ops: WarpskinOps, skin: bp.SkinData) -> list[Case]:
    """A whole skeletal frame: animation sampled on the host, FK, LBS, vertex normals.

    Through the :class:`warpskin.deform.skin.Skinning` deformer (``apply``: sample the 64-joint
    animation, upload, FK kernel, skinning kernel) then ``launch_vertex_normals``. On CUDA the
    device part is also captured once as a CUDA graph and replayed (``warpskin graph``).
    """
    from warpskin.deform.skin import Skinning
    from warpskin.normals import launch_vertex_normals
    from warpskin.timeline import Timeline
    from warpskin.weights import SkinWeights

    wp, device = ops.wp, ops.device
    skeleton, animation = bp.make_frame_rig(skin.joint_count)
    weights = SkinWeights(skin.indices, skin.weights)
    deformer = Skinning(skeleton, animation, weights, method="lbs")
    deformer.bind(ops.mesh, device)
    dm = ops.device_mesh
    rest = dm.points
    skinned = wp.empty_like(rest)
    normals = wp.empty_like(rest)
    time = Timeline(100).at(37)

    def run():
        deformer.apply(rest, skinned, time)
        launch_vertex_normals(dm, skinned, normals, weighting="area")

    def result():
        return skinned.numpy(), normals.numpy()

    cases = ops._pair(run, result)
    cases.append(Case("warpskin pose only", "1", lambda: deformer.pose(time),
                      result, sync=_sync_of(device), is_warpskin=True, variant="untimed-check",
                      note="frame: 'pose only' is the host part of Skinning.apply (sample the 64 "
                      "joint tracks in Python, upload) plus the FK kernel"))
    if ops.cpu:
        return cases
    # CUDA graph: the frame's device work (pose upload, FK, LBS, normals) captured once and
    # replayed; the host-side animation sampling ran at capture time and is not in the graph.
    try:
        run()  # load every module outside the capture
        wp.synchronize_device(device)
        with wp.ScopedCapture(device=device) as capture:
            run()
        graph = capture.graph
    except Exception as exc:  # noqa: BLE001 - report and keep the uncaptured rows
        cases[0].note = f"frame: CUDA graph capture failed ({type(exc).__name__}: {exc})"
        return cases
    cases.append(Case(f"warpskin graph ({device})", "GPU", lambda: wp.capture_launch(graph),
                      result, sync=_sync_of(device), is_warpskin=True,
                      note="frame (graph): pose upload + FK + LBS + normals replayed as one CUDA "
                      "graph (host animation sampling not included)"))
    # the whole frame on the device (warpskin.device_frame): clock, track sampling, FK, LBS and
    # normals in one graph; frame_step=0 recomputes frame 37 at every replay
    from warpskin.device_frame import DeviceFrame

    frame = DeviceFrame(ops.mesh, skeleton, animation, weights, timeline=Timeline(100),
                        device=device, frame_step=0)
    frame.seek(37)
    cases.append(Case(f"warpskin device frame ({device})", "GPU", frame.step,
                      lambda: (frame.points.numpy(), frame.normals.numpy()),
                      sync=_sync_of(device), is_warpskin=True,
                      note="frame (device frame): device clock + joint-track sampling kernel + "
                      "FK + LBS + normals as one CUDA graph, no host work per frame "
                      "(warpskin.device_frame)"))
    return cases


# --------------------------------------------------------------------------------------------
# the run
# --------------------------------------------------------------------------------------------


def _cases_for(op: str, mesh: bp.MeshData, device: str, threads: int, workdir: Path,
               ws: WarpskinOps) -> list[tuple[str, Callable[[], list[Case]]]]:
    """``(label, factory)`` pairs; each factory returns cases or raises :class:`Unavailable`."""
    cpu = device == "cpu"
    out: list[tuple[str, Callable[[], list[Case]]]] = []

    def add(label, factory):
        out.append((label, factory))

    if op == "adjacency":
        add("warpskin", ws.adjacency)
        add("scipy", lambda: [bp.adjacency_scipy(mesh)])  # host, also beside a CUDA build
        if cpu:
            add("trimesh", lambda: [bp.adjacency_trimesh(mesh)])
    elif op == "normals":
        add("warpskin", ws.normals)
        if cpu:
            add("numpy", lambda: [bp.normals_numpy(mesh)])
            add("trimesh", lambda: [bp.normals_trimesh(mesh)])
            add("libigl", lambda: [bp.normals_igl(mesh)])
            add("open3d", lambda: [bp.normals_open3d(mesh)])
    elif op == "laplacian":
        add("warpskin", ws.laplacian)
        add("torch", lambda: [bp.laplacian_torch(mesh, device, threads)])
        if cpu:
            add("scipy", lambda: [bp.laplacian_scipy(mesh)])
            add("open3d", lambda: [bp.laplacian_open3d(mesh)])
            add("trimesh", lambda: [bp.laplacian_trimesh(mesh)])
    elif op.startswith("lbs") or op.startswith("dqs"):
        method, joints = op.split(":")
        skin = bp.make_skin(mesh.vertex_count, int(joints))
        if method == "lbs":
            add("warpskin", lambda: ws.skinning(skin, "lbs"))
            add("torch", lambda: [bp.lbs_torch(mesh, skin, device, threads)])
            add("torch dense", lambda: [bp.lbs_torch_dense(mesh, skin, device, threads)])
            if cpu:
                add("numpy", lambda: [bp.lbs_numpy(mesh, skin)])
                add("usd", lambda: [bp.lbs_usd(mesh, skin)])
                add("libigl", lambda: [bp.lbs_igl(mesh, skin)])
        else:
            add("warpskin", lambda: ws.skinning(skin, "dqs"))
            if cpu:
                add("numpy", lambda: [bp.dqs_numpy(mesh, skin)])
                add("usd", lambda: [bp.dqs_usd(mesh, skin)])
    elif op == "frame":
        skin = bp.make_skin(mesh.vertex_count, 64)
        add("warpskin", lambda: ws.frame(skin))
    elif op == "usd":
        add("warpskin", lambda: ws.usd(workdir / "warpskin.usdc", USD_FRAMES))
        add("pxr", lambda: [bp.usd_write_pxr(mesh, workdir / "pxr.usdc", USD_FRAMES)])
    return out


def _reference(op: str, mesh: bp.MeshData, variant: str, cache: dict):
    """``(reference, kind, rows)`` of ``op`` (cached per variant)."""
    key = (op, variant)
    if key in cache:
        return cache[key]
    rows = None
    if op == "adjacency":
        value = (mesh.ring, "exact")
    elif op == "normals":
        # isolated vertices and vertices whose face normals cancel have no defined normal
        rows = np.flatnonzero(bp.normal_conditioning(mesh.points64, mesh.faces) > 1e-3)
        ref = bp.reference_normals(mesh.points64, mesh.faces,
                                   variant if variant != "default" else "area")
        value = (ref[rows], "unit")
    elif op == "laplacian":
        # peers differ on isolated vertices (some pull them toward the origin): not compared
        rows = np.flatnonzero(np.diff(mesh.ring[0]) > 0)
        weighting = "uniform" if variant == "default" else variant
        ref = bp.reference_laplacian(mesh.points64, *mesh.ring, weighting=weighting)
        value = (ref[rows], "points")
    elif op.startswith(("lbs", "dqs")):
        method, joints = op.split(":")
        skin = bp.make_skin(mesh.vertex_count, int(joints))
        if mesh.vertex_count > 1_000_000:  # check a fixed random subset of large meshes
            rows = np.sort(np.random.default_rng(0).choice(mesh.vertex_count, 200_000, False))
            skin = bp.SkinData(skin.joint_count, skin.indices[rows], skin.weights[rows],
                               skin.matrices)
        points = mesh.points64 if rows is None else mesh.points64[rows]
        ref = bp.reference_lbs(points, skin) if method == "lbs" else bp.reference_dqs(points, skin)
        value = (ref, "points")
    elif op == "usd":
        a = 0.01 * (USD_FRAMES - 1)
        r = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        value = (mesh.points64 @ r.T, "points")
    elif op == "frame" and variant == "untimed-check":
        value = (None, "none")
    elif op == "frame":
        skin = bp.make_skin(mesh.vertex_count, 64)
        skeleton, animation = bp.make_frame_rig(skin.joint_count)
        points, normals = bp.reference_frame(mesh, skin, skeleton, animation, 37, 100)
        rows = np.flatnonzero(bp.normal_conditioning(points, mesh.faces) > 1e-3)
        value = ((points[rows], normals[rows]), "frame")
    else:
        value = (None, "none")
    cache[key] = (*value, rows)
    return cache[key]


def _excluded(op: str, mesh: bp.MeshData, variant: str, cache: dict) -> int:
    """Number of vertices the check of ``op`` leaves out (not a subset sample)."""
    if op.startswith(("lbs", "dqs")):
        return 0
    rows = cache.get((op, variant), (None, None, None))[2]
    return 0 if rows is None else mesh.vertex_count - len(rows)


def floor_bytes(op: str, mesh: bp.MeshData) -> float | None:
    """Minimum bytes ``op`` must read + write on ``mesh`` (float32 points, int32 indices)."""
    v, f = mesh.vertex_count, mesh.face_count
    if op == "adjacency":
        return 12.0 * f + 4.0 * (v + 1) + 4.0 * mesh.directed_edge_count
    if op == "normals":
        return 12.0 * v + 12.0 * f + 12.0 * v
    if op == "laplacian":
        return 12.0 * v + 4.0 * (v + 1) + 4.0 * mesh.directed_edge_count + 12.0 * v
    if op.startswith(("lbs", "dqs")):
        return (12.0 + 16.0 + 16.0 + 12.0) * v
    if op == "frame":  # rest points + influences + faces read; points + normals written
        return (12.0 + 32.0 + 12.0 + 12.0) * v + 12.0 * f
    return None


def expand_ops(ops: list[str]) -> list[str]:
    """``lbs`` → ``lbs:16, lbs:64``; ``dqs`` → ``dqs:64``."""
    out = []
    for op in ops:
        if op == "lbs":
            out += ["lbs:16", "lbs:64"]
        elif op == "dqs":
            out += ["dqs:64"]
        else:
            out.append(op)
    return out


def run_bench(args) -> tuple[list[Row], dict]:
    import warp as wp

    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    wp.init()
    device = args.device
    cuda = device.startswith("cuda")
    if cuda and not wp.is_cuda_available():
        raise SystemExit(f"--device {device}: Warp finds no CUDA device here")
    import warpskin.launch as launch

    threads = args.threads
    launch.set_cpu_thread_count(threads)
    info = machine_info(device, threads, args)
    print(info_text(info), flush=True)

    ops = expand_ops(args.ops)
    sizes = list(args.sizes)
    if cuda and not args.sizes_given and any(op.startswith("lbs") for op in ops):
        sizes.append("10M")  # LBS at 10M vertices against the device copy bandwidth
    bandwidth = info["bandwidth_gbs"]
    rows: list[Row] = []
    notes: dict[str, None] = {}
    skipped: list[str] = []
    with tempfile.TemporaryDirectory(prefix="warpskin-bench-", dir=args.usd_dir) as tmp:
        workdir = Path(tmp)
        for size in sizes:
            try:
                mesh = bp.load_mesh(size)
            except Unavailable as exc:
                skipped.append(f"{size}: {exc}")
                continue
            refs: dict = {}
            ws = WarpskinOps(mesh, device, threads)  # warpskin's mesh, uploaded once per size
            for op in ops:
                base = op.split(":")[0]
                if mesh.faces is None and base not in ("lbs", "dqs"):
                    continue
                if size == "10M" and base != "lbs":
                    continue
                if base == "usd" and mesh.vertex_count > USD_MAX_VERTICES:
                    skipped.append(f"usd {size}: {USD_FRAMES} frames would write "
                                   f"{24 * USD_FRAMES * mesh.vertex_count / 1e9:.1f} GB; the USD "
                                   f"write runs up to {USD_MAX_VERTICES:,} vertices")
                    continue
                if cuda and base in HOST_ONLY_OPS:
                    skipped.append(f"{op} {size}: host-only op (pxr), run it with --device cpu")
                    continue
                label_op = op.replace(":", " J=")
                ready: list[tuple[Case, float | None, bool]] = []
                for label, factory in _cases_for(op, mesh, device, threads, workdir, ws):
                    try:
                        with warnings.catch_warnings():
                            warnings.simplefilter("ignore")
                            cases = factory()
                    except Unavailable as exc:
                        skipped.append(f"{label_op} {size} {label}: {exc}")
                        continue
                    except ImportError as exc:
                        skipped.append(f"{label_op} {size} {label}: not importable ({exc})")
                        continue
                    for case in cases:  # the check run is also the warm-up
                        try:
                            checked = _check(case, op, mesh, refs)
                        except Exception as exc:  # noqa: BLE001 - a broken peer skips its row
                            skipped.append(f"{label_op} {size} {case.impl}: raised "
                                           f"{type(exc).__name__}: {exc}")
                            continue
                        ready.append((case, *checked))
                        excluded = _excluded(op, mesh, case.variant, refs)
                        if excluded:
                            notes[f"{label_op} {size}: the check skips {excluded} vertices "
                                  "(isolated, or whose face normals cancel)"] = None
                repeat = min(args.repeat, 3) if base == "usd" else args.repeat
                timings = time_cases([c for c, _, _ in ready], repeat, args.budget)
                group: list[Row] = []
                for (case, error, passed), (median, count) in zip(ready, timings, strict=True):
                    row = _row(case, op, base, mesh, size, error, passed, median, count)
                    group.append(row)
                    if case.note:
                        notes[case.note] = None
                    if case.output_path is not None and case.output_path.exists():
                        mb = case.output_path.stat().st_size / 1e6
                        notes[f"{label_op} {size}: {case.impl} wrote {mb:.0f} MB "
                              f"({mb / row.median_s:.0f} MB/s)"] = None
                    print(format_row(row, bandwidth), flush=True)
                del ready
                gc.collect()
                _ratios(group)
                rows += group
            del mesh, refs, ws
            gc.collect()
    info["notes"] = list(notes)
    info["skipped"] = skipped
    return rows, info


def _check(case: Case, op: str, mesh: bp.MeshData, refs: dict) -> tuple[float | None, bool]:
    """Run ``case`` once (the warm-up) and check it against the float64 reference."""
    reference, kind, rows = _reference(op, mesh, case.variant, refs)
    if case.variant == "untimed-check" or kind == "none":
        _time_once(case)
        return None, True
    scale = mesh.diagonal if mesh.faces is not None else 2.0
    return check_case(case, reference, kind, scale, rows)


def _row(case: Case, op: str, base: str, mesh: bp.MeshData, size: str, error, passed: bool,
         median: float, count: int) -> Row:
    plain = case.variant in ("default", "untimed-check")
    label = case.impl if plain else f"{case.impl} [{case.variant}]"
    floor = None if case.variant == "untimed-check" else floor_bytes(base, mesh)
    return Row(op.replace(":", " J="), size, mesh.vertex_count, label, case.threads, median,
               count, error, passed, floor, case.is_warpskin)


def _ratios(group: list[Row]) -> None:
    peers = [r.median_s for r in group if not r.is_warpskin and r.passed]
    if not peers:
        return
    fastest = min(peers)
    for row in group:
        row.ratio = fastest / row.median_s


# --------------------------------------------------------------------------------------------
# machine description and output
# --------------------------------------------------------------------------------------------


def _lscpu_model() -> str:
    try:
        text = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return platform.processor() or "unknown"
    for line in text.splitlines():
        if line.startswith("Model name:"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def machine_info(device: str, threads: int, args) -> dict:
    import warp as wp

    info: dict = {
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "device": device,
        "cpu": f"{_lscpu_model()}, {os.cpu_count()} cores",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "warp": wp.config.version,
        "threads": threads,
        "command": "python tools/bench.py " + " ".join(sys.argv[1:]),
        "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE", "(unset)"),
        "load": " ".join(f"{x:.2f}" for x in os.getloadavg()),
    }
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        info["blas"] = f"{blas.get('name')} {blas.get('version')}"
    except Exception:  # noqa: BLE001 - informational only
        info["blas"] = "unknown"
    try:
        from pxr import Work

        info["usd_threads"] = Work.GetConcurrencyLimit()
    except ImportError:
        info["usd_threads"] = None
    if device.startswith("cuda"):
        info["gpu"] = wp.get_device(device).name
        info["bandwidth_gbs"] = membw.cuda_copy_bandwidth(device)
        info["bandwidth_text"] = f"{info['bandwidth_gbs']:.0f} GB/s device-to-device wp.copy"
    else:
        mib = args.membw_mib
        one = membw.cpu_copy_bandwidth(mib=mib, threads=1, repeat=5)
        many = membw.cpu_copy_bandwidth(mib=mib, threads=threads, repeat=5) if threads > 1 else one
        info["bandwidth_gbs"] = max(one, many)
        info["bandwidth_text"] = (f"{one:.1f} GB/s on 1 thread, {many:.1f} GB/s on {threads} "
                                  f"threads (numpy copy, read + write)")
    return info


def info_text(info: dict) -> str:
    lines = [
        f"date: {info['date']}",
        f"device: {info['device']}" + (f" ({info['gpu']})" if "gpu" in info else ""),
        f"cpu: {info['cpu']} (load average at start {info['load']})",
        f"memory bandwidth: {info['bandwidth_text']}",
        f"threads: warpskin CPU launches split over {info['threads']} threads "
        f"(Warp runs each launch on one thread); torch {info['threads']}; OpenUSD WorkPool "
        f"{info['usd_threads']}; Open3D OpenMP default; numpy/scipy/trimesh/libigl 1",
        f"python {info['python']}, numpy {info['numpy']} ({info['blas']}), warp {info['warp']}, "
        f"OPENBLAS_CORETYPE={info['openblas_coretype']}",
        f"command: {info['command']}",
    ]
    return "\n".join(lines)


HEADER = ("| op | mesh | V | implementation | threads | median ms | Mvert/s | vs fastest peer "
          "| % BW floor | check |")
RULE = "|---|---|---:|---|---|---:|---:|---:|---:|---|"


def format_row(row: Row, bandwidth_gbs: float) -> str:
    ms = row.median_s * 1e3
    mvps = row.vertices / row.median_s / 1e6
    ratio = "—" if row.ratio is None else f"{row.ratio:.2f}×"
    if row.floor_bytes is None:
        floor = "—"
    else:
        floor = f"{100 * row.floor_bytes / row.median_s / 1e9 / bandwidth_gbs:.0f}%"
    if row.error is None:
        check = "—"
    else:
        check = ("ok " if row.passed else "FAIL ") + (f"{row.error:.0e}" if row.error else "exact")
    name = f"**{row.impl}**" if row.is_warpskin else row.impl
    return (f"| {row.op} | {row.mesh} | {row.vertices:,} | {name} | {row.threads} | {ms:.2f} "
            f"| {mvps:.1f} | {ratio} | {floor} | {check} |")


#: Issue 8's targets: (op, mesh, peer, warpskin must be at least this many times faster).
TARGETS = (
    ("normals", "650k", "Open3D compute_vertex_normals", 2.0),
    ("laplacian", "2.6M", "PyTorch sparse CSR (cpu)", 1.3),
    ("lbs J=16", "2.6M", "OpenUSD SkinPointsLBS", 2.0),
    ("lbs J=64", "2.6M", "OpenUSD SkinPointsLBS", 2.0),
    ("dqs J=64", "2.6M", "OpenUSD SkinPoints DQS", 1.5),
    ("adjacency", "2.6M", "scipy.sparse coo→csr", 2.0),
)
USD_TARGET_S = 5.0  # "100 frames of 160k vertices to .usdc in a few seconds"
GPU_LBS_TARGET = 0.6  # LBS at 10M vertices: fraction of the device copy bandwidth


def targets_text(rows: list[Row], info: dict) -> str:
    """One line per issue-8 target whose rows this run has: met or missed, and by how much."""
    def find(op, mesh, impl):
        for r in rows:
            if r.op == op and r.mesh == mesh and r.impl == impl:
                return r
        return None

    lines = []
    for op, mesh, peer, need in TARGETS:
        ours = next((r for r in rows if r.op == op and r.mesh == mesh and r.is_warpskin
                     and r.impl not in ("warpskin 1t", "warpskin pose only")), None)
        theirs = find(op, mesh, peer)
        if ours is None or theirs is None:
            continue
        ratio = theirs.median_s / ours.median_s
        verdict = "met" if ratio >= need and ours.passed else "MISSED"
        lines.append(f"- {op} at {mesh}: warpskin {ours.median_s * 1e3:.1f} ms vs {peer} "
                     f"{theirs.median_s * 1e3:.1f} ms = {ratio:.2f}× (target ≥ {need}×): {verdict}")
    usd = find("usd", "160k", "warpskin PointCacheWriter")
    if usd is not None:
        verdict = "met" if usd.median_s <= USD_TARGET_S else "MISSED"
        lines.append(f"- usd: {USD_FRAMES} frames of 160k vertices written in {usd.median_s:.1f} s "
                     f"(target ≤ {USD_TARGET_S:.0f} s): {verdict}")
    for r in rows:
        if r.mesh == "10M" and r.op.startswith("lbs") and r.is_warpskin and r.floor_bytes:
            frac = r.floor_bytes / r.median_s / 1e9 / info["bandwidth_gbs"]
            verdict = "met" if frac >= GPU_LBS_TARGET else "MISSED"
            lines.append(f"- {r.op} at 10M ({r.impl}): {100 * frac:.0f}% of the copy bandwidth "
                         f"(target ≥ {100 * GPU_LBS_TARGET:.0f}%): {verdict}")
    return "\n".join(lines)


def table_text(rows: list[Row], info: dict) -> str:
    lines = [HEADER, RULE]
    lines += [format_row(r, info["bandwidth_gbs"]) for r in rows]
    return "\n".join(lines)


def docs_section(rows: list[Row], info: dict) -> str:
    device = info["device"]
    parts = [
        f"<!-- bench:{device} -->",
        f"## {device}" + (f": {info['gpu']}" if "gpu" in info else ""),
        "",
        *[f"- {line}" for line in info_text(info).splitlines()],
        "",
        "Median of the timed runs after a checked warm-up run; `vs fastest peer` is the fastest "
        "peer's time divided by this row's (> 1: faster than every peer); `% BW floor` is the "
        "op's minimum bytes (read + write) over its time, as a fraction of the measured copy "
        "bandwidth; `check` is the largest error against a float64 reference (relative to the "
        f"mesh's bounding-box diagonal for points, passing at ≤ {POINT_TOL:g}; absolute for unit "
        f"normals, passing at ≤ {UNIT_TOL:g}). `[variant]` marks a peer computing another "
        "variant of the op, checked against a reference of that variant; its ratio column "
        "still counts it as a peer.",
        "",
        table_text(rows, info),
        "",
    ]
    targets = targets_text(rows, info)
    if targets:
        parts += ["Targets (issue 8):", "", targets, ""]
    if info.get("notes"):
        parts += ["Notes:", "", *[f"- {n}" for n in info["notes"]], ""]
    if info.get("skipped"):
        parts += ["Not run:", "", *[f"- {s}" for s in info["skipped"]], ""]
    parts.append(f"<!-- /bench:{device} -->")
    return "\n".join(parts)


def write_docs(rows: list[Row], info: dict, path: Path = DOCS) -> None:
    """Write (or replace) this device's section of ``docs/BENCHMARKS.md``."""
    from warpskin.atomic import atomic_write_path

    section = docs_section(rows, info)
    start, stop = f"<!-- bench:{info['device']} -->", f"<!-- /bench:{info['device']} -->"
    text = path.read_text() if path.exists() else (
        "# Benchmark tables\n\nWritten by `tools/bench.py --write-docs`; one section per device.\n"
    )
    if start in text and stop in text:
        head, rest = text.split(start, 1)
        tail = rest.split(stop, 1)[1]
        text = head + section + tail
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    with atomic_write_path(path) as tmp:
        tmp.write_text(text)


def parse_args(argv: list[str] | None = None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", help="cpu or cuda:0")
    parser.add_argument("--sizes", default=DEFAULT_SIZES,
                        help="comma list of 10k,160k,650k,2.6M,dragon (and 10M: skinning only)")
    parser.add_argument("--ops", default=",".join(ALL_OPS),
                        help="comma list of " + ",".join(ALL_OPS))
    parser.add_argument("--repeat", type=int, default=7, help="timed runs per case (>= 1)")
    parser.add_argument("--budget", type=float, default=10.0,
                        help="seconds per case after which a slow case stops at 3 runs")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1,
                        help="CPU threads for warpskin launches and torch")
    parser.add_argument("--write-docs", action="store_true", help=f"write {DOCS.relative_to(ROOT)}")
    parser.add_argument("--docs", type=Path, default=DOCS, help="file --write-docs writes")
    parser.add_argument("--usd-dir", default=None,
                        help="folder for the .usdc files of the usd op (default: the system's "
                        "temporary folder; /dev/shm takes the disk out of the timing)")
    parser.add_argument("--membw-mib", type=int, default=256,
                        help="buffer size (MiB) of the CPU bandwidth measurement")
    args = parser.parse_args(argv)
    args.sizes_given = args.sizes != DEFAULT_SIZES
    args.sizes = [s for s in args.sizes.split(",") if s]
    args.ops = [o for o in args.ops.split(",") if o]
    unknown = [o for o in args.ops if o not in ALL_OPS]
    if unknown:
        parser.error(f"unknown ops {unknown}; choose from {', '.join(ALL_OPS)}")
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    os.environ.setdefault("WARP_CACHE_PATH", str(ROOT / ".cache" / "warp"))
    rows, info = run_bench(args)
    print()
    print(table_text(rows, info))
    targets = targets_text(rows, info)
    if targets:
        print("\ntargets:\n" + targets)
    for note in info["notes"]:
        print(f"note: {note}")
    for skip in info["skipped"]:
        print(f"not run: {skip}")
    if args.write_docs:
        write_docs(rows, info, args.docs)
        print(f"wrote {args.docs}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
