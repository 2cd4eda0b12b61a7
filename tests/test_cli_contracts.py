"""Command-line contracts across the newer paths: one JSON object with --json, options refused
where they cannot apply, spring bones simulated over a whole --then sequence, .gltf buffers
named by a URI and committed before their .gltf."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from conftest import shared_file
from spring_files import write_spring_file

import warpskin
from warpskin.cli import main


def _one_json_object(out: str) -> dict:
    text = out.strip()
    assert text.count("\n") == 0, f"more than one line on stdout: {out!r}"
    return json.loads(text)


def test_json_is_one_object_for_gltf_and_motion_only_bakes(tmp_path, capsys):
    skin = shared_file("rigged", "simple_skin.gltf")
    assert main(["bake", str(skin), "-o", str(tmp_path / "a.glb"), "--frames", "3",
                 "--json"]) == 0
    summary = _one_json_object(capsys.readouterr().out)
    assert summary["format"] == "gltf" and summary["frames"] == 3
    assert summary["path"] == str(tmp_path / "a.glb") and summary["bytes"] > 0
    walk = shared_file("rigged", "cmu_01_01.bvh")
    for out in ("w.usda", "w.glb"):
        assert main(["bake", str(walk), "-o", str(tmp_path / out), "--frames", "3",
                     "--json"]) == 0
        summary = _one_json_object(capsys.readouterr().out)
        assert summary["frames"] == 3 and summary["path"] == str(tmp_path / out)


def _two_clip_spring_file(tmp_path: Path) -> Path:
    path = write_spring_file(tmp_path / "springs.gltf", frames=61, fps=60.0, mesh=True)
    doc = json.loads(path.read_text())
    second = dict(doc["animations"][0], name="sway2")
    doc["animations"].append(second)
    path.write_text(json.dumps(doc))
    return path


def test_springs_simulate_the_whole_then_sequence_and_json_stays_one_object(tmp_path, capsys):
    path = _two_clip_spring_file(tmp_path)
    out = tmp_path / "seq.usda"
    assert main(["bake", str(path), "-o", str(out), "--then", "sway2", "--crossfade", "0.1",
                 "--format", "skel", "--json", "--no-progress"]) == 0
    captured = capsys.readouterr()
    _one_json_object(captured.out)
    assert "springs:" in captured.err  # the springs line goes to stderr with --json
    played = warpskin.load_character(out)
    hair = played.skeleton.index("hair2")
    clip = played.clips[0]
    rotations = np.array([clip.animation.sample_trs(f / 60.0)[1][hair]
                          for f in range(int(round(clip.duration * 60)) + 1)])
    moves = np.abs(np.diff(rotations, axis=0)).max(axis=1)
    half = len(moves) // 2
    # the hair keeps swinging in the second clip (it froze at rest there before)
    assert moves[:half].max() > 1e-3 and moves[half + 10:].max() > 1e-3


def test_options_that_cannot_apply_are_refused_in_one_line(tmp_path, capsys):
    skin = shared_file("rigged", "simple_skin.gltf")
    walk = shared_file("rigged", "cmu_01_01.bvh")
    cases = [
        (["bake", str(skin), "-o", str(tmp_path / "a.usda"), "--substeps", "4"],
         "has no spring bones"),
        (["bake", str(walk), "-o", str(tmp_path / "b.usda"), "--method", "dqs"],
         "--method applies to skinned meshes"),
        (["bake", str(walk), "-o", str(tmp_path / "c.usda"), "--memory-budget", "1M"],
         "--memory-budget applies to bakes of meshes"),
        (["bake", "crowd", "-o", str(tmp_path / "d.usdc"), "--frames", "2",
          "--memory-budget", "1k"], "a crowd bake is not chunked"),
        (["bake", str(skin), "-o", str(tmp_path / "e.glb"), "--flatten"],
         "--flatten applies to USD output only"),
    ]
    for args, message in cases:
        assert main([*args, "--no-progress"]) == 2, args
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (args, err)
    assert list(tmp_path.iterdir()) == []


def test_retarget_takes_allow_outside_uris(tmp_path, capsys):
    human = shared_file("rigged", "bcn_human.glb")
    walk = shared_file("rigged", "cmu_01_01.bvh")
    assert main(["retarget", str(walk), "--onto", str(human), "-o", str(tmp_path / "r.usdc"),
                 "--frames", "2", "--allow-outside-uris", "--no-progress"]) == 0


def test_gltf_buffer_uri_is_percent_encoded_and_reads_back(tmp_path, capsys):
    skin = shared_file("rigged", "simple_skin.gltf")
    out = tmp_path / "my model#1.gltf"
    assert main(["bake", str(skin), "-o", str(out), "--frames", "2", "--no-progress"]) == 0
    doc = json.loads(out.read_text())
    assert doc["buffers"][0]["uri"] == "my%20model%231.bin"
    assert warpskin.load_character(out).vertex_count == 10


def test_a_failed_bin_commit_leaves_the_old_gltf(tmp_path, monkeypatch, capsys):
    skin = shared_file("rigged", "simple_skin.gltf")
    out = tmp_path / "kept.gltf"
    assert main(["bake", str(skin), "-o", str(out), "--frames", "2", "--no-progress"]) == 0
    before = out.read_bytes(), out.with_suffix(".bin").read_bytes()
    real = os.replace

    def failing(src, dst, *a, **k):
        if str(dst).endswith(".bin"):
            raise OSError(28, "No space left on device")
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", failing)
    assert main(["bake", str(skin), "-o", str(out), "--frames", "5", "--no-progress"]) == 2
    assert (out.read_bytes(), out.with_suffix(".bin").read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.bin", "kept.gltf"]


def test_the_viewer_takes_vrm_files(tmp_path):
    from warpskin.viewer.asset import prepare_asset

    skin = shared_file("rigged", "simple_skin.gltf")
    glb = tmp_path / "a.glb"
    assert main(["bake", str(skin), "-o", str(glb), "--frames", "2", "--no-progress"]) == 0
    vrm = glb.with_suffix(".vrm")
    glb.rename(vrm)
    asset = prepare_asset(vrm, tmp_path)
    assert asset.files["model.glb"] == vrm
