"""``warpskin info RIG`` and ``warpskin bake RIG``: the CLI contract for rig files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from gltf_builder import GltfBuilder
from pxr import Usd, UsdGeom, UsdSkel
from test_gltf import STRIP, STRIP_FACES, chain_rig, quat_z, rigged

from warpskin.cli import main
from warpskin.usd.bake import baked_points


def run(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_line_error(code: int, err: str, *needles: str) -> None:
    assert code == 2
    lines = [line for line in err.splitlines() if not line.startswith("warpskin: warning")]
    assert len(lines) == 1 and lines[0].startswith("warpskin: error: "), err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_info_json_has_the_rig_block(capsys):
    code, out, err = run(capsys, "info", str(rigged("bcn_human.glb")), "--json")
    assert code == 0, err
    info = json.loads(out)
    assert info["vertices"] == 3014
    assert set(info["rig"]) == {"joints", "max_influences", "clips", "blend_shapes"}
    assert info["rig"]["joints"] == 54 and info["rig"]["max_influences"] == 3
    (clip,) = info["rig"]["clips"]
    assert clip["name"] == "Epileptisch" and clip["duration"] == pytest.approx(3.3, abs=1e-6)
    code, out, _ = run(capsys, "info", str(rigged("simple_skin.gltf")))
    assert code == 0 and "2 joints, up to 2 influences, clips: animation0 (5.5 s)" in out


def test_info_of_motion_capture_and_of_a_plain_glb(capsys, tmp_path):
    code, out, err = run(capsys, "info", str(rigged("cmu_01_01.bvh")), "--json")
    assert code == 0, err
    assert json.loads(out)["rig"]["joints"] == 31
    plain = tmp_path / "plain.glb"
    b = GltfBuilder()
    b.node("m", mesh=b.mesh(STRIP, STRIP_FACES))
    b.write(plain)
    code, out, err = run(capsys, "info", str(plain), "--json")
    assert code == 0, err
    info = json.loads(out)
    assert "rig" not in info and info["vertices"] == 10


def test_bake_default_frames_fps_units_and_first_clip(capsys, tmp_path):
    out = tmp_path / "simple.usda"
    code, stdout, err = run(capsys, "bake", str(rigged("simple_skin.gltf")), "-o", str(out),
                            "--fps", "4", "--no-progress")
    assert code == 0, err
    assert "23 frames at 4 fps" in stdout  # round(5.5 · 4) + 1
    stage = Usd.Stage.Open(str(out))
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == 22
    assert stage.GetTimeCodesPerSecond() == 4
    assert UsdGeom.GetStageUpAxis(stage) == "Y" and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    skel = [p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)]
    assert len(skel) == 1  # default format of a purely skinned character: the rig


def test_bake_clip_frames_method_weights_and_meters(capsys, tmp_path):
    b = GltfBuilder()
    root, mid, tip = chain_rig(b)
    b.animation([(mid, "rotation", [0.0, 1.0], [quat_z(0), quat_z(1)], "LINEAR")], "wave")
    b.animation([(mid, "rotation", [0.0, 2.0], [quat_z(0), quat_z(-1)], "LINEAR")], "bow")
    rig = b.write(tmp_path / "two.glb")
    out = tmp_path / "bow.usdc"
    code, stdout, err = run(capsys, "bake", str(rig), "-o", str(out), "--clip", "bow",
                            "--fps", "2", "--format", "both", "--method", "dqs",
                            "--weights", "distance", "--meters-per-unit", "0.01",
                            "--no-progress")
    assert code == 0, err
    assert "5 frames at 2 fps" in stdout
    stage = Usd.Stage.Open(str(out))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 0.01
    root_path = f"/{stage.GetDefaultPrim().GetName()}/strip"
    binding = UsdSkel.BindingAPI(stage.GetPrimAtPath(f"{root_path}/mesh"))
    assert binding.GetSkinningMethodAttr().Get() == "dualQuaternion"
    points = baked_points(out, f"{root_path}/baked")
    assert points.shape == (5, 10, 3)
    assert np.abs(points[-1] - points[0]).max() > 0.3  # the bow clip (2 s) moved the strip
    code, stdout, err = run(capsys, "bake", str(rig), "-o", str(tmp_path / "w.usda"),
                            "--frames", "3", "--format", "points", "--no-progress")
    assert code == 0 and "3 frames at 24 fps" in stdout, err


def test_bake_motion_capture_skeleton_only_and_points_error(capsys, tmp_path):
    bvh = str(rigged("cmu_01_01.bvh"))
    out = tmp_path / "mocap.usda"
    code, stdout, err = run(capsys, "bake", bvh, "-o", str(out), "--frames", "4",
                            "--format", "skel", "--meters-per-unit", "0.0254")
    assert code == 0, err
    stage = Usd.Stage.Open(str(out))
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.0254)
    assert any(p.IsA(UsdSkel.Skeleton) for p in stage.Traverse())
    for fmt in ("points", "both"):
        code, _, err = run(capsys, "bake", bvh, "-o", str(tmp_path / "x.usda"), "--format", fmt)
        assert_one_line_error(code, err, "has no mesh", "--format skel")


def test_bake_rig_errors_are_one_line(capsys, tmp_path):
    simple = str(rigged("simple_skin.gltf"))
    code, _, err = run(capsys, "bake", simple, "-o", str(tmp_path / "x.usda"), "--clip", "run")
    assert_one_line_error(code, err, "no clip named 'run'", "clips: 'animation0'")
    broken = tmp_path / "broken.glb"
    broken.write_bytes(b"glTF\x02\x00\x00\x00\xff\x00\x00\x00")
    code, _, err = run(capsys, "bake", str(broken), "-o", str(tmp_path / "x.usda"))
    assert_one_line_error(code, err, "broken.glb", "truncated GLB")
    code, _, err = run(capsys, "info", str(broken))
    assert_one_line_error(code, err, "broken.glb", "truncated GLB")
    code, _, err = run(capsys, "bake", simple, "-o", str(tmp_path / "x.usda"), "--set", "a=1")
    assert_one_line_error(code, err, "--set applies to scene files")
    code, _, err = run(capsys, "bake", simple, "-o", str(tmp_path / "x.usda"),
                       "--meters-per-unit", "0")
    assert_one_line_error(code, err, "--meters-per-unit must be a finite number > 0")


def test_scene_bakes_are_unchanged_and_refuse_rig_options(capsys, tmp_path):
    out = tmp_path / "scene.usda"
    code, stdout, err = run(capsys, "bake", "global_rotation", "-o", str(out), "--frames", "2",
                            "--no-progress", "--meters-per-unit", "0.5")
    assert code == 0, err
    assert UsdGeom.GetStageMetersPerUnit(Usd.Stage.Open(str(out))) == 0.5
    code, _, err = run(capsys, "bake", "global_rotation", "-o", str(out), "--clip", "x")
    assert_one_line_error(code, err, "--clip applies to rig files")
