"""Candy-wrapper study: twist a two-bone cylinder 0…180° and measure LBS against DQS.

For each twist angle, for linear blend and dual quaternion skinning and for two weightings
(the compact falloff of ``warpskin.rigs.candy_wrapper_weight_options`` and the default
inverse-square falloff), it measures the enclosed volume and the smallest cross-section
(area of a side ring projected on the plane across the axis), both relative to the rest
cylinder. Prints a Markdown table and writes a PNG plot.

    .venv/bin/python tools/candy_wrapper.py --plot docs/img/candy_wrapper.png
"""

from __future__ import annotations

import argparse

import numpy as np

from warpskin.atomic import atomic_write_path
from warpskin.rigs import candy_wrapper_weight_options, make_candy_wrapper
from warpskin.skinning import skin_mesh
from warpskin.weights import compute_skin_weights

SIDES, RINGS = 48, 81


def signed_volume(points: np.ndarray, faces: np.ndarray) -> float:
    a, b, c = points[faces[:, 0]], points[faces[:, 1]], points[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def ring_areas(points: np.ndarray) -> np.ndarray:
    ring = points[: RINGS * SIDES].reshape(RINGS, SIDES, 3)
    y, z = ring[..., 1], ring[..., 2]
    return 0.5 * np.abs((y * np.roll(z, -1, axis=1) - np.roll(y, -1, axis=1) * z).sum(axis=1))


def study(degrees: np.ndarray, device: str) -> dict:
    mesh, skel, anim = make_candy_wrapper(sides=SIDES, rings=RINGS)
    weightings = {
        "compact": compute_skin_weights(
            mesh, skel, device=device, **candy_wrapper_weight_options()
        ),
        "inverse-square": compute_skin_weights(mesh, skel, leaf_length=0.5, device=device),
    }
    rest_volume = signed_volume(mesh.points, mesh.faces)
    rest_areas = ring_areas(mesh.points)
    results: dict = {"degrees": degrees, "x": mesh.points[: RINGS * SIDES : SIDES, 0]}
    for wname, weights in weightings.items():
        for method in ("lbs", "dqs"):
            vol, sec, prof = [], [], None
            for deg in degrees:
                local = anim.sample_local(np.radians(deg) / np.pi)  # twist = pi · t
                p = skin_mesh(mesh, skel, weights, local, method=method, device=device).astype(
                    float
                )
                areas = ring_areas(p) / rest_areas
                vol.append(signed_volume(p, mesh.faces) / rest_volume)
                sec.append(areas.min())
                prof = areas
            results[(wname, method)] = {
                "volume": np.array(vol),
                "section": np.array(sec),
                "profile": prof,
            }
    return results


def table(results: dict, every: int) -> str:
    degrees = results["degrees"]
    head = (
        "| twist | "
        + " | ".join(
            f"{m.upper()} {w} vol | {m.upper()} {w} min sect"
            for w in ("compact", "inverse-square")
            for m in ("lbs", "dqs")
        )
        + " |"
    )
    lines = [head, "|" + "---|" * (1 + 8)]
    for k in range(0, len(degrees), every):
        cells = []
        for w in ("compact", "inverse-square"):
            for m in ("lbs", "dqs"):
                r = results[(w, m)]
                cells += [f"{r['volume'][k]:.3f}", f"{r['section'][k]:.3f}"]
        lines.append(f"| {degrees[k]:.0f}° | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(results: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    style = {"lbs": "-", "dqs": "--"}
    colour = {"compact": "tab:blue", "inverse-square": "tab:orange"}
    for (w, m), r in ((k, v) for k, v in results.items() if isinstance(k, tuple)):
        label = f"{m.upper()}, {w} weights"
        axes[0].plot(results["degrees"], r["volume"], style[m], color=colour[w], label=label)
        axes[1].plot(results["degrees"], r["section"], style[m], color=colour[w], label=label)
        axes[2].plot(results["x"], r["profile"], style[m], color=colour[w], label=label)
    axes[0].set(xlabel="twist (degrees)", ylabel="volume / rest volume", title="Enclosed volume")
    axes[1].set(
        xlabel="twist (degrees)", ylabel="min cross-section / rest", title="Smallest cross-section"
    )
    axes[2].set(
        xlabel="x along the cylinder (m)",
        ylabel="cross-section / rest",
        title=f"Cross-sections at {results['degrees'][-1]:.0f}° twist",
    )
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_ylim(-0.05, 1.1)
    axes[1].legend(fontsize=8, loc="lower left")
    fig.suptitle(
        "Candy wrapper: a two-bone cylinder (length 1 m, radius 0.1 m) twisted about its axis"
    )
    fig.tight_layout()
    with atomic_write_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plot", help="write the PNG plot here")
    parser.add_argument("--step", type=float, default=5.0, help="twist step in degrees")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    degrees = np.arange(0.0, 180.0 + 1e-9, args.step)
    results = study(degrees, args.device)
    print(table(results, every=max(1, int(round(30 / args.step)))))
    if args.plot:
        plot(results, args.plot)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
