"""Crowds: the crowd kernels against numpy float64 and single characters; USD's own skinning."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from conftest import count_allocations
from pxr import Gf, Usd, UsdGeom, UsdSkel
from scipy.spatial.transform import Rotation

import warpskin.crowd as crowd_module
from warpskin.crowd import Crowd, CrowdClip, CrowdError, CrowdInstance, CrowdPart, CrowdRig
from warpskin.deform.skin import Skinning
from warpskin.errors import SceneError
from warpskin.mesh import Mesh
from warpskin.normals import vertex_normals
from warpskin.rigs import make_candy_wrapper, make_pig_rig
from warpskin.scenes import data_path
from warpskin.timeline import FrameTime, Timeline
from warpskin.usd import bake_scene, validate_file
from warpskin.weights import SkinWeights

PIG_SAMPLES = 41  # pose table of the pig's clip: clip times k / 40
WRAP_SAMPLES = 11


def placement(yaw: float, offset, scale: float = 1.0) -> np.ndarray:
    """(4, 4) T(offset) · R_y(yaw) · S(scale), built with scipy."""
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec((0.0, yaw, 0.0)).as_matrix() * scale
    m[:3, 3] = offset
    return m


@pytest.fixture(scope="module")
def rigs():
    return make_rigs()


def make_rigs() -> tuple[CrowdRig, CrowdRig]:
    """The pig (trot clip) and the candy wrapper (twist clip, not looping)."""
    pig = Mesh.load(data_path("pig.off"))
    pig_skeleton, pig_animation = make_pig_rig()
    pig_rig = CrowdRig("pig", pig_skeleton, [pig],
                       clips=[CrowdClip("trot", pig_animation, 1.0, samples=PIG_SAMPLES)])
    # twist 2 rad at most: at π a 50/50 LBS blend collapses to a line (no normal)
    mesh, skeleton, animation = make_candy_wrapper(sides=8, rings=9, twist=2.0)
    wrapper = CrowdRig("wrapper", skeleton, [mesh], weight_options={"influences": 2},
                       clips=[CrowdClip("twist", animation, 1.0, loop=False,
                                        samples=WRAP_SAMPLES)])
    return pig_rig, wrapper


def mixed_crowd(rigs, **options) -> Crowd:
    """Three pigs and two candy wrappers, interleaved: offsets, speeds, turns, one scaled."""
    pig, wrapper = rigs
    instances = [
        CrowdInstance("pig", "trot", 0.0, placement(0.0, (0, 0, 0))),
        CrowdInstance("wrapper", "twist", 0.2, placement(0.5, (2, 0, 0)), speed=0.5),
        CrowdInstance("pig", "trot", 0.35, placement(1.0, (0, 0, 3), 1.5), speed=2.0),
        ("pig", "trot", 0.9, placement(-2.0, (-1, 1, 0))),
        CrowdInstance("wrapper", "twist", 0.6, placement(-0.4, (3, 0, 2)), speed=1.0),
    ]
    return Crowd("mixed", [pig, wrapper], instances, timeline=Timeline(4, 8.0), **options)


# -- numpy float64 reference -----------------------------------------------------------------


def slerp(a: np.ndarray, b: np.ndarray, u: float) -> np.ndarray:
    """Shortest-path slerp of (J, 4) unit quaternions (x, y, z, w), float64."""
    dot = np.sum(a * b, axis=1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot).clip(-1.0, 1.0)
    theta = np.arccos(dot)
    small = theta < 1e-8
    s = np.where(small, 1.0, np.sin(theta))
    wa = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / s)
    wb = np.where(small, u, np.sin(u * theta) / s)
    q = wa * a + wb * b
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def reference_local(clip: CrowdClip, clip_time: float) -> np.ndarray:
    """(J, 4, 4) local matrices the crowd should use at ``clip_time`` (float64)."""
    samples = clip.sample_count()
    u = clip_time / clip.duration
    u = u - np.floor(u) if clip.loop else min(max(u, 0.0), 1.0)
    position = u * (samples - 1)
    lo = min(int(np.floor(position)), samples - 2)
    w = position - lo
    times = np.linspace(0.0, clip.duration, samples)
    ta, ra, sa = clip.animation.sample_trs(times[lo])
    tb, rb, sb = clip.animation.sample_trs(times[lo + 1])
    t = ta + w * (tb - ta)
    r = slerp(ra, rb, w)
    s = sa + w * (sb - sa)  # exact: the points never see the rig's half3 rounding
    local = np.repeat(np.eye(4)[None], len(t), axis=0)
    local[:, :3, :3] = Rotation.from_quat(r).as_matrix() * s[:, None, :]
    local[:, :3, 3] = t
    return local


def reference_instance(crowd: Crowd, index: int, seconds: float):
    """(V, 3) points and (V, 3) normals of one instance by FK + LBS in float64."""
    inst = crowd.instances[index]
    rig = crowd.rigs[inst.rig]
    clip = rig.clips[inst.clip]
    local = reference_local(clip, inst.offset + inst.speed * seconds)
    skeleton = rig.skeleton
    world = np.empty_like(local)
    for j, p in enumerate(skeleton.parents):
        world[j] = local[j] if p < 0 else world[p] @ local[j]
    skin = inst.transform @ world @ skeleton.inverse_bind
    points, normals = [], []
    for part in rig.parts:
        w = part.weights.joint_weights.astype(np.float64)
        w /= w.sum(axis=1, keepdims=True)
        blend = np.einsum("vk,vkij->vij", w, skin[part.weights.joint_indices])
        p = np.asarray(part.mesh.points, dtype=np.float32).astype(np.float64)
        points.append(np.einsum("vij,vj->vi", blend[:, :3, :3], p) + blend[:, :3, 3])
        n = vertex_normals(part.mesh, device="cpu").astype(np.float64)
        n = np.einsum("vji,vj->vi", np.linalg.inv(blend[:, :3, :3]), n)  # (L⁻¹)ᵀ n
        normals.append(n / np.linalg.norm(n, axis=1, keepdims=True))
    return np.concatenate(points), np.concatenate(normals)


def diagonal(crowd: Crowd) -> float:
    return max(p.mesh.diagonal for rig in crowd.rigs.values() for p in rig.parts)


# -- tests ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("seconds", [0.0, 0.137, 0.71])
def test_crowd_matches_a_numpy_float64_reference(device, rigs, seconds):
    crowd = mixed_crowd(rigs)
    model = crowd.finalize(device)
    model.step(seconds)
    points = model.points.numpy()
    normals = model.normals.numpy()
    tol = 1e-5 * diagonal(crowd) * 1.5  # the scaled instance
    for k in range(len(crowd.instances)):
        expected_points, expected_normals = reference_instance(crowd, k, seconds)
        rows = model.instance_slice(k)
        np.testing.assert_allclose(points[rows], expected_points, atol=tol)
        np.testing.assert_allclose(normals[rows], expected_normals, atol=2e-5)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)


def test_vertex_runs_give_bit_identical_results(device, rigs):
    """Runs of 1 (CUDA's), 5 (crossing instance boundaries) and 64 (the CPU's) vertices."""
    crowd = mixed_crowd(rigs)
    model = crowd.finalize(device)
    model.pose(0.3)
    results = []
    for run in (1, 5, 64):
        model.vertex_run = run
        model.points.zero_()
        model.skin()
        results.append((model.all_points(), model.normals.numpy().copy()))
    for points, normals in results[1:]:
        np.testing.assert_array_equal(points, results[0][0])
        np.testing.assert_array_equal(normals, results[0][1])
    expected, _ = reference_instance(crowd, 4, 0.3)
    np.testing.assert_allclose(results[0][0][model.instance_slice(4)], expected,
                               atol=1e-5 * diagonal(crowd))


def test_crowd_matches_single_character_skinning(device, rigs):
    """At clip times on the table's samples, every instance is its rig's own Skinning result."""
    crowd = mixed_crowd(rigs)
    model = crowd.finalize(device)
    seconds = 0.4  # clip times: 0.4, 0.4, 1.15, 1.3, 1.0 — all multiples of 1/40 and 1/10
    model.step(FrameTime(frame=0, seconds=seconds, t=0.0))
    for k, inst in enumerate(crowd.instances):
        rig = crowd.rigs[inst.rig]
        clip = rig.clips[inst.clip]
        part = rig.parts[0]
        clip_time = inst.offset + inst.speed * seconds
        clip_time = clip_time % 1.0 if clip.loop else min(clip_time, 1.0)
        single = Skinning(rig.skeleton, clip.animation, part.weights)
        single.bind(part.mesh, device)
        out = wp.empty(part.mesh.vertex_count, dtype=wp.vec3, device=device)
        single.apply(part.mesh.to_device(device).points, out, FrameTime(0, 0.0, clip_time))
        local = out.numpy().astype(np.float64)
        expected = local @ inst.transform[:3, :3].T + inst.transform[:3, 3]
        np.testing.assert_allclose(model.instance_points(k), expected,
                                   atol=1.5e-5 * part.mesh.diagonal)


def test_a_frame_is_three_launches_and_allocates_nothing(rigs, monkeypatch):
    crowd = mixed_crowd(rigs)
    model = crowd.finalize("cpu")
    model.step(0.1)
    launches = []
    original_launch = crowd_module.launch_elements
    monkeypatch.setattr(crowd_module, "launch_elements",
                        lambda *a, **k: launches.append(a[0]) or original_launch(*a, **k))
    allocations = []
    original_init = wp.array._init_new
    monkeypatch.setattr(wp.array, "_init_new",
                        lambda self, *a, **k: allocations.append(1) or original_init(self, *a, **k))
    model.step(0.2)
    monkeypatch.undo()
    assert allocations == []
    assert len(launches) == 3  # pose sampling, FK, skinning: for all five instances at once


def test_a_captured_frame_allocates_nothing_and_replays(rigs, monkeypatch):
    from warpskin.launch import single_threaded

    crowd = mixed_crowd(rigs)
    model = crowd.finalize("cpu")
    model.step(0.3)
    expected = model.all_points()
    model.step(0.0)
    allocations = count_allocations(monkeypatch)
    with single_threaded(), wp.ScopedCapture(device="cpu") as capture:
        model.step(0.3)
    monkeypatch.undo()
    assert allocations == []
    wp.capture_launch(capture.graph)
    np.testing.assert_array_equal(model.all_points(), expected)


def test_instances_of_one_clip_differ_only_by_phase_and_placement(rigs):
    pig = rigs[0]
    offsets = [0.0, 0.25, 0.5]
    crowd = Crowd("phases", [pig], [("pig", "trot", o, placement(0.0, (3 * k, 0, 0)))
                                    for k, o in enumerate(offsets)])
    model = crowd.finalize("cpu")
    model.step(0.25)  # instance 0 at clip time 0.25 = instance 1 at time 0
    first = model.instance_points(0)
    model.step(0.0)
    np.testing.assert_allclose(model.instance_points(1) - (3, 0, 0), first, atol=1e-6)
    assert np.abs(model.instance_points(2) - (6, 0, 0) - first).max() > 1e-3


def usd_instance_points(stage, prim_path: str, mesh_name: str, frame: int) -> np.ndarray:
    """(V, 3) crowd-space points UsdSkel computes for one instanced mesh at ``frame``."""
    prim = stage.GetPrimAtPath(prim_path)
    cache = UsdSkel.Cache()
    assert cache.Populate(UsdSkel.Root(prim), Usd.TraverseInstanceProxies())
    skel_query = cache.GetSkelQuery(UsdSkel.Skeleton(prim.GetChild("skeleton")))
    query = cache.GetSkinningQuery(prim.GetChild(mesh_name))
    transforms = skel_query.ComputeSkinningTransforms(frame)
    points = UsdGeom.Mesh(prim.GetChild(mesh_name)).GetPointsAttr().Get()
    assert query.ComputeSkinnedPoints(transforms, points, frame)
    local = np.asarray(points, dtype=np.float64)
    m = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(frame)).T
    return local @ m[:3, :3].T + m[:3, 3]


def test_usd_skel_instancing_reproduces_the_crowd(tmp_path, rigs):
    crowd = mixed_crowd(rigs)
    path = tmp_path / "crowd.usdc"
    result = bake_scene(crowd, path, device="cpu", format="skel")
    assert result.frames == 4 and result.format == "skel"
    assert [str(i) for i in validate_file(path) if i.severity == "error"] == []
    stage = Usd.Stage.Open(str(path))
    # one Skeleton and one Mesh per rig, in abstract (class) rig prims; every instance refers
    skeletons = [p for p in Usd.PrimRange.Stage(stage, Usd.PrimAllPrimsPredicate)
                 if p.IsA(UsdSkel.Skeleton) and not p.IsInstanceProxy()]
    assert sorted(str(p.GetPath()) for p in skeletons) == [
        "/mixed/rigs/pig/skeleton", "/mixed/rigs/wrapper/skeleton"]
    assert stage.GetPrimAtPath("/mixed/rigs/pig").IsAbstract()
    model = crowd.finalize("cpu")
    for k in (0, 1, 2, 4):  # a sample of the instances: both rigs, scaled, clamped clip
        inst = crowd.instances[k]
        prim = stage.GetPrimAtPath(f"/mixed/instances/{inst.name}")
        assert prim.IsInstance()
        source = UsdSkel.BindingAPI(prim).GetAnimationSourceRel().GetTargets()
        assert [str(t) for t in source] == [f"/mixed/animations/{inst.name}"]
        mesh_name = crowd.rigs[inst.rig].parts[0].name
        size = crowd.rigs[inst.rig].parts[0].mesh.diagonal * np.abs(inst.transform[:3, :3]).max()
        for time in crowd.timeline:
            model.step(time)
            got = usd_instance_points(stage, str(prim.GetPath()), mesh_name, time.frame)
            np.testing.assert_allclose(got, model.instance_points(k), atol=1e-5 * size)


def test_usd_bake_skinning_of_a_deinstanced_sample(tmp_path, rigs):
    """UsdSkel.BakeSkinning (it writes points, so the sampled instance is made editable)."""
    crowd = mixed_crowd(rigs)
    path = tmp_path / "crowd.usda"
    bake_scene(crowd, path, device="cpu")
    stage = Usd.Stage.Open(str(path))
    k = 2  # the scaled, fast pig
    prim = stage.GetPrimAtPath(f"/mixed/instances/{crowd.instances[k].name}")
    prim.SetInstanceable(False)
    assert UsdSkel.BakeSkinning(UsdSkel.Root(prim), Gf.Interval(0, 3))
    mesh = UsdGeom.Mesh(prim.GetChild("pig"))
    model = crowd.finalize("cpu")
    m = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(0)).T
    size = crowd.rigs["pig"].parts[0].mesh.diagonal * 1.5
    for time in crowd.timeline:
        model.step(time)
        local = np.asarray(mesh.GetPointsAttr().Get(time.frame), dtype=np.float64)
        got = local @ m[:3, :3].T + m[:3, 3]
        np.testing.assert_allclose(got, model.instance_points(k), atol=1e-5 * size)


def test_point_cache_format_writes_every_instance(tmp_path, rigs):
    crowd = mixed_crowd(rigs)
    path = tmp_path / "points.usdc"
    result = bake_scene(crowd, path, device="cpu", format="points")
    assert result.format == "points"
    assert [str(i) for i in validate_file(path) if i.severity == "error"] == []
    stage = Usd.Stage.Open(str(path))
    model = crowd.finalize("cpu")
    model.step(crowd.timeline.at(3))
    for k, inst in enumerate(crowd.instances):
        part = crowd.rigs[inst.rig].parts[0]
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(f"/mixed/instances/{inst.name}/{part.name}"))
        np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get()),
                                      part.mesh.faces.ravel())
        np.testing.assert_allclose(np.asarray(mesh.GetPointsAttr().Get(3)),
                                   model.instance_points(k), atol=1e-6)
        assert len(mesh.GetNormalsAttr().Get(3)) == part.mesh.vertex_count


def test_bad_crowds_raise_one_line_errors(rigs):
    pig, wrapper = rigs
    with pytest.raises(CrowdError, match="unknown rig 'cow'; rigs: pig"):
        Crowd("c", [pig], [("cow", "trot")])
    with pytest.raises(CrowdError, match="rig 'pig' has no clip 'walk'; clips: trot"):
        Crowd("c", [pig], [("pig", "walk")])
    with pytest.raises(CrowdError, match="instance 1: offset must be a finite number"):
        Crowd("c", [pig], [("pig", "trot"), ("pig", "trot", float("nan"))])
    with pytest.raises(CrowdError, match="instance 0: transform must be a finite"):
        Crowd("c", [pig], [("pig", "trot", 0.0, np.eye(3))])
    with pytest.raises(CrowdError, match="has no instance"):
        Crowd("c", [pig], [])
    with pytest.raises(CrowdError, match="two rigs are named 'pig'"):
        Crowd("c", [pig, pig], [("pig", "trot")])
    mesh = Mesh.load(data_path("pig.off"))
    five = SkinWeights(np.zeros((mesh.vertex_count, 5), np.int32),
                       np.full((mesh.vertex_count, 5), 0.2, np.float32))
    with pytest.raises(CrowdError, match="5 influences per vertex; crowds skin with at most 4"):
        CrowdRig("p", pig.skeleton, [(mesh, five)], clips=list(pig.clips.values()))
    other_skeleton = wrapper.skeleton
    with pytest.raises(CrowdError, match="clip 'trot' animates another skeleton"):
        CrowdRig("p", other_skeleton, [mesh], clips=list(pig.clips.values()))


def test_bundled_crowd_scene_bakes_from_the_cli(tmp_path, capsys):
    from warpskin.cli import main

    out = tmp_path / "crowd.usda"
    code = main(["bake", "crowd", "-o", str(out), "--frames", "2", "--set", "rows=2",
                 "--set", "columns=3", "--no-progress"])
    assert code == 0
    assert "6 instances of 1 rig(s)" in capsys.readouterr().out
    stage = Usd.Stage.Open(str(out))
    assert len(stage.GetPrimAtPath("/crowd/animations").GetChildren()) == 6
    del stage  # else USD's layer registry keeps serving the replaced file's layer
    code = main(["bake", "crowd", "-o", str(out), "--set", "rig='cow'"])
    assert code == 2
    assert "unknown rig 'cow'" in capsys.readouterr().err
    code = main(["bake", "crowd", "-o", str(out), "--frames", "2", "--method", "dqs",
                 "--no-progress"])
    assert code == 0 and "skinning DQS" in capsys.readouterr().out
    stage = Usd.Stage.Open(str(out))
    mesh = next(p for p in stage.GetPrimAtPath("/crowd/rigs/pig").GetAllChildren()
                if p.IsA(UsdGeom.Mesh))
    assert UsdSkel.BindingAPI(mesh).GetSkinningMethodAttr().Get() == "dualQuaternion"


def test_a_crowd_job_plans_chunks_by_its_animations_size(tmp_path):
    from warpskin.batch.jobs import load_jobs
    from warpskin.batch.tasks import plan_job

    batch = tmp_path / "jobs.toml"
    batch.write_text('[[job]]\nscene = "crowd"\noutput = "c.usda"\nframes = 40\n'
                     'range = [5, 30]\noptions = { rows = 2, columns = 3 }\n')
    plan = plan_job(load_jobs(batch)[0], "test-crowd-plan")
    assert (plan.format, plan.first, plan.last, plan.chunkable) == ("skel", 5, 30, True)
    assert plan.bytes_per_frame == 34 * 6 * 17  # a SkelAnimation per pig, .usdc


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_a_crowd_of_the_shared_human_is_reproduced_by_usd(tmp_path, method):
    from conftest import shared_file

    from warpskin.scenes import load_scene

    human = shared_file("rigged", "bcn_human.glb")
    crowd = load_scene("crowd", rig="human", rows=1, columns=3, frames=3, human=str(human),
                       method=method)
    rig = crowd.rigs["human"]
    assert rig.joint_count == 54 and [p.name for p in rig.parts] == ["Torso", "Head", "Legs"]
    path = tmp_path / "humans.usdc"
    bake_scene(crowd, path, device="cpu")
    stage = Usd.Stage.Open(str(path))
    model = crowd.finalize("cpu")
    k = 2
    inst = crowd.instances[k]
    for time in crowd.timeline:
        model.step(time)
        got = np.concatenate([
            usd_instance_points(stage, f"/crowd/instances/{inst.name}", part.name, time.frame)
            for part in rig.parts])
        np.testing.assert_allclose(got, model.instance_points(k),
                                   atol=1e-5 * max(p.mesh.diagonal for p in rig.parts))


def test_previews_read_each_instance_where_it_stands(tmp_path, rigs):
    """warpskin.usd.read poses instanced skeletons with their instance's placement."""
    from warpskin.usd.read import SkinnedMeshes, find_mesh_prims, make_xform_cache

    crowd = mixed_crowd(rigs)
    path = tmp_path / "crowd.usdc"
    bake_scene(crowd, path, device="cpu")
    stage = Usd.Stage.Open(str(path))
    skinned = SkinnedMeshes(stage)
    prims = {str(p.GetPath()): p for p in find_mesh_prims(stage, 2)}
    model = crowd.finalize("cpu")
    model.step(crowd.timeline.at(2))
    assert len(prims) == len(crowd.instances)  # the abstract rig prims are not drawn
    for k, inst in enumerate(crowd.instances):
        part = crowd.rigs[inst.rig].parts[0]
        prim = prims[f"/mixed/instances/{inst.name}/{part.name}"]
        assert skinned.is_skinned(prim)
        got = skinned.world_points(prim, make_xform_cache(2), 2)
        np.testing.assert_allclose(got, model.instance_points(k),
                                   atol=1e-5 * 1.5 * part.mesh.diagonal)


