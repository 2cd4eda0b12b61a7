"""Every bundled scene builds, bakes a few frames on the CPU and writes a valid USD file."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd, UsdGeom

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
                      'def build_scene(**options):\n    return Scene("mine", description=str(options))\n')
    assert load_scene(str(helper), a=1).description == "{'a': 1}"
    assert [i.summary for i in list_scenes(tmp_path)] == ["Mine."]


@pytest.mark.parametrize("name", SCENES)
def test_scene_step_allocates_nothing_under_cpu_capture(name, monkeypatch):
    import warp as wp

    from warpskin.launch import single_threaded
    from warpskin.scene import Evaluator

    scene = load_scene(name)
    scene.timeline = Timeline(FRAMES, scene.timeline.fps)
    model = scene.finalize("cpu")
    state = model.state()
    evaluator = Evaluator(model)
    evaluator.step(state, scene.timeline.at(0))
    allocations = []
    for method in ("_init_new", "_init_from_data"):
        original = getattr(wp.array, method)

        def counting(self, *args, _original=original, _method=method, **kwargs):
            allocations.append(_method)
            return _original(self, *args, **kwargs)

        monkeypatch.setattr(wp.array, method, counting)
    with single_threaded(), wp.ScopedCapture(device="cpu"):
        evaluator.step(state, scene.timeline.at(FRAMES - 1))
    assert allocations == []
