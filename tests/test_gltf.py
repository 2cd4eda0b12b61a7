"""glTF 2.0 import: the shared files, skins, samplers and every error, against numpy references.

References are independent of the importer: ``gltf_builder.reference_*`` read the files with
the standard library and numpy and evaluate the spec's formulas (node TRS, slerp, Hermite,
``G(joint) · IBM`` skinning) in plain loops; hand-computed values come from the glTF tutorial's
simple skin.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from conftest import shared_file
from gltf_builder import (
    GltfBuilder,
    glb_bytes,
    reference_sample,
    reference_skinned_points,
    reference_slerp,
)

from warpskin.character import CharacterError, CharacterWarning, NoRigError
from warpskin.importers import load_character
from warpskin.importers.gltf import sample_channel
from warpskin.scene import Evaluator


def rigged(name: str):
    """Path of a file in ``../shared/data/rigged`` (skips locally, fails in CI when missing)."""
    return shared_file("rigged", name)


def evaluate(character, *, clip=None, fps=24.0, frames=None, device="cpu", method="lbs"):
    """``{binding name: (F, V, 3)}`` points warpskin's kernels compute for a clip."""
    scene = character.scene(clip, fps=fps, frames=frames, method=method)
    model = scene.finalize(device)
    state = model.state()
    evaluator = Evaluator(model)
    out = {obj.name: [] for obj in scene.objects}
    for time in scene.timeline:
        evaluator.step(state, time)
        for obj, buffers in zip(scene.objects, state.objects, strict=True):
            out[obj.name].append(buffers.points.numpy().astype(np.float64))
    return {k: np.stack(v) for k, v in out.items()}


# -- a small test rig -----------------------------------------------------------------------

STRIP = np.array([[x, y, 0.0] for y in (0.0, 0.5, 1.0, 1.5, 2.0) for x in (0.0, 1.0)])
STRIP_FACES = np.array([[2 * r, 2 * r + 1, 2 * r + 3] for r in range(4)]
                       + [[2 * r, 2 * r + 3, 2 * r + 2] for r in range(4)])


