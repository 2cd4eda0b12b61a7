"""pxr.UsdValidation reports no errors on any kind of file warpskin writes."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PROJECT_DATA
from pxr import Usd, UsdGeom
from test_usd_skel import skinned_scene

from warpskin import Mesh
from warpskin.deform.influence import InfluenceSphere
from warpskin.deform.rigid import Rotate
from warpskin.scene import Scene
from warpskin.timeline import Timeline
from warpskin.usd import bake_scene, validate_file, validate_stage


def errors(path) -> list[str]:
    return [str(issue) for issue in validate_file(path) if issue.severity == "error"]


def deformer_scene() -> Scene:
    sphere = Mesh.load(PROJECT_DATA / "sphere.off")
    scene = Scene("validation", timeline=Timeline(3, 24.0))
    colors = np.linspace(0, 1, sphere.vertex_count)[:, None].repeat(3, axis=1)
    scene.add(sphere, deformers=[InfluenceSphere((0, 0.4, 0), 0.3, lambda t: t, name="cap"),
                                 Rotate(lambda t: t)], name="ball", display_color=colors,
              transform=np.diag([2.0, 2.0, 2.0, 1.0]))
    scene.add(Mesh.load(PROJECT_DATA / "cube_quad.off"), name="cube")
    return scene


@pytest.mark.parametrize("ext", [".usda", ".usdc"])
def test_point_cache_with_helpers_validates(tmp_path, ext):
    path = tmp_path / f"points{ext}"
    bake_scene(deformer_scene(), path, device="cpu")
    assert errors(path) == []


@pytest.mark.parametrize("fmt", ["points", "skel", "both"])
@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_skeletal_files_validate(tmp_path, fmt, method):
    path = tmp_path / f"{fmt}_{method}.usda"
    bake_scene(skinned_scene(method), path, device="cpu", format=fmt)
    assert errors(path) == []


def test_validation_reports_what_is_wrong(tmp_path):
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.Mesh.Define(stage, "/m")
    names = {issue.name for issue in validate_stage(stage) if issue.severity == "error"}
    assert {"MissingDefaultPrim", "MissingUpAxisMetadata", "MissingMetersPerUnitMetadata"} <= names
    unreadable = tmp_path / "broken.usda"
    unreadable.write_text("#usda 1.0\n def Xform \"x\" {\n")
    assert errors(unreadable)