# -- DQS -----------------------------------------------------------------------------------------


def with_method(rig: CrowdRig, method: str | None) -> CrowdRig:
    """The same rig (its computed weights) with its own skinning method."""
    rig.part_weights()
    parts = [CrowdPart(p.name, p.mesh, p.weights) for p in rig.parts]
    return CrowdRig(rig.name, rig.skeleton, parts, clips=list(rig.clips.values()), method=method)


def dqs_crowd(rigs, which: str, **options) -> Crowd:
    """The mixed crowd with DQS: every rig (``"crowd"``) or the wrapper alone (``"rig"``)."""
    pig, wrapper = rigs
    if which == "crowd":
        return mixed_crowd((pig, wrapper), method="dqs", **options)
    return mixed_crowd((pig, with_method(wrapper, "dqs")), **options)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) quaternions (x, y, z, w)."""
    av, aw = a[..., :3], a[..., 3:]
    bv, bw = b[..., :3], b[..., 3:]
    return np.concatenate([aw * bv + bw * av + np.cross(av, bv),
                           aw * bw - np.sum(av * bv, axis=-1, keepdims=True)], axis=-1)


def reference_dqs_instance(crowd: Crowd, index: int, seconds: float):
    """(V, 3) points and normals of one instance by FK + DQS in float64 (Kavan et al., as
    UsdSkel's dualQuaternion: stretch ``S = Rᵀ L`` blended linearly first, dual quaternions
    flipped to the most-weighted influence's hemisphere), in skeleton space, then placed."""
    inst = crowd.instances[index]
    rig = crowd.rigs[inst.rig]
    local = reference_local(rig.clips[inst.clip], inst.offset + inst.speed * seconds)
    skeleton = rig.skeleton
    world = np.empty_like(local)
    for j, p in enumerate(skeleton.parents):
        world[j] = local[j] if p < 0 else world[p] @ local[j]
    skin = world @ skeleton.inverse_bind  # skeleton space
    u, _, vt = np.linalg.svd(skin[:, :3, :3])
    u[np.linalg.det(u @ vt) < 0, :, 2] *= -1.0  # the closest rotation, det +1
    rotation = u @ vt
    stretch = rotation.transpose(0, 2, 1) @ skin[:, :3, :3]
    real = Rotation.from_matrix(rotation).as_quat()
    dual = 0.5 * quat_mul(np.concatenate([skin[:, :3, 3], np.zeros((len(skin), 1))], 1), real)
    place = inst.transform
    points, normals = [], []
    for part in rig.parts:
        w = part.weights.joint_weights.astype(np.float64)
        w = (w / w.sum(axis=1, keepdims=True)).astype(np.float32).astype(np.float64)
        idx = part.weights.joint_indices
        pivot = idx[np.arange(len(idx)), np.argmax(w, axis=1)]  # first largest weight
        side = np.where(np.einsum("vkc,vc->vk", real[idx], real[pivot]) < 0, -1.0, 1.0)
        q = np.einsum("vk,vkc->vc", w * side, real[idx])
        d = np.einsum("vk,vkc->vc", w * side, dual[idx])
        norm = np.linalg.norm(q, axis=1, keepdims=True)
        q, d = q / norm, d / norm
        conj = q * (-1.0, -1.0, -1.0, 1.0)
        t = 2.0 * quat_mul(d, conj)[:, :3]
        s = np.einsum("vk,vkij->vij", w, stretch[idx])
        r = Rotation.from_quat(q)
        p = np.asarray(part.mesh.points, dtype=np.float32).astype(np.float64)
        skinned = r.apply(np.einsum("vij,vj->vi", s, p)) + t
        points.append(skinned @ place[:3, :3].T + place[:3, 3])
        n = vertex_normals(part.mesh, device="cpu").astype(np.float64)
        n = np.einsum("vji,vj->vi", np.linalg.inv(s), n)  # S⁻ᵀ n
        n = r.apply(n / np.linalg.norm(n, axis=1, keepdims=True))
        n = n @ np.linalg.inv(place[:3, :3])  # P⁻ᵀ n, as rows
        normals.append(n / np.linalg.norm(n, axis=1, keepdims=True))
    return np.concatenate(points), np.concatenate(normals)


@pytest.mark.parametrize("which", ["crowd", "rig"])
@pytest.mark.parametrize("seconds", [0.137, 0.71])
def test_dqs_crowd_matches_a_numpy_float64_reference(device, rigs, which, seconds):
    crowd = dqs_crowd(rigs, which)
    model = crowd.finalize(device)
    model.step(seconds)
    points, normals = model.all_points(), model.normals.numpy()
    tol = 1e-5 * diagonal(crowd) * 1.5  # the scaled instance
    checked = []
    for k, inst in enumerate(crowd.instances):
        method = crowd.rig_method(inst.rig)
        reference = reference_dqs_instance if method == "dqs" else reference_instance
        expected_points, expected_normals = reference(crowd, k, seconds)
        rows = model.instance_slice(k)
        np.testing.assert_allclose(points[rows], expected_points, atol=tol)
        np.testing.assert_allclose(normals[rows], expected_normals, atol=2e-5)
        checked.append(method)
    assert checked.count("dqs") == (5 if which == "crowd" else 2)
    # DQS keeps the twisted wrapper's volume where LBS collapses it: not the LBS result
    lbs = mixed_crowd(rigs).finalize(device)
    lbs.step(seconds)
    assert np.abs(lbs.instance_points(1) - model.instance_points(1)).max() > 1e-3


def test_dqs_crowd_matches_single_character_dqs_skinning(device, rigs):
    """At clip times on the table's samples, each instance is its rig's Skinning(method="dqs")
    result, placed by the instance's transform (one scaled by 1.5)."""
    crowd = dqs_crowd(rigs, "crowd")
    model = crowd.finalize(device)
    seconds = 0.4
    model.step(seconds)
    for k, inst in enumerate(crowd.instances):
        rig = crowd.rigs[inst.rig]
        clip = rig.clips[inst.clip]
        part = rig.parts[0]
        clip_time = inst.offset + inst.speed * seconds
        clip_time = clip_time % 1.0 if clip.loop else min(clip_time, 1.0)
        single = Skinning(rig.skeleton, clip.animation, part.weights, method="dqs")
        single.bind(part.mesh, device)
        out = wp.empty(part.mesh.vertex_count, dtype=wp.vec3, device=device)
        single.apply(part.mesh.to_device(device).points, out, FrameTime(0, 0.0, clip_time))
        expected = out.numpy().astype(np.float64) @ inst.transform[:3, :3].T \
            + inst.transform[:3, 3]
        np.testing.assert_allclose(model.instance_points(k), expected,
                                   atol=1.5e-5 * part.mesh.diagonal)


def test_dqs_vertex_runs_give_bit_identical_results(device, rigs):
    crowd = dqs_crowd(rigs, "rig")
    model = crowd.finalize(device)
    model.pose(0.3)
    results = []
    for run in (1, 5, 64):
        model.vertex_run = run
        model.points.zero_()
        model.normals.zero_()
        model.skin()
        results.append((model.all_points(), model.normals.numpy().copy()))
    for points, normals in results[1:]:
        np.testing.assert_array_equal(points, results[0][0])
        np.testing.assert_array_equal(normals, results[0][1])


def test_a_dqs_frame_is_four_launches_and_allocates_nothing(rigs, monkeypatch):
    crowd = dqs_crowd(rigs, "rig")
    model = crowd.finalize("cpu")
    model.step(0.1)
    launches = []
    original_launch = crowd_module.launch_elements
    monkeypatch.setattr(crowd_module, "launch_elements",
                        lambda *a, **k: launches.append(a[0].key) or original_launch(*a, **k))
    allocations = []
    original_init = wp.array._init_new
    monkeypatch.setattr(wp.array, "_init_new",
                        lambda self, *a, **k: allocations.append(1) or original_init(self, *a, **k))
    model.step(0.2)
    monkeypatch.undo()
    assert allocations == []
    assert [k.split("_", 1)[0] for k in launches] == ["sample", "compute", "convert", "skin"]
    assert "dqs" in launches[-1]


def test_usd_skel_dqs_rigs_are_reproduced_by_usd(tmp_path, rigs):
    crowd = dqs_crowd(rigs, "rig")
    path = tmp_path / "dqs.usdc"
    result = bake_scene(crowd, path, device="cpu")
    assert result.notes[0].endswith("55 joints, skinning DQS and LBS")
    assert [str(i) for i in validate_file(path) if i.severity == "error"] == []
    stage = Usd.Stage.Open(str(path))
    methods = {name: UsdSkel.BindingAPI(stage.GetPrimAtPath(f"/mixed/rigs/{name}/{mesh}"))
               .GetSkinningMethodAttr().Get()
               for name, mesh in ((n, r.parts[0].name) for n, r in crowd.rigs.items())}
    assert methods == {"pig": "classicLinear", "wrapper": "dualQuaternion"}
    model = crowd.finalize("cpu")
    for k in (1, 2, 4):  # both wrappers (DQS; one clamped, one slowed) and the scaled pig
        inst = crowd.instances[k]
        part = crowd.rigs[inst.rig].parts[0]
        size = part.mesh.diagonal * np.abs(inst.transform[:3, :3]).max()
        for time in crowd.timeline:
            model.step(time)
            got = usd_instance_points(stage, f"/mixed/instances/{inst.name}", part.name,
                                      time.frame)
            np.testing.assert_allclose(got, model.instance_points(k), atol=1e-5 * size)


def test_unknown_methods_raise_one_line_errors(rigs):
    pig, _ = rigs
    with pytest.raises(CrowdError, match="crowd 'c': unknown skinning method 'slerp'; expected"):
        Crowd("c", [pig], [("pig", "trot")], method="slerp")
    with pytest.raises(CrowdError, match="rig 'p': unknown skinning method 'DQS'"):
        CrowdRig("p", pig.skeleton, [pig.parts[0].mesh], clips=list(pig.clips.values()),
                 method="DQS")


# -- frame ranges --------------------------------------------------------------------------------


def spinning_crowd() -> Crowd:
    """A candy wrapper whose joint turns a full 2π per loop: its pose table ends at −q."""
    mesh, skeleton, animation = make_candy_wrapper(sides=6, rings=5, twist=2 * np.pi)
    rig = CrowdRig("spin", skeleton, [mesh], weight_options={"influences": 2},
                   clips=[CrowdClip("turn", animation, 1.0, samples=WRAP_SAMPLES)])
    instances = [("spin", "turn", 0.3, placement(0.0, (0, 0, 0))),
                 ("spin", "turn", 0.0, placement(1.0, (2, 0, 0)), -0.75)]
    return Crowd("spin", [rig], instances, timeline=Timeline(12, 8.0), normals=False)


def animation_rotations(stage, frame: int) -> np.ndarray:
    prims = stage.GetPrimAtPath(f"{stage.GetDefaultPrim().GetPath()}/animations").GetChildren()
    return np.stack([np.asarray(UsdSkel.Animation(p).GetRotationsAttr().Get(frame))
                     for p in prims])


def test_a_frame_range_writes_the_whole_bakes_samples_at_absolute_time_codes(tmp_path, rigs):
    from usd_checks import attribute_values

    stages = []
    for crowd in (spinning_crowd(), dqs_crowd(rigs, "rig", normals=True)):
        whole, part = tmp_path / f"{crowd.name}_whole.usda", tmp_path / f"{crowd.name}_3.usda"
        bake_scene(crowd, whole, device="cpu", format="both")
        result = bake_scene(crowd, part, device="cpu", format="both", frame_range=(1, 3))
        assert result.frames == 2
        a, b = Usd.Stage.Open(str(part)), Usd.Stage.Open(str(whole))
        assert (a.GetStartTimeCode(), a.GetEndTimeCode()) == (1, 2)
        for frame in (1, 2):
            assert attribute_values(a, frame) == attribute_values(b, frame)
        assert [str(i) for i in validate_file(part) if i.severity == "error"] == []
        stages.append(b)
    # the spinning joint wraps at frames 6 (instance 0) and 5 (instance 1, backwards): its
    # rotations stay sign-continuous, though each frame is sampled without the ones before
    rotations = np.stack([animation_rotations(stages[0], f) for f in range(12)])  # (F, N, J, 4)
    dots = np.einsum("fnjc,fnjc->fnj", rotations[1:], rotations[:-1])
    assert dots.min() > 0.9
    assert (rotations[..., 3] < 0).any()  # a full turn: the quaternion does reach −q
    with pytest.raises(SceneError, match="frame range 10..12 is outside"):
        bake_scene(spinning_crowd(), tmp_path / "x.usda", frame_range=(10, 13))
