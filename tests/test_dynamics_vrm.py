"""VRMC_springBone files: import, bake, info, and the reference implementation (three-vrm, Node)."""

from __future__ import annotations

import json
import shutil
import subprocess
import warnings

import numpy as np
import pytest
from spring_files import HAIR, HAIR_LENGTH, NODES, TAIL, write_spring_file

from warpskin.character import CharacterError, CharacterWarning
from warpskin.cli import main
from warpskin.dynamics import simulate_animation, simulate_clip
from warpskin.importers import load_character

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
PLAYER = ROOT / "tools" / "js" / "springbone_reference.mjs"
PACKAGE = ROOT / "node_modules" / "@pixiv" / "three-vrm-springbone" / "package.json"


def spring_file(tmp_path, name="springs.glb", **options):
    return write_spring_file(tmp_path / name, **options)


def test_import_reads_springs_colliders_groups_and_center(tmp_path):
    character = load_character(spring_file(tmp_path))
    springs = character.springs
    assert springs.summary() == [{"joints": HAIR, "colliders": 2},
                                 {"joints": TAIL, "colliders": 2}]
    hair, tail = springs.chains
    assert hair.link_count == 3 and np.allclose(hair.stiffness, 0.6)
    assert np.allclose(hair.drag, 0.25) and np.allclose(hair.hit_radius, 0.03)
    assert tail.center == "hips" and np.allclose(tail.gravity_dir, [0, -0.7, 0.3])
    shapes = [(c.shape, c.inside) for c in springs.colliders]
    assert shapes == [("sphere", False), ("capsule", False), ("plane", False), ("sphere", True)]
    assert np.allclose(springs.colliders[2].normal, [0, 1, 0.2])
    assert character.meshes == [] and set(NODES) <= set(character.skeleton.names)


def test_defaults_are_the_reference_implementations(tmp_path):
    def edit(doc):
        for joint in doc["extensions"]["VRMC_springBone"]["springs"][0]["joints"]:
            for key in ("dragForce", "stiffness", "hitRadius", "gravityDir"):
                joint.pop(key)

    hair = load_character(rewrite(spring_file(tmp_path), edit)).springs.chains[0]
    assert np.allclose(hair.drag, 0.4)  # three-vrm's default; the spec says 0.5
    assert np.allclose(hair.stiffness, 1.0) and np.allclose(hair.hit_radius, 0.0)
    assert np.allclose(hair.gravity_dir, [0, -1, 0])


def rewrite(path, edit):
    from gltf_builder import glb_bytes

    data = path.read_bytes()
    length = int.from_bytes(data[12:16], "little")
    doc = json.loads(data[20:20 + length])
    edit(doc)
    path.write_bytes(glb_bytes(doc, data[20 + length + 8:]))
    return path


def test_unknown_spec_version_or_unused_extension_is_ignored(tmp_path):
    path = rewrite(spring_file(tmp_path, "a.glb"), lambda d: d["extensions"][
        "VRMC_springBone"].update(specVersion="0.9"))
    with pytest.warns(CharacterWarning, match="unknown specVersion"):
        with pytest.raises(CharacterError, match="no skin"):  # nothing else makes it a rig
            load_character(path)
    path = rewrite(spring_file(tmp_path, "b.glb"), lambda d: d.pop("extensionsUsed"))
    with pytest.raises(CharacterError, match="no skin"):
        load_character(path)


def test_missing_references_are_skipped_with_a_warning(tmp_path):
    def edit(doc):
        ext = doc["extensions"]["VRMC_springBone"]
        ext["colliders"][0]["node"] = 99
        ext["springs"][0]["colliderGroups"] = [0, 7]

    path = rewrite(spring_file(tmp_path), edit)
    with pytest.warns(CharacterWarning) as caught:
        springs = load_character(path).springs
    messages = " | ".join(str(w.message) for w in caught)
    assert "collider 0 refers to node 99" in messages and "collider group 7" in messages
    assert springs.summary()[0]["colliders"] == 1


