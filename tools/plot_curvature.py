"""Measured vs analytic Gaussian curvature of offset spheres and tori against λ.

Writes docs/img/curvature_vs_lambda.png and prints the numbers quoted in docs/SURFACE.md.

    .venv/bin/python tools/plot_curvature.py [--out docs/img/curvature_vs_lambda.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import trimesh  # noqa: E402
import warp as wp  # noqa: E402

from warpskin.atomic import atomic_write_path  # noqa: E402
from warpskin.curvature import compute_curvature  # noqa: E402
from warpskin.deform.surface import NormalOffset  # noqa: E402
from warpskin.mesh import Mesh  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
R_SPHERE = 1.0
R_BIG, R_SMALL = 1.0, 0.4

#: Warp device of the kernels (``--device``).
DEVICE = "cpu"


def offset_curvature(mesh: Mesh, lam: float, weighting: str):
    points = NormalOffset(lam, weighting=weighting).deform(mesh, device=DEVICE)
    return points, compute_curvature(mesh, points, device=DEVICE)


def sphere_series(lams, weighting):
    sphere = trimesh.creation.icosphere(3, radius=R_SPHERE)
    mesh = Mesh(sphere.vertices, sphere.faces)
    rows = []
    for lam in lams:
        _, c = offset_curvature(mesh, lam, weighting)
        rows.append((lam, c.gaussian.mean(), c.gaussian.min(), c.gaussian.max(),
                     1 / (R_SPHERE + lam) ** 2))
    return np.array(rows)


def torus_series(lams, weighting):
    torus = trimesh.creation.torus(R_BIG, R_SMALL, major_sections=96, minor_sections=48)
    mesh = Mesh(torus.vertices, torus.faces)
    rho = np.hypot(mesh.points[:, 0], mesh.points[:, 1])
    outer = rho > rho.max() - 1e-9  # the outer equator, v = 0
    inner = rho < rho.min() + 1e-9  # the inner equator, v = π
    rows = []
    for lam in lams:
        _, c = offset_curvature(mesh, lam, weighting)
        a = R_SMALL + lam  # the offset tube radius
        rows.append((lam, c.gaussian[outer].mean(), 1 / (a * (R_BIG + a)),
                     c.gaussian[inner].mean(), -1 / (a * (R_BIG - a)), c.total_gaussian))
    return np.array(rows)


def cube_analysis() -> None:
    """Offsets of a cube: coarse (8 vertices) and subdivided, by normal weighting."""
    from warpskin.mesh import load_mesh

    coarse = load_mesh(ROOT / "data" / "cube_quad.off", check=False)
    side = np.ptp(coarse.points[:, 0])
    box = trimesh.creation.box((side, side, side)).subdivide().subdivide()
    fine = Mesh(box.vertices, box.faces)
    lam = 0.1 * side
    print(f"cube of side a = {side:g}, offset λ = {lam:g}")
    for name, mesh in (("8-vertex cube", coarse), ("subdivided cube", fine)):
        c0 = compute_curvature(mesh, device=DEVICE)
        centre = mesh.points.mean(axis=0)
        rel = np.abs(mesh.points - centre)
        corner = np.all(np.isclose(rel, side / 2), axis=1)
        on_edge = (np.isclose(rel, side / 2).sum(axis=1) == 2)
        on_face = (np.isclose(rel, side / 2).sum(axis=1) == 1)
        for weighting in ("area", "angle"):
            points, c = offset_curvature(mesh, lam, weighting)
            moved = points - mesh.points
            # how far each kind of vertex moved along the face normal(s) it lies on
            face_move = np.abs(moved[on_face]).max(axis=1) if on_face.any() else np.zeros(0)
            extent = np.ptp(points, axis=0)
            print(f"  {name:<16} {weighting:<5} new extents {np.round(extent, 4).tolist()} "
                  f"(a + 2λ = {side + 2 * lam:g}, a + 2λ/√3 = {side + 2 * lam / np.sqrt(3):.4f})")
            if on_face.any():
                edge_move = np.abs(moved[on_edge]).max(axis=1)
                print(f"      face vertices move {face_move.min():.4f}..{face_move.max():.4f}, "
                      f"edge vertices {edge_move.min():.4f}..{edge_move.max():.4f} per axis "
                      f"(λ/√2 = {lam / np.sqrt(2):.4f}), corners "
                      f"{np.abs(moved[corner]).min():.4f} (λ/√3 = {lam / np.sqrt(3):.4f})")
            print(f"      angle defect at corners {c0.angle_defect[corner].mean():.4f} -> "
                  f"{c.angle_defect[corner].mean():.4f} (π/2 = {np.pi / 2:.4f}); at edges "
                  f"{np.abs(c.angle_defect[on_edge]).max() if on_edge.any() else 0:.2e}; "
                  f"total {c.total_gaussian / np.pi:.4f} π")


def linearity_analysis() -> None:
    """y = x + λ n(x) is linear in λ, not in x."""
    sphere = trimesh.creation.icosphere(2, radius=1.0)
    rng = np.random.default_rng(1)
    mesh = Mesh(sphere.vertices * (1 + 0.05 * rng.standard_normal((len(sphere.vertices), 1))),
                sphere.faces)
    x = mesh.points
    lam = 0.2

    def y(points, distance=lam):
        return NormalOffset(distance).deform(mesh, points=points, device=DEVICE).astype(np.float64)

    other = x + 0.1 * rng.standard_normal(x.shape)
    print("linearity of y = x + λ n(x)")
    print(f"  |y(2x) − 2y(x)|max = {np.abs(y(2 * x) - 2 * y(x)).max():.4f} (= λ = {lam})")
    print(f"  |y(x+x') − y(x) − y(x')|max = {np.abs(y(x + other) - y(x) - y(other)).max():.4f}")
    shift = [3.0, -1, 2]
    print(f"  |y(x+c) − y(x) − c|max = {np.abs(y(x + shift) - y(x) - shift).max():.1e}")
    mid = 0.5 * (y(x, 0.1) + y(x, 0.3))
    print(f"  |y_λ=0.2 − (y_λ=0.1 + y_λ=0.3)/2|max = {np.abs(y(x, 0.2) - mid).max():.1e}")
    radius = np.linalg.norm(x, axis=1)
    for distance in (0.1, -0.1):
        r = np.linalg.norm(y(x, distance), axis=1)
        print(f"  noise (std of radius) {radius.std():.4f} -> {r.std():.4f} "
              f"after offset {distance:+}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "img" / "curvature_vs_lambda.png"))
    parser.add_argument("--weighting", default="angle", choices=("uniform", "area", "angle"))
    parser.add_argument("--device", default="cpu", help="Warp device of the kernels")
    args = parser.parse_args()
    global DEVICE
    DEVICE = args.device
    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)

    sphere_lams = np.linspace(-0.7, 2.0, 28)
    sphere = sphere_series(sphere_lams, args.weighting)
    torus_lams = np.linspace(-0.3, 0.5, 17)
    torus = torus_series(torus_lams, args.weighting)

    print(f"sphere r = {R_SPHERE}, icosphere(3), {args.weighting}-weighted normals")
    print("   lambda   K mean    K min     K max   1/(r+l)^2  max rel err")
    for lam, mean, lo, hi, exact in sphere[::3]:
        err = max(abs(lo - exact), abs(hi - exact)) / exact
        print(f"  {lam:7.2f} {mean:8.4f} {lo:8.4f} {hi:8.4f} {exact:10.4f} {err:10.2e}")
    print(f"torus R = {R_BIG}, r = {R_SMALL}, 96 x 48")
    print("   lambda  K outer  analytic   K inner   analytic   total/2pi")
    for lam, ko, eo, ki, ei, total in torus[::2]:
        print(f"  {lam:7.2f} {ko:8.4f} {eo:9.4f} {ki:9.4f} {ei:10.4f} {total / (2 * np.pi):10.2e}")

    cube_analysis()
    linearity_analysis()

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    fine = np.linspace(sphere_lams[0], sphere_lams[-1], 200)
    left.plot(fine, 1 / (R_SPHERE + fine) ** 2, "k-", lw=1.2, label="analytic 1/(r+λ)²")
    left.fill_between(sphere[:, 0], sphere[:, 2], sphere[:, 3], color="C0", alpha=0.25,
                      label="measured min–max")
    left.plot(sphere[:, 0], sphere[:, 1], "o", color="C0", ms=4, label="measured mean")
    left.set_yscale("log")
    left.set_xlabel("offset λ (m)")
    left.set_ylabel("Gaussian curvature K (m⁻²)")
    left.set_title(f"sphere r = {R_SPHERE:g} (icosphere, 642 vertices)")
    left.legend()
    left.grid(alpha=0.3)

    fine = np.linspace(torus_lams[0], torus_lams[-1], 200)
    a = R_SMALL + fine
    right.plot(fine, 1 / (a * (R_BIG + a)), "k-", lw=1.2, label="analytic, outer equator")
    right.plot(fine, -1 / (a * (R_BIG - a)), "k--", lw=1.2, label="analytic, inner equator")
    right.plot(torus[:, 0], torus[:, 1], "o", color="C1", ms=4, label="measured, outer")
    right.plot(torus[:, 0], torus[:, 3], "s", color="C2", ms=4, label="measured, inner")
    right.axhline(0, color="0.6", lw=0.8)
    right.set_xlabel("offset λ (m)")
    right.set_ylabel("Gaussian curvature K (m⁻²)")
    right.set_title(f"torus R = {R_BIG:g}, r = {R_SMALL:g}: K = cos v / ((r+λ)(R+(r+λ)cos v))")
    right.set_ylim(-12, 6)
    right.legend(loc="lower center")
    right.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_write_path(args.out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
