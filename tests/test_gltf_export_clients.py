"""glTF export checked by real clients.

* the Khronos glTF-Validator (npm ``gltf-validator``): no error and no warning for every
  bundled scene and shared rig exported;
* three.js (npm ``three``: ``GLTFLoader``, ``AnimationMixer``, ``Mesh.getVertexPosition``, which
  applies the morph targets and ``SkinnedMesh.applyBoneTransform``) under Node: the same world
  positions as warpskin at frame times, to 1e-5 of the diagonal;
* warpskin's own importer: the export read back and baked gives the source bake to 1e-6 of the
  diagonal;
* Blender's glTF importer, where a Python with ``bpy`` is found (``tests/blender_client.py``:
  ``$WARPSKIN_BPY_PYTHON``, else this interpreter).

The Node scripts are ``tests/js/``; the tests skip when ``node`` or the packages are missing.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from blender_client import bpy_python_or_skip, run_blender_script
from conftest import shared_file

from warpskin.cli import main
from warpskin.exporters.gltf import stage_to_gltf
from warpskin.importers import load_character
from warpskin.scene import Evaluator
from warpskin.scenes import load_scene

ROOT = Path(__file__).resolve().parents[1]
JS = ROOT / "tests" / "js"
NODE_TIMEOUT = 300


def node_or_skip(package: str) -> str:
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed")
    if not (ROOT / "node_modules" / package / "package.json").is_file():
        pytest.skip(f"npm package {package} is not installed (./dev installs node_modules)")
    return node


def validate(path: Path) -> dict:
    """The validator's report of ``path``."""
    node = node_or_skip("gltf-validator")
    done = subprocess.run([node, str(JS / "validate.mjs"), str(path)], capture_output=True,
                          text=True, timeout=NODE_TIMEOUT, cwd=ROOT, check=False)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def assert_valid(path: Path) -> dict:
    report = validate(path)
    issues = report["issues"]
    bad = [m for m in issues["messages"] if m["severity"] <= 1]  # 0 error, 1 warning
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, bad
    return report


def three_positions(path: Path, times: list[float], tmp_path: Path, animation: int = 0):
    """three.js world positions: ``(times, vertices + nodes, 3)`` and the script's summary."""
    node = node_or_skip("three")
    out = tmp_path / f"{path.stem}.three.bin"
    done = subprocess.run([node, str(JS / "skin_positions.mjs"), str(path), str(animation),
                           str(out), *map(repr, times)], capture_output=True, text=True,
                          timeout=NODE_TIMEOUT, cwd=ROOT, check=False)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    return np.fromfile(out, dtype="<f8").reshape(len(times), -1, 3), summary


@dataclass
class Case:
    """One export: how to bake it and the scene warpskin evaluates for reference."""

    name: str
    args: list[str]
    scene: object  # () -> Scene (frames as the export's)
    skinned: bool = True


def _scene_case(name: str, frames: int, *options: str, morph: bool = False) -> Case:
    settings = dict(o.split("=") for o in options)
    args = [name, "--frames", str(frames)]
    for option in options:
        args += ["--set", option]
    if morph:
        args.append("--gltf-morph")
    return Case(f"{name}{'_morph' if morph else ''}", args,
                lambda: load_scene(name, frames=frames, **settings), skinned=not morph)


def _rig_case(file: str, frames: int | None = None) -> Case:
    def scene():
        return load_character(shared_file("rigged", file)).scene(frames=frames)

    args = [file]
    if frames is not None:
        args += ["--frames", str(frames)]
    return Case(Path(file).stem, args, scene)


SKELETAL = [
    _scene_case("chain_skinning", 8),
    _scene_case("candy_wrapper", 6, "method=lbs"),
    _scene_case("skeleton_auto_weights", 6, "method=lbs"),
    _scene_case("candy_wrapper", 4, morph=True),  # LBS and DQS side by side, as morph targets
    _scene_case("skeleton_auto_weights", 4, morph=True),
]
DEFORMERS = [_scene_case(name, 5) for name in (
    "global_rotation", "laplacian_smoothing", "normal_offset", "pig_front_bend",
    "pig_head_rigid", "pig_head_smooth", "pig_head_snout", "twist", "vertex_wave")]
for case in DEFORMERS:
    case.skinned = False
RIGS = [_rig_case("bcn_human.glb"), _rig_case("simple_skin.gltf")]


def export(case: Case, tmp_path: Path, suffix: str = ".glb") -> Path:
    args = list(case.args)
    if args[0].endswith((".glb", ".gltf")):
        args[0] = str(shared_file("rigged", args[0]))
    out = tmp_path / f"{case.name}{suffix}"
    assert main(["bake", *args, "-o", str(out), "--no-progress"]) == 0
    return out


