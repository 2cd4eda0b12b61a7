"""Every bundled scene builds, bakes a few frames on the CPU and writes a valid USD file."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import count_allocations
from pxr import Usd, UsdGeom

from warpskin.crowd import Crowd
from warpskin.errors import SceneError
from warpskin.scene import Scene
from warpskin.scenes import SCENES_DIR, find_scene, list_scenes, load_scene, scene_options
from warpskin.timeline import Timeline
from warpskin.usd import bake_scene, validate_file

SCENES = [info.name for info in list_scenes()]
FRAMES = 3


def test_every_lab_exercise_has_a_scene():
    assert set(SCENES) >= {
        "vertex_wave", "normal_offset", "laplacian_smoothing", "global_rotation", "twist",
        "pig_front_bend", "pig_head_rigid", "pig_head_smooth", "pig_head_snout",
        "skeleton_auto_weights", "candy_wrapper",
    }


@pytest.mark.parametrize("name", SCENES)
def test_scene_bakes_and_validates(tmp_path, name):
    scene = load_scene(name)
    assert isinstance(scene, Scene) and scene.description
    scene.timeline = Timeline(FRAMES, scene.timeline.fps)
    formats = ["points", "both"] if scene.skeletal else [None]
    for fmt in formats:
        path = tmp_path / f"{name}_{fmt}.usdc"
        result = bake_scene(scene, path, device="cpu", format=fmt)
        assert result.frames == FRAMES
        assert [str(i) for i in validate_file(path) if i.severity == "error"] == []
        stage = Usd.Stage.Open(str(path))
        meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
        assert meshes
        for obj in scene.objects:  # each object keeps its file's vertex order and faces
            prim = stage.GetPrimAtPath(f"/{scene.name}/{obj.name}/mesh")
            mesh = UsdGeom.Mesh(prim)
            faces = np.asarray(mesh.GetFaceVertexIndicesAttr().Get())
            np.testing.assert_array_equal(faces, obj.mesh.faces.ravel())
            points = np.asarray(mesh.GetPointsAttr().Get(FRAMES - 1))
            assert points.shape == (obj.mesh.vertex_count, 3) and np.isfinite(points).all()
            assert_stays_near_the_rest_pose(stage, scene, obj)


def assert_stays_near_the_rest_pose(stage, scene, obj) -> None:
    """Every baked frame's points lie within 3 rest bounding-box diagonals of the rest centre.

    The points checked are warpskin's own: the point cache, or the ``baked`` copy beside a rig.
    A rig alone (no evaluated points) is checked by tests/test_usd_skel.py.
    """
    rest = np.asarray(obj.mesh.points, dtype=np.float64)
    low, high = rest.min(axis=0), rest.max(axis=0)
    centre, diagonal = (low + high) / 2, float(np.linalg.norm(high - low))
    checked = 0
    for child in ("mesh", "baked"):
        prim = stage.GetPrimAtPath(f"/{scene.name}/{obj.name}/{child}")
        if not prim or not UsdGeom.Mesh(prim).GetPointsAttr().GetNumTimeSamples():
            continue
        for frame in range(FRAMES):
            points = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(frame), dtype=np.float64)
            far = float(np.linalg.norm(points - centre, axis=1).max())
            assert far <= 3.0 * diagonal, (
                f"{scene.name}/{obj.name}/{child} frame {frame}: a point lies {far:.3g} m from the "
                f"rest centre, more than 3 rest diagonals ({3 * diagonal:.3g} m)")
            checked += 1
    assert checked == FRAMES


def test_find_and_load_errors(tmp_path):
    with pytest.raises(SceneError, match="no scene named 'nope'; bundled scenes: candy_wrapper"):
        find_scene("nope")
    assert find_scene("twist") == SCENES_DIR / "twist.py"
    assert find_scene(str(SCENES_DIR / "twist.py")) == SCENES_DIR / "twist.py"
    with pytest.raises(SceneError, match="unknown option"):
        load_scene("twist", wings=2)
    assert "max_angle" in scene_options("twist")
    helper = tmp_path / "mine.py"
    helper.write_text('"""Mine."""\nfrom warpskin.scene import Scene\n'
                      'def build_scene(**options):\n'
                      '    return Scene("mine", description=str(options))\n')
    assert load_scene(str(helper), a=1).description == "{'a': 1}"
    assert [i.summary for i in list_scenes(tmp_path)] == ["Mine."]


@pytest.mark.parametrize("name", SCENES)
def test_scene_step_allocates_nothing_under_cpu_capture(name, monkeypatch):
    import warp as wp

    from warpskin.launch import single_threaded
    from warpskin.scene import Evaluator

    scene = load_scene(name)
    if isinstance(scene, Crowd):
        pytest.skip("a Crowd steps by CrowdModel.step: tests/test_crowd.py checks its capture")
    scene.timeline = Timeline(FRAMES, scene.timeline.fps)
    model = scene.finalize("cpu")
    state = model.state()
    evaluator = Evaluator(model)
    evaluator.step(state, scene.timeline.at(0))
    allocations = count_allocations(monkeypatch)
    with single_threaded(), wp.ScopedCapture(device="cpu"):
        evaluator.step(state, scene.timeline.at(FRAMES - 1))
    assert allocations == []


CROSS_DEVICE = [
    ("pig_head_snout", {}),
    ("laplacian_smoothing", {}),
    ("skeleton_auto_weights", {"method": "dqs"}),
    ("chain_skinning", {"vertices": 40000}),  # large enough for split CPU launches
]


def baked(name: str, options: dict, path, device: str) -> tuple[Scene, np.ndarray]:
    from warpskin.usd import baked_points

    scene = load_scene(name, **options)
    scene.timeline = Timeline(FRAMES, scene.timeline.fps)
    bake_scene(scene, path, device=device, format="points")
    obj = scene.objects[0]
    return scene, baked_points(path, f"/{scene.name}/{obj.name}/mesh")


@pytest.mark.parametrize(("name", "options"), CROSS_DEVICE)
def test_bakes_agree_across_devices_and_thread_counts(tmp_path, name, options):
    """CPU bakes are bit-identical for any thread split; CUDA matches CPU to 1e-5 of the size."""
    import warp as wp

    from warpskin.launch import cpu_thread_count, set_cpu_thread_count

    scene, reference = baked(name, options, tmp_path / "cpu.usdc", "cpu")
    threads = cpu_thread_count()
    set_cpu_thread_count(1)
    try:
        _, single = baked(name, options, tmp_path / "cpu1.usdc", "cpu")
    finally:
        set_cpu_thread_count(threads)
    np.testing.assert_array_equal(single, reference)
    size = scene.objects[0].mesh.diagonal
    for device in wp.get_cuda_devices():
        _, other = baked(name, options, tmp_path / f"{device.alias}.usdc", device.alias)
        assert np.abs(other - reference).max() <= 1e-5 * size, f"{device.alias} differs from cpu"
