"""Automatic weights measured against an artist's: distance vs bone heat, plots and timings.

    .venv/bin/python tools/weights_study.py human   # the measure on the shared 54-joint human
    .venv/bin/python tools/weights_study.py pig     # the lab's pig: weight maps and frames
    .venv/bin/python tools/weights_study.py speed   # 100k dragon + 50 joints, solvers, 1M

The measure: skin each clip with the file's weights (the truth), with distance and with heat
weights on the same skeleton (LBS, the clip's frame rate); per frame, every vertex's distance
to its true position divided by the mesh's bind-pose diagonal; the mean and the 95th
percentile over all vertices and frames of the clip. Figures go to ``docs/img/weights_*.png``,
numbers to stdout (and ``--json``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
IMG = ROOT / "docs" / "img"
sys.path.insert(0, str(ROOT / "scenes"))


def _quiet():
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    from warpskin.weights import WeightsWarning

    warnings.simplefilter("ignore", WeightsWarning)
    warnings.filterwarnings("ignore", module="warpskin.importers")


def _play(scene, device="cpu") -> np.ndarray:
    """(frames, V, 3) skinned points of every object of ``scene``, stacked in scene order."""
    from warpskin.scene import Evaluator

    model = scene.finalize(device)
    state = model.state()
    frames = []
    for _ in Evaluator(model).frames(state):
        frames.append(np.vstack([o.points.numpy() for o in state.objects]).astype(np.float64))
    return np.stack(frames)


#: (label, Character.scene weights=, weight_options) of the human study. "heat, per mesh" goes
#: through the distance source with method="heat": each mesh solved alone, seams not welded.
VARIANTS = (
    ("distance", "distance", None),
    ("heat", "heat", None),
    ("heat, per mesh", "distance", {"method": "heat"}),
    ("heat, c = 0.5", "heat", {"heat_c": 0.5}),
    ("heat, c = 2", "heat", {"heat_c": 2.0}),
    ("heat, c = 4", "heat", {"heat_c": 4.0}),
    ("distance, power 4", "distance", {"power": 4.0}),
)


def measure_character(path, *, fps=None, device="cpu", variants=VARIANTS[:2]) -> dict:
    """Per clip: per-frame mean / p95 error of each automatic method against the file."""
    from warpskin import load_character

    character = load_character(path)
    points = np.vstack([b.mesh.points for b in character.meshes])
    diagonal = float(np.linalg.norm(points.max(0) - points.min(0)))
    out = {"character": character.name, "vertices": int(points.shape[0]),
           "joints": character.joint_count, "diagonal": diagonal, "clips": {}}
    for clip in character.clips:
        truth = _play(character.scene(clip.name, fps=fps, weights="file"), device)
        row = {"frames": int(truth.shape[0])}
        for method, source, options in variants:
            t = time.perf_counter()
            scene = character.scene(clip.name, fps=fps, weights=source, weight_options=options)
            posed = _play(scene, device)
            err = np.linalg.norm(posed - truth, axis=2) / diagonal  # (frames, V)
            row[method] = {
                "mean": float(err.mean()),
                "p95": float(np.percentile(err, 95)),
                "max": float(err.max()),
                "per_frame_mean": err.mean(axis=1).tolist(),
                "per_frame_p95": np.percentile(err, 95, axis=1).tolist(),
                "seconds": time.perf_counter() - t,
            }
        out["clips"][clip.name] = row
    return out


def _painter(ax, points, faces, colours, view=(0, 1, 2), flip=1.0, edges=0.12):
    """Draw triangles far to near (x: view[0], y: view[1], depth: view[2] toward the viewer)."""
    from matplotlib.collections import PolyCollection

    a, b, c = view
    tri = points[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    shade = 0.45 + 0.55 * np.abs(normal[:, c])
    order = np.argsort(flip * tri[:, :, c].mean(axis=1))
    face_colour = colours[faces].mean(axis=1)
    ax.add_collection(PolyCollection(
        tri[order][:, :, [a, b]] * [flip, 1], facecolors=np.clip(face_colour[order]
                                                                * shade[order, None], 0, 1),
        edgecolors=(0, 0, 0, edges), linewidths=0.2))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_axis_off()


def _weight_colours(dense_column):
    import matplotlib.pyplot as plt

    return plt.get_cmap("inferno")(0.1 + 0.85 * np.clip(dense_column, 0, 1))[:, :3]


def human(args) -> int:
    _quiet()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from warpskin import load_character
    from warpskin.atomic import atomic_write_path
    from warpskin.heat import compute_shared_heat_weights
    from warpskin.weights import compute_skin_weights

    path = SHARED / "rigged" / "bcn_human.glb"
    result = measure_character(path, device=args.device, variants=VARIANTS)
    for name, row in result["clips"].items():
        for method, _, _ in VARIANTS:
            m = row[method]
            print(f"{result['character']} clip {name!r} ({row['frames']} frames) {method:18s}: "
                  f"mean {100 * m['mean']:.3f} %  p95 {100 * m['p95']:.3f} %  "
                  f"max {100 * m['max']:.3f} % of the diagonal ({m['seconds']:.1f} s)")
    if args.json:
        with atomic_write_path(args.json) as tmp, open(tmp, "w") as f:
            json.dump(result, f, indent=1)
    # error per frame
    fig, ax = plt.subplots(figsize=(8, 3.4))
    for name, row in result["clips"].items():
        for method, colour in (("distance", "tab:red"), ("heat", "tab:blue")):
            ax.plot(100 * np.asarray(row[method]["per_frame_mean"]), color=colour,
                    label=f"{method}: mean")
            ax.plot(100 * np.asarray(row[method]["per_frame_p95"]), color=colour, ls="--",
                    label=f"{method}: 95th percentile")
        ax.set_title(f"{result['character']}, clip {name!r}: vertex error against the file's "
                     "weights")
    ax.set_xlabel("frame (30 fps)")
    ax.set_ylabel("% of the mesh diagonal")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_write_path(IMG / "weights_human_error.png") as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    # weight maps of one joint: file, distance, heat
    character = load_character(path)
    meshes = [b.mesh for b in character.meshes]
    skeleton = character.skeleton
    points = np.vstack([m.points for m in meshes])
    starts = np.cumsum([0] + [m.vertex_count for m in meshes])
    faces = np.vstack([m.faces + s for m, s in zip(meshes, starts[:-1], strict=True)])
    file_w = np.vstack([b.weights.dense(skeleton.joint_count) for b in character.meshes])
    dist_w = np.vstack([compute_skin_weights(m, skeleton, device=args.device)
                        .dense(skeleton.joint_count) for m in meshes])
    heat_w = np.vstack([w.dense(skeleton.joint_count)
                        for w in compute_shared_heat_weights(meshes, skeleton,
                                                             device=args.device)])
    joints = [j for j in ("B_Hip_Left", "B_UpperArm_Left") if j in skeleton.names]
    fig, axes = plt.subplots(len(joints), 3, figsize=(9, 4.6 * len(joints)))
    axes = np.atleast_2d(axes)
    for row, joint in zip(axes, joints, strict=True):
        j = skeleton.index(joint)
        for ax, (title, w) in zip(row, (("file (artist)", file_w), ("distance", dist_w),
                                        ("heat", heat_w)), strict=True):
            _painter(ax, points, faces, _weight_colours(w[:, j]), view=(0, 1, 2))
            ax.set_title(f"{joint}: {title}", fontsize=9)
    fig.tight_layout()
    with atomic_write_path(IMG / "weights_human_maps.png") as tmp:
        fig.savefig(tmp, dpi=80, format="png")
    plt.close(fig)
    print(f"wrote {IMG / 'weights_human_error.png'} and {IMG / 'weights_human_maps.png'}")
    return 0


def pig(args) -> int:
    _quiet()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from _lab import load_pig

    from warpskin.atomic import atomic_write_path
    from warpskin.rigs import make_pig_rig
    from warpskin.skinning import skin_mesh
    from warpskin.weights import compute_skin_weights

    mesh = load_pig()
    skeleton, animation = make_pig_rig()
    weights = {m: compute_skin_weights(mesh, skeleton, method=m, device=args.device)
               for m in ("distance", "heat")}
    def view(p):  # side view: forward (−z), up (−y), depth x
        return np.column_stack([-p[:, 2], -p[:, 1], p[:, 0]])

    joints = ("head", "leg_fl")
    times = (0.125, 0.375)
    fig, axes = plt.subplots(len(joints) + len(times), 2,
                             figsize=(9, 3.0 * (len(joints) + len(times))))
    for r, joint in enumerate(joints):
        for c, method in enumerate(("distance", "heat")):
            w = weights[method].dense(skeleton.joint_count)[:, skeleton.index(joint)]
            _painter(axes[r, c], view(mesh.points), mesh.faces, _weight_colours(w))
            axes[r, c].set_title(f"pig, weight of {joint!r}: {method}", fontsize=9)
    palette = plt.get_cmap("tab20")(np.arange(skeleton.joint_count) % 20)[:, :3]
    for r, t in enumerate(times, start=len(joints)):
        local = animation.sample_local(t)
        for c, method in enumerate(("distance", "heat")):
            posed = skin_mesh(mesh, skeleton, weights[method], local, device=args.device)
            colours = weights[method].dense(skeleton.joint_count) @ palette
            _painter(axes[r, c], view(np.asarray(posed, dtype=float)), mesh.faces, colours)
            axes[r, c].set_title(f"t = {t} (LBS), {method}: colour = joint mix", fontsize=9)
    fig.tight_layout()
    with atomic_write_path(IMG / "weights_pig.png") as tmp:
        fig.savefig(tmp, dpi=66, format="png")
    plt.close(fig)
    # how different are they (no truth here): per-vertex displacement between the two skins
    diffs = []
    for t in np.linspace(0, 1, 25):
        local = animation.sample_local(float(t))
        a = skin_mesh(mesh, skeleton, weights["distance"], local, device=args.device)
        b = skin_mesh(mesh, skeleton, weights["heat"], local, device=args.device)
        diffs.append(np.linalg.norm(np.asarray(a) - np.asarray(b), axis=1) / mesh.diagonal)
    diffs = np.asarray(diffs)
    print(f"pig: distance vs heat skins differ by mean {100 * diffs.mean():.2f} %, "
          f"p95 {100 * np.percentile(diffs, 95):.2f} % of the diagonal over one loop")
    print(f"wrote {IMG / 'weights_pig.png'}")
    return 0


def synthetic_skeleton(mesh, joints=50, seed=0):
    """``joints`` k-means centres of the vertices joined by their minimum spanning tree."""
    from scipy.cluster.vq import kmeans2
    from scipy.sparse.csgraph import breadth_first_order, minimum_spanning_tree
    from scipy.spatial.distance import cdist

    from warpskin.skeleton import Skeleton

    rng = np.random.default_rng(seed)
    pts = mesh.points
    sample = pts[rng.choice(len(pts), min(len(pts), 20000), replace=False)]
    centres, _ = kmeans2(sample, joints, seed=seed, minit="++")
    tree = minimum_spanning_tree(cdist(centres, centres))
    _, parent = breadth_first_order(tree, 0, directed=False)
    names = [f"j{k}" for k in range(joints)]
    parents = [None if parent[k] < 0 else f"j{parent[k]}" for k in range(joints)]
    return Skeleton.from_positions(names, parents, centres)


def _loop_subdivide(mesh):
    """Midpoint subdivision (each triangle into 4): V' ≈ 4V."""
    from warpskin.mesh import Mesh

    edges = mesh.topology.edges
    v = mesh.vertex_count
    key = edges[:, 0].astype(np.int64) * v + edges[:, 1]
    mid = v + np.arange(len(edges))
    f = mesh.faces.astype(np.int64)

    def middle(a, b):
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        return mid[np.searchsorted(key, lo * v + hi)]

    ab, bc, ca = middle(f[:, 0], f[:, 1]), middle(f[:, 1], f[:, 2]), middle(f[:, 2], f[:, 0])
    faces = np.vstack([np.column_stack([f[:, 0], ab, ca]), np.column_stack([ab, f[:, 1], bc]),
                       np.column_stack([ca, bc, f[:, 2]]), np.column_stack([ab, bc, ca])])
    points = np.vstack([mesh.points, mesh.points[edges].mean(axis=1)])
    return Mesh(points, faces.astype(np.int32))