@pytest.mark.parametrize("edit, message", [
    (lambda ext: ext["springs"][0]["joints"][1].update(stiffness="stiff"),
     "spring 0 joint 1: stiffness must be a finite number, got 'stiff'"),
    (lambda ext: ext["springs"][0]["joints"][2].update(node=42),
     "spring 0 joint 2: node 42 does not exist"),
    (lambda ext: ext["colliders"][0]["shape"]["sphere"].update(radius=-1),
     "collider 0: collider on 'head': radius must be >= 0"),
])
def test_bad_numbers_are_one_line_errors(tmp_path, edit, message):
    path = rewrite(spring_file(tmp_path), lambda d: edit(d["extensions"]["VRMC_springBone"]))
    with pytest.raises(CharacterError, match=message) as info:
        load_character(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_info_lists_the_springs(tmp_path, capsys):
    path = spring_file(tmp_path)
    assert main(["info", str(path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["springs"] == [{"joints": HAIR, "colliders": 2},
                                  {"joints": TAIL, "colliders": 2}]
    assert summary["rig"]["joints"] == len(NODES)
    assert main(["info", str(path)]) == 0
    assert "hair1 > hair2 > hair3 > hair4 (2 colliders)" in capsys.readouterr().out


def skel_world_positions(path, names):
    """``(F, len(names), 3)`` joint world positions UsdSkel computes from the written rig."""
    from pxr import Usd, UsdSkel

    stage = Usd.Stage.Open(str(path))
    skel = next(UsdSkel.Skeleton(p) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    query = UsdSkel.Cache().GetSkelQuery(skel)
    order = [str(j).split("/")[-1] for j in query.GetJointOrder()]
    index = [order.index(n) for n in names]
    frames = int(stage.GetEndTimeCode()) + 1
    out = []
    for f in range(frames):
        world = np.array(query.ComputeJointSkelTransforms(Usd.TimeCode(f)))
        out.append(np.array([world[i][3][:3] for i in index]))  # row-vector matrices
    return np.array(out)


def test_bake_writes_the_simulated_rotations(tmp_path, capsys):
    path = spring_file(tmp_path, frames=61)
    out = tmp_path / "out.usda"
    assert main(["bake", str(path), "-o", str(out), "--fps", "60", "--no-progress"]) == 0
    stdout = capsys.readouterr().out
    assert "springs: 2 simulated (5 joints, 1 step(s) per frame" in stdout and "skel" in stdout
    written = skel_world_positions(out, NODES)
    character = load_character(path)
    clip = character.clip()
    _, worlds = simulate_animation(character.skeleton, clip.animation, character.springs,
                                   clip.timeline(60.0), record_world=True)
    index = [character.skeleton.index(n) for n in NODES]
    assert written.shape[0] == 61
    assert np.abs(written - worlds[:, index][..., :3, 3]).max() < 1e-4 * HAIR_LENGTH  # half3 scales
    still = tmp_path / "still.usda"
    assert main(["bake", str(path), "-o", str(still), "--fps", "60", "--no-dynamics",
                 "--no-progress"]) == 0
    kinematic = skel_world_positions(still, NODES)
    rest = [np.array([character.skeleton.world_transforms(clip.animation.sample_local(k / 60))[
        i, :3, 3] for i in index]) for k in range(61)]
    assert np.abs(kinematic - np.array(rest)).max() < 1e-4 * HAIR_LENGTH
    assert np.abs(written[:, NODES.index("hair4")] - kinematic[:, NODES.index("hair4")]).max() \
        > 0.05  # the springs did swing


def test_bake_substeps_and_settle(tmp_path, capsys):
    path = spring_file(tmp_path, frames=31)
    character = load_character(path)
    for args, substeps, settle in ((["--substeps", "3"], 3, 0.0), (["--settle", "0.5"], 1, 0.5)):
        out = tmp_path / f"o{substeps}.usda"
        assert main(["bake", str(path), "-o", str(out), "--fps", "30", "--no-progress",
                     *args]) == 0
        clip = character.clip()
        _, worlds = simulate_animation(character.skeleton, clip.animation, character.springs,
                                       clip.timeline(30.0), substeps=substeps, settle=settle,
                                       record_world=True)
        index = [character.skeleton.index(n) for n in NODES]
        error = np.abs(skel_world_positions(out, NODES) - worlds[:, index][..., :3, 3]).max()
        assert error < 1e-4 * HAIR_LENGTH  # half3 scales
    settled = simulate_clip(character, fps=30.0, settle=2.0)
    first = settled.clip().animation.sample_local(0.0)
    plain = simulate_clip(character, fps=30.0).clip().animation.sample_local(0.0)
    hair1 = character.skeleton.index("hair1")
    assert not np.allclose(first[hair1], plain[hair1], atol=1e-3)  # gravity has pulled it


@pytest.mark.parametrize("args, message", [
    (["--substeps", "0"], "substeps must be a whole number in 1..64"),
    (["--settle", "-1"], "settle must be 0..600 seconds"),
])
def test_bad_dynamics_options_exit_2(tmp_path, capsys, args, message):
    path = spring_file(tmp_path, frames=5)
    code = main(["bake", str(path), "-o", str(tmp_path / "o.usda"), "--no-progress", *args])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err


def test_points_follow_the_simulated_joints(tmp_path):
    path = spring_file(tmp_path, frames=41, mesh=True)
    character = load_character(path)
    assert [b.name for b in character.meshes] == ["hairbox"]
    simulated = simulate_clip(character, fps=60.0)
    scene = simulated.scene(fps=60.0)
    from warpskin.scene import Evaluator

    model = scene.finalize("cpu")
    state = model.state()
    evaluator = Evaluator(model)
    skel = character.skeleton
    hair1 = skel.index("hair1")
    anim = simulated.clip().animation
    mesh = character.meshes[0].mesh
    for time in scene.timeline:
        evaluator.step(state, time)
        world = skel.world_transforms(anim.sample_local(time.seconds))
        m = world[hair1] @ skel.inverse_bind[hair1]
        want = mesh.points @ m[:3, :3].T + m[:3, 3]
        assert np.abs(state.objects[0].points.numpy() - want).max() < 1e-5


def test_vrm_suffix_is_a_rig(tmp_path):
    path = spring_file(tmp_path, "model.vrm")
    assert load_character(path).springs is not None


def test_device_frame_steps_the_springs_like_the_simulator(tmp_path, device):
    from warpskin.device_frame import DeviceFrame
    from warpskin.dynamics import SpringSimulator

    path = spring_file(tmp_path, frames=61, mesh=True)
    character = load_character(path)
    clip = character.clip()
    timeline = clip.timeline(60.0)
    binding = character.meshes[0]
    frame = DeviceFrame(binding.mesh, character.skeleton, clip.animation, binding.weights,
                        timeline=timeline, device=device, springs=character.springs)
    sim = SpringSimulator(character.skeleton, clip.animation, character.springs, device)
    sim.reset(0.0)
    for k in range(40):
        frame.step()  # shows frame k after one spring step of 1/60 s
        sim.step(k / 60.0, 1 / 60.0)
        got = frame.skeleton_buffers.world.numpy()[:, :3, 3]
        assert np.abs(got - sim.world()[:, :3, 3]).max() < 1e-5


def node_available() -> bool:
    return shutil.which("node") is not None and PACKAGE.is_file()


def reference_positions(path, fps, frames, tmp_path):
    if not node_available():
        pytest.skip("node or node_modules/@pixiv/three-vrm-springbone is missing (./dev installs "
                    "them)")
    out = tmp_path / "reference.json"
    subprocess.run(["node", str(PLAYER), str(path), str(fps), str(frames), str(out)],
                   check=True, capture_output=True, timeout=300)
    return np.array(json.loads(out.read_text())["positions"])


@pytest.mark.parametrize("colliders, mesh", [(False, False), (True, False), (True, True)])
def test_matches_three_vrm_springbone(tmp_path, device, colliders, mesh):
    """The same glTF, root motion and dt in three-vrm: joint positions within 1e-4 chain."""
    path = spring_file(tmp_path, frames=300, colliders=colliders, mesh=mesh)
    reference = reference_positions(path, 60, 300, tmp_path)
    character = load_character(path)
    clip = character.clip()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, worlds = simulate_animation(character.skeleton, clip.animation, character.springs,
                                       clip.timeline(60.0, 300), device=device,
                                       record_world=True)
    index = [character.skeleton.index(n) for n in NODES]
    got = worlds[:, index][..., :3, 3]
    reference = reference[:, :len(NODES)]  # the skinned file has a mesh node after them
    assert reference.shape == got.shape == (300, len(NODES), 3)
    assert np.abs(got - reference).max() < 1e-4 * HAIR_LENGTH
    kinematic = np.array([character.skeleton.world_transforms(clip.animation.sample_local(
        k / 60))[index, :3, 3] for k in range(300)])
    assert np.abs(reference - kinematic).max() > 0.05  # the reference swings too


def test_reference_with_and_without_colliders_differ(tmp_path):
    """The colliders of the test file change the reference's motion (the test above can fail)."""
    with_c = reference_positions(spring_file(tmp_path, "c.glb", frames=300), 60, 300, tmp_path)
    without = reference_positions(spring_file(tmp_path, "n.glb", frames=300, colliders=False),
                                  60, 300, tmp_path)
    assert np.abs(with_c - without).max() > 0.01


def test_the_shared_humans_ponytail_swings(tmp_path):
    """Python springs on any joints: B_PTail1..3 of the shared human, baked through the CLI path."""
    from conftest import shared_file

    from warpskin.dynamics import SpringChain, SpringSet

    character = load_character(shared_file("rigged", "bcn_human.glb"))
    names = ["B_PTail1", "B_PTail2", "B_PTail3"]
    character.springs = SpringSet([SpringChain(names, tip=(0.05, 0, 0), stiffness=0.6,
                                               drag=0.2, gravity_power=0.4)])
    simulated = simulate_clip(character, fps=24.0, frames=40)
    skeleton = character.skeleton
    tail = skeleton.index("B_PTail3")
    gaps, lengths = [], []
    for k in range(40):
        world = skeleton.world_transforms(simulated.clip().animation.sample_local(k / 24))
        kinematic = skeleton.world_transforms(character.clip().animation.sample_local(k / 24))
        gaps.append(np.linalg.norm(world[tail, :3, 3] - kinematic[tail, :3, 3]))
        lengths.append(np.linalg.norm(world[tail, :3, 3] - world[tail - 1, :3, 3]))
        others = [j for j, n in enumerate(skeleton.names) if n not in names]
        assert np.allclose(world[others], kinematic[others], atol=1e-9)  # only the ponytail
    assert max(gaps) > 0.02
    rest = np.linalg.norm(skeleton.rest_local[tail][:3, 3])
    assert np.allclose(lengths, rest, rtol=1e-4)
    scene = simulated.scene(fps=24.0, frames=3)  # the meshes follow (a Scene, as for any clip)
    assert len(scene.objects) == len(character.meshes)


def test_batch_rig_jobs_simulate_the_springs(tmp_path):
    from warpskin.batch.jobs import Job
    from warpskin.batch.tasks import build_job_scene

    path = spring_file(tmp_path, frames=31, mesh=True)
    job = Job(1, "springs", str(path), "rig", tmp_path / "o.usda", fps=30.0)
    scene = build_job_scene(job)
    animation = scene.objects[0].skinning.animation
    character = load_character(path)
    want = simulate_clip(character, fps=30.0).clip().animation
    hair1 = character.skeleton.index("hair1")
    for k in (10, 30):
        assert np.allclose(animation.sample_local(k / 30)[hair1],
                           want.sample_local(k / 30)[hair1])
    kinematic = character.clip().animation.sample_local(1.0)[hair1]
    assert not np.allclose(animation.sample_local(1.0)[hair1], kinematic, atol=1e-3)


@pytest.mark.parametrize("human", [None, "missing.glb"])
def test_the_bundled_ponytail_scene(tmp_path, human):
    """`warpskin bake ponytail`: the human's ponytail, or a stand-in tail without the human."""
    from warpskin.animation import RotationKeys
    from warpskin.scenes import load_scene

    if human is None:
        from conftest import shared_file

        shared_file("rigged", "bcn_human.glb")
    options = {} if human is None else {"human": str(tmp_path / human)}
    scene = load_scene("ponytail", frames=12, **options)
    skinning = scene.objects[0].skinning
    names = skinning.skeleton.names
    simulated = {names[j] for j, t in skinning.animation.tracks.items()
                 if isinstance(t.rotation, RotationKeys)}
    expected = {"B_PTail1", "B_PTail2", "B_PTail3"} if human is None else \
        {"tail1", "tail2", "tail3", "tail4"}
    assert simulated == expected
    assert scene.timeline.frame_count == 12


@pytest.mark.parametrize("edit", [
    lambda ext: ext.update(springs="x"),
    lambda ext: ext.update(springs=[1, None, {"joints": "a"}]),
    lambda ext: ext.update(colliders=[None, 3, {"node": 1, "shape": "s"}]),
    lambda ext: ext["colliders"][0].update(extensions={
        "VRMC_springBone_extended_collider": {"specVersion": "1.0", "shape": 5}}),
    lambda ext: ext.update(colliderGroups=[{"colliders": "x"}, 5]),
    lambda ext: ext["springs"][0].update(colliderGroups=[True, -1, 99], center="x"),
])
def test_malformed_extensions_warn_instead_of_failing(tmp_path, edit):
    path = rewrite(spring_file(tmp_path), lambda d: edit(d["extensions"]["VRMC_springBone"]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CharacterWarning)
        character = load_character(path)  # no traceback: what is readable is read
    assert character.skeleton.joint_count >= 1


def test_a_joint_that_is_not_an_object_is_a_one_line_error(tmp_path):
    path = rewrite(spring_file(tmp_path), lambda d: d["extensions"]["VRMC_springBone"][
        "springs"][0].update(joints=[1, 2]))
    with pytest.raises(CharacterError, match=r"spring 0 joint 0: not an object \(1\)"):
        load_character(path)
