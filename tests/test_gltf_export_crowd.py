"""A crowd as one glTF: each rig's meshes once, a skin per instance, one animation.

References: the glTF spec's own skinning (``tests/gltf_builder.py``, float64, standard library)
and the clients of ``test_gltf_export_clients.py`` (Khronos validator, three.js under Node,
Blender's glTF importer where a Python with ``bpy`` is found) against warpskin's crowd points
(:meth:`CrowdModel.instance_points`).
"""

from __future__ import annotations

import numpy as np
import pytest
from blender_client import bpy_python_or_skip, run_blender_script
from conftest import shared_file
from gltf_builder import (
    reference_accessor,
    reference_document,
    reference_morph_points,
    reference_skinned_points,
)
from test_crowd import dqs_crowd, make_rigs, mixed_crowd
from test_gltf_export_clients import (
    assert_valid,
    three_positions,
    to_blender,
    warpskin_world,
    world_diagonal,
)

from warpskin.cli import main
from warpskin.exporters.gltf import GltfExportError, export_gltf, stage_to_gltf
from warpskin.exporters.gltf_crowd import export_crowd_gltf
from warpskin.importers import load_character
from warpskin.scenes import load_scene


@pytest.fixture(scope="module")
def rigs():
    return make_rigs()


def crowd_world(crowd, frames: list[int], device: str = "cpu") -> dict[str, np.ndarray]:
    """``{"<instance>_<part>": (frames, V, 3)}``: warpskin's crowd points in glTF's axes."""
    conversion = stage_to_gltf(crowd.up_axis, crowd.meters_per_unit)
    model = crowd.finalize(device)
    out: dict[str, list] = {}
    for f in frames:
        model.step(crowd.timeline.at(f))
        for k, inst in enumerate(crowd.instances):
            points = model.instance_points(k).astype(np.float64)
            start = 0
            for part in crowd.rigs[inst.rig].parts:
                rows = points[start:start + part.mesh.vertex_count]
                start += part.mesh.vertex_count
                placed = rows @ conversion[:3, :3].T + conversion[:3, 3]
                out.setdefault(f"{inst.name}_{part.name}", []).append(placed)
    return {name: np.stack(values) for name, values in out.items()}


def crowd_size(expected: dict[str, np.ndarray]) -> float:
    return world_diagonal(np.concatenate(list(expected.values()), axis=1))


def assert_three_plays(path, crowd, frames: list[int], tmp_path) -> None:
    """three.js's world positions of every mesh node at ``frames``: warpskin's, to 1e-5."""
    expected = crowd_world(crowd, frames)
    got, summary = three_positions(path, [f / crowd.timeline.fps for f in frames], tmp_path)
    size = crowd_size(expected)
    start = 0
    for mesh in summary["meshes"]:
        rows = got[:, start:start + mesh["vertices"]]
        start += mesh["vertices"]
        error = np.abs(rows - expected.pop(mesh["name"])).max()
        assert error < 1e-5 * size, f"{mesh['name']}: three.js differs by {error / size:.3g}"
    assert not expected, "every instance's parts are drawn"


def by_node_name(path, points: dict[int, np.ndarray]) -> dict[str, np.ndarray]:
    doc, _ = reference_document(path)
    return {doc["nodes"][n]["name"]: p for n, p in points.items()}


def test_each_rig_mesh_is_written_once_and_every_instance_has_its_own_skin(tmp_path, rigs):
    crowd = mixed_crowd(rigs)
    path = tmp_path / "mixed.glb"
    result = export_gltf(crowd, path, device="cpu")
    doc, _ = reference_document(path)
    assert result.instances == 5 and result.clips == ["mixed"] and result.frames == 4
    assert [m["name"] for m in doc["meshes"]] == ["pig_pig", "wrapper_candy_wrapper"]
    mesh_nodes = [n for n in doc["nodes"] if "mesh" in n]
    assert [n["name"] for n in mesh_nodes] == [f"{i.name}_{crowd.rigs[i.rig].parts[0].name}"
                                               for i in crowd.instances]
    # the pigs share mesh 0 and the wrappers mesh 1; each node its own skin and joints
    assert [n["mesh"] for n in mesh_nodes] == [0, 1, 0, 0, 1]
    assert sorted(n["skin"] for n in mesh_nodes) == list(range(5))
    joints = [j for skin in doc["skins"] for j in skin["joints"]]
    assert len(joints) == len(set(joints)) == crowd.joint_count
    inverse = [doc["skins"][n["skin"]]["inverseBindMatrices"] for n in mesh_nodes]
    assert inverse[0] == inverse[2] == inverse[3] != inverse[1] == inverse[4]
    assert all("translation" not in n and "matrix" not in n for n in mesh_nodes)
    assert len(doc["animations"]) == 1
    animated = {c["target"]["node"] for c in doc["animations"][0]["channels"]}
    assert animated <= set(joints) and len(animated) > 5
    assert_valid(path)


