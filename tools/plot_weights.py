"""Plot the pig's automatic skinning weights: each joint a colour, vertices the weighted mix.

    .venv/bin/python tools/plot_weights.py --out docs/img/pig_weights.png

Rest pose from the side and from above with the bones, and the pose at ``t = 0.25`` (LBS).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from warpskin.atomic import atomic_write_path
from warpskin.mesh import Mesh
from warpskin.rigs import make_pig_rig
from warpskin.skinning import skin_mesh
from warpskin.weights import compute_skin_weights

PIG = Path(__file__).resolve().parents[1] / "data" / "pig.off"


def _view(points: np.ndarray) -> np.ndarray:
    """Pig coordinates (front −z, up −y) to plot axes (x: forward, y: left, z: up)."""
    return np.column_stack([-points[:, 2], points[:, 0], -points[:, 1]])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", default=str(PIG))
    parser.add_argument("--out", default="docs/img/pig_weights.png")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    mesh = Mesh.load(args.mesh)
    skel, anim = make_pig_rig()
    weights = compute_skin_weights(mesh, skel, device=args.device)
    palette = plt.get_cmap("tab20")(np.arange(skel.joint_count) % 20)[:, :3]
    vertex_colour = weights.dense(skel.joint_count) @ palette
    face_colour = vertex_colour[mesh.faces].mean(axis=1)

    posed = skin_mesh(mesh, skel, weights, anim.sample_local(0.25), device=args.device)
    world = skel.world_transforms(anim.sample_local(0.25))[:, :3, 3]
    # (points, joints, title, view: (right axis, up axis, towards-viewer axis) in plot coords)
    panels = [
        (mesh.points, skel.bind_positions, "rest pose: side", (0, 2, -1)),
        (mesh.points, skel.bind_positions, "rest pose: from above", (0, 1, 2)),
        (posed.astype(float), world, "t = 0.25 (LBS): side", (0, 2, -1)),
    ]
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.2))
    for ax, (pts, joints, title, (a, b, c)) in zip(axes, panels, strict=True):
        v = _view(pts)
        sign = -1.0 if c < 0 else 1.0
        c = abs(c)
        tri = v[mesh.faces]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
        facing = sign * normal[:, c]
        shade = 0.45 + 0.55 * np.abs(facing)
        order = np.argsort(sign * tri[:, :, c].mean(axis=1))  # far to near (painter)
        polys = tri[order][:, :, [a, b]]
        ax.add_collection(
            PolyCollection(
                polys,
                facecolors=np.clip(face_colour[order] * shade[order, None], 0, 1),
                edgecolors=(0, 0, 0, 0.15),
                linewidths=0.3,
            )
        )
        j = _view(joints)
        for k, p in enumerate(skel.parents):
            if p >= 0:
                ax.plot([j[p, a], j[k, a]], [j[p, b], j[k, b]], color="k", lw=1.5, alpha=0.8)
        ax.scatter(j[:, a], j[:, b], c=palette, s=30, edgecolors="k", zorder=3)
        ax.set_aspect("equal")
        ax.set_xlim(-0.6, 0.6)
        ax.set_ylim(-0.4, 0.4)
        ax.set_title(title)
        ax.set_axis_off()
    handles = [
        plt.Line2D([], [], marker="o", ls="", color=palette[k], label=name)
        for k, name in enumerate(skel.names)
    ]
    fig.legend(handles=handles, loc="center right", fontsize=8, title="joints")
    fig.suptitle(
        "pig.off: automatic weights (inverse square, K = 4); colour = weighted mix of joint colours"
    )
    fig.tight_layout(rect=(0, 0, 0.9, 1))
    with atomic_write_path(args.out) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
