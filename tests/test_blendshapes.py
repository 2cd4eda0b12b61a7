"""Blend shapes (glTF morph targets): the kernel, the weight animation, import, USD export.

References are float64 numpy: ``rest + Σ w_s · offset_s`` (glTF 2.0 §3.7.2.2), the spec's
sampler formulas (``gltf_builder.reference_sample``), and for a skinned character the skinning
of a second file whose POSITION is the morphed base (skinning is linear in the rest points).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import warp as wp
from gltf_builder import (
    GltfBuilder,
    chain_strip,
    reference_sample,
    reference_skinned_points,
    strip_mesh,
)
from pxr import Gf, Usd, UsdGeom, UsdSkel

import warpskin
from warpskin.blendshapes import (
    BlendShape,
    BlendShapeError,
    DeviceBlendShapes,
    MorphWeights,
    shaped_points,
)
from warpskin.character import CharacterError
from warpskin.cli import main
from warpskin.usd import bake_scene, baked_points

STRIP, STRIP_FACES = strip_mesh(5)


def random_shapes(rng, vertex_count: int, count: int) -> list[BlendShape]:
    shapes = []
    for k in range(count):
        moved = np.sort(rng.choice(vertex_count, size=vertex_count // (k + 2), replace=False))
        shapes.append(BlendShape(f"s{k}", moved, rng.normal(size=(len(moved), 3))))
    return shapes


# -- the kernel -----------------------------------------------------------------------------


def test_kernel_matches_the_float64_reference_and_leaves_unmoved_vertices(device):
    rng = np.random.default_rng(3)
    rest = rng.normal(size=(300, 3))
    shapes = random_shapes(rng, 300, 4)
    shapes.append(BlendShape("empty", [], np.zeros((0, 3))))
    rest_dev = wp.array(rest.astype(np.float32), dtype=wp.vec3, device=device)
    blend = DeviceBlendShapes(shapes, rest_dev)
    moved = np.unique(np.concatenate([s.indices for s in shapes]))
    assert blend.moved_count == len(moved) < 300  # work in proportion to the moved vertices
    assert blend.entry_count == sum(len(s.indices) for s in shapes)
    for weights in ([0.0] * 5, [1.0, 0, 0, 0, 0], [0.3, -1.2, 0.5, 2.0, 7.0]):
        blend.weights.assign(np.asarray(weights, np.float32))
        got = blend.apply().numpy()
        want = shaped_points(rest.astype(np.float32), shapes, weights)
        np.testing.assert_allclose(got, want, atol=1e-5)
        untouched = np.setdiff1d(np.arange(300), moved)
        np.testing.assert_array_equal(got[untouched], rest.astype(np.float32)[untouched])
    again = blend.apply().numpy()
    np.testing.assert_array_equal(again, got)  # the same bits every run


def test_blend_shapes_check_their_input():
    with pytest.raises(BlendShapeError, match="increasing"):
        BlendShape("bad", [3, 1], np.zeros((2, 3)))
    with pytest.raises(BlendShapeError, match=r"\(2, 3\) offsets"):
        BlendShape("bad", [1, 3], np.zeros((3, 3)))
    with pytest.raises(BlendShapeError, match="vertex 3 is not finite"):
        BlendShape("bad", [1, 3], [[0, 0, 0], [np.nan, 0, 0]])
    dense = np.zeros((6, 3))
    dense[[1, 4]] = [[1, 2, 3], [0, 0, -1]]
    shape = BlendShape.from_dense("d", dense)
    assert shape.indices.tolist() == [1, 4]
    np.testing.assert_array_equal(shape.dense(6), dense)
    rest = wp.zeros(3, dtype=wp.vec3, device="cpu")
    with pytest.raises(BlendShapeError, match="vertex 4 of a 3-vertex mesh"):
        DeviceBlendShapes([shape], rest)


@pytest.mark.parametrize("interpolation", ["LINEAR", "STEP", "CUBICSPLINE"])
def test_morph_weights_follow_the_spec_samplers(interpolation):
    rng = np.random.default_rng(5)
    times = np.array([0.0, 0.4, 1.0, 1.7])
    rows = 3 * len(times) if interpolation == "CUBICSPLINE" else len(times)
    values = rng.normal(size=(rows, 3))
    track = MorphWeights(times, values, interpolation)
    for t in (-1.0, 0.0, 0.1, 0.4, 0.55, 1.0, 1.69, 1.7, 3.0):
        want = reference_sample(interpolation, "weights", times, values, t)
        np.testing.assert_allclose(track.sample(t), want, atol=1e-12, err_msg=f"t = {t}")
    with pytest.raises(BlendShapeError, match="increase"):
        MorphWeights([0.0, 0.0], np.zeros((2, 1)))


# -- glTF import ----------------------------------------------------------------------------


def morph_rig(path, *, interpolation="LINEAR", sparse=False, animate_joint=True,
              node_weights=None):
    """root → mid → tip up +y, a strip bound to them, two morph targets on the strip."""
    b = GltfBuilder()
    (root, mid, tip), mesh, bind = chain_strip(b, STRIP, STRIP_FACES)
    bulge = np.zeros((len(STRIP), 3))
    bulge[4:6] = [[-0.2, 0.0, 0.3], [0.2, 0.0, 0.3]]  # the middle row bulges out
    tip_bend = np.zeros((len(STRIP), 3))
    tip_bend[8:] = [[0.0, 0.1, -0.4]] * 2
    if sparse:  # POSITION as a sparse accessor with no bufferView: zeros + substitutions
        targets = []
        for offsets in (bulge, tip_bend):
            moved = np.flatnonzero(offsets.any(axis=1))
            accessor = len(b.doc["accessors"])
            b.doc["accessors"].append({"componentType": 5126, "count": len(STRIP),
                                       "type": "VEC3"})
            b.sparse(accessor, moved, offsets[moved])
            targets.append({"POSITION": accessor})
    else:
        normals = np.zeros((len(STRIP), 3))
        normals[4:6] = [[0.0, 0.0, 0.5]] * 2
        targets = [{"POSITION": b.accessor(bulge), "NORMAL": b.accessor(normals)},
                   {"POSITION": b.accessor(tip_bend)}]
    primitive = b.doc["meshes"][mesh]["primitives"][0]
    primitive["targets"] = targets
    b.doc["meshes"][mesh]["weights"] = [0.25, 0.0]
    b.doc["meshes"][mesh]["extras"] = {"targetNames": ["bulge", "tip bend"]}
    node = b.node("strip", mesh=mesh, skin=b.skin([root, mid, tip], bind))
    if node_weights is not None:
        b.doc["nodes"][node]["weights"] = node_weights
    times = [0.0, 0.5, 1.0]
    rows = [[0.0, 0.0], [1.0, 0.5], [0.2, 1.0]]
    if interpolation == "CUBICSPLINE":
        rows = [r for value in rows for r in ([0.3, -0.2], value, [0.1, 0.4])]
    channels = [(node, "weights", times, np.asarray(rows).reshape(-1, 1), interpolation)]
    if animate_joint:
        channels.append((mid, "rotation", times,
                         [[0, 0, np.sin(a / 2), np.cos(a / 2)] for a in (0.0, 0.6, 1.1)],
                         "LINEAR"))
    b.animation(channels, name="smile")
    return b.write(path), (bulge, tip_bend), (times, np.asarray(rows), interpolation)


def _skin_morphed(tmp_path, doc: dict, morphed: np.ndarray, t: float) -> np.ndarray:
    """Skin ``morphed`` rest points with the rig of ``doc`` (the targets dropped)."""
    b = GltfBuilder()
    b.doc = json.loads(json.dumps(doc))
    b.doc.pop("buffers", None)
    b.blob = bytearray(_blob(doc))
    position = b.accessor(morphed)
    primitive = b.doc["meshes"][0]["primitives"][0]
    primitive["attributes"]["POSITION"] = position
    primitive.pop("targets")
    flat = b.write(tmp_path / "flat.gltf")
    return next(iter(reference_skinned_points(flat, t).values()))


def _blob(doc: dict) -> bytes:
    import base64

    return base64.b64decode(doc["buffers"][0]["uri"].split(",", 1)[1])


def bake_points(path, fps: float, frames: int, out, method="lbs", fmt="both"):
    character = warpskin.load_character(path)
    scene = character.scene(fps=fps, frames=frames, method=method)
    bake_scene(scene, out, device="cpu", format=fmt)
    stage = Usd.Stage.Open(str(out))
    baked = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh) and p.GetName() == "baked")
    return baked_points(out, str(baked.GetPath())).astype(np.float64), stage


@pytest.mark.parametrize("interpolation", ["LINEAR", "STEP", "CUBICSPLINE"])
def test_imported_morph_targets_are_applied_before_skinning(tmp_path, interpolation):
    path, offsets, track = morph_rig(tmp_path / "morph.gltf", interpolation=interpolation)
    character = warpskin.load_character(path)
    (binding,) = character.meshes
    assert [s.name for s in binding.blend_shapes] == ["bulge", "tip_bend"]
    assert binding.blend_shapes[0].indices.tolist() == [4, 5]  # only what the target moves
    np.testing.assert_array_equal(binding.default_weights, [0.25, 0.0])
    assert set(character.clips[0].morph_weights) == {binding.name}
    fps, frames = 8.0, 9
    ours, _ = bake_points(path, fps, frames, tmp_path / "morph.usdc")
    doc = json.loads(path.read_text())
    for f in range(frames):
        t = f / fps
        times, rows, interp = track
        w = reference_sample(interp, "weights", times, rows, t)
        want = _skin_morphed(tmp_path, doc, STRIP + w[0] * offsets[0] + w[1] * offsets[1], t)
        np.testing.assert_allclose(ours[f], want, atol=2e-6, err_msg=f"frame {f}")


def test_sparse_targets_and_node_weights(tmp_path):
    path, offsets, _ = morph_rig(tmp_path / "morph.gltf", sparse=True, node_weights=[0.5, 0.5])
    character = warpskin.load_character(path)
    (binding,) = character.meshes
    np.testing.assert_allclose(binding.blend_shapes[1].dense(len(STRIP)), offsets[1], atol=1e-7)
    np.testing.assert_array_equal(binding.default_weights, [0.5, 0.5])  # the node's win
    info = character.info()["blend_shapes"]
    assert info == [{"mesh": binding.name, "name": "bulge", "vertices": 2},
                    {"mesh": binding.name, "name": "tip_bend", "vertices": 2}]


def test_bad_morph_weights_name_the_file(tmp_path):
    path, _, _ = morph_rig(tmp_path / "morph.gltf", node_weights=[1.0])
    with pytest.raises(CharacterError, match=r"morph.gltf: node \d+: weights must be 2"):
        warpskin.load_character(path)


def test_info_json_lists_blend_shapes(tmp_path, capsys):
    path, _, _ = morph_rig(tmp_path / "morph.gltf")
    assert main(["info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert [s["name"] for s in info["rig"]["blend_shapes"]] == ["bulge", "tip_bend"]


# -- USD export -----------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_usdskel_plays_the_blend_shapes_as_warpskin_bakes_them(tmp_path, method):
    path, _, _ = morph_rig(tmp_path / "morph.gltf")
    fps, frames = 8.0, 9
    out = tmp_path / f"morph_{method}.usda"
    ours, stage = bake_points(path, fps, frames, out, method=method)
    roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    mesh = UsdGeom.Mesh(roots[0].GetChild("mesh"))
    binding = UsdSkel.BindingAPI(mesh.GetPrim())
    assert list(binding.GetBlendShapesAttr().Get()) == ["bulge", "tip_bend"]
    shape = UsdSkel.BlendShape(stage.GetPrimAtPath(binding.GetBlendShapeTargetsRel()
                                                   .GetTargets()[0]))
    assert list(shape.GetPointIndicesAttr().Get()) == [4, 5]
    # OpenUSD's own evaluation: blend shapes, then skinning (written into the mesh points)
    assert UsdSkel.BakeSkinning(UsdSkel.Root(roots[0]), Gf.Interval(0, frames - 1))
    size = float(np.ptp(ours.reshape(-1, 3), axis=0).max())
    for f in range(frames):
        theirs = np.asarray(mesh.GetPointsAttr().Get(f), dtype=np.float64)
        assert np.abs(theirs - ours[f]).max() <= 1e-5 * size, f"frame {f}"
    moved = np.abs(ours[4] - ours[0]).max()
    assert moved > 0.05 * size  # the weights really animate something


# -- glTF export: the shapes go back out as the skin's own morph targets --------------------


def test_blend_shapes_survive_gltf_export_for_the_validator_three_and_warpskin(tmp_path):
    from test_gltf_export_clients import Case, assert_valid, check_three

    path, offsets, _ = morph_rig(tmp_path / "morph.gltf", interpolation="CUBICSPLINE")
    fps, frames = 8.0, 9
    out = tmp_path / "morph_out.glb"
    assert main(["bake", str(path), "-o", str(out), "--fps", str(fps), "--frames",
                 str(frames), "--no-progress"]) == 0
    back = warpskin.load_character(out)
    (binding,) = back.meshes
    assert [s.name for s in binding.blend_shapes] == ["bulge", "tip_bend"]
    for shape, dense in zip(binding.blend_shapes, offsets, strict=True):
        np.testing.assert_allclose(shape.dense(len(STRIP)), dense, atol=1e-7)
    # warpskin's own bake of the export = the source's bake (weights keyed at every frame)
    ours, _ = bake_points(path, fps, frames, tmp_path / "a.usdc")
    again = warpskin.load_character(out).scene(fps=fps, frames=frames)
    bake_scene(again, tmp_path / "b.usdc", device="cpu", format="both")
    stage = Usd.Stage.Open(str(tmp_path / "b.usdc"))
    baked = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh) and p.GetName() == "baked")
    theirs = baked_points(tmp_path / "b.usdc", str(baked.GetPath())).astype(np.float64)
    size = float(np.ptp(ours.reshape(-1, 3), axis=0).max())
    assert np.abs(theirs - ours).max() <= 1e-6 * size
    # the Khronos validator and three.js (morph targets, then the bone transform)
    assert_valid(out)
    case = Case("morph", [], lambda: warpskin.load_character(path).scene(fps=fps,
                                                                         frames=frames))
    check_three(case, out, tmp_path)