@pytest.mark.parametrize("axes", [("Y", 1.0), ("Z", 0.01)], ids=["y_up_m", "z_up_cm"])
def test_the_specs_skinning_of_the_crowd_glb_is_warpskins_crowd(device, tmp_path, rigs, axes):
    """Every instance at every frame time, float64 spec formulas vs the crowd kernels."""
    crowd = mixed_crowd(rigs, up_axis=axes[0], meters_per_unit=axes[1])
    path = tmp_path / "mixed.glb"
    export_gltf(crowd, path, device=device)
    frames = list(range(crowd.timeline.frame_count))
    expected = crowd_world(crowd, frames, device)
    size = crowd_size(expected)
    for k, frame in enumerate(frames):
        got = by_node_name(path, reference_skinned_points(path, frame / crowd.timeline.fps))
        assert sorted(got) == sorted(expected)
        for name, points in got.items():
            error = np.abs(points - expected[name][k]).max()
            assert error < 1e-6 * size, f"frame {frame} {name}: {error / size:.3g}"
    moved = max(np.abs(v - v[:1]).max() for v in expected.values())
    assert moved > 1e-2 * size


def test_warpskins_importer_reads_the_crowd_back_and_bakes_the_same(tmp_path, rigs):
    """One character: every instance's joints in one skeleton, a mesh per instance and part."""
    crowd = mixed_crowd(rigs)
    path = tmp_path / "mixed.glb"
    export_gltf(crowd, path, device="cpu")
    character = load_character(path)
    # the joints, and the placement node of every instance not at the identity (all but one)
    assert character.joint_count == crowd.joint_count + len(crowd.instances) - 1
    scene = character.scene(fps=crowd.timeline.fps, frames=crowd.timeline.frame_count)
    frames = list(range(crowd.timeline.frame_count))
    expected = crowd_world(crowd, frames)
    got = warpskin_world(scene, frames)
    want = np.concatenate([expected[obj.name] for obj in scene.objects], axis=1)
    error = np.abs(got - want).max() / crowd_size(expected)
    assert error < 1e-6, f"re-imported crowd differs by {error:.3g} of the diagonal"


def test_the_bundled_crowd_bakes_to_glb_from_the_cli_and_the_validator_accepts_it(tmp_path,
                                                                                  capsys):
    path = tmp_path / "crowd.glb"
    assert main(["bake", "crowd", "--frames", "6", "-o", str(path), "--no-progress"]) == 0
    assert "16 crowd instances" in capsys.readouterr().out
    report = assert_valid(path)
    info = report["info"]
    assert info["animationCount"] == 1 and info["hasSkins"]
    assert info["totalVertexCount"] == 468  # the pig's mesh, once
    doc, _ = reference_document(path)
    assert len(doc["meshes"]) == 1 and len(doc["skins"]) == 16
    assert len(doc["nodes"]) == 16 * (17 + 1 + 1)  # joints, placement and mesh node each


def test_three_js_plays_the_crowd_like_warpskin(tmp_path, rigs):
    crowd = mixed_crowd(rigs)
    path = tmp_path / "mixed.glb"
    export_gltf(crowd, path, device="cpu")
    assert_three_plays(path, crowd, [0, 1, 3], tmp_path)


def test_three_js_plays_a_crowd_of_the_shared_human(tmp_path):
    """Three meshes per instance written once, 54 joints per skin, each instance its phase."""
    human = str(shared_file("rigged", "bcn_human.glb"))
    path = tmp_path / "humans.glb"
    options = ["rig='human'", "rows=1", "columns=3", "frames=5", f"human={human!r}"]
    assert main(["bake", "crowd", *[x for o in options for x in ("--set", o)], "-o", str(path),
                 "--no-progress"]) == 0
    assert_valid(path)
    doc, _ = reference_document(path)
    assert len(doc["meshes"]) == 3 and len(doc["skins"]) == 3
    crowd = load_scene("crowd", rig="human", rows=1, columns=3, frames=5, human=human)
    assert_three_plays(path, crowd, [0, 2, 4], tmp_path)


