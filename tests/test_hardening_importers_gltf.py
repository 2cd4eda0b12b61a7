"""Issue 22, items 2, 3, 5, 6, 7 (glTF): crafted files refused in one line, or read right.

Each case is the small valid rig of ``test_gltf.chain_rig`` with one thing changed.
"""

from __future__ import annotations

import json
import tracemalloc
import warnings

import numpy as np
import pytest
from gltf_builder import GltfBuilder, reference_skinned_points
from test_gltf import STRIP, STRIP_FACES, chain_rig, evaluate, quat_z, strip_weights

from warpskin.character import CharacterError, CharacterWarning
from warpskin.importers import load_character


def traced_peak(load, *args):
    """``(load(*args), peak bytes tracemalloc saw meanwhile)`` (numpy reports to it)."""
    tracemalloc.start()
    try:
        result = load(*args)
        return result, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def _rig_with_weights(tmp_path, name, *, joints=None, weights=None, **mesh_options):
    """The chain rig plus a second strip mesh whose JOINTS_0/WEIGHTS_0 are given."""
    b = GltfBuilder()
    chain_rig(b)
    j, w = strip_weights()
    mesh = b.mesh(STRIP, STRIP_FACES, joints=[j if joints is None else joints],
                  weights=[w if weights is None else weights], name="bad", **mesh_options)
    b.node("bad", mesh=mesh, skin=0)
    return b.write(tmp_path / name)


# -- item 2: component types of JOINTS_n / WEIGHTS_n --------------------------------------------


@pytest.mark.parametrize("component, normalized, message", [
    ("f4", False, r"JOINTS_0 accessor \d+ is FLOAT; the glTF spec allows UNSIGNED_BYTE or "
                  r"UNSIGNED_SHORT"),
    ("u4", False, r"JOINTS_0 accessor \d+ is UNSIGNED_INT"),
    ("i1", False, r"JOINTS_0 accessor \d+ is BYTE"),
])
def test_joints_of_a_component_type_the_spec_forbids_are_refused(tmp_path, component,
                                                                 normalized, message):
    path = _rig_with_weights(tmp_path, "j.gltf", joint_component=component)
    with pytest.raises(CharacterError, match=rf"j\.gltf: mesh 1 primitive 0: {message}"):
        load_character(path)


@pytest.mark.parametrize("component, normalized, message", [
    ("u1", False, r"WEIGHTS_0 accessor \d+ is UNSIGNED_BYTE; the glTF spec allows FLOAT, or "
                  r"normalized UNSIGNED_BYTE / UNSIGNED_SHORT"),
    ("i2", True, r"WEIGHTS_0 accessor \d+ is normalized SHORT"),
    ("u4", False, r"WEIGHTS_0 accessor \d+ is UNSIGNED_INT"),
])
def test_weights_of_a_component_type_the_spec_forbids_are_refused(tmp_path, component,
                                                                  normalized, message):
    _, w = strip_weights()
    path = _rig_with_weights(tmp_path, "w.gltf", weights=w if normalized else (w > 0.5) * 1,
                             weight_component=component, weight_normalized=normalized)
    with pytest.raises(CharacterError, match=rf"w\.gltf: mesh 1 primitive 0: {message}"):
        load_character(path)


def test_allowed_component_types_still_load(tmp_path):
    for joint, weight in (("u1", "u1"), ("u2", "u2"), ("u1", "f4")):
        path = _rig_with_weights(tmp_path, f"{joint}{weight}.gltf", joint_component=joint,
                                 weight_component=weight, weight_normalized=weight != "f4")
        assert len(load_character(path).meshes) == 2


# -- item 6: a negative joint index ---------------------------------------------------------


