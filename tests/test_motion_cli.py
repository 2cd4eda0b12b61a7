"""``warpskin retarget`` and ``warpskin bake --then``: the CLI contract; crowds with per-instance
layered clips."""

from __future__ import annotations

import json

import numpy as np
import pytest
from gltf_builder import GltfBuilder
from motion_clips import pig_walk_run, world_positions
from pxr import Usd, UsdSkel
from test_cli_rig import assert_one_line_error, run
from test_gltf import chain_rig, quat_z, rigged

from warpskin.crowd import Crowd, CrowdClip, CrowdInstance, CrowdRig
from warpskin.importers import load_character
from warpskin.mesh import Mesh
from warpskin.motion import crossfade
from warpskin.scenes import data_path
from warpskin.timeline import Timeline


def skel_animation(path):
    stage = Usd.Stage.Open(str(path))
    anims = [UsdSkel.Animation(p) for p in stage.Traverse() if p.IsA(UsdSkel.Animation)]
    assert len(anims) == 1
    return stage, anims[0]


def test_retarget_cmu_onto_the_human_json(capsys, tmp_path):
    out = tmp_path / "walk.usda"
    code, stdout, err = run(capsys, "retarget", str(rigged("cmu_01_01.bvh")), "--onto",
                            str(rigged("bcn_human.glb")), "-o", str(out), "--fps", "30",
                            "--frames", "12", "--json", "--no-progress")
    assert code == 0, err
    report = json.loads(stdout)  # stdout is one JSON object, nothing else
    assert {"mapped", "unmapped_target", "unmapped_source", "root_scale"} <= set(report)
    assert report["mapped"]["B_Hip_Left"] == "LeftUpLeg"
    assert report["mapped"]["B_Neck"] == "Head"
    assert report["unmapped_source"]["LThumb"] == "no naming rule matches"
    assert 0.05 < report["root_scale"] < 0.08  # about 1 m of human hips over 16 CMU units
    assert report["frames"] == 12
    stage, anim = skel_animation(out)
    assert stage.GetEndTimeCode() == 11
    assert len(anim.GetRotationsAttr().GetTimeSamples()) == 12


def test_bare_skeleton_targets_and_results_chain(capsys, tmp_path):
    bvh, human = str(rigged("cmu_01_01.bvh")), str(rigged("bcn_human.glb"))
    first = tmp_path / "on_cmu.usda"
    code, _, err = run(capsys, "retarget", human, "--onto", bvh, "-o", str(first),
                       "--format", "skel", "--frames", "10")
    assert code == 0, err
    code, _, err = run(capsys, "retarget", human, "--onto", bvh, "-o", str(tmp_path / "x.usda"),
                       "--format", "points")
    assert_one_line_error(code, err, "has no mesh", "--format skel")
    # the skeleton-only USD written above is a source again
    back = load_character(first)
    assert back.joint_count == 31 and back.clips
    second = tmp_path / "again.usdc"
    code, stdout, err = run(capsys, "retarget", str(first), "--onto", human, "-o", str(second),
                            "--json", "--no-progress")
    assert code == 0, err
    assert json.loads(stdout)["mapped"]["B_Knee_Right"] == "RightLeg"
    assert second.exists()


def test_retarget_errors_are_one_line(capsys, tmp_path):
    bvh, human = str(rigged("cmu_01_01.bvh")), str(rigged("bcn_human.glb"))
    bad = tmp_path / "map.toml"
    bad.write_text('[joints]\nB_Neck = "Skull"\n')
    code, _, err = run(capsys, "retarget", bvh, "--onto", human, "-o", str(tmp_path / "o.usda"),
                       "--map", str(bad))
    assert_one_line_error(code, err, "map.toml", "'Skull'", "not in the source")
    code, _, err = run(capsys, "retarget", bvh, "--onto", str(tmp_path / "none.glb"), "-o",
                       str(tmp_path / "o.usda"))
    assert_one_line_error(code, err, "none.glb", "no such file")
    code, _, err = run(capsys, "retarget", bvh, "--onto", human, "-o", str(tmp_path / "o.txt"))
    assert code == 2 and "Traceback" not in err
    code, _, err = run(capsys, "retarget", bvh, "--onto", human, "-o", str(tmp_path / "o.usda"),
                       "--clip", "dance")
    assert_one_line_error(code, err, "no clip named 'dance'")