def warpskin_world(scene, frames: list[int]) -> np.ndarray:
    """``(frames, V, 3)`` warpskin's points of every object, placed, in glTF's axes and units."""
    conversion = stage_to_gltf(scene.up_axis, scene.meters_per_unit)
    model = scene.finalize("cpu")
    state = model.state()
    evaluator = Evaluator(model)
    out = []
    for f in frames:
        evaluator.step(state, scene.timeline.at(f))
        rows = []
        for obj, buffers in zip(scene.objects, state.objects, strict=True):
            m = conversion @ obj.transform
            rows.append(buffers.points.numpy().astype(np.float64) @ m[:3, :3].T + m[:3, 3])
        out.append(np.concatenate(rows))
    return np.stack(out)


def world_diagonal(points: np.ndarray) -> float:
    flat = points.reshape(-1, 3)
    return float(np.linalg.norm(flat.max(axis=0) - flat.min(axis=0)))


def sample_frames(scene) -> list[int]:
    last = scene.timeline.frame_count - 1
    return sorted({0, last // 3, last // 2, (2 * last) // 3, last})


def order_like_scene(scene, summary) -> list[int]:
    """three.js mesh order → scene object order (by name)."""
    names = [m["name"] for m in summary["meshes"]]
    return [names.index(obj.name) for obj in scene.objects]


def check_three(case: Case, path: Path, tmp_path: Path) -> float:
    """Max difference three.js − warpskin over the sampled frames, over the diagonal."""
    scene = case.scene()
    frames = sample_frames(scene)
    expected = warpskin_world(scene, frames)
    got, summary = three_positions(path, [f / scene.timeline.fps for f in frames], tmp_path)
    counts = [m["vertices"] for m in summary["meshes"]]
    assert all(m["skinned"] == case.skinned for m in summary["meshes"]), summary["meshes"]
    starts = np.concatenate([[0], np.cumsum(counts)])
    pieces = [got[:, starts[k]:starts[k + 1]] for k in order_like_scene(scene, summary)]
    error = np.abs(np.concatenate(pieces, axis=1) - expected).max() / world_diagonal(expected)
    moved = np.abs(expected - expected[:1]).max() / world_diagonal(expected)
    assert moved > 1e-4, "the sampled frames must differ for the check to mean something"
    assert error < 1e-5, f"{case.name}: three.js differs by {error:.3g} of the diagonal"
    return error


# -- the validator ---------------------------------------------------------------------------


@pytest.mark.parametrize("case", SKELETAL + DEFORMERS + RIGS, ids=lambda c: c.name)
def test_validator_accepts_every_bundled_scene_and_shared_rig(case, tmp_path):
    assert_valid(export(case, tmp_path))


def test_validator_accepts_the_motion_capture_without_mesh(tmp_path):
    path = tmp_path / "cmu.glb"
    source = shared_file("rigged", "cmu_01_01.bvh")
    assert main(["bake", str(source), "--frames", "30", "-o", str(path), "--no-progress"]) == 0
    report = assert_valid(path)
    assert report["info"]["animationCount"] == 1 and not report["info"]["hasSkins"]


@pytest.mark.parametrize("embed", [False, True])
def test_validator_accepts_gltf_text_with_bin_or_embedded(embed, tmp_path):
    case = RIGS[0]
    args = [str(shared_file("rigged", "bcn_human.glb")), "--frames", "10"]
    out = tmp_path / "human.gltf"
    assert main(["bake", *args, "-o", str(out), "--no-progress",
                 *(["--gltf-embed"] if embed else [])]) == 0
    report = assert_valid(out)
    storage = {r["storage"] for r in report["info"]["resources"]}
    assert storage == ({"data-uri"} if embed else {"external"}), (case.name, storage)


def test_validator_reports_a_broken_export(tmp_path):
    """The check can fail: the same file with one weight changed gets an error."""
    path = export(SKELETAL[1], tmp_path)
    data = bytearray(path.read_bytes())
    doc_length = int.from_bytes(data[12:16], "little")
    doc = json.loads(data[20:20 + doc_length])
    weights = doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"]
    view = doc["bufferViews"][doc["accessors"][weights]["bufferView"]]
    start = 20 + doc_length + 8 + view["byteOffset"]
    data[start:start + 4] = np.float32(0.25).tobytes()  # vertex 0's weights no longer sum to 1
    path.write_bytes(bytes(data))
    report = validate(path)
    codes = {m["code"] for m in report["issues"]["messages"]}
    assert report["issues"]["numErrors"] >= 1 and "ACCESSOR_WEIGHTS_NON_NORMALIZED" in codes


# -- three.js ----------------------------------------------------------------------------------


@pytest.mark.parametrize("case", SKELETAL + RIGS + [DEFORMERS[-1], DEFORMERS[3]],
                         ids=lambda c: c.name)
def test_three_js_skins_like_warpskin(case, tmp_path):
    check_three(case, export(case, tmp_path), tmp_path)


def test_three_js_plays_the_motion_capture_like_warpskin(tmp_path):
    source = shared_file("rigged", "cmu_01_01.bvh")
    character = load_character(source)
    path = tmp_path / "cmu.glb"
    assert main(["bake", str(source), "--frames", "30", "-o", str(path), "--no-progress"]) == 0
    clip = character.clip()
    timeline = clip.timeline(None, 30)
    frames = [0, 15, 29]
    got, summary = three_positions(path, [f / timeline.fps for f in frames], tmp_path)
    conversion = stage_to_gltf(character.up_axis, character.meters_per_unit)
    skeleton = character.skeleton
    order = [summary["nodes"].index(name) for name in skeleton.names]
    expected = []
    for f in frames:
        world = conversion @ skeleton.world_transforms(clip.animation.sample_local(
            timeline.at(f)))
        expected.append(world[:, :3, 3])
    expected = np.stack(expected)
    size = world_diagonal(expected)
    assert np.abs(got[:, order] - expected).max() < 1e-5 * size
    assert np.abs(expected[-1] - expected[0]).max() > 1e-3 * size


# -- warpskin's importer -------------------------------------------------------------------------


@pytest.mark.parametrize("case", [c for c in SKELETAL + RIGS if c.skinned], ids=lambda c: c.name)
def test_warpskin_reads_the_export_back_and_bakes_the_same(case, tmp_path):
    path = export(case, tmp_path)
    scene = case.scene()
    frames = sample_frames(scene)
    expected = warpskin_world(scene, frames)
    character = load_character(path)
    again = character.scene(fps=scene.timeline.fps, frames=scene.timeline.frame_count)
    assert [o.mesh.vertex_count for o in again.objects] == \
        [o.mesh.vertex_count for o in scene.objects]
    got = warpskin_world(again, frames)
    error = np.abs(got - expected).max() / world_diagonal(expected)
    assert error < 1e-6, f"{case.name}: re-imported bake differs by {error:.3g} of the diagonal"


# -- Blender ---------------------------------------------------------------------------------------


def to_blender(points: np.ndarray) -> np.ndarray:
    """glTF's Y-up ``(..., 3)`` points in Blender's Z-up axes: ``(x, y, z) → (x, −z, y)``."""
    return np.stack([points[..., 0], -points[..., 2], points[..., 1]], axis=-1)


@pytest.mark.parametrize("case", [RIGS[0], SKELETAL[2], DEFORMERS[-1]], ids=lambda c: c.name)
def test_blender_plays_the_export_like_warpskin(case, tmp_path):
    """Blender's glTF importer: frame k plays warpskin's frame k, to 1e-5 of the size.

    Run in a Python with ``bpy`` (``tests/blender_client.py``; skipped without one) by
    ``tests/blender/evaluated_points.py``, the scene's frame rate set to the bake's first.
    Blender's vertex order is its own, so the points are compared as sets (nearest
    neighbours, both ways).
    """
    from scipy.spatial import cKDTree

    bpy_python_or_skip()
    path = export(case, tmp_path)
    scene = case.scene()
    frames = sample_frames(scene)
    expected = to_blender(warpskin_world(scene, frames))
    size = world_diagonal(expected)
    seen = run_blender_script("evaluated_points.py", path, ",".join(map(str, frames)),
                              scene.timeline.fps, cwd=tmp_path)
    names = {obj.name for obj in scene.objects}
    for k, frame in enumerate(frames):
        meshes = zip(seen["names"][str(frame)], seen["frames"][str(frame)], strict=True)
        got = np.concatenate([np.asarray(points) for name, points in meshes if name in names])
        assert got.shape == expected[k].shape
        apart = max(cKDTree(got).query(expected[k])[0].max(),
                    cKDTree(expected[k]).query(got)[0].max())
        assert apart < 1e-5 * size, f"frame {frame}: {apart / size:.3g} of the diagonal"
    assert np.abs(expected - expected[:1]).max() > 1e-3 * size


def test_three_js_plays_every_clip_of_an_all_clips_export(tmp_path):
    from test_gltf_export import two_clip_character

    from warpskin.exporters.gltf import export_gltf

    character = two_clip_character()
    scenes = [character.scene(c.name, fps=24) for c in character.clips]
    path = tmp_path / "clips.glb"
    export_gltf(scenes, path, clip_names=[c.name for c in character.clips])
    for number, scene in enumerate(scenes):
        frames = sample_frames(scene)
        expected = warpskin_world(scene, frames)
        got, summary = three_positions(path, [f / 24 for f in frames], tmp_path, number)
        assert [a["name"] for a in summary["animations"]] == ["bend", "twist"]
        vertices = got[:, :expected.shape[1]]  # then the joints
        assert np.abs(vertices - expected).max() < 1e-5 * world_diagonal(expected)
        assert np.abs(expected - expected[:1]).max() > 1e-3 * world_diagonal(expected)