def test_negative_joint_index_is_refused_not_wrapped_to_the_last_joint(tmp_path):
    j, _ = strip_weights()
    j = j.copy()
    j[4, 0] = -1
    path = _rig_with_weights(tmp_path, "neg.gltf", joints=j)
    doc = json.loads(path.read_text())
    # a file that writes signed bytes anyway: the type check is the spec's rule, and the
    # index check below it must not let numpy's negative indexing pick the last joint
    with pytest.raises(CharacterError, match=r"JOINTS_0 accessor \d+ is SHORT"):
        doc["accessors"][doc["meshes"][1]["primitives"][0]["attributes"]["JOINTS_0"]][
            "componentType"] = 5122
        path.write_text(json.dumps(doc))
        load_character(path)


# -- items 2 and 3: accessors without a bufferView ------------------------------------------


@pytest.mark.parametrize("count", [150_000_000, 10**12])
def test_huge_accessor_without_buffer_view_is_refused_before_allocating(tmp_path, count):
    b = GltfBuilder()
    chain_rig(b)
    weights = b.doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"]
    b.doc["accessors"][weights].pop("bufferView")
    b.doc["accessors"][weights]["count"] = count
    path = b.write(tmp_path / "zeros.gltf")
    assert path.stat().st_size < 5000
    with pytest.raises(CharacterError, match=rf"zeros\.gltf: accessor {weights}: {count} "
                       r"VEC4 elements without a bufferView \(zeros\) are over the limit of "
                       r"33554432 .*MAX_ZERO_VALUES"):
        tracemalloc.start()
        try:
            load_character(path)
        finally:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
    assert peak < 50e6, peak


def test_accessor_without_buffer_view_is_zeros(tmp_path):
    """A sparse POSITION over zeros still imports (the limit is far above real files)."""
    b = GltfBuilder()
    chain_rig(b)
    position = b.doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    b.doc["accessors"][position].pop("bufferView")
    b.sparse(position, np.arange(10), STRIP)
    character = load_character(b.write(tmp_path / "sparse.gltf"))
    np.testing.assert_array_equal(character.meshes[0].mesh.points, STRIP)


# -- item 2: the JSON ---------------------------------------------------------------------


def test_deeply_nested_json_is_one_line(tmp_path):
    b = GltfBuilder()
    chain_rig(b)
    path = b.write(tmp_path / "deep.gltf")
    text = path.read_text()
    depth = 100_000
    path.write_text(text[:-1] + ', "extras": ' + "[" * depth + "]" * depth + "}")
    with pytest.raises(CharacterError, match=r"deep\.gltf: invalid glTF JSON: nested deeper "
                       r"than the JSON parser's limit"):
        load_character(path)


def test_json_over_the_value_limit_is_refused_before_parsing(tmp_path, monkeypatch):
    b = GltfBuilder()
    chain_rig(b)
    b.doc["extras"] = {"junk": [[]] * 5000}
    path = b.write(tmp_path / "many.gltf")
    monkeypatch.setattr("warpskin.importers._gltf_json.MAX_JSON_VALUES", 4000)
    with pytest.raises(CharacterError, match=r"many\.gltf: glTF JSON holds about \d+ values, "
                       r"over the limit of 4000 \(MAX_JSON_VALUES\)"):
        load_character(path)


def test_json_over_the_size_limit_is_refused(tmp_path, monkeypatch):
    b = GltfBuilder()
    chain_rig(b)
    gltf_path = b.write(tmp_path / "big.gltf")
    glb_path = b.write(tmp_path / "big.glb")
    monkeypatch.setattr("warpskin.importers.gltf.MAX_JSON_BYTES", 1000)
    with pytest.raises(CharacterError, match=r"big\.gltf: glTF JSON of \d+ bytes is over the "
                       r"limit of 1000 \(MAX_JSON_BYTES\)"):
        load_character(gltf_path)
    with pytest.raises(CharacterError, match=r"big\.glb: GLB JSON chunk of \d+ bytes is over "
                       r"the limit of 1000"):
        load_character(glb_path)


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["nodes"][3].__setitem__("mesh", "0"), r"nodes\[3\]\.mesh must be an integer, "
                                                       r"got \"0\""),
    (lambda d: d["nodes"][0].__setitem__("children", [1.5]),
     r"nodes\[0\]\.children must be a list of integers, got 1\.5 at \[0\]"),
    (lambda d: d["accessors"][0].__setitem__("count", True), r"accessors\[0\]\.count must be "
                                                            r"an integer, got true"),
    (lambda d: d.__setitem__("nodes", {"0": {}}), r"nodes must be a list, got dict"),
    (lambda d: d["meshes"][0]["primitives"][0].__setitem__("attributes", []),
     r"meshes\[0\]\.primitives\[0\]\.attributes must be a JSON object, got list"),
    (lambda d: d["nodes"][1].__setitem__("translation", ["1", 0, 0]),
     r"nodes\[1\]\.translation must be a list of numbers"),
])
def test_fields_of_the_wrong_json_type_are_one_line(tmp_path, edit, message):
    b = GltfBuilder()
    chain_rig(b)
    path = b.write(tmp_path / "typed.gltf")
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(CharacterError, match=rf"typed\.gltf: {message}"):
        load_character(path)


