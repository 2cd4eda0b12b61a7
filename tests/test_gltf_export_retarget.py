"""``warpskin retarget … -o OUT.glb|.gltf``: the retargeted clip through the glTF exporter.

The CMU walk (BVH) retargeted onto the shared human: the validator accepts the glTF, and
warpskin's importer reads it back and bakes what the USD output of the same command holds (its
point cache) to 1e-6 of the diagonal; onto a bare skeleton (the BVH itself) it is joint nodes
and the animation.
"""

from __future__ import annotations

import json

import numpy as np
from conftest import shared_file
from test_gltf_export_clients import assert_valid, warpskin_world, world_diagonal

from warpskin.cli import main
from warpskin.exporters.gltf import stage_to_gltf
from warpskin.importers import load_character
from warpskin.usd.read import (
    find_mesh_prims,
    make_xform_cache,
    open_stage,
    read_points,
    read_world_transform,
    stage_up_axis,
)

FRAMES = 30


def retarget(tmp_path, output: str, *options: str, onto: str = "bcn_human.glb") -> int:
    return main(["retarget", str(shared_file("rigged", "cmu_01_01.bvh")), "--onto",
                 str(shared_file("rigged", onto)), "-o", str(tmp_path / output), "--frames",
                 str(FRAMES), "--no-progress", *options])


def usd_world(path, frames: list[int]) -> tuple[dict[str, np.ndarray], float]:
    """``({object name: (frames, V, 3)}, fps)``: a point cache's world points in glTF's axes.

    A scene object's cache is ``/<scene>/<object>/mesh``.
    """
    stage = open_stage(path)
    conversion = stage_to_gltf(stage_up_axis(stage), stage.GetMetadata("metersPerUnit"))
    cache = make_xform_cache()
    out: dict[str, list] = {}
    for frame in frames:
        cache.SetTime(frame)
        for prim in find_mesh_prims(stage):
            m = conversion @ read_world_transform(cache, prim)
            out.setdefault(prim.GetParent().GetName(), []).append(
                read_points(prim, frame) @ m[:3, :3].T + m[:3, 3])
    return {k: np.stack(v) for k, v in out.items()}, float(stage.GetTimeCodesPerSecond())


def test_retarget_onto_the_human_writes_a_glb_that_bakes_like_the_usd_output(tmp_path, capsys):
    assert retarget(tmp_path, "walk.glb", "--json") == 0
    report = json.loads(capsys.readouterr().out)
    assert report["output"].endswith("walk.glb") and report["frames"] == FRAMES
    info = assert_valid(tmp_path / "walk.glb")["info"]
    assert info["hasSkins"] and info["animationCount"] == 1
    assert retarget(tmp_path, "walk.usdc", "--format", "points") == 0
    frames = [0, FRAMES // 3, FRAMES // 2, FRAMES - 1]
    expected, fps = usd_world(tmp_path / "walk.usdc", frames)
    character = load_character(tmp_path / "walk.glb")
    assert [c.name for c in character.clips] == ["cmu_01_01"]  # the animation: the clip's name
    scene = character.scene(fps=fps, frames=FRAMES)
    got = warpskin_world(scene, frames)
    want = np.concatenate([expected[obj.name] for obj in scene.objects], axis=1)
    size = world_diagonal(want)
    error = np.abs(got - want).max() / size
    assert error < 1e-6, f"the glTF re-imported differs from the USD bake by {error:.3g}"
    assert np.abs(want - want[:1]).max() > 1e-2 * size  # the walk moves


def test_retarget_onto_a_bare_skeleton_writes_joints_and_the_animation(tmp_path):
    assert retarget(tmp_path, "on_cmu.gltf", "--gltf-embed", onto="cmu_01_01.bvh") == 0
    report = assert_valid(tmp_path / "on_cmu.gltf")
    assert report["info"]["animationCount"] == 1 and not report["info"]["hasSkins"]
    assert not (tmp_path / "on_cmu.bin").exists()


def test_retarget_refuses_usd_options_for_gltf_and_dqs_without_morph(tmp_path, capsys):
    assert retarget(tmp_path, "x.glb", "--format", "skel") == 2
    assert "--format applies to USD output only" in capsys.readouterr().err
    assert retarget(tmp_path, "x.usda", "--gltf-morph") == 2
    assert "--gltf-morph applies to glTF" in capsys.readouterr().err
    assert retarget(tmp_path, "x.glb", "--method", "dqs") == 2
    errors = [x for x in capsys.readouterr().err.splitlines() if "error" in x]
    assert len(errors) == 1 and "dual-quaternion" in errors[0] and "--gltf-morph" in errors[0]
    assert not (tmp_path / "x.glb").exists()
