"""Enclosed volume against iterations for uniform, cotan, Taubin and implicit smoothing.

Writes docs/img/smoothing_volume.png and prints the numbers quoted in docs/SURFACE.md.

    .venv/bin/python tools/plot_smoothing.py [--mesh data/cow.off] [--iterations 100]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import warp as wp  # noqa: E402

from warpskin.atomic import atomic_write_path  # noqa: E402
from warpskin.measures import enclosed_volume, surface_area  # noqa: E402
from warpskin.mesh import load_mesh  # noqa: E402
from warpskin.smoothing import LaplacianSmoother  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

#: (label, method, λ, line style) of each curve.
RUNS = [
    ("uniform λ=0.5", "uniform", 0.5, "-"),
    ("cotan λ=0.5", "cotan", 0.5, "-"),
    ("Taubin λ=0.5, μ=−0.53", "taubin", 0.5, "-"),
    ("implicit λ=0.5", "implicit", 0.5, "--"),
    ("implicit λ=5", "implicit", 5.0, "-"),
]

#: Warp device of the kernels (``--device``).
DEVICE = "cpu"


def volume_curve(mesh, method, lam, iterations):
    """Relative volume and area after 0..iterations steps, and seconds per step."""
    smoother = LaplacianSmoother(mesh, method=method, device=DEVICE)
    a = wp.array(mesh.points.astype(np.float32), dtype=wp.vec3, device=DEVICE)
    b = wp.empty_like(a)
    v0, s0 = enclosed_volume(mesh), surface_area(mesh)
    volumes, areas = [1.0], [1.0]
    elapsed = 0.0
    for _ in range(iterations):
        start = time.perf_counter()
        # the figure's Taubin curve uses the classic fixed μ = −0.53 (default: taubin_mu(λ))
        smoother.smooth(a, b, lam=lam, iterations=1, mu=-0.53 if method == "taubin" else None)
        wp.synchronize_device(DEVICE)
        elapsed += time.perf_counter() - start
        a, b = b, a
        points = a.numpy()
        volumes.append(enclosed_volume(mesh, points) / v0)
        areas.append(surface_area(mesh, points) / s0)
    return np.array(volumes), np.array(areas), elapsed / max(iterations, 1)


def eigen_analysis(mesh, name) -> None:
    """Highest frequency k_max of I − D⁻¹A, the stable limit 2/k_max, and measured growth."""
    import scipy.linalg
    import scipy.sparse

    from warpskin.smoothing import smooth_points

    topo = mesh.topology
    e = topo.edges
    v = mesh.vertex_count
    a = scipy.sparse.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]],
                                                       np.r_[e[:, 1], e[:, 0]])), shape=(v, v))
    a = a.toarray()
    mu_w, vectors = scipy.linalg.eigh(a, np.diag(a.sum(axis=1)))
    k_max = 1 - mu_w[0]
    mode = vectors[:, 0] / np.abs(vectors[:, 0]).max()
    print(f"{name}: k_max = {k_max:.4f} (2 on a bipartite mesh), explicit uniform smoothing "
          f"stable for λ <= 2/k_max = {2 / k_max:.4f}")
    points = np.outer(mode, [1.0, 0.0, 0.0])
    print("   λ     predicted 1−λk_max   measured ratio")
    import warnings

    for lam in (0.5, 1.0, 1.2, 1.4, 1.8):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out = smooth_points(mesh, points, lam=lam, iterations=1, device=DEVICE)
        ratio = float(np.sum(out * points) / np.sum(points * points))
        print(f"  {lam:4.1f}   {1 - lam * k_max:12.5f}   {ratio:14.5f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", default=str(ROOT / "data" / "cow.off"))
    parser.add_argument("--iterations", type=int, default=100)
    parser.add_argument("--out", default=str(ROOT / "docs" / "img" / "smoothing_volume.png"))
    parser.add_argument("--device", default="cpu", help="Warp device of the kernels")
    args = parser.parse_args()
    global DEVICE
    DEVICE = args.device
    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    mesh = load_mesh(args.mesh)
    n = args.iterations
    import trimesh

    from warpskin.mesh import Mesh

    ico = trimesh.creation.icosphere(1)
    eigen_analysis(Mesh(ico.vertices, ico.faces), "icosphere(1), 42 vertices")
    eigen_analysis(load_mesh(ROOT / "data" / "pig.off", check=False), "pig.off, 468 vertices")

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    print(f"{Path(args.mesh).name}: {mesh.vertex_count} vertices, {n} iterations")
    print(f"  {'run':<24} {'V@10':>7} {'V@50':>7} {f'V@{n}':>7} {f'A@{n}':>7}  ms/step")
    for label, method, lam, style in RUNS:
        volumes, areas, seconds = volume_curve(mesh, method, lam, n)
        ax.plot(np.arange(n + 1), volumes, style, label=label, lw=2.2 if style == "-" else 1.6)
        at = [volumes[min(k, n)] for k in (10, 50, n)]
        print(f"  {label:<24} {at[0]:7.3f} {at[1]:7.3f} {at[2]:7.3f} {areas[-1]:7.3f}"
              f"  {1e3 * seconds:7.2f}")
    ax.set_xlabel("iterations")
    ax.set_ylabel("enclosed volume / initial volume")
    ax.set_title(f"Laplacian smoothing of {Path(args.mesh).name} ({mesh.vertex_count} vertices)")
    ax.set_ylim(0, 1.1)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_write_path(args.out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