def test_two_hundred_thousand_empty_nodes_import(tmp_path):
    """Parsed once, no per-object decoding: the rig beside 200,000 empty nodes imports."""
    b = GltfBuilder()
    chain_rig(b)
    first = len(b.doc["nodes"])
    b.doc["nodes"].extend({} for _ in range(200_000))
    b.doc["scenes"][0]["nodes"].extend(range(first, first + 200_000))
    path = b.write(tmp_path / "nodes.glb")
    assert path.stat().st_size > 1_000_000
    character = load_character(path)
    assert list(character.skeleton.names) == ["root", "mid", "tip"]


# -- item 6: a skin joint outside the scene -----------------------------------------------


def test_skin_joint_outside_the_scene_warns_and_keeps_the_spec_meaning(tmp_path):
    """NODE_SKIN_NO_SCENE: joints keep their node-tree transforms, as the spec defines them."""
    b = GltfBuilder()
    holder = b.node("holder", root=False, translation=(5.0, 0.0, 0.0))
    root, mid, tip = chain_rig(b)
    b.doc["scenes"][0]["nodes"].remove(root)  # the joints hang under a node of no scene
    b.doc["nodes"][holder]["children"] = [root]
    b.animation([(mid, "rotation", [0.0, 1.0], [quat_z(0), quat_z(1)], "LINEAR")])
    path = b.write(tmp_path / "noscene.gltf")
    with pytest.warns(CharacterWarning, match=r"noscene\.gltf: skin 0: joint nodes 1, 2, 3 "
                      r"are not in the scene .*NODE_SKIN_NO_SCENE"):
        character = load_character(path)
    ours = evaluate(character, fps=4.0, frames=5)["strip"]
    for f in range(5):
        ref = reference_skinned_points(path, f / 4.0)[4]
        np.testing.assert_allclose(ours[f], ref, atol=2e-6)


# -- item 7: a zero quaternion in an animation --------------------------------------------


@pytest.mark.parametrize("interpolation", ["LINEAR", "CUBICSPLINE"])
def test_zero_quaternion_key_is_refused_at_import_naming_the_channel(tmp_path, interpolation):
    b = GltfBuilder()
    root, mid, tip = chain_rig(b)
    keys = np.array([quat_z(0), [0.0, 0.0, 0.0, 0.0], quat_z(1)])
    if interpolation == "CUBICSPLINE":
        keys = np.stack([np.zeros_like(keys), keys, np.zeros_like(keys)], axis=1).reshape(-1, 4)
    b.animation([(tip, "translation", [0.0, 1.0], [[0, 1, 0], [0, 2, 0]], "LINEAR"),
                 (mid, "rotation", [0.0, 0.5, 1.0], keys, interpolation)], "wave")
    path = b.write(tmp_path / "zeroq.gltf")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy RuntimeWarning either
        with pytest.raises(CharacterError, match=r"zeroq\.gltf: animation 0 channel 1: rotation "
                           r"key 1 \(node 1, mid\) is a zero quaternion"):
            load_character(path)


# -- item 5: float32 range --------------------------------------------------------------


