"""glTF 2.0 export: the document, skins and animations against the spec's own formulas.

The references are independent of the exporter: :mod:`tests.gltf_builder`'s readers decode the
written file with the standard library and skin it straight from the glTF 2.0 spec
(``reference_skinned_points``); warpskin's evaluator gives the expected points. The clients
(Khronos validator, three.js, warpskin's importer) are in ``test_gltf_export_clients.py``.
"""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from gltf_builder import (
    reference_accessor,
    reference_document,
    reference_globals,
    reference_morph_points,
    reference_skinned_points,
)

from warpskin.animation import JointTrack, SkeletonAnimation
from warpskin.character import Character, Clip, SkinBinding
from warpskin.cli import main
from warpskin.exporters import is_gltf_path
from warpskin.exporters._gltf_document import GltfDocument
from warpskin.exporters._gltf_parts import _skin_attributes
from warpskin.exporters.gltf import (
    GltfExportError,
    export_gltf,
    export_motion_gltf,
    stage_to_gltf,
)
from warpskin.params import Keyframes
from warpskin.rigs import candy_wrapper_weight_options, make_candy_wrapper
from warpskin.scene import Evaluator, Scene
from warpskin.scenes import load_scene
from warpskin.skeleton import Skeleton
from warpskin.timeline import Timeline
from warpskin.transforms import axis_angle_matrix4, quat_from_axis_angle, translation_matrix
from warpskin.weights import SkinWeights


def warpskin_frames(scene, frames, device="cpu") -> list[list[np.ndarray]]:
    """Per frame, per object: warpskin's evaluated points ``(V, 3)`` float64, object space."""
    model = scene.finalize(device)
    state = model.state()
    evaluator = Evaluator(model)
    out = []
    for f in frames:
        evaluator.step(state, scene.timeline.at(f))
        out.append([b.points.numpy().astype(np.float64) for b in state.objects])
    return out


