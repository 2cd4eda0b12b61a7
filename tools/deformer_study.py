"""Numbers and figures of docs/DEFORMERS.md: are blended matrices still rotations?

Run ``.venv/bin/python tools/deformer_study.py [--out docs/img] [--device cpu]``. It prints the
tables of docs/DEFORMERS.md (markdown) and writes

* ``deformers_blend.png``: det and ‖MᵀM − I‖ of the lab's matrix blend ``f R + (1 − f) I``
  against f for several angles (analytic, checked against the matrices the code builds), and
  the enclosed volume after a smooth influence on a closed ball and on the pig's head, for
  the matrix blend, the rotation blend and the rigid sphere, against the angle;
* ``deformers_pig.png``: the pig recipes of docs/DEFORMERS.md rendered headless.

Takes ~10 s on the CPU.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import warp as wp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from warpskin.atomic import atomic_write_path  # noqa: E402
from warpskin.deform.base import DeformerStack  # noqa: E402
from warpskin.deform.influence import InfluenceHierarchy, InfluenceSphere  # noqa: E402
from warpskin.deform.rigid import Bend  # noqa: E402
from warpskin.mesh import Mesh  # noqa: E402

PIG = ROOT / "data" / "pig.off"

# -- the pig recipes (mesh coordinates: head towards −z, the pig's up is −y, feet at y ≈ +0.2) --
HEAD = dict(center=(0.0, 0.0, -0.42), radius=0.30, pivot=(0.0, 0.06, -0.20))
HEAD_BETA = 4.0  # smooth head: a wide plateau, the transition in the neck
SNOUT = dict(center=(0.0, 0.19, -0.48), radius=0.085, pivot=(0.0, 0.18, -0.43))
FRONT_BEND = dict(length=0.45, origin=(0.0, 0.03, -0.05), direction=(0.0, 0.0, -1.0),
                  axis=(1.0, 0.0, 0.0))
BALL_CENTER, BALL_RADIUS = (0.0, 0.0, 0.7), 0.9  # a cap of the closed unit ball, like a head
NOD_AXIS = (1.0, 0.0, 0.0)  # positive angle turns the snout towards +y: down, for this pig
TURN_AXIS = (0.0, 1.0, 0.0)  # shake the head left/right


def signed_volume(points: np.ndarray, faces: np.ndarray) -> float:
    """Σ a·(b × c)/6 over triangles (exact for a closed surface; origin-dependent otherwise)."""
    p = np.asarray(points, np.float64)
    a, b, c = p[faces[:, 0]], p[faces[:, 1]], p[faces[:, 2]]
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)


def blend_metrics(f: np.ndarray, theta: float) -> tuple[np.ndarray, np.ndarray]:
    """Analytic det and ‖MᵀM − I‖_F of ``M = f R(θ) + (1 − f) I`` (R about any unit axis).

    In the plane ⊥ the axis M acts as the complex number ``f e^{iθ} + 1 − f``, of squared modulus
    ``s² = 1 − 2 f (1 − f)(1 − cos θ)``; along the axis it is 1. M is normal, so
    ``MᵀM = diag(1, s², s²)`` in that frame: det M = s², ‖MᵀM − I‖_F = √2 (1 − s²).
    """
    shrink = 2.0 * f * (1.0 - f) * (1.0 - np.cos(theta))
    return 1.0 - shrink, np.sqrt(2.0) * shrink


def lens_volume(big: float, small: float, distance: float) -> float:
    """Volume of the intersection of two balls of radii ``big``, ``small`` at ``distance``."""
    r, s, d = big, small, distance
    return np.pi * (r + s - d) ** 2 * (d * d + 2 * d * s - 3 * s * s + 2 * d * r + 6 * s * r
                                       - 3 * r * r) / (12 * d)


def check_against_code(thetas, fs) -> float:
    """Largest gap between the analytic metrics and the matrices the influence code builds."""
    worst = 0.0
    for theta in thetas:
        sphere = InfluenceSphere((0, 0, 0), 1.0, theta, (0.3, -1.0, 0.5), falloff="smooth",
                                 beta=1.0, blend="matrix")
        points = np.zeros((len(fs), 3))
        points[:, 0] = 1.0 - fs  # β = 1: f = 1 − d
        mats = sphere.level(0.0).blended_matrices(points)[:, :3, :3]
        det, gram = blend_metrics(fs, theta)
        worst = max(worst, np.abs(np.linalg.det(mats) - det).max())
        g = np.linalg.norm(np.einsum("kji,kjl->kil", mats, mats) - np.eye(3), axis=(1, 2))
        worst = max(worst, np.abs(g - gram).max())
    return worst


def ball_mesh() -> Mesh:
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    return Mesh(np.asarray(sphere.vertices), np.asarray(sphere.faces), name="ball")


def volume_sweep(mesh: Mesh, make, thetas, device) -> dict[str, np.ndarray]:
    rest = signed_volume(mesh.points, mesh.faces)
    out = {}
    for label, kwargs in (("rigid", dict(falloff="rigid")),
                          ("matrix blend", dict(falloff="smooth", blend="matrix")),
                          ("rotation blend", dict(falloff="smooth", blend="rotation"))):
        out[label] = np.array([
            signed_volume(make(theta, **kwargs).deform(mesh, device=device), mesh.faces) / rest
            for theta in thetas
        ])
    return out


def head_sphere(theta, axis=NOD_AXIS, **kwargs) -> InfluenceSphere:
    kwargs.setdefault("beta", HEAD_BETA)
    return InfluenceSphere(HEAD["center"], HEAD["radius"], theta, axis, HEAD["pivot"],
                           name="head", **kwargs)


def snout_sphere(theta, axis=TURN_AXIS, **kwargs) -> InfluenceSphere:
    return InfluenceSphere(SNOUT["center"], SNOUT["radius"], theta, axis, SNOUT["pivot"],
                           name="snout", **kwargs)


def save_figure(fig, path: Path) -> None:
    with atomic_write_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")


def blend_figure(path: Path, ball_sweep, pig_sweep, thetas) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = np.linspace(0.0, 1.0, 201)
    fig, ax = plt.subplots(1, 4, figsize=(18, 4.2))
    for deg in (30, 60, 90, 120, 150, 180):
        det, gram = blend_metrics(f, np.radians(deg))
        ax[0].plot(f, det, label=f"θ = {deg}°")
        ax[1].plot(f, gram, label=f"θ = {deg}°")
    ax[0].set(title="det (f R + (1 − f) I)", xlabel="falloff f", ylabel="det")
    ax[1].set(title="‖MᵀM − I‖_F", xlabel="falloff f")
    ax[0].legend(fontsize=8)
    for a, sweep, title in ((ax[2], ball_sweep, "unit ball, sphere c=(0,0,0.7), r=0.9, pivot=c"),
                            (ax[3], pig_sweep, "pig head (β = 4, pivot at the neck)")):
        for label, ratio in sweep.items():
            a.plot(np.degrees(thetas), ratio, marker="o", ms=3, label=label)
        a.set(title=title, xlabel="angle θ (degrees)", ylabel="volume / rest volume")
        a.legend(fontsize=8)
    for a in ax:
        a.grid(alpha=0.3)
    save_figure(fig, path)
    plt.close(fig)


def pig_figure(path: Path, pig: Mesh, device) -> None:
    from PIL import Image

    from warpskin.preview import Camera, contact_sheet, render_frames

    nod = 0.7
    smooth_rotation = dict(falloff="smooth", blend="rotation")
    wide = [
        ("rest (red: head f, blue: snout)", None),
        ("front bend, angle -0.8", Bend(-0.8, **FRONT_BEND)),
        ("head rigid, nod 0.7", head_sphere(nod)),
        ("head smooth, matrix blend", head_sphere(nod, falloff="smooth", blend="matrix")),
        ("head smooth, rotation blend", head_sphere(nod, **smooth_rotation)),
        ("bend -0.4, then head turn 0.6",
         DeformerStack([Bend(-0.4, **FRONT_BEND), head_sphere(0.6, TURN_AXIS, **smooth_rotation)])),
    ]
    close = [
        ("close: head 0.7 only (rigid)", head_sphere(nod)),
        ("close: head 0.7 + snout -0.9 (rigid)",
         InfluenceHierarchy([head_sphere(nod), snout_sphere(-0.9, NOD_AXIS)])),
    ]
    head_f = head_sphere(0.0, falloff="smooth").level(0.0).weights(pig.points)
    snout_in = snout_sphere(0.0).level(0.0).weights(pig.points)
    colors = np.full((pig.vertex_count, 3), 0.45)
    colors[:, 0] += 0.45 * head_f
    colors[:, 1] -= 0.25 * head_f
    colors[snout_in > 0] = (0.15, 0.25, 0.85)

    def render(cases, camera):
        frames = [pig.points if d is None else d.deform(pig, device=device) for _, d in cases]
        return render_frames(frames, pig.faces, colors=colors, size=(300, 300), camera=camera,
                             device=device)

    images = render(wide, Camera((1.7, -0.35, -0.55), (0.0, 0.0, -0.1), (0.0, -1.0, 0.0), 36.0))
    images += render(close, Camera((1.0, 0.05, -0.55), (0.0, 0.2, -0.3), (0.0, -1.0, 0.0), 36.0))
    sheet = contact_sheet(images, [label for label, _ in wide + close], columns=4)
    with atomic_write_path(path) as tmp:
        Image.fromarray(sheet).save(tmp, format="PNG", optimize=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args(argv)
    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    wp.init()
    args.out.mkdir(parents=True, exist_ok=True)

    fs = np.linspace(0.0, 1.0, 11)
    thetas_table = np.radians([30, 60, 90, 120, 150, 180])
    print(f"analytic vs code (max |Δ| over f, θ): {check_against_code(thetas_table, fs):.2e}")
    print("\n| θ | det at f = 0.25 | det at f = 0.5 | ‖MᵀM − I‖_F at f = 0.5 |")
    print("|---|---|---|---|")
    for theta in thetas_table:
        d25, _ = blend_metrics(np.array(0.25), theta)
        d50, g50 = blend_metrics(np.array(0.5), theta)
        print(f"| {np.degrees(theta):.0f}° | {d25:.3f} | {d50:.3f} | {g50:.3f} |")

    thetas = np.radians(np.arange(0, 181, 15))
    ball = ball_mesh()
    ball_sweep = volume_sweep(
        ball, lambda th, **kw: InfluenceSphere(BALL_CENTER, BALL_RADIUS, th, (1, 0, 0), **kw),
        thetas, args.device)
    lens = lens_volume(1.0, BALL_RADIUS, float(np.linalg.norm(BALL_CENTER)))
    print(f"\nball ∩ influence sphere (the transition zone): {lens:.4f} m³ = "
          f"{lens / (4 / 3 * np.pi):.3f} of the ball")
    pig = Mesh.load(PIG)
    pig_sweep = volume_sweep(pig, lambda th, **kw: head_sphere(th, **kw), thetas, args.device)
    for name, sweep in (("unit ball, sphere c = (0, 0, 0.7), r = 0.9, pivot = c", ball_sweep),
                        ("pig head sphere, pivot at the neck", pig_sweep)):
        print(f"\nvolume / rest, {name}")
        print("| θ | " + " | ".join(sweep) + " |")
        print("|---|" + "---|" * len(sweep))
        for k, theta in enumerate(thetas):
            if round(np.degrees(theta)) % 45 == 0:
                row = " | ".join(f"{sweep[label][k]:.4f}" for label in sweep)
                print(f"| {np.degrees(theta):.0f}° | {row} |")

    inside = head_sphere(0.0).level(0.0).weights(pig.points) > 0
    f = head_sphere(0.0, falloff="smooth").level(0.0).weights(pig.points)
    print(f"\npig: {inside.sum()} of {pig.vertex_count} vertices in the head sphere, "
          f"{(inside & (f < 0.9)).sum()} of them with f < 0.9; "
          f"{(snout_sphere(0.0).level(0.0).weights(pig.points) > 0).sum()} in the snout sphere")

    blend_figure(args.out / "deformers_blend.png", ball_sweep, pig_sweep, thetas)
    pig_figure(args.out / "deformers_pig.png", pig, args.device)
    print(f"\nwrote {args.out / 'deformers_blend.png'} and {args.out / 'deformers_pig.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