def test_translations_beyond_float32_are_refused_naming_the_file(tmp_path):
    b = GltfBuilder()
    root = b.node("root", translation=(0.0, 3e38, 0.0))
    mid = b.node("mid", parent=root, translation=(0.0, 3e38, 0.0))
    joints, weights = strip_weights(2)
    mesh = b.mesh(STRIP, STRIP_FACES, joints=[joints], weights=[weights], name="strip")
    skin = b.skin([root, mid])
    b.node("strip", mesh=mesh, skin=skin)
    path = b.write(tmp_path / "huge.gltf")
    with pytest.raises(CharacterError, match=r"huge\.gltf: .*float32"):
        load_character(path)


@pytest.mark.parametrize("fmt", ["skel", "points"])
def test_joints_chained_past_float32_at_a_frame_stop_the_bake(tmp_path, capsys, fmt):
    """Each value fits float32, their sum at frame 2 does not: no ``inf`` in any file."""
    from warpskin.cli import main

    b = GltfBuilder()
    root, mid, tip = chain_rig(b)
    b.doc["nodes"][mid]["translation"] = [0.0, 3e38, 0.0]
    b.animation([(root, "translation", [0.0, 1.0], [[0, 0, 0], [0, 3e38, 0]], "LINEAR")])
    path = b.write(tmp_path / "runtime.gltf")
    out = tmp_path / "runtime.usda"
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no "overflow encountered in cast"
        code = main(["bake", str(path), "-o", str(out), "--format", fmt, "--fps", "2",
                     "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "float32" in err[0] and "nothing was written" in err[0]
    assert not out.exists()


# -- item 2: no traceback, whatever a field holds -----------------------------------------


def _json_paths(value, path=()):
    """Every key path of a JSON document (the first 3 items of each list)."""
    items = value.items() if isinstance(value, dict) else \
        enumerate(value[:3]) if isinstance(value, list) else ()
    for key, child in items:
        yield path + (key,)
        yield from _json_paths(child, path + (key,))


def test_every_field_deleted_or_of_the_wrong_type_is_one_line_or_loads(tmp_path):
    """958 variants of the animated chain rig; the code before this issue raised 51 TypeErrors,
    IndexErrors and AttributeErrors among them."""
    import copy

    from warpskin.errors import WarpskinError

    b = GltfBuilder()
    root, mid, tip = chain_rig(b)
    b.animation([(mid, "rotation", [0.0, 1.0], [quat_z(0), quat_z(1)], "LINEAR"),
                 (tip, "translation", [0.0, 1.0], [[0, 1, 0], [0, 2, 0]], "STEP")])
    doc = json.loads(b.write(tmp_path / "base.gltf").read_text())
    case = tmp_path / "case.gltf"
    unexpected = []
    for path in _json_paths(doc):
        if path[:3] == ("buffers", 0, "uri"):
            continue
        for variant in ("del", None, -1, 10**12, "x", [], {}, 1.5, True):
            edited = copy.deepcopy(doc)
            parent = edited
            for key in path[:-1]:
                parent = parent[key]
            if variant != "del":
                parent[path[-1]] = variant
            elif isinstance(parent, dict):
                del parent[path[-1]]
            else:
                continue
            case.write_text(json.dumps(edited))
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    load_character(case)
            except WarpskinError as exc:
                assert "\n" not in str(exc)
            except Exception as exc:  # noqa: BLE001 - what the test looks for
                unexpected.append((path, variant, f"{type(exc).__name__}: {exc}"))
    assert not unexpected, unexpected[:5]


# -- item 3: the JSON parsed once --------------------------------------------------------


def test_the_json_is_parsed_once_and_pygltflib_is_not_used(tmp_path, monkeypatch):
    import sys

    b = GltfBuilder()
    chain_rig(b)
    path = b.write(tmp_path / "once.glb")
    calls = []
    loads = json.loads
    monkeypatch.setattr(json, "loads", lambda *a, **k: calls.append(1) or loads(*a, **k))
    monkeypatch.setitem(sys.modules, "pygltflib", None)  # importing it would fail
    assert load_character(path).joint_count == 3
    assert len(calls) == 1


def test_the_document_reads_like_pygltflib(tmp_path):
    """Absent fields are None (lists empty), extensions/extras dicts, unread parts objects."""
    from warpskin.importers.gltf import read_gltf_document

    b = GltfBuilder()
    chain_rig(b)
    b.doc["materials"] = [{"name": "skin", "pbrMetallicRoughness": {"metallicFactor": 0.5}}]
    b.doc["nodes"][0]["extensions"] = {"VRMC_x": {"a": [1, {"b": 2}]}}
    doc, blob = read_gltf_document(b.write(tmp_path / "doc.glb"))
    node = doc.nodes[1]
    assert node.name == "mid" and node.mesh is None and node.matrix is None
    assert list(node.children) == [2] and list(doc.nodes[2].children) == []
    assert node.extensions == {} and node.extras == {}
    assert doc.nodes[0].extensions == {"VRMC_x": {"a": [1, {"b": 2}]}}
    assert doc.materials[0].pbrMetallicRoughness.metallicFactor == 0.5
    assert vars(doc.meshes[0].primitives[0].attributes).keys() == {"POSITION", "JOINTS_0",
                                                                   "WEIGHTS_0"}
    assert doc.accessors[0].sparse is None and doc.scene == 0 and len(blob) > 0


# -- item 3: one long channel is not padded into every channel --------------------------


def test_a_long_channel_beside_short_ones_costs_its_own_keys(tmp_path, rng):
    """40 two-key rotation channels and one of 50,000 keys: the sampler's key tables were
    padded to the longest channel for every channel (41 × 50,001 × 12 float64, 197 MB)."""
    from gltf_builder import reference_quat_matrix, reference_sample

    b = GltfBuilder()
    root, mid, tip = chain_rig(b, ibm=False)
    extra = [b.node(f"e{k}", parent=root, translation=(0.1 * k, 0.0, 0.0)) for k in range(40)]
    b.doc["skins"][0]["joints"] += extra
    long_times = np.linspace(0.0, 100.0, 50_000).astype(np.float32).astype(np.float64)
    long_keys = rng.normal(size=(50_000, 4))
    long_keys /= np.linalg.norm(long_keys, axis=1, keepdims=True)
    long_keys = long_keys.astype(np.float32).astype(np.float64)  # as the file stores them
    channels = [(mid, "rotation", long_times, long_keys, "LINEAR")]
    short = [quat_z(0.0), quat_z(1.0)]
    channels += [(e, "rotation", [0.0, 100.0], short, "LINEAR") for e in extra]
    b.animation(channels)
    path = b.write(tmp_path / "long.glb")
    character, peak = traced_peak(load_character, path)
    assert peak < 40e6, peak
    animation = character.clips[0].animation
    names = list(character.skeleton.names)
    for t in (0.0, 12.3456, 50.0, 99.99, 100.0):
        local = animation.sample_local(t)
        for node, keys, times in ((mid, long_keys, long_times), (extra[7], short, [0, 100])):
            want = reference_sample("LINEAR", "rotation", times, keys, t)
            got = local[names.index(b.doc["nodes"][node]["name"])][:3, :3]
            np.testing.assert_allclose(got, reference_quat_matrix(want), atol=1e-6)


def test_info_on_a_skinless_gltf_with_a_huge_zero_accessor_is_one_line(tmp_path, capsys):
    """Without a skin, ``info`` reads the file as a plain mesh through trimesh, which allocated
    the declared zeros (150M points: 22 GB and minutes before it was killed); the declared
    sizes are checked first. Just over the limit here, so a regression stays affordable."""
    from warpskin.cli import main

    b = GltfBuilder()
    b.node("plain", mesh=b.mesh(STRIP, STRIP_FACES))
    position = b.doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    accessor = b.doc["accessors"][position]
    for key in ("bufferView", "min", "max"):
        accessor.pop(key)
    accessor["count"] = 2**25 // 3 + 1
    path = b.write(tmp_path / "plain.gltf")
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "MAX_ZERO_VALUES" in err[0] and str(path) in err[0]