def test_dqs_crowds_are_refused_with_one_line_or_written_as_morph_targets(tmp_path, rigs,
                                                                         capsys):
    crowd = dqs_crowd(rigs, "crowd")
    with pytest.raises(GltfExportError, match="rig 'pig': dual-quaternion skinning cannot be "
                       "written as a glTF skin"):
        export_crowd_gltf(crowd, tmp_path / "dqs.glb", device="cpu")
    assert not (tmp_path / "dqs.glb").exists()
    assert main(["bake", "crowd", "--method", "dqs", "--frames", "3",
                 "-o", str(tmp_path / "cli.glb"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--gltf-morph" in err and len(err.splitlines()) == 1 and "Traceback" not in err
    # --gltf-morph: warpskin's DQS frames as one target per frame, each frame time exact
    path = tmp_path / "morph.glb"
    result = export_crowd_gltf(crowd, path, device="cpu", morph=True)
    assert result.morph_meshes == len(crowd.instances) and result.skinned_meshes == 0
    assert_valid(path)
    frames = list(range(crowd.timeline.frame_count))
    expected = crowd_world(crowd, frames)
    size = crowd_size(expected)
    for k, frame in enumerate(frames):
        got = by_node_name(path, reference_morph_points(path, frame / crowd.timeline.fps))
        for name, points in got.items():
            assert np.abs(points - expected[name][k]).max() < 1e-6 * size, (frame, name)
    assert_three_plays(path, crowd, frames, tmp_path)


def test_morph_targets_of_a_crowd_without_skinned_normals_carry_the_points_normals(tmp_path,
                                                                                   rigs):
    """``normals=False`` crowds skin no normals: each frame's come from its points."""
    from warpskin.normals import vertex_normals

    crowd = mixed_crowd(rigs, normals=False)
    path = tmp_path / "morph.glb"
    export_crowd_gltf(crowd, path, device="cpu", morph=True)
    assert_valid(path)
    doc, buffers = reference_document(path)
    model = crowd.finalize("cpu")
    frame = 2
    model.step(crowd.timeline.at(frame))
    node = next(n for n in doc["nodes"] if n["name"] == "pig_0002_pig")
    primitive = doc["meshes"][node["mesh"]]["primitives"][0]
    normals = (reference_accessor(doc, buffers, primitive["attributes"]["NORMAL"])
               + reference_accessor(doc, buffers, primitive["targets"][frame]["NORMAL"]))
    mesh = crowd.rigs["pig"].parts[0].mesh
    expected = vertex_normals(mesh, model.instance_points(2).astype(np.float64), device="cpu")
    np.testing.assert_allclose(normals, expected, atol=1e-6)
    bind = vertex_normals(mesh, device="cpu")
    assert np.abs(expected - bind).max() > 1e-2  # the frame's normals, not the bind pose's


def test_usd_only_crowd_options_are_refused_for_gltf(tmp_path, capsys):
    assert main(["bake", "crowd", "--instancing", "none", "-o", str(tmp_path / "c.glb")]) == 2
    assert "--instancing applies to USD output only" in capsys.readouterr().err


def test_blender_plays_the_crowd_glb(tmp_path):
    """Blender's glTF importer: an armature with an action per instance; its frames 1 and 6 differ
    and each evaluated mesh is where warpskin puts that instance (Blender is Z-up)."""
    bpy_python_or_skip()
    path = tmp_path / "crowd.glb"
    assert main(["bake", "crowd", "--frames", "8", "-o", str(path), "--no-progress"]) == 0
    crowd = load_scene("crowd", frames=8)
    frames = [1, 6]
    seen = run_blender_script("evaluated_points.py", path, ",".join(map(str, frames)),
                              crowd.timeline.fps, cwd=tmp_path)
    assert seen["armatures"] == seen["with_action"] == len(crowd.instances)
    assert seen["instancers"] == 0
    expected = crowd_world(crowd, frames)
    size = crowd_size(expected)
    blender = {name: [] for name in expected}
    for k, frame in enumerate(frames):
        names = seen["names"][str(frame)]
        assert sorted(names) == sorted(expected)
        for name, points in zip(names, seen["frames"][str(frame)], strict=True):
            blender[name].append(np.asarray(points))
            error = np.abs(blender[name][-1] - to_blender(expected[name][k])).max()
            assert error < 1e-5 * size, f"frame {frame} {name}: {error / size:.3g}"
    moved = min(np.abs(b[1] - b[0]).max() for b in blender.values())
    assert moved > 1e-3 * size, "every instance moves between frames 1 and 6"
