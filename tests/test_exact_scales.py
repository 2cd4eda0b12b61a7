"""Scales are never rounded for the points; the rig says what its half3 scales cost.

The Panda3D panda's root holds an animated scale channel whose value is the constant 0.687415
with float32 jitter in the last bit, and a child joint may carry an animated non-uniform
scale. The rig built here has both: the point cache must reproduce glTF's own skinning
(computed in float64 by ``gltf_builder.reference_skinned_points``) to 1e-6 of the diagonal;
the UsdSkel rig folds the jittered constant exactly and stores the animated non-uniform scale
as ``half3``, and the bake measures and reports what that moves the rig's points by.
"""

from __future__ import annotations

import json

import numpy as np
from gltf_builder import GltfBuilder, chain_strip, reference_skinned_points, strip_mesh
from pxr import Usd, UsdGeom, UsdSkel
from usd_checks import usd_skinned_points

import warpskin
from warpskin.cli import main
from warpskin.usd import bake_scene, baked_points

ROOT_SCALE = np.float32(0.687415)
FPS = 8.0
FRAMES = 9  # 0 .. 1 s
STRIP, STRIP_FACES = strip_mesh(9)


def _quat_x(angle: float) -> list[float]:
    return [np.sin(angle / 2), 0.0, 0.0, np.cos(angle / 2)]


def panda_like_rig(path, *, child_scale: bool = True):
    """root (jittered constant scale 0.687415) → mid (rotating; animated non-uniform scale) →
    tip, a strip mesh bound to the three; 1 s of animation keyed at 9 times."""
    b = GltfBuilder()
    (root, mid, tip), mesh, bind = chain_strip(b, STRIP, STRIP_FACES)
    b.node("strip", mesh=mesh, skin=b.skin([root, mid, tip], bind))
    times = np.linspace(0.0, 1.0, FRAMES)
    ulp = np.spacing(ROOT_SCALE)
    jitter = ROOT_SCALE + ulp * np.array([0, 1, -1, 0, 1, 0, -1, 1, 0], np.float32)
    channels = [
        (root, "scale", times, np.repeat(jitter.astype(np.float64)[:, None], 3, axis=1), "LINEAR"),
        (mid, "rotation", times, [_quat_x(0.8 * t) for t in times], "LINEAR"),
    ]
    if child_scale:  # 1.3 · 0.8 · 1.1 at 0.5 s: no value float16 holds exactly
        channels.append((mid, "scale", [0.0, 0.5, 1.0],
                         [[1.0, 1.0, 1.0], [1.3, 0.8, 1.1], [1.0, 1.0, 1.0]], "LINEAR"))
    b.animation(channels, name="walk")
    return b.write(path)


def _reference(path) -> np.ndarray:
    return np.stack([next(iter(reference_skinned_points(path, f / FPS).values()))
                     for f in range(FRAMES)])


def _bake(path, out, fmt="both"):
    scene = warpskin.load_character(path).scene(fps=FPS, frames=FRAMES)
    result = bake_scene(scene, out, device="cpu", format=fmt)
    stage = Usd.Stage.Open(str(out))
    roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    return result, stage, str(roots[0].GetPath())


def test_points_reproduce_the_source_and_the_rig_reports_its_half3_deviation(tmp_path):
    path = panda_like_rig(tmp_path / "panda_like.glb")
    reference = _reference(path)
    size = float(np.ptp(reference.reshape(-1, 3), axis=0).max())
    result, stage, root = _bake(path, tmp_path / "panda.usda")
    baked = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh) and p.GetName() == "baked"]
    ours = baked_points(tmp_path / "panda.usda", str(baked[0].GetPath())).astype(np.float64)
    # the point cache: glTF's own skinning to 1e-6 of the diagonal at every frame
    assert np.abs(ours - reference).max() <= 1e-6 * size
    # the rig: the jittered root is folded (one half3 value at every frame, no jitter) ...
    anim = UsdSkel.Animation(stage.GetPrimAtPath(f"{root}/animation"))
    joints = [str(j).rsplit("/", 1)[-1] for j in anim.GetJointsAttr().Get()]
    root_scales = {tuple(anim.GetScalesAttr().Get(f)[joints.index("root")])
                   for f in range(FRAMES)}
    assert root_scales == {(float(np.float16(ROOT_SCALE)),) * 3}
    # ... while mid's animated non-uniform scale is rounded: USD plays points off the cache
    theirs = usd_skinned_points(tmp_path / "panda.usda", root, FRAMES)
    error = np.linalg.norm(theirs - reference, axis=2).max()
    assert error > 1e-5 * size
    assert abs(result.rig_scale_deviation - error) <= 1e-6 * size
    (note,) = result.notes
    assert "half3" in note and "--format both" in note
    assert f"{result.rig_scale_deviation:.3g}" in note


def test_a_jittered_constant_root_scale_alone_plays_exactly_in_the_rig(tmp_path):
    path = panda_like_rig(tmp_path / "root_only.glb", child_scale=False)
    reference = _reference(path)
    size = float(np.ptp(reference.reshape(-1, 3), axis=0).max())
    result, _, root = _bake(path, tmp_path / "root_only.usdc", fmt="skel")
    theirs = usd_skinned_points(tmp_path / "root_only.usdc", root, FRAMES)
    assert np.abs(theirs - reference).max() <= 1e-6 * size
    assert result.notes == [] and result.rig_scale_deviation <= 1e-6 * size


def test_cli_prints_the_rig_deviation_and_json_carries_it(tmp_path, capsys):
    path = panda_like_rig(tmp_path / "panda_like.glb")
    out = tmp_path / "panda.usdc"
    args = [str(path), "-o", str(out), "--fps", str(FPS), "--frames", str(FRAMES),
            "--format", "skel", "--no-progress"]
    assert main(["bake", *args]) == 0
    printed = capsys.readouterr().out
    assert "note:" in printed and "--format both" in printed
    assert main(["bake", *args, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["rig_scale_deviation"] > 0 and summary["path"] == str(out)
    assert any("--format both" in note for note in summary["notes"])
