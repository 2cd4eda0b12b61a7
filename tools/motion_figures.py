"""Figures of docs/MOTION.md: CMU 01_01 retargeted onto the shared human, the round trip, and a
walk → run crossfade of the lab's pig.

Prints a JSON object with the measures (and writes it with ``--json``):

* per mapped bone, the angle between the source's and the target's world bone directions
  (mean and 95th percentile over the frames, degrees);
* foot sliding during contacts over leg length (ankles; contacts:
  :func:`warpskin.motion.detect_contacts`, the detector foot locking uses: within 0.1 leg
  length of the ankle's lowest point, slower than 0.5 leg lengths per second, runs of 3
  frames or more), source vs target on the source's contact frames, and the target on its own;
* the A → B → A round trip (B: renamed, legs ×1.3, arms ×0.8, arms lowered 40°): largest
  local rotation error (radians) and root path error over A's height;
* the crossfade's largest per-frame joint displacement inside the blend vs inside each clip.

Contact sheets (``--images``): ``motion_cmu_human.png`` (the human, with the CMU skeleton as
sticks at the human's scale beside it; the view follows the hips) and ``motion_pig_crossfade.png``.

    python tools/motion_figures.py --json /tmp/motion.json --images docs/img
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT / "tests"))

from motion_data import load_quietly, rigged, write_json  # noqa: E402


def stick_mesh(starts: np.ndarray, ends: np.ndarray, radius: float):
    """Boxes along segments ``(B, 3)`` → ``(B · 8, 3)`` points and ``(B · 12, 3)`` faces."""
    axis = ends - starts
    length = np.linalg.norm(axis, axis=1, keepdims=True)
    axis = axis / np.where(length > 0, length, 1)
    helper = np.where(np.abs(axis[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(axis, u)
    corners = []
    for end in (starts, ends):
        for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            corners.append(end + radius * (a * u + b * v))
    points = np.stack(corners, axis=1).reshape(-1, 3)
    quads = [(0, 1, 2, 3), (4, 7, 6, 5), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 4, 0)]
    tris = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    faces = (np.arange(len(starts))[:, None, None] * 8 + tris[None]).reshape(-1, 3)
    return points, faces


def skinned_points(character, clip_name: str, fps: float, frames: list[int]):
    from warpskin.scene import Evaluator

    scene = character.scene(clip_name, fps=fps)
    model = scene.finalize("cpu")
    state = model.state()
    evaluator = Evaluator(model)
    timeline = list(scene.timeline)
    out = []
    for f in frames:
        evaluator.step(state, timeline[f])
        out.append([b.points.numpy().astype(np.float64) for b in state.objects])
    faces = [obj.mesh.faces for obj in scene.objects]
    return out, faces


def merge(parts: list[np.ndarray], faces: list[np.ndarray]):
    offsets = np.cumsum([0] + [len(p) for p in parts[:-1]])
    return np.concatenate(parts), np.concatenate([f + o for f, o in zip(faces, offsets,
                                                                         strict=True)])


def cmu_on_human(images: Path | None) -> dict:
    from warpskin.importers import load_character
    from warpskin.motion import (
        Retargeter,
        character_with_clip,
        detect_contacts,
        foot_sliding,
        retarget,
        sample_clip,
    )
    from warpskin.motion.measures import bone_direction_angles
    from warpskin.motion.sampling import world_poses
    from warpskin.motion.variants import variant
    from warpskin.transforms import quat_from_axis_angle

    cmu = load_character(rigged("cmu_01_01.bvh"))
    human = load_quietly(rigged("bcn_human.glb"))
    r = Retargeter(cmu, human)
    clip = r.clip()
    source = sample_clip(cmu.clips[0])
    target = r.target_samples(source)
    names, angles = bone_direction_angles(r, source, target)
    bones = {n: {"mean_deg": float(np.degrees(a.mean())),
                 "p95_deg": float(np.degrees(np.percentile(a, 95)))}
             for n, a in zip(names, angles.T, strict=True)}
    _, ps = world_poses(cmu.skeleton, source.rotations, source.translations)
    _, pt = world_poses(human.skeleton, target.rotations, target.translations)
    fps = cmu.clips[0].frame_rate
    cs = cmu.skeleton
    rest_s = cs.world_transforms(cs.rest_local)[:, :3, 3]
    # the one contact detector (foot locking's): ankles low and slow, in leg lengths
    src = detect_contacts(cs, ps, fps, feet=["LeftFoot", "RightFoot"], up_axis=cmu.up_axis)
    own = detect_contacts(human.skeleton, pt, fps, feet=["B_Ankle_Left", "B_Ankle_Right"],
                          up_axis=human.up_axis)
    on_src = dataclasses.replace(own, contact=src.contact)  # the human on CMU's contact frames
    slid = {"source": foot_sliding(src), "target": foot_sliding(on_src),
            "own": foot_sliding(own)}
    seconds, own_seconds = src.contact.sum(axis=0) / fps, own.contact.sum(axis=0) / fps
    feet = {}
    for k, side in enumerate(("left", "right")):
        feet[side] = {
            "contact_frames": int(src.contact[:, k].sum()),
            "source_sliding_over_leg": float(slid["source"][k]),
            "target_sliding_over_leg": float(slid["target"][k]),
            "source_leg_per_s": float(slid["source"][k] / seconds[k]),
            "target_leg_per_s": float(slid["target"][k] / seconds[k]),
            "target_own_contact_frames": int(own.contact[:, k].sum()),
            "target_own_sliding_over_leg": float(slid["own"][k]),
            "target_own_leg_per_s": float(slid["own"][k] / own_seconds[k]),
        }
    # round trip A -> B -> A
    legs = ("LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot")
    arms = ("LeftArm", "LeftForeArm", "RightArm", "RightForeArm")
    down = np.radians(40.0)
    b = variant(cmu, rename=lambda n: f"rig_{n}", name="B",
                bone_scale={**{j: 1.3 for j in legs}, **{j: 0.8 for j in arms}},
                rest_rotation={"LeftArm": quat_from_axis_angle((0, 0, 1), -down),
                               "RightArm": quat_from_axis_angle((0, 0, 1), down)})
    to_b = {f"rig_{n}": n for n in cs.names}
    clip_b = retarget(cmu, b, mapping=to_b)
    back = retarget(character_with_clip(b, clip_b), cmu, mapping={v: k for k, v in to_b.items()})
    recovered = sample_clip(back, source.times)
    dot = np.abs(np.einsum("fjk,fjk->fj", source.rotations, recovered.rotations))
    height = float(np.ptp(rest_s[:, 1]))
    trip = {"max_rotation_error_rad": float((2 * np.arccos(np.minimum(dot, 1.0))).max()),
            "max_root_error_over_height": float(
                np.abs(recovered.translations[:, 0] - source.translations[:, 0]).max() / height)}
    if images is not None:
        render_cmu_sheet(images / "motion_cmu_human.png", human, clip, r, cmu, source, ps, pt)
    return {"root_scale": r.root_scale, "mapped": len(r.mapping.mapped),
            "frames": source.frame_count, "bones": bones, "feet": feet, "round_trip": trip}


def render_cmu_sheet(path, human, clip, retargeter, cmu, source, ps, pt):
    from warpskin.motion import character_with_clip
    from warpskin.preview import contact_sheet, render_frames

    frames = [0, 250, 500, 800, 1100, 1400, 1700, 2000, 2400]
    played = character_with_clip(human, clip)
    points, faces = skinned_points(played, clip.name, clip.frame_rate, frames)
    cs = cmu.skeleton
    bones = [(int(p), j) for j, p in enumerate(cs.parents) if p >= 0]
    scale = retargeter.root_scale
    hips = human.skeleton.index(retargeter.hips[0])
    meshes = []
    for k, f in enumerate(frames):
        centre = pt[f, hips] * np.array([1.0, 0.0, 1.0])
        body, body_faces = merge(points[k], faces)
        src = ps[f] * scale - ps[f, 0] * scale * np.array([1.0, 0.0, 1.0])
        a = np.array([src[p] for p, _ in bones])
        b = np.array([src[j] for _, j in bones])
        keep = np.linalg.norm(b - a, axis=1) > 1e-6
        sticks, stick_faces = stick_mesh(a[keep], b[keep], 0.015)
        sticks = sticks + np.array([-0.9, pt[f, hips, 1] - src[0, 1], 0.0])  # hips level
        mesh_points, mesh_faces = merge([body - centre, sticks], [body_faces, stick_faces])
        meshes.append(mesh_points)
    images = render_frames(meshes, mesh_faces, size=(320, 320), supersample=2, device="cpu")
    labels = [f"frame {f} ({f / 120:.1f} s)" for f in frames]
    save_png(contact_sheet(images, labels, columns=3), path)


def save_png(image: np.ndarray, path: Path) -> None:
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).save(path)


def pig_crossfade(images: Path | None) -> dict:
    from motion_clips import pig_character, world_positions

    from warpskin.motion import crossfade

    character = pig_character()
    walk, run = character.clips
    start, duration = 1.4, 0.3
    blend = crossfade(walk, run, start, duration)
    skel = character.skeleton
    fps = 30.0

    def largest(clip, t0, t1):
        times = np.arange(round(t0 * fps), round(t1 * fps) + 1) / fps
        p = world_positions(skel, clip, times)
        return float(np.linalg.norm(np.diff(p, axis=0), axis=2).max())

    figures = {"start_s": start, "duration_s": duration,
               "blend_largest_step_m": largest(blend, start - 1 / fps, start + duration + 1 / fps),
               "walk_largest_step_m": largest(walk, 0, walk.duration),
               "run_largest_step_m": largest(run, 0, run.duration)}
    if images is not None:
        from warpskin.motion import character_with_clip
        from warpskin.preview import contact_sheet, render_frames
        from warpskin.transforms import axis_angle_matrix, transform_points

        played = character_with_clip(character, blend)
        frames = [30, 36, 40, 42, 44, 46, 48, 52, 60]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            points, faces = skinned_points(played, blend.name, fps, frames)
        upright = np.eye(4)
        upright[:3, :3] = axis_angle_matrix((0, 0, 1), np.pi)
        frames_points = [transform_points(upright, p[0]) for p in points]
        images_ = render_frames(frames_points, faces[0], size=(320, 240), supersample=2,
                                device="cpu")
        labels = [f"{f / fps:.2f} s" + (" blend" if start <= f / fps <= start + duration
                                        else "") for f in frames]
        save_png(contact_sheet(images_, labels, columns=3), images / "motion_pig_crossfade.png")
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="write the figures here")
    parser.add_argument("--images", help="folder for the contact sheets")
    args = parser.parse_args()
    images = Path(args.images) if args.images else None
    figures = {"cmu_on_human": cmu_on_human(images), "pig_crossfade": pig_crossfade(images)}
    print(json.dumps(figures, indent=1))
    if args.json:
        write_json(args.json, figures)


if __name__ == "__main__":
    main()
