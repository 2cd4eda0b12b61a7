"""The Character model: explicit bind poses, scenes of clips, and a UsdSkel round trip.

OpenUSD's own skinning (``UsdSkel`` skinning query) of the rig warpskin writes for an imported
glTF character must reproduce warpskin's points: that checks that an explicit bind (inverse bind
matrices that are not the rest pose) is written as ``bindTransforms`` with the rest pose kept in
``restTransforms``.
"""

from __future__ import annotations

import numpy as np
import pytest
from gltf_builder import GltfBuilder
from pxr import Usd, UsdSkel
from test_gltf import STRIP, STRIP_FACES, chain_rig, evaluate, quat_z, rigged
from usd_checks import usd_skinned_points

from warpskin.character import WEIGHT_SOURCES, Character, CharacterError, SkinBinding
from warpskin.errors import SkeletonError
from warpskin.importers import is_rig_path, load_character
from warpskin.mesh import Mesh
from warpskin.skeleton import Skeleton
from warpskin.usd import bake_scene
from warpskin.usd.bake import baked_points


def _t(x, y, z):
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def test_skeleton_explicit_bind_is_reordered_and_used_for_skinning():
    rest = np.stack([_t(0, 1, 0), _t(0, 0, 0)])  # child listed first
    bind = np.stack([_t(3, 0, 0), _t(1, 0, 0)])
    skel = Skeleton(["child", "root"], ["root", None], rest, bind_world=bind)
    assert skel.names == ("root", "child") and skel.explicit_bind
    np.testing.assert_allclose(skel.bind_world, bind[[1, 0]])
    np.testing.assert_allclose(skel.inverse_bind, np.linalg.inv(bind[[1, 0]]))
    # at the rest pose the skinning matrices are FK(rest) · bind⁻¹, not the identity
    np.testing.assert_allclose(skel.skinning_matrices(skel.rest_local)[1], _t(-3, 1, 0))
    plain = Skeleton(["child", "root"], ["root", None], rest)
    assert not plain.explicit_bind
    np.testing.assert_allclose(plain.skinning_matrices(plain.rest_local),
                               np.repeat(np.eye(4)[None], 2, axis=0), atol=1e-12)
    with pytest.raises(SkeletonError, match=r"bind_world must have shape \(2, 4, 4\)"):
        Skeleton(["a", "b"], [None, "a"], rest, bind_world=np.eye(4))
    singular = bind.copy()
    singular[0, 0, 0] = 0
    with pytest.raises(SkeletonError, match="not invertible"):
        Skeleton(["a", "b"], [None, "a"], rest, bind_world=singular)


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_usdskel_reproduces_an_imported_rig_with_explicit_bind(tmp_path, method):
    character = load_character(rigged("simple_skin.gltf"))
    scene = character.scene(fps=2.0, method=method)
    assert scene.timeline.frame_count == 12  # round(5.5 · 2) + 1
    path = tmp_path / f"simple_{method}.usdc"
    bake_scene(scene, path, device="cpu", format="both")
    stage = Usd.Stage.Open(str(path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(f"/{scene.name}/mesh0/skeleton"))
    bind = np.array(skel.GetBindTransformsAttr().Get())
    rest = np.array(skel.GetRestTransformsAttr().Get())
    np.testing.assert_allclose(bind[0][3, :3], [0.5, 1.0, 0.0], atol=1e-9)  # row-vector USD
    np.testing.assert_allclose(rest[0][3, :3], [0.0, 1.0, 0.0], atol=1e-9)
    ours = baked_points(path, f"/{scene.name}/mesh0/baked")
    theirs = usd_skinned_points(path, f"/{scene.name}/mesh0", 12)
    np.testing.assert_allclose(ours, theirs, atol=1e-5 * 2.0)
    # and warpskin's points are the glTF spec's (see test_gltf), not the rest mesh
    assert np.abs(ours[4] - ours[0]).max() > 0.5


def test_usdskel_reproduces_the_shared_human(tmp_path):
    character = load_character(rigged("bcn_human.glb"))
    scene = character.scene(fps=10.0)
    path = tmp_path / "human.usdc"
    bake_scene(scene, path, device="cpu", format="both")
    frames = scene.timeline.frame_count
    assert frames == 34
    for name in ("Torso", "Head", "Legs"):  # one SkelRoot, Skeleton and SkelAnimation
        ours = baked_points(path, f"/{scene.name}/rig/baked/{name}")
        theirs = usd_skinned_points(path, f"/{scene.name}/rig", frames, mesh=name)
        np.testing.assert_allclose(ours, theirs, atol=1e-5 * 2.0, err_msg=name)
        assert np.abs(theirs - theirs[0]).max() > 0.01, name  # the mesh really moves


def test_scene_defaults_and_requests(tmp_path):
    b = GltfBuilder()
    root, mid, tip = chain_rig(b)
    b.animation([(mid, "rotation", [0.25, 1.25], [quat_z(0), quat_z(1)], "LINEAR")], "a")
    character = load_character(b.write(tmp_path / "c.glb"))
    clip = character.clip()
    assert clip.start == 0.25 and clip.duration == 1.0 and clip.frame_rate is None
    scene = character.scene()
    assert scene.timeline.fps == 24.0 and scene.timeline.frame_count == 25
    assert character.scene(fps=10, frames=3).timeline.frame_count == 3
    assert scene.up_axis == "Y" and scene.meters_per_unit == 1.0
    # frame k samples clip time k / fps: the last frame is the last key
    points = evaluate(character, fps=1.0, frames=2)["strip"]
    moved = evaluate(character, fps=1.0, frames=2)["strip"][1]
    np.testing.assert_allclose(points[0], STRIP, atol=1e-6)
    assert np.abs(moved - STRIP).max() > 0.3
    with pytest.raises(CharacterError, match="unknown weight source 'magic'"):
        character.scene(weights="magic")
    with pytest.raises(CharacterError, match="fps must be a finite number > 0"):
        character.scene(fps=0)
    assert character.info() == {"joints": 3, "max_influences": 2,
                                "clips": [{"name": "a", "duration": 1.0}],
                                "blend_shapes": []}


def test_distance_weights_replace_the_files(tmp_path):
    b = GltfBuilder()
    chain_rig(b)
    character = load_character(b.write(tmp_path / "w.glb"))
    assert "distance" in WEIGHT_SOURCES and "file" in WEIGHT_SOURCES
    scene = character.scene(weights="distance")
    model = scene.finalize("cpu")
    computed = model.objects[0].skinning.weights
    assert computed is not character.meshes[0].weights
    np.testing.assert_allclose(computed.joint_weights.sum(1), 1.0, atol=1e-6)


def test_characters_without_clips_or_meshes():
    skel = Skeleton(["a"], [None], np.eye(4)[None])
    mesh = Mesh(STRIP, STRIP_FACES)
    from warpskin.weights import SkinWeights

    character = Character("c", skel, [SkinBinding("m", mesh, SkinWeights.rigid(np.zeros(10)))])
    rest = character.scene()  # no clip: the rest pose, one frame
    assert rest.timeline.frame_count == 1
    with pytest.raises(CharacterError, match="has no animation clip"):
        character.scene("walk")
    with pytest.raises(CharacterError, match="has no mesh"):
        Character("m", skel).scene()
    assert is_rig_path("x.GLB") and is_rig_path("a.usda") and not is_rig_path("pig.off")
    with pytest.raises(CharacterError, match="not a rig file"):
        load_character("pig.off")
    with pytest.raises(CharacterError, match="no such file"):
        load_character("missing.glb")