def _cg_estimate(matrix, rhs, tol=1e-6, warp_iterations=30):
    """Iterations Jacobi-preconditioned CG needs on one right-hand side (counted with SciPy's
    CG on the same system) and seconds per iteration of warp.optim.linear.cg (warp.sparse)."""
    import scipy.sparse.linalg as spla
    import warp as wp
    import warp.sparse as wsp
    from warp.optim.linear import cg, preconditioner

    diagonal = matrix.diagonal()
    jacobi = spla.LinearOperator(matrix.shape, matvec=lambda x: x / diagonal)
    count = [0]

    def step(_):
        count[0] += 1

    t = time.perf_counter()
    _, info = spla.cg(matrix, rhs, rtol=tol, maxiter=100000, M=jacobi, callback=step)
    scipy_seconds = time.perf_counter() - t
    coo = matrix.tocoo()
    n = matrix.shape[0]
    a = wsp.bsr_from_triplets(n, n, wp.array(coo.row.astype(np.int32)),
                              wp.array(coo.col.astype(np.int32)),
                              wp.array(coo.data.astype(np.float64)))
    b = wp.array(rhs, dtype=wp.float64)
    x = wp.zeros(n, dtype=wp.float64)
    m = preconditioner(a, "diag")
    cg(a, b, x, tol=1e-30, maxiter=3, M=m, use_cuda_graph=False)  # compile, warm up
    wp.synchronize()
    x.zero_()
    t = time.perf_counter()
    cg(a, b, x, tol=1e-30, maxiter=warp_iterations, M=m, use_cuda_graph=False)
    wp.synchronize()
    per_iteration = (time.perf_counter() - t) / warp_iterations
    return count[0], info, scipy_seconds, per_iteration