def strip_weights(joint_count: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Row r of the strip blends joints ⌊r/2⌋ and ⌊r/2⌋ + 1 (a readable, smooth binding)."""
    joints = np.zeros((10, 4), dtype=np.int64)
    weights = np.zeros((10, 4))
    for v in range(10):
        y = STRIP[v, 1] * (joint_count - 1) / 2.0
        j = min(int(y), joint_count - 2)
        f = y - j
        joints[v, :2] = (j, j + 1)
        weights[v, :2] = (1 - f, f)
    return joints, weights


def chain_rig(b: GltfBuilder, *, ibm: bool = True, mesh_transform=None, names=None):
    """Three joints up +y (root, mid, tip), a strip mesh bound to them; returns joint nodes."""
    names = names or ["root", "mid", "tip"]
    root = b.node(names[0], translation=(0.0, 0.0, 0.0))
    mid = b.node(names[1], parent=root, translation=(0.0, 1.0, 0.0))
    tip = b.node(names[2], parent=mid, translation=(0.0, 1.0, 0.0))
    joints, weights = strip_weights()
    mesh = b.mesh(STRIP, STRIP_FACES, joints=[joints], weights=[weights], name="strip")
    bind = None
    if ibm:
        bind = np.stack([np.linalg.inv(_translation((0, y, 0))) for y in (0.0, 1.0, 2.0)])
    skin = b.skin([root, mid, tip], bind)
    b.node("strip", mesh=mesh, skin=skin, translation=mesh_transform)
    return root, mid, tip


def _translation(t) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = t
    return m


def quat_z(angle: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)])


def assert_matches_reference(path, character, *, fps, frames, animation=0, clip=None,
                             start=0.0, tol=2e-6, device="cpu"):
    ours = evaluate(character, clip=clip, fps=fps, frames=frames, device=device)
    doc = json.loads(path.read_text()) if path.suffix == ".gltf" else None
    names = None if doc is None else {i: n.get("name") for i, n in enumerate(doc["nodes"])}
    for f in range(frames):
        ref = reference_skinned_points(path, start + f / fps, animation)
        for node, points in ref.items():
            name = names[node] if names else None
            got = ours[name][f] if name in ours else next(iter(ours.values()))[f]
            size = np.ptp(points, axis=0).max()
            np.testing.assert_allclose(got, points, atol=tol * max(size, 1.0),
                                       err_msg=f"frame {f} node {node}")


# -- shared files -----------------------------------------------------------------------------


def test_simple_skin_structure_and_hand_computed_pose():
    path = rigged("simple_skin.gltf")
    character = load_character(path)
    assert character.joint_count == 2 and character.vertex_count == 10
    assert character.max_influences == 2
    (clip,) = character.clips
    assert clip.duration == pytest.approx(5.5) and clip.start == 0.0
    # inverse bind matrices translate by (-0.5, -1, 0) while the rest pose is at (0, 1, 0):
    # the bind is explicit and differs from the rest pose
    assert character.skeleton.explicit_bind
    np.testing.assert_allclose(character.skeleton.bind_world[0][:3, 3], [0.5, 1.0, 0.0])
    np.testing.assert_allclose(character.skeleton.rest_local[0][:3, 3], [0.0, 1.0, 0.0])
    points = evaluate(character, fps=1.0, frames=2)["mesh0"]
    rest = np.asarray(character.meshes[0].mesh.points)
    # t = 0: identity rotation, every vertex moved by G · IBM = T(-0.5, 0, 0)
    np.testing.assert_allclose(points[0], rest + [-0.5, 0.0, 0.0], atol=1e-6)
    # t = 1 s: key 2, rotation (0, 0, 0.707, 0.707) = 90° about z on joint 2
    #   vertex 9 (1, 2, 0), weight 1 on joint 2: T(0,1,0) Rz90 (0.5, 1, 0) = (-1, 1.5, 0)
    #   vertex 4 (0, 1, 0), 0.5 / 0.5: ((-0.5, 1, 0) + (0, 0.5, 0)) / 2 = (-0.25, 0.75, 0)
    np.testing.assert_allclose(points[1][9], [-1.0, 1.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(points[1][4], [-0.25, 0.75, 0.0], atol=1e-6)
    np.testing.assert_allclose(points[1][0], [-0.5, 0.0, 0.0], atol=1e-6)  # joint 1 only


def test_simple_skin_matches_reference_skinning():
    path = rigged("simple_skin.gltf")
    assert_matches_reference(path, load_character(path), fps=4.0, frames=23)


def test_bcn_human_imports_bakes_and_matches_reference():
    path = rigged("bcn_human.glb")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        character = load_character(path)
    assert [str(w.message).count("materials") for w in caught] == [1]  # warned once
    assert character.joint_count == 54 and character.vertex_count == 3014
    assert [b.name for b in character.meshes] == ["Torso", "Head", "Legs"]
    assert character.max_influences == 3
    (clip,) = character.clips
    assert clip.duration == pytest.approx(3.3, abs=1e-6) and clip.frame_rate == 30.0
    assert clip.default_frames(30.0) == 100
    for binding in character.meshes:
        w = binding.weights.joint_weights.astype(np.float64)
        np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-6)
        assert (w >= 0).all()
    # the independent reference at a few clip times (all three meshes)
    ours = evaluate(character, fps=30.0, frames=100)
    from gltf_builder import reference_document
    doc, _ = reference_document(path)
    for f in (0, 17, 50, 99):
        ref = reference_skinned_points(path, f / 30.0 + clip.start)
        for node, points in ref.items():
            name = doc["nodes"][node]["name"]
            np.testing.assert_allclose(ours[name][f], points, atol=2e-6 * 2.0, err_msg=name)
    # the clip moves the body (it jumps): not a rest pose throughout
    assert np.ptp(ours["Legs"][:, :, 1].mean(axis=1)) > 0.05


# -- skins, nodes, names ------------------------------------------------------------------------


@pytest.mark.parametrize("suffix,external", [(".glb", False), (".gltf", False), (".gltf", True)])
def test_containers_give_the_same_character(tmp_path, suffix, external):
    b = GltfBuilder()
    root, mid, tip = chain_rig(b)
    b.animation([(mid, "rotation", [0.0, 1.0], [quat_z(0.0), quat_z(1.0)], "LINEAR")], "bend")
    path = b.write(tmp_path / f"rig{suffix}", external=external)
    character = load_character(path)
    assert character.joint_count == 3 and [c.name for c in character.clips] == ["bend"]
    points = evaluate(character, fps=2.0, frames=3)["strip"]
    np.testing.assert_allclose(points[0], STRIP, atol=1e-6)  # bind = rest: identity at t=0
    if path.suffix == ".gltf":
        assert_matches_reference(path, character, fps=2.0, frames=3)


def test_mesh_node_transform_is_ignored_and_absent_ibm_is_identity(tmp_path):
    b = GltfBuilder()
    root, mid, tip = chain_rig(b, ibm=False, mesh_transform=(5.0, 0.0, 0.0))
    b.animation([(mid, "rotation", [0.0, 1.0], [quat_z(0.0), quat_z(0.7)], "LINEAR")])
    path = b.write(tmp_path / "noibm.gltf")
    character = load_character(path)
    np.testing.assert_allclose(character.skeleton.bind_world, np.repeat(np.eye(4)[None], 3, 0))
    assert_matches_reference(path, character, fps=4.0, frames=5)
    # identity IBMs: at t = 0 each vertex is carried by its joints' world transforms
    points = evaluate(character, fps=1.0, frames=1)["strip"][0]
    joints, weights = strip_weights()
    offsets = np.array([0.0, 1.0, 2.0])
    expected = STRIP + (weights[:, :2] * offsets[joints[:, :2]]).sum(1)[:, None] * [0, 1, 0]
    np.testing.assert_allclose(points, expected, atol=1e-6)


def test_matrix_nodes_equal_trs_nodes(tmp_path):
    rotation = np.array([0.2, -0.1, 0.3, 0.9])
    rotation /= np.linalg.norm(rotation)
    results = []
    for use_matrix in (False, True):
        b = GltfBuilder()
        if use_matrix:
            from warpskin.transforms import trs_matrix
            root = b.node("root", matrix=trs_matrix((0.1, 0.2, 0.3), rotation, 1.5))
        else:
            root = b.node("root", translation=(0.1, 0.2, 0.3), rotation=rotation, scale=(1.5,) * 3)
        mid = b.node("mid", parent=root, translation=(0, 1, 0))
        joints, weights = strip_weights(2)
        mesh = b.mesh(STRIP, STRIP_FACES, joints=[joints], weights=[weights], name="strip")
        skin = b.skin([root, mid], np.stack([np.eye(4), _translation((0, -1, 0))]))
        b.node("strip", mesh=mesh, skin=skin)
        b.animation([(mid, "rotation", [0.0, 1.0], [quat_z(0.0), quat_z(1.2)], "LINEAR")])
        path = b.write(tmp_path / f"m{use_matrix}.gltf")
        character = load_character(path)
        assert_matches_reference(path, character, fps=4.0, frames=5)
        results.append(evaluate(character, fps=4.0, frames=5)["strip"])
    np.testing.assert_allclose(results[0], results[1], atol=1e-6)


def test_animated_non_joint_ancestor_becomes_a_joint(tmp_path):
    b = GltfBuilder()
    armature = b.node("Armature", translation=(0.0, 0.0, 0.0))
    still = b.node("Still", parent=armature)  # identity, not animated: dropped
    root = b.node("root", parent=still, translation=(0.0, 0.0, 0.0))
    mid = b.node("mid", parent=root, translation=(0.0, 1.0, 0.0))
    tip = b.node("tip", parent=mid, translation=(0.0, 1.0, 0.0))
    joints, weights = strip_weights()
    mesh = b.mesh(STRIP, STRIP_FACES, joints=[joints], weights=[weights], name="strip")
    bind = np.stack([np.linalg.inv(_translation((0, y, 0))) for y in (0.0, 1.0, 2.0)])
    skin = b.skin([root, mid, tip], bind)
    b.node("strip", mesh=mesh, skin=skin)
    b.animation([
        (armature, "translation", [0.0, 1.0], [[0, 0, 0], [2.0, 0.5, 0]], "LINEAR"),
        (mid, "rotation", [0.0, 1.0], [quat_z(0.0), quat_z(0.9)], "LINEAR"),
    ])
    path = b.write(tmp_path / "ancestor.gltf")
    character = load_character(path)
    assert character.skeleton.names == ("Armature", "root", "mid", "tip")
    assert_matches_reference(path, character, fps=4.0, frames=5)
    end = evaluate(character, fps=1.0, frames=2)["strip"][1]
    np.testing.assert_allclose(end[0], [2.0, 0.5, 0.0], atol=1e-6)  # root-only vertex moves


def test_names_become_unique_identifiers(tmp_path):
    b = GltfBuilder()
    chain_rig(b, names=["mixamorig:Hips", "mixamorig:Hips", "1st bone"])
    path = b.write(tmp_path / "names.glb")
    character = load_character(path)
    assert character.skeleton.names == ("mixamorig_Hips", "mixamorig_Hips_2", "_1st_bone")
    assert character.source_names == {
        "mixamorig_Hips": "mixamorig:Hips", "mixamorig_Hips_2": "mixamorig:Hips",
        "_1st_bone": "1st bone"}


def test_several_meshes_share_one_skeleton_and_unskinned_meshes(tmp_path):
    b = GltfBuilder()
    root, mid, tip = chain_rig(b)
    joints, weights = strip_weights()
    other = b.mesh(STRIP + [3.0, 0, 0], STRIP_FACES, joints=[joints], weights=[weights],
                   name="other")
    b.node("second", mesh=other, skin=0)
    prop = b.mesh(np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]]), np.array([[0, 1, 2]]),
                  name="prop")
    holder = b.node("holder", parent=tip, translation=(0.5, 0, 0))
    b.node("prop", parent=holder, mesh=prop)
    b.node("loose", mesh=prop)
    b.animation([(mid, "rotation", [0.0, 1.0], [quat_z(0.0), quat_z(np.pi / 2)], "LINEAR")])
    path = b.write(tmp_path / "multi.gltf")
    with pytest.warns(CharacterWarning, match="loose.*skipped"):
        character = load_character(path)
    assert [m.name for m in character.meshes] == ["strip", "second", "prop"]
    assert character.joint_count == 3
    assert_matches_reference(path, character, fps=1.0, frames=2)  # both skinned meshes
    out = evaluate(character, fps=1.0, frames=2)
    # the prop rides the tip rigidly: rest world = T(0.5, 2, 0); at t=1 mid turned 90° about z
    np.testing.assert_allclose(out["prop"][0][0], [0.5, 2.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(out["prop"][1][0], [-1.0, 1.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(out["prop"][1][1], [-1.0, 1.6, 0.0], atol=1e-6)


# -- influences ------------------------------------------------------------------------------


def _influence_file(tmp_path, count: int, name: str, **mesh_options):
    """A strip whose vertex v spreads over ``count`` influences of 10 joints in a chain."""
    rng = np.random.default_rng(count)
    b = GltfBuilder()
    nodes = [b.node("j0")]
    for k in range(1, 10):
        nodes.append(b.node(f"j{k}", parent=nodes[-1], translation=(0, 0.2, 0)))
    sets = (count + 3) // 4
    joints = np.zeros((10, 4 * sets), dtype=np.int64)
    weights = np.zeros((10, 4 * sets))
    for v in range(10):
        joints[v, :count] = rng.permutation(10)[:count]
        weights[v, :count] = rng.uniform(0.1, 1.0, count)
    weights /= weights.sum(1, keepdims=True)
    mesh = b.mesh(STRIP, STRIP_FACES, name="strip",
                  joints=[joints[:, 4 * s : 4 * s + 4] for s in range(sets)],
                  weights=[weights[:, 4 * s : 4 * s + 4] for s in range(sets)], **mesh_options)
    bind = np.stack([np.linalg.inv(_translation((0, 0.2 * k, 0))) for k in range(10)])
    b.node("strip", mesh=mesh, skin=b.skin(nodes, bind))
    b.animation([(nodes[k], "rotation", [0.0, 1.0], [quat_z(0.0), quat_z(0.3)], "LINEAR")
                 for k in range(0, 10, 2)])
    return b.write(tmp_path / name), joints, weights


def test_eight_influences_use_the_general_path(tmp_path):
    path, joints, weights = _influence_file(tmp_path, 7, "eight.gltf")
    character = load_character(path)
    w = character.meshes[0].weights
    assert w.influence_count == 7 and character.max_influences == 7
    assert (np.diff(w.joint_weights, axis=1) <= 0).all()  # sorted by weight
    assert_matches_reference(path, character, fps=2.0, frames=3)


def test_more_than_eight_influences_keep_the_largest(tmp_path):
    path, joints, weights = _influence_file(tmp_path, 10, "ten.gltf")
    with pytest.warns(CharacterWarning, match="more than 8 influences"):
        character = load_character(path)
    w = character.meshes[0].weights
    assert w.influence_count == 8
    names = character.skeleton.names
    for v in range(10):
        order = np.argsort(-weights[v])[:8]
        kept = weights[v, order] / weights[v, order].sum()
        np.testing.assert_allclose(w.joint_weights[v], kept, atol=1e-6)
        got = [names[j] for j in w.joint_indices[v]]
        assert got == [f"j{joints[v, k]}" for k in order]


def test_normalized_integer_weights_and_unnormalized_sums(tmp_path):
    b = GltfBuilder()
    root, mid, tip = chain_rig(b)
    joints, weights = strip_weights()
    scaled = weights * 2.0  # sums of 2: normalized on import, with one warning
    m = b.mesh(STRIP, STRIP_FACES, joints=[joints], weights=[scaled], name="twice")
    b.node("twice", mesh=m, skin=0)
    q = b.mesh(STRIP, STRIP_FACES, joints=[joints], weights=[weights], name="bytes",
               joint_component="u1", weight_component="u1", weight_normalized=True)
    b.node("bytes", mesh=q, skin=0)
    path = b.write(tmp_path / "norm.glb")
    with pytest.warns(CharacterWarning, match="do not sum to 1"):
        character = load_character(path)
    by_name = {m.name: m.weights.dense(3) for m in character.meshes}

    def dense(w):
        out = np.zeros((10, 3))
        for v in range(10):
            for c in range(4):
                out[v, joints[v, c]] += w[v, c]
        return out / out.sum(1, keepdims=True)

    np.testing.assert_allclose(by_name["twice"], dense(weights), atol=1e-6)
    # UNSIGNED_BYTE normalized: c / 255 (the spec's table), then renormalized
    stored = np.round(weights * 255) / 255
    np.testing.assert_allclose(by_name["bytes"], dense(stored), atol=1e-6)


# -- samplers --------------------------------------------------------------------------------

TIMES = np.array([0.0, 0.4, 1.0, 1.3])
PROBES = np.array([-0.5, 0.0, 0.1, 0.4, 0.55, 0.99, 1.0, 1.2, 1.3, 2.0])


def _rotations(rng, count):
    q = rng.normal(size=(count, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[2] = -q[2]  # a sign flip between keys: slerp must take the short arc
    return q


@pytest.mark.parametrize("interpolation", ["LINEAR", "STEP", "CUBICSPLINE"])
@pytest.mark.parametrize("path", ["translation", "rotation", "scale"])
def test_sampler_matches_spec_formulas(rng, interpolation, path):
    width = 4 if path == "rotation" else 3
    per_key = 3 if interpolation == "CUBICSPLINE" else 1
    if path == "rotation" and interpolation != "CUBICSPLINE":
        values = _rotations(rng, len(TIMES))
    else:
        values = rng.normal(size=(len(TIMES) * per_key, width))
    for t in PROBES:
        got = sample_channel(interpolation, path, TIMES, values, t)
        want = reference_sample(interpolation, path, TIMES, values, t)
        np.testing.assert_allclose(got, want, atol=1e-12, err_msg=f"t={t}")


def test_step_holds_until_the_next_key_and_lerp_is_linear():
    values = np.array([[0.0, 0, 0], [1.0, 2, 3], [4.0, 4, 4], [0.0, 0, 0]])
    np.testing.assert_allclose(sample_channel("STEP", "translation", TIMES, values, 0.39),
                               [0, 0, 0])
    np.testing.assert_allclose(sample_channel("STEP", "translation", TIMES, values, 0.4),
                               [1, 2, 3])
    np.testing.assert_allclose(sample_channel("LINEAR", "translation", TIMES, values, 0.7),
                               [2.5, 3, 3.5])
    # slerp of 0 and 90° about z halfway is 45°
    q = sample_channel("LINEAR", "rotation", [0.0, 1.0], [quat_z(0), quat_z(np.pi / 2)], 0.5)
    np.testing.assert_allclose(q, quat_z(np.pi / 4), atol=1e-12)
    np.testing.assert_allclose(reference_slerp(quat_z(0), quat_z(np.pi / 2), 0.5),
                               quat_z(np.pi / 4), atol=1e-12)


def test_cubic_spline_hermite_with_scaled_tangents():
    # one segment from 0 to 1 over 2 s, out-tangent 1/s at the start, in-tangent 0 at the end:
    # p(u) = (2u³ − 3u² + 1)·0 + 2(u³ − 2u² + u)·1 + (−2u³ + 3u²)·1 + 0
    values = np.array([[9.0, 9, 9], [0, 0, 0], [1, 1, 1], [0, 0, 0], [1, 1, 1], [9, 9, 9]])
    for u in (0.25, 0.5, 0.8):
        expected = 2 * (u**3 - 2 * u**2 + u) + (-2 * u**3 + 3 * u**2)
        got = sample_channel("CUBICSPLINE", "translation", [0.0, 2.0], values, 2.0 * u)
        np.testing.assert_allclose(got, [expected] * 3, atol=1e-12)


@pytest.mark.parametrize("interpolation", ["STEP", "CUBICSPLINE"])
def test_clip_samplers_through_the_skinning(tmp_path, rng, interpolation):
    b = GltfBuilder()
    root, mid, tip = chain_rig(b)
    times = np.array([0.5, 1.0, 1.75])  # the clip starts at 0.5 s
    if interpolation == "CUBICSPLINE":
        rot = np.concatenate([[rng.normal(size=4) * 0.2, quat_z(a), rng.normal(size=4) * 0.2]
                              for a in (0.0, 0.8, -0.4)])
        tr = rng.normal(size=(9, 3)) * 0.1
    else:
        rot = np.stack([quat_z(a) for a in (0.0, 0.8, -0.4)])
        tr = rng.normal(size=(3, 3)) * 0.1
    b.animation([(mid, "rotation", times, rot, interpolation),
                 (root, "translation", times, tr, interpolation),
                 (tip, "scale", times[:2], [[1, 1, 1], [1.5, 0.5, 2.0]], "LINEAR")], "c")
    path = b.write(tmp_path / f"{interpolation}.gltf")
    character = load_character(path)
    clip = character.clip("c")
    assert clip.start == 0.5 and clip.duration == pytest.approx(1.25)
    assert_matches_reference(path, character, fps=8.0, frames=11, start=0.5)


def test_constant_scale_channels_are_not_sampled_per_frame(tmp_path):
    """A scale keyed with one value is a constant track; the clip's sampler holds only the
    channels that change (here the rotation), and the pose still matches the spec's."""
    b = GltfBuilder()
    _, mid, tip = chain_rig(b)
    times = np.array([0.0, 0.5, 1.0])
    b.animation([(mid, "rotation", times, np.stack([quat_z(a) for a in (0.0, 0.6, 0.2)]),
                  "LINEAR"),
                 (tip, "scale", times, [[1.5, 1.5, 1.5]] * 3, "LINEAR")], "c")
    path = b.write(tmp_path / "constant.gltf")
    character = load_character(path)
    tracks = character.clip("c").animation.tracks
    scale = tracks[character.skeleton.index("tip")].scale
    np.testing.assert_array_equal(scale, [1.5, 1.5, 1.5])
    assert tracks[character.skeleton.index("mid")].rotation.sampler.count == 1
    assert_matches_reference(path, character, fps=8.0, frames=9)


# -- errors ----------------------------------------------------------------------------------


def _valid(tmp_path, suffix=".glb"):
    b = GltfBuilder()
    chain_rig(b)
    return b, b.write(tmp_path / f"ok{suffix}")


def test_error_truncated_and_wrong_magic_glb(tmp_path):
    _, path = _valid(tmp_path)
    data = path.read_bytes()
    cut = tmp_path / "cut.glb"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(CharacterError, match=r"cut\.glb: truncated GLB"):
        load_character(cut)
    (tmp_path / "tiny.glb").write_bytes(b"glT")
    with pytest.raises(CharacterError, match="truncated GLB: 3 bytes"):
        load_character(tmp_path / "tiny.glb")
    wrong = tmp_path / "wrong.glb"
    wrong.write_bytes(b"GLTF" + data[4:])
    with pytest.raises(CharacterError, match=r"wrong\.glb: not a GLB file \(magic"):
        load_character(wrong)


def test_error_missing_buffer_file(tmp_path):
    b = GltfBuilder()
    chain_rig(b)
    path = b.write(tmp_path / "ext.gltf", external=True)
    (tmp_path / "ext.bin").unlink()
    with pytest.raises(CharacterError, match=r"ext\.gltf: buffer 0: file 'ext\.bin' not found"):
        load_character(path)


def test_error_accessor_out_of_range(tmp_path):
    b = GltfBuilder()
    chain_rig(b)
    b.doc["accessors"][0]["count"] += 5  # POSITION runs past its buffer view
    path = b.write(tmp_path / "range.gltf")
    with pytest.raises(CharacterError, match=r"range\.gltf: accessor 0: .* out of range"):
        load_character(path)


def _edit_weights(tmp_path, name, edit):
    b = GltfBuilder()
    root, mid, tip = chain_rig(b)
    joints, weights = strip_weights()
    edit(joints, weights)
    mesh = b.mesh(STRIP, STRIP_FACES, joints=[joints], weights=[weights], name="bad")
    b.node("bad", mesh=mesh, skin=0)
    return b.write(tmp_path / name)


@pytest.mark.parametrize("case,edit,message", [
    ("index", lambda j, w: j.__setitem__((3, 1), 3), r"vertex 3 JOINTS_0 index 3 >= .* 3"),
    ("negative", lambda j, w: w.__setitem__((2, 0), -0.25), r"vertex 2 has a negative or NaN"),
    ("nan", lambda j, w: w.__setitem__((6, 1), np.nan), r"vertex 6 has a negative or NaN"),
    ("zero", lambda j, w: w.__setitem__(7, 0.0), r"vertex 7 has weights summing to 0"),
])
def test_error_bad_weights(tmp_path, case, edit, message):
    path = _edit_weights(tmp_path, f"{case}.gltf", edit)
    with pytest.raises(CharacterError, match=rf"{case}\.gltf: mesh 1 primitive 0: {message}"):
        load_character(path)


def test_error_singular_inverse_bind_matrix(tmp_path):
    b = GltfBuilder()
    root, mid, tip = chain_rig(b, ibm=False)
    singular = np.repeat(np.eye(4)[None], 3, axis=0)
    singular[1, 1, 1] = 0.0
    b.doc["skins"][0]["inverseBindMatrices"] = b.matrices(singular)
    path = b.write(tmp_path / "singular.gltf")
    with pytest.raises(CharacterError, match=r"singular\.gltf: skin 0: inverse bind matrix 1 "
                       r"\(joint node 1\) is singular"):
        load_character(path)


@pytest.mark.parametrize("case,edit,message", [
    # the first bad matrix is named, whichever check fails (all are checked together)
    ("first", lambda m: (m.__setitem__((2, 0, 0), 0.0), m.__setitem__((1, 3, 0), 0.5)),
     r"inverse bind matrix 1 \(joint node 1\) is singular or not affine \(det 1\)"),
    ("nan", lambda m: m.__setitem__((0, 2, 3), np.nan),
     r"inverse bind matrix 0 \(joint node 0\) is singular or not affine \(det 0\)"),
    ("row", lambda m: m.__setitem__((2, 3, 3), 2.0),
     r"inverse bind matrix 2 \(joint node 2\) is singular or not affine \(det 1\)"),
    ("tiny", lambda m: m.__setitem__((2, slice(0, 3), slice(0, 3)), 1e-5 * np.eye(3)),
     r"inverse bind matrix 2 \(joint node 2\) is singular or not affine \(det 1e-15\)"),
])
def test_error_inverse_bind_matrices_name_the_first_bad_one(tmp_path, case, edit, message):
    b = GltfBuilder()
    chain_rig(b, ibm=False)
    matrices = np.repeat(np.eye(4)[None], 3, axis=0)
    edit(matrices)
    b.doc["skins"][0]["inverseBindMatrices"] = b.matrices(matrices)
    path = b.write(tmp_path / f"{case}.gltf")
    with pytest.raises(CharacterError, match=rf"{case}\.gltf: skin 0: {message}"):
        load_character(path)


def test_bind_pose_is_the_inverse_of_each_inverse_bind_matrix(tmp_path):
    b = GltfBuilder()
    chain_rig(b, ibm=False)
    rng = np.random.default_rng(7)
    matrices = np.repeat(np.eye(4)[None], 3, axis=0)
    matrices[:, :3, :3] += rng.uniform(-0.3, 0.3, (3, 3, 3))
    matrices[:, :3, 3] = rng.uniform(-2, 2, (3, 3))
    b.doc["skins"][0]["inverseBindMatrices"] = b.matrices(matrices)
    skeleton = load_character(b.write(tmp_path / "bind.gltf")).skeleton
    for k in range(3):  # reference: numpy's inverse of each matrix alone
        j = skeleton.names.index(("root", "mid", "tip")[k])
        stored = matrices[k].astype(np.float32).astype(np.float64)  # the accessor is float32
        np.testing.assert_allclose(skeleton.bind_world[j], np.linalg.inv(stored),
                                   atol=1e-12)


def test_error_unknown_clip_lists_the_clips(tmp_path):
    b = GltfBuilder()
    root, mid, tip = chain_rig(b)
    b.animation([(mid, "rotation", [0.0, 1.0], [quat_z(0), quat_z(1)], "LINEAR")], "wave")
    b.animation([(mid, "rotation", [0.0, 1.0], [quat_z(0), quat_z(-1)], "LINEAR")], "bow")
    character = load_character(b.write(tmp_path / "clips.glb"))
    with pytest.raises(CharacterError, match=r"clips\.glb: no clip named 'jump'; "
                       r"clips: 'wave', 'bow'"):
        character.scene("jump")


def test_errors_of_the_document(tmp_path):
    bad = tmp_path / "bad.gltf"
    bad.write_text("{not json")
    with pytest.raises(CharacterError, match=r"bad\.gltf: invalid glTF JSON"):
        load_character(bad)
    old = tmp_path / "old.gltf"
    old.write_text(json.dumps({"asset": {"version": "1.0"}}))
    with pytest.raises(CharacterError, match="only glTF 2.0"):
        load_character(old)
    draco = tmp_path / "draco.glb"
    draco.write_bytes(glb_bytes({"asset": {"version": "2.0"},
                                 "extensionsRequired": ["KHR_draco_mesh_compression"]}, b""))
    with pytest.raises(CharacterError, match="unsupported glTF extensions"):
        load_character(draco)
    plain = tmp_path / "plain.glb"
    b = GltfBuilder()
    b.node("m", mesh=b.mesh(STRIP, STRIP_FACES))
    b.write(plain)
    with pytest.raises(NoRigError, match="has no skin"):
        load_character(plain)


def test_cuda_and_cpu_skin_the_same(device):
    path = rigged("simple_skin.gltf")
    character = load_character(path)
    here = evaluate(character, fps=2.0, frames=12, device=device)["mesh0"]
    cpu = evaluate(character, fps=2.0, frames=12, device="cpu")["mesh0"]
    np.testing.assert_allclose(here, cpu, atol=1e-6)
