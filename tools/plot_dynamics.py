"""The shared human's ponytail as a spring chain: tip path, contact sheet (docs/DYNAMICS.md).

    .venv/bin/python tools/plot_dynamics.py --out-dir docs/img

Springs on ``B_PTail1..3`` (the last one simulated too, with a tip 5 cm along its bone), the
file's clip at 24 fps with 2 substeps, settled 1 s on the first pose. Writes
``dynamics_ponytail_tip.png`` (the tip's path seen from the side and its distance to the
kinematic tip over time) and ``dynamics_ponytail_sheet.png`` (the human from behind, clip
without and with the springs).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HUMAN = (Path(os.environ.get("WARPSKIN_SHARED_DATA") or ROOT.parent / "shared" / "data")
         / "rigged" / "bcn_human.glb")
PONYTAIL = ["B_PTail1", "B_PTail2", "B_PTail3"]
TIP = (0.05, 0.0, 0.0)


def ponytail_springs():
    """The springs the figures use (also the Python example of docs/DYNAMICS.md)."""
    from warpskin.dynamics import SpringChain, SpringSet

    return SpringSet([SpringChain(PONYTAIL, tip=TIP, stiffness=0.6, drag=0.2,
                                  gravity_power=0.4)])


def scene_frames(character, frames, device):
    """``(points per frame, faces)`` of every mesh of ``character``'s first clip."""
    from warpskin.scene import Evaluator

    scene = character.scene(fps=24.0)
    model = scene.finalize(device)
    state = model.state()
    evaluator = Evaluator(model)
    out = {}
    for time in scene.timeline:
        evaluator.step(state, time)
        if time.frame in frames:
            out[time.frame] = np.concatenate([o.points.numpy() for o in state.objects])
    offsets = np.cumsum([0] + [o.mesh.vertex_count for o in scene.objects])
    faces = np.concatenate([o.mesh.faces + offsets[k] for k, o in enumerate(scene.objects)])
    return [out[f] for f in frames], faces


def skinned_rows(character):
    """Per mesh ``(weights on the ponytail joints (V,), bind points)``."""
    names = set(PONYTAIL)
    joints = [j for j, n in enumerate(character.skeleton.names) if n in names]
    for binding in character.meshes:
        w = binding.weights
        on = np.isin(w.joint_indices, joints)
        yield (w.joint_weights * on).sum(axis=1), binding.mesh.points


def ponytail_colors(character) -> np.ndarray:
    """Linear RGB per vertex: the ponytail (weights on B_PTail*) red, the rest grey."""
    weight = np.concatenate([w for w, _ in skinned_rows(character)])[:, None]
    return (1 - weight) * np.array([0.6, 0.6, 0.6]) + weight * np.array([0.8, 0.1, 0.08])


def near_joint(character, joint: str, radius: float) -> np.ndarray:
    """Indices of the vertices within ``radius`` of ``joint``'s bind position."""
    centre = character.skeleton.bind_world[character.skeleton.index(joint)][:3, 3]
    points = np.concatenate([p for _, p in skinned_rows(character)])
    return np.flatnonzero(np.linalg.norm(points - centre, axis=1) < radius)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--human", default=str(HUMAN))
    parser.add_argument("--out-dir", default="docs/img")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from warpskin.atomic import atomic_write_path
    from warpskin.dynamics import simulate_animation
    from warpskin.importers import load_character
    from warpskin.preview import contact_sheet, frame_camera, framing_points, render_frames

    character = load_character(args.human)
    springs = ponytail_springs()
    clip = character.clip()
    timeline = clip.timeline(24.0)
    skeleton = character.skeleton
    animation, worlds = simulate_animation(skeleton, clip.animation, springs, timeline,
                                           substeps=2, settle=1.0, device=args.device,
                                           record_world=True)
    tail = skeleton.index(PONYTAIL[-1])
    kinematic = np.array([skeleton.world_transforms(clip.animation.sample_local(t.seconds))[tail]
                          for t in timeline])
    tip = np.append(TIP, 1.0)
    with_springs = (worlds[:, tail] @ tip)[:, :3]
    without = (kinematic @ tip)[:, :3]
    seconds = np.arange(timeline.frame_count) / timeline.fps

    out_dir = Path(args.out_dir)
    fig, (side, gap) = plt.subplots(1, 2, figsize=(10, 4.2))
    side.plot(without[:, 2], without[:, 1], color="0.55", label="clip only (kinematic)")
    side.plot(with_springs[:, 2], with_springs[:, 1], color="C3", label="spring chain")
    side.set_xlabel("z (m, + is the front)")
    side.set_ylabel("y (m, up)")
    side.set_title("ponytail tip, seen from the side")
    side.set_aspect("equal", adjustable="datalim")
    side.legend(loc="best", fontsize=8)
    gap.plot(seconds, 100 * np.linalg.norm(with_springs - without, axis=1), color="C3")
    gap.set_xlabel("clip time (s)")
    gap.set_ylabel("tip distance to the kinematic tip (cm)")
    gap.set_title("lag and swing of the simulated tip")
    fig.tight_layout()
    with atomic_write_path(out_dir / "dynamics_ponytail_tip.png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)

    gaps = np.linalg.norm(with_springs - without, axis=1)
    frames = sorted({0, *np.argsort(gaps)[::-1][::7][:4].tolist(), timeline.frame_count - 1})
    still, faces = scene_frames(character, frames, args.device)
    swinging, _ = scene_frames(dataclasses.replace(character, clips=[dataclasses.replace(
        clip, animation=animation, frame_rate=24.0)]), frames, args.device)
    colors = ponytail_colors(character)
    head = near_joint(character, "B_Neck", 0.25)
    size = (240, 260)
    images = []
    for k in range(len(frames)):  # each frame's own camera on the head, shared by both rows
        bounds, hull = framing_points([still[k][head], swinging[k][head]])
        camera = frame_camera(bounds, "Y", aspect=size[0] / size[1], points=hull,
                              azimuth=150.0, elevation=10.0)
        images += render_frames([still[k], swinging[k]], faces, colors=colors, size=size,
                                camera=camera, supersample=2, device=args.device)
    images = images[0::2] + images[1::2]
    labels = [f"clip, frame {f}" for f in frames] + [f"springs, frame {f}" for f in frames]
    sheet = contact_sheet(images, labels, columns=len(frames))
    from PIL import Image

    with atomic_write_path(out_dir / "dynamics_ponytail_sheet.png") as tmp:
        Image.fromarray(sheet).save(tmp, format="PNG")
    print(f"tip: max distance to the kinematic tip "
          f"{100 * np.linalg.norm(with_springs - without, axis=1).max():.1f} cm; "
          f"wrote {out_dir}/dynamics_ponytail_tip.png, dynamics_ponytail_sheet.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