def speed(args) -> int:
    _quiet()
    from warpskin.heat import HeatReport, _Factor, compute_heat_weights, heat_system
    from warpskin.mesh import Mesh

    print("uptime:", os.popen("uptime").read().strip())
    dragon = Mesh.load(SHARED / "meshes" / "dragon_100k.ply")
    skeleton = synthetic_skeleton(dragon)
    rows = []

    def run(mesh, label, solver, repeats):
        for r in range(repeats):
            report = HeatReport()
            compute_heat_weights(mesh, skeleton, solver=solver, device=args.device,
                                 report=report)
            s = report.seconds
            rows.append((label, solver, r, s))
            print(f"{label:>14s} {solver:8s} run {r}: total {s['total']:.2f} s = "
                  + " + ".join(f"{key} {value:.2f}" for key, value in s.items()
                               if key != "total")
                  + f" ({report.welded_vertices} vertices, {report.solved_joints} joints, "
                  f"{report.unseen_vertices} see no bone)",
                  flush=True)

    compute_heat_weights(dragon, skeleton, device=args.device)  # compile kernels first
    for solver in filter(None, args.solvers.split(",")):
        run(dragon, "dragon 100k", solver, args.repeats)
    if not args.cg:
        return _million(args, dragon, skeleton)
    # warp.sparse CG: one right-hand side, extrapolated to the joints
    from warpskin.heat import find_visible_bones
    from warpskin.weights import bone_segments

    offsets, starts, ends = bone_segments(skeleton)
    distance, nearest = find_visible_bones(dragon, offsets, starts, ends, device=args.device)
    matrix, mh = heat_system(dragon, distance, device=args.device)
    labels = dragon.topology.component_labels
    lit = np.zeros(labels.max() + 1, dtype=bool)
    lit[labels[mh > 0]] = True
    keep = np.flatnonzero(lit[labels] & (matrix.diagonal() > 0))  # as compute_heat_weights
    matrix = matrix[keep][:, keep].tocsr()
    joint = int(np.bincount(nearest[:, 0][nearest[:, 0] >= 0]).argmax())
    rhs = (mh * (nearest[:, 0] == joint))[keep]
    iterations, info, scipy_seconds, per_iteration = _cg_estimate(matrix, rhs)
    print(f"CG (Jacobi) to a relative residual of 1e-6 on one joint's system: {iterations} "
          f"iterations (SciPy cg: {scipy_seconds:.2f} s, info {info}); warp.optim.linear.cg "
          f"{1000 * per_iteration:.1f} ms per iteration ⇒ {iterations * per_iteration:.1f} s "
          f"per joint, ≈ {50 * iterations * per_iteration:.0f} s for 50 joints")
    t = time.perf_counter()
    _Factor(matrix.tocsr(), "splu")
    print(f"splu factor alone: {time.perf_counter() - t:.2f} s")
    return _million(args, dragon, skeleton)


def _million(args, dragon, skeleton) -> int:
    from warpskin.heat import HeatReport, compute_heat_weights

    if args.million:
        big = dragon
        while big.vertex_count < 1_000_000:
            big = _loop_subdivide(big)
        for r in range(args.repeats):
            report = HeatReport()
            compute_heat_weights(big, skeleton, device=args.device, report=report)
            s = report.seconds
            print(f"dragon {big.vertex_count} vertices run {r}: total {s['total']:.2f} s = "
                  + " + ".join(f"{k} {v:.2f}" for k, v in s.items() if k != "total"),
                  flush=True)
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", choices=("human", "pig", "speed"))
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--json", help="human: write the numbers here")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--solvers", default="cholespy,splu", help="speed: solvers to time")
    parser.add_argument("--no-cg", dest="cg", action="store_false", help="speed: skip CG")
    parser.add_argument("--million", action="store_true",
                        help="speed: also the dragon subdivided to 1.6M vertices")
    args = parser.parse_args()
    return {"human": human, "pig": pig, "speed": speed}[args.study](args)


if __name__ == "__main__":
    raise SystemExit(main())
