"""The forms a crowd is written in, and which clients play them.

``instancing="instanceable"`` (the default) shares one prototype per rig; Blender imports it
as collection instances of the prototype, whose skeleton has no animation, so every instance
stands still there. ``instancing="none"`` keeps the shared rig prims and references but binds
each instance's own skeleton to its animation: OpenUSD's skinning reproduces the crowd, and so
does Blender (checked where a Python with ``bpy`` is found: ``WARPSKIN_BPY_PYTHON`` or this one).
"""

from __future__ import annotations

import numpy as np
import pytest
from blender_client import bpy_python_or_skip, run_blender_script
from pxr import Sdf, Usd, UsdGeom, UsdSkel
from test_crowd import make_rigs, mixed_crowd, usd_instance_points

from warpskin.errors import SceneError
from warpskin.usd import bake_scene, validate_file


@pytest.fixture(scope="module")
def rigs():
    return make_rigs()


def test_instancing_none_binds_every_instance_and_usd_reproduces_the_crowd(tmp_path, rigs):
    crowd = mixed_crowd(rigs)
    path = tmp_path / "crowd.usdc"
    bake_scene(crowd, path, device="cpu", format="skel", instancing="none")
    assert [str(i) for i in validate_file(path) if i.severity == "error"] == []
    stage = Usd.Stage.Open(str(path))
    # the rig's data is written once still: one Skeleton definition per rig in the layer
    defined = []
    stage.GetRootLayer().Traverse("/", lambda path: defined.append(path))
    layer = stage.GetRootLayer()
    skeletons = [str(p) for p in defined if p.IsPrimPath()
                 and layer.GetPrimAtPath(p).typeName == "Skeleton"
                 and layer.GetPrimAtPath(p).specifier == Sdf.SpecifierDef]
    assert sorted(skeletons) == ["/mixed/rigs/pig/skeleton", "/mixed/rigs/wrapper/skeleton"]
    model = crowd.finalize("cpu")
    for k, inst in enumerate(crowd.instances):
        prim = stage.GetPrimAtPath(f"/mixed/instances/{inst.name}")
        assert not prim.IsInstance() and prim.IsA(UsdSkel.Root)
        animation = [f"/mixed/animations/{inst.name}"]
        skeleton = prim.GetChild("skeleton")
        for bound in (prim, skeleton):  # the root and the instance's own skeleton
            targets = UsdSkel.BindingAPI(bound).GetAnimationSourceRel().GetTargets()
            assert [str(t) for t in targets] == animation
        if k not in (0, 2):
            continue
        part = crowd.rigs[inst.rig].parts[0]
        size = part.mesh.diagonal * np.abs(inst.transform[:3, :3]).max()
        for time in crowd.timeline:
            model.step(time)
            got = usd_instance_points(stage, str(prim.GetPath()), part.name, time.frame)
            np.testing.assert_allclose(got, model.instance_points(k), atol=1e-5 * size)


def test_instancing_is_refused_for_scenes_that_are_not_crowds(tmp_path, rigs):
    from warpskin.scenes import load_scene

    scene = load_scene("twist")
    with pytest.raises(SceneError, match="instancing applies to crowds"):
        bake_scene(scene, tmp_path / "twist.usda", device="cpu", instancing="none")
    with pytest.raises(SceneError, match="unknown instancing 'shared'"):
        bake_scene(mixed_crowd(rigs), tmp_path / "c.usda", device="cpu", instancing="shared")


def test_blender_plays_instancing_none_and_not_the_instanceable_form(tmp_path, rigs):
    bpy_python_or_skip()
    crowd = mixed_crowd(rigs)
    frames = [1, 3]
    seen = {}
    for instancing in ("instanceable", "none"):
        path = tmp_path / f"{instancing}.usdc"
        bake_scene(crowd, path, device="cpu", format="both", instancing=instancing)
        seen[instancing] = run_blender_script("evaluated_points.py", path,
                                              ",".join(map(str, frames)), cwd=tmp_path)
    # the instanceable form: collection instances of still prototypes (Blender 5.0)
    still = seen["instanceable"]
    assert still["instancers"] == len(crowd.instances) and still["with_action"] == 0
    # instancing none: an animated armature per instance, every mesh where warpskin puts it
    played = seen["none"]
    assert played["instancers"] == 0
    assert played["armatures"] == played["with_action"] == len(crowd.instances)
    stage = Usd.Stage.Open(str(tmp_path / "none.usdc"))
    baked = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)
             and str(p.GetPath()).startswith("/mixed/baked/")]
    size = max(p.mesh.diagonal for rig in crowd.rigs.values() for p in rig.parts)
    for frame in frames:
        ours = [np.asarray(UsdGeom.Mesh(p).GetPointsAttr().Get(frame), float) for p in baked]
        ours = [np.c_[o[:, 0], -o[:, 2], o[:, 1]] for o in ours]  # Y-up to Blender's Z-up
        theirs = [np.asarray(m) for m in played["frames"][str(frame)]]
        assert len(theirs) == len(ours)
        for points in theirs:  # each Blender mesh is one of warpskin's instances
            error = min(np.abs(points - o).max() if o.shape == points.shape else np.inf
                        for o in ours)
            assert error <= 1e-5 * size * 1.5, f"frame {frame}: {error / size:.2e}"