def walk_run_glb(path):
    """The test strip rig with a 'walk' (root moves 1 m/s, 2 s) and a 'run' (3 m/s, 1 s)."""
    b = GltfBuilder()
    root, mid, _ = chain_rig(b)
    tw, tr = np.linspace(0, 2, 21), np.linspace(0, 1, 11)
    b.animation([(root, "translation", tw, np.c_[tw, 0 * tw, 0 * tw], "LINEAR"),
                 (mid, "rotation", tw, [quat_z(0.3 * np.sin(3 * t)) for t in tw], "LINEAR")],
                "walk")
    b.animation([(root, "translation", tr, np.c_[3 * tr, 0 * tr, 0 * tr], "LINEAR"),
                 (mid, "rotation", tr, [quat_z(0.6 * np.sin(6 * t)) for t in tr], "LINEAR")],
                "run")
    return b.write(path)


def test_bake_then_crossfade(capsys, tmp_path):
    rig = walk_run_glb(tmp_path / "two.glb")
    out = tmp_path / "walk_run.usda"
    code, stdout, err = run(capsys, "bake", str(rig), "--clip", "walk", "--then", "run",
                            "--crossfade", "0.3", "-o", str(out), "--fps", "10",
                            "--no-progress")
    assert code == 0, err
    assert "28 frames at 10 fps" in stdout  # 2 + 1 − 0.3 s = 2.7 s: 27 + 1
    stage, anim = skel_animation(out)
    times = anim.GetTranslationsAttr().GetTimeSamples()
    root = np.array([np.array(anim.GetTranslationsAttr().Get(t))[0] for t in times])
    steps = np.diff(root[:, 0])
    assert steps.min() > 0.09 and steps.max() < 0.31  # never back to run's start; 1 → 3 m/s
    assert root[-1, 0] == pytest.approx(root[17, 0] + 3 * 1.0, abs=0.31)
    code, _, err = run(capsys, "bake", str(rig), "--crossfade", "0.3", "-o", str(out))
    assert_one_line_error(code, err, "--crossfade applies with --then")
    code, _, err = run(capsys, "bake", str(rig), "--then", "sprint", "-o", str(out))
    assert_one_line_error(code, err, "no clip named 'sprint'")
    code, _, err = run(capsys, "bake", "offset_sphere", "--then", "run", "-o", str(out))
    assert_one_line_error(code, err, "--then applies to rig files")


def test_crowd_instances_play_their_own_layered_clips(tmp_path):
    skeleton, walk, run_clip = pig_walk_run()
    blends = [crossfade(walk, run_clip, start, 0.3) for start in (0.6, 1.2)]
    pig = CrowdRig("pig", skeleton, [Mesh.load(data_path("pig.off"))],
                   clips=[CrowdClip("walk", walk.animation, walk.duration)])
    instances = [CrowdInstance("pig", blends[0]), CrowdInstance("pig", blends[1]),
                 CrowdInstance("pig", blends[0], offset=0.1)]
    crowd = Crowd("herd", [pig], instances)
    assert [i.clip for i in crowd.instances] == ["walk_to_run", "walk_to_run_2", "walk_to_run"]
    model = crowd.finalize("cpu")
    for seconds in (0.5, 1.0, 1.4):
        model.pose(seconds)
        world = model.joint_world.numpy()
        for k, inst in enumerate(crowd.instances):
            clip = blends[0] if inst.clip == "walk_to_run" else blends[1]
            ref = world_positions(skeleton, clip, [inst.offset + seconds])[0]
            np.testing.assert_allclose(world[model.joint_slice(k), :3, 3], ref, atol=2e-5)
    # and the crowd writer gives every instance its own clip's animation
    from warpskin.usd import bake_scene
    from warpskin.usd.validate import validate_file

    crowd.timeline = Timeline(3, 10.0)
    path = tmp_path / "herd.usda"
    bake_scene(crowd, path, device="cpu", format="skel")
    assert [str(i) for i in validate_file(path) if i.severity == "error"] == []