def placed(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def scene_diagonal(scene) -> float:
    lo = np.min([o.mesh.bounds[0] for o in scene.objects], axis=0)
    hi = np.max([o.mesh.bounds[1] for o in scene.objects], axis=0)
    return float(np.linalg.norm(hi - lo))


def two_bone_scene(method="lbs", frames=5, up_axis="Y", meters=1.0, transform=None) -> Scene:
    """The candy-wrapper cylinder twisted by its second joint, placed by ``transform``."""
    from warpskin.deform.skin import Skinning

    mesh, skeleton, animation = make_candy_wrapper(sides=12, rings=8)
    options = candy_wrapper_weight_options()
    scene = Scene("twist", timeline=Timeline(frames, 24.0), up_axis=up_axis,
                  meters_per_unit=meters)
    scene.add(mesh, skinning=Skinning(skeleton, animation, method=method,
                                      weight_options=options),
              name="cylinder", transform=np.eye(4) if transform is None else transform)
    return scene


# -- the container -----------------------------------------------------------------------------


def test_glb_container_is_aligned_and_its_lengths_add_up(tmp_path):
    doc = GltfDocument()
    doc.add_accessor(np.arange(5, dtype=np.float32), bounds=True)  # 20 bytes
    doc.add_accessor(np.arange(3, dtype=np.uint8))  # 3 bytes, padded to 4
    doc.add("scenes", {"nodes": []})
    path = tmp_path / "x.glb"
    assert doc.write(path) == [path]
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    json_length, kind = struct.unpack_from("<II", data, 12)
    assert kind == 0x4E4F534A and json_length % 4 == 0
    document = json.loads(data[20:20 + json_length])
    bin_length, kind = struct.unpack_from("<II", data, 20 + json_length)
    assert kind == 0x004E4942 and bin_length == 24 == document["buffers"][0]["byteLength"]
    assert [v["byteOffset"] for v in document["bufferViews"]] == [0, 20]
    assert document["accessors"][0]["min"] == [0.0] and document["accessors"][0]["max"] == [4.0]
    assert len(data) == 20 + json_length + 8 + bin_length


@pytest.mark.parametrize("embed", [False, True])
def test_gltf_text_with_a_bin_beside_it_or_embedded(tmp_path, embed):
    scene = two_bone_scene(frames=3)
    path = tmp_path / "twist.gltf"
    result = export_gltf(scene, path, embed=embed)
    assert result.files == ([path] if embed else [path, tmp_path / "twist.bin"])
    document = json.loads(path.read_text())
    uri = document["buffers"][0]["uri"]
    assert uri.startswith("data:application/octet-stream;base64,") if embed else uri == "twist.bin"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(f.name for f in result.files)
    # the same points whichever container
    glb = tmp_path / "twist.glb"
    export_gltf(scene, glb)
    a = reference_skinned_points(path, 2 / 24)
    b = reference_skinned_points(glb, 2 / 24)
    assert [np.array_equal(a[k], b[k]) for k in a] == [True]


def test_is_gltf_path():
    assert is_gltf_path("a/b.GLB") and is_gltf_path("x.gltf")
    assert not is_gltf_path("x.usda") and not is_gltf_path("glb")


# -- weights ----------------------------------------------------------------------------------


def test_skin_attributes_sets_of_four_normalized_in_float32():
    rng = np.random.default_rng(3)
    weights = rng.random((50, 6))
    weights[:, 4:] *= rng.random((50, 1)) < 0.5  # some vertices with only 4 influences
    weights /= weights.sum(axis=1, keepdims=True)
    order = np.argsort(-weights, axis=1)
    indices = np.tile(np.arange(6), (50, 1))[np.arange(50)[:, None], order]
    values = np.take_along_axis(weights, order, axis=1)
    sets = _skin_attributes(SkinWeights(indices, values), 6)
    assert len(sets) == 2 and sets[0][0].dtype == np.uint8 and sets[0][1].dtype == np.float32
    joints = np.concatenate([j for j, _ in sets], axis=1).astype(int)
    w = np.concatenate([v for _, v in sets], axis=1)
    assert joints.shape == (50, 8)
    np.testing.assert_array_equal(joints[w == 0], 0)  # unused slots: joint 0, weight 0
    np.testing.assert_allclose(w.astype(np.float64).sum(axis=1), 1.0, atol=4e-7)
    # the same influences as given
    for v in range(50):
        given = {int(j): float(x) for j, x in zip(indices[v], values[v], strict=True) if x > 0}
        written = {int(j): float(x) for j, x in zip(joints[v], w[v], strict=True) if x > 0}
        assert given.keys() == written.keys()
        np.testing.assert_allclose([written[j] for j in given], list(given.values()), atol=1e-6)


def test_joint_indices_widen_to_unsigned_short_past_256_joints():
    weights = SkinWeights(np.array([[300, 0, 0, 0]]), np.array([[1.0, 0, 0, 0]]))
    (joints, _), = _skin_attributes(weights, 301)
    assert joints.dtype == np.uint16 and joints[0, 0] == 300
    (joints, _), = _skin_attributes(SkinWeights([[255, 0, 0, 0]], [[1.0, 0, 0, 0]]), 256)
    assert joints.dtype == np.uint8


# -- skinned scenes -----------------------------------------------------------------------------


def test_skinned_scene_matches_warpskin_by_the_spec_formulas(tmp_path, device):
    scene = two_bone_scene(frames=5)
    path = tmp_path / "twist.glb"
    result = export_gltf(scene, path, device=device)  # weights computed on the device
    assert (result.skinned_meshes, result.morph_meshes, result.joints) == (1, 0, 2)
    doc, buffers = reference_document(path)
    skeleton = scene.objects[0].skinning.skeleton
    ibm = reference_accessor(doc, buffers, doc["skins"][0]["inverseBindMatrices"])
    np.testing.assert_allclose(ibm.reshape(-1, 4, 4).transpose(0, 2, 1), skeleton.inverse_bind,
                               atol=1e-6)
    anim = doc["animations"][0]
    assert {s["interpolation"] for s in anim["samplers"]} == {"LINEAR"}
    times = reference_accessor(doc, buffers, anim["samplers"][0]["input"])[:, 0]
    np.testing.assert_allclose(times, np.arange(5) / 24.0, rtol=1e-7)
    diagonal = scene_diagonal(scene)
    frames = [0, 2, 4]
    for f, points in zip(frames, warpskin_frames(scene, frames), strict=True):
        (got,) = reference_skinned_points(path, f / 24.0).values()
        assert np.abs(got - points[0]).max() < 1e-6 * diagonal
    # the twist moves the far end: the check above is not of a still mesh
    (still,), (moved,) = warpskin_frames(scene, [0, 4])
    assert np.abs(moved - still).max() > 0.05 * diagonal


def test_placement_and_z_up_units_go_on_the_joints_parent(tmp_path):
    place = translation_matrix((1.0, 2.0, 3.0)) @ axis_angle_matrix4((0, 0, 1), 0.7)
    scene = two_bone_scene(frames=3, up_axis="Z", meters=0.01, transform=place)
    path = tmp_path / "placed.glb"
    export_gltf(scene, path)
    doc, buffers = reference_document(path)
    skinned = [n for n in doc["nodes"] if "skin" in n]
    assert skinned and all(not ({"translation", "rotation", "scale", "matrix"} & n.keys())
                           for n in skinned)  # skinned mesh nodes: roots without transform
    world = stage_to_gltf("Z", 0.01) @ place
    np.testing.assert_allclose(stage_to_gltf("Z", 1.0)[:3, :3] @ [0, 0, 1], [0, 1, 0])
    (points,) = warpskin_frames(scene, [2])[0]
    (got,) = reference_skinned_points(path, 2 / 24.0).values()
    assert np.abs(got - placed(world, points)).max() < 1e-6 * 0.01 * scene_diagonal(scene)


def test_dqs_is_refused_with_one_line_or_baked_as_morph_targets(tmp_path):
    scene = two_bone_scene(method="dqs", frames=3)
    with pytest.raises(GltfExportError, match="linear blending only") as info:
        export_gltf(scene, tmp_path / "dqs.glb")
    assert "\n" not in str(info.value) and not (tmp_path / "dqs.glb").exists()
    result = export_gltf(scene, tmp_path / "dqs.glb", morph=True)
    assert (result.skinned_meshes, result.morph_meshes, result.morph_targets) == (0, 1, 3)
    check_morph_frames(tmp_path / "dqs.glb", scene, [0, 1, 2])


def test_cli_refuses_dqs_to_gltf_with_one_line(tmp_path, capsys):
    out = tmp_path / "dqs.glb"
    code = main(["bake", "candy_wrapper", "--frames", "2", "--method", "dqs", "-o", str(out),
                 "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "linear blending only" in err
    assert not out.exists()
    code = main(["bake", "candy_wrapper", "--frames", "2", "--method", "dqs", "-o", str(out),
                 "--gltf-morph", "--no-progress"])
    assert code == 0 and out.exists()


@pytest.mark.parametrize("args, message", [
    (["--format", "points"], "--format applies to USD output only"),
    (["--gltf-embed"], "--gltf-embed applies to .gltf output"),
])
def test_cli_refuses_options_of_the_other_output(tmp_path, capsys, args, message):
    code = main(["bake", "vertex_wave", "--frames", "2", "-o", str(tmp_path / "x.glb"), *args])
    assert code == 2 and message in capsys.readouterr().err
    code = main(["bake", "vertex_wave", "--frames", "2", "-o", str(tmp_path / "x.usda"),
                 "--all-clips"])
    assert code == 2 and "--all-clips applies to glTF" in capsys.readouterr().err


# -- morph targets ------------------------------------------------------------------------------


def check_morph_frames(path, scene, frames) -> None:
    """Each frame time of the file shows warpskin's frame (world space), to 1e-6 of the size."""
    conversion = stage_to_gltf(scene.up_axis, scene.meters_per_unit)
    diagonal = scene_diagonal(scene) * scene.meters_per_unit
    for f, points in zip(frames, warpskin_frames(scene, frames), strict=True):
        got = list(reference_morph_points(path, f / scene.timeline.fps).values())
        assert len(got) == len(points)
        for obj, mine, theirs in zip(scene.objects, points, got, strict=True):
            expected = placed(conversion @ obj.transform, mine)
            assert np.abs(theirs - expected).max() < 1e-6 * diagonal


def test_deformer_scene_exports_one_target_per_frame_keyed_exactly(tmp_path, device):
    scene = load_scene("vertex_wave", frames=4)
    path = tmp_path / "wave.gltf"
    result = export_gltf(scene, path, device=device)  # frames evaluated on the device
    assert (result.morph_meshes, result.morph_targets, result.skinned_meshes) == (1, 4, 0)
    doc, buffers = reference_document(path)
    (mesh,) = doc["meshes"]
    assert len(mesh["primitives"][0]["targets"]) == 4 and mesh["weights"] == [0.0] * 4
    assert mesh["extras"]["targetNames"] == [f"frame_{k}" for k in range(4)]
    (anim,) = doc["animations"]
    keys = reference_accessor(doc, buffers, anim["samplers"][0]["output"]).reshape(4, 4)
    np.testing.assert_array_equal(keys, np.eye(4))  # frame k's time: its target alone
    check_morph_frames(path, scene, [0, 1, 3])
    # halfway between frames 1 and 2 the file shows their average (LINEAR)
    (a,), (b,) = (list(reference_morph_points(path, f / 24).values()) for f in (1, 2))
    (mid,) = reference_morph_points(path, 1.5 / 24).values()
    np.testing.assert_allclose(mid, (a + b) / 2, atol=1e-6)
    assert np.abs(b - a).max() > 1e-3  # the wave moves


def test_scene_mixing_skins_and_morph_targets(tmp_path):
    from warpskin.deform.surface import NormalOffset

    scene = two_bone_scene(frames=3)
    cube_scene = load_scene("normal_offset", frames=3)
    obj = cube_scene.objects[1]
    scene.add(obj.mesh, deformers=[NormalOffset(0.02)], name="cube", transform=obj.transform)
    path = tmp_path / "mixed.glb"
    result = export_gltf(scene, path)
    assert (result.skinned_meshes, result.morph_meshes) == (1, 1)
    points = warpskin_frames(scene, [2])[0]
    (skinned,) = reference_skinned_points(path, 2 / 24).values()
    (morphed,) = reference_morph_points(path, 2 / 24).values()
    assert np.abs(skinned - points[0]).max() < 1e-6 * scene_diagonal(scene)
    assert np.abs(morphed - placed(obj.transform, points[1])).max() < 1e-6


# -- several clips, and motion without mesh ---------------------------------------------


def two_clip_character() -> Character:
    mesh, skeleton, _ = make_candy_wrapper(sides=8, rings=6)
    options = candy_wrapper_weight_options()
    from warpskin.weights import compute_skin_weights

    weights = compute_skin_weights(mesh, skeleton, device="cpu", **options)
    clips = []
    for name, angle, duration in (("bend", 0.8, 0.5), ("twist", 1.5, 0.25)):
        axis = (0, 0, 1) if name == "bend" else (1, 0, 0)
        keys = RotationKeysOf([0.0, duration], [[0, 0, 0, 1], quat_from_axis_angle(axis, angle)])
        animation = SkeletonAnimation(skeleton, {skeleton.names[1]: JointTrack(rotation=keys)},
                                      time_unit="seconds")
        clips.append(Clip(name, animation, duration))
    return Character("wrapper", skeleton, [SkinBinding("cylinder", mesh, weights)], clips)


def RotationKeysOf(times, quats):  # noqa: N802 - reads like the class it builds
    from warpskin.animation import RotationKeys

    return RotationKeys(times, quats)


def test_all_clips_each_an_animation_of_the_same_skin(tmp_path):
    character = two_clip_character()
    scenes = [character.scene(c.name, fps=24) for c in character.clips]
    path = tmp_path / "clips.glb"
    result = export_gltf(scenes, path, clip_names=["bend", "twist"])
    assert result.clips == ["bend", "twist"] and result.frames == 13 + 7
    doc, _ = reference_document(path)
    assert [a["name"] for a in doc["animations"]] == ["bend", "twist"]
    assert len(doc["skins"]) == 1 and len(doc["meshes"]) == 1
    diagonal = scene_diagonal(scenes[0])
    for number, scene in enumerate(scenes):
        last = scene.timeline.frame_count - 1
        (points,) = warpskin_frames(scene, [last])[0]
        (got,) = reference_skinned_points(path, last / 24, animation=number).values()
        assert np.abs(got - points).max() < 1e-6 * diagonal


def test_clips_of_other_objects_are_refused(tmp_path):
    with pytest.raises(GltfExportError, match="the same objects"):
        export_gltf([two_bone_scene(), load_scene("vertex_wave", frames=2)], tmp_path / "x.glb")
    with pytest.raises(GltfExportError, match="not skinned by the first clip's skeleton"):
        export_gltf([two_bone_scene(), two_bone_scene()], tmp_path / "x.glb")
    assert not list(tmp_path.iterdir())


def test_cli_all_clips_and_clip_choice(tmp_path, capsys):
    character = two_clip_character()
    source = tmp_path / "clips.glb"
    export_gltf([character.scene(c.name, fps=24) for c in character.clips], source,
                clip_names=["bend", "twist"])
    out = tmp_path / "all.glb"
    assert main(["bake", str(source), "--all-clips", "-o", str(out), "--no-progress"]) == 0
    assert "clips 'bend', 'twist'" in capsys.readouterr().out
    assert [a["name"] for a in reference_document(out)[0]["animations"]] == ["bend", "twist"]
    one = tmp_path / "one.gltf"
    assert main(["bake", str(source), "--clip", "twist", "-o", str(one), "--no-progress"]) == 0
    assert [a["name"] for a in reference_document(one)[0]["animations"]] == ["twist"]
    assert (tmp_path / "one.bin").exists()


def test_motion_without_mesh_is_joint_nodes_and_an_animation(tmp_path):
    skeleton = Skeleton(["hips", "knee"], [-1, 0],
                        [translation_matrix((0, 1, 0)), translation_matrix((0, -0.5, 0))])
    keys = Keyframes([0.0, 1.0], [[0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    animation = SkeletonAnimation(skeleton, {"hips": JointTrack(translation=keys)},
                                  time_unit="seconds")
    character = Character("walk", skeleton, [], [Clip("walk", animation, 1.0)],
                          meters_per_unit=0.01)
    path = tmp_path / "walk.glb"
    result = export_motion_gltf(character, path, clips=[None], fps=4)
    assert result.frames == 5 and result.joints == 2
    doc, buffers = reference_document(path)
    assert "meshes" not in doc and "skins" not in doc
    names = [n["name"] for n in doc["nodes"]]
    for f in range(5):
        world = reference_globals(doc, buffers, 0, f / 4)
        expected = skeleton.world_transforms(animation.sample_local(f / 4))
        knee = world[names.index("knee")]
        np.testing.assert_allclose(knee[:3, 3], 0.01 * expected[1, :3, 3], atol=1e-8)


def test_a_crowd_among_clips_is_refused(tmp_path):
    """A crowd is one glTF animation of its own (test_gltf_export_crowd.py), not a clip."""
    crowd = load_scene("crowd", rows=1, columns=1, frames=2)
    with pytest.raises(GltfExportError, match="'crowd' is a crowd: export it alone"):
        export_gltf([crowd, crowd], tmp_path / "crowd.glb")
    assert not (tmp_path / "crowd.glb").exists()


def test_bake_reporting_reused_with_other_arguments_writes_gltf(tmp_path, capsys):
    """A command reusing the bake's report with its own arguments (``warpskin retarget``)."""
    import argparse

    from warpskin.cli.bake import _bake_and_report, _write_motion

    out = tmp_path / "twist.glb"
    args = argparse.Namespace(output=str(out), no_progress=True, clip=None, fps=None,
                              frames=None)
    assert _bake_and_report(args, two_bone_scene(frames=2), "cpu") == 0
    assert reference_document(out)[0]["skins"]
    skeleton = Skeleton(["hips"], [-1], [np.eye(4)])
    motion = Character("still", skeleton, [])
    args.output = str(tmp_path / "still.gltf")
    assert _write_motion(args, motion, None) == 0
    assert "1 joints, no mesh" in capsys.readouterr().out
