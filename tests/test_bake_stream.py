"""Bakes streamed to disk: value-clip chunks under a memory budget equal single-file bakes,
the device-frame source equals the scene evaluator, interrupts leave no temporaries."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
from conftest import FailAt
from pxr import Usd, Vt
from usd_checks import assert_same_samples

from warpskin import Mesh, Timeline
from warpskin.atomic import (
    Terminated,
    atomic_write_path,
    deferred_signals,
    raise_on_interrupts,
    raise_on_sigterm,
)
from warpskin.batch.stitch import chunk_folder
from warpskin.deform.base import Deformer
from warpskin.deform.rigid import Rotate
from warpskin.deform.skin import Skinning
from warpskin.errors import SceneError
from warpskin.rigs import candy_wrapper_weight_options, make_candy_wrapper
from warpskin.scene import Scene
from warpskin.scenes import data_path
from warpskin.usd.bake import bake_scene, memory_frame_bytes, plan_chunks
from warpskin.usd.stage import vec3f_array
from warpskin.usd.validate import validate_file

FPS = 24.0


def spin(frames: int) -> Scene:
    scene = Scene("spin", timeline=Timeline(frames, FPS), up_axis="Z")
    mesh = Mesh.load(data_path("sphere.off"))
    scene.add(mesh, deformers=[Rotate(lambda t: np.pi * t, (0, 1, 0))], name="ball")
    return scene


def candy(frames: int, method: str = "lbs", *, rig_mesh: int = 1) -> Scene:
    """The candy wrapper twisting by 1.5 turns (quaternion signs flip along the take)."""
    mesh, skeleton, animation = make_candy_wrapper(sides=12, rings=9, twist=3 * np.pi)
    scene = Scene("candy", timeline=Timeline(frames, FPS))
    for k in range(rig_mesh):
        scene.add(mesh, skinning=Skinning(skeleton, animation, method=method,
                                          weight_options=candy_wrapper_weight_options()),
                  name=f"wrapper{k}")
    return scene


def budget_for(scene: Scene, fmt: str, frames_per_chunk: int) -> int:
    return memory_frame_bytes(scene, fmt) * (frames_per_chunk + 1)


def test_plan_chunks_fits_the_budget_and_covers_every_frame():
    frames = range(3, 40)
    chunks = plan_chunks(frames, 100, 100 * 6)  # 6 frames a chunk: 5 + the next one's first
    assert len(chunks) > 1
    assert [c.first for c in chunks] == list(range(3, 40, 5))
    assert all(c.stop - c.first <= 6 for c in chunks)
    assert chunks[-1].stop == 40 and chunks[-1].last == 39
    assert all(a.stop == b.first + 1 for a, b in zip(chunks, chunks[1:]))
    assert plan_chunks(frames, 100, 100 * 37) == [type(chunks[0])(3, 39, 40)]


@pytest.mark.parametrize("ext", [".usda", ".usdc"])
def test_a_chunked_points_bake_equals_the_single_file_bake(tmp_path, ext, device):
    single = tmp_path / f"single{ext}"
    bake_scene(spin(23), single, device=device)
    chunked = tmp_path / f"take{ext}"
    scene = spin(23)
    result = bake_scene(scene, chunked, device=device, memory_budget=budget_for(scene, "points", 4))
    assert result.chunks == 6
    folder = chunk_folder(chunked)
    names = sorted(p.name for p in folder.iterdir())
    assert len([n for n in names if n.startswith("take.0")]) == 6  # take.<first>-<last>.<tag>
    assert any(".topology." in n for n in names) and any(".manifest." in n for n in names)
    assert {p.name for p in result.files} == set(names)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [single.name, chunked.name, folder.name])
    assert result.file_size == chunked.stat().st_size + sum(
        p.stat().st_size for p in folder.iterdir())
    assert_same_samples(chunked, single)
    assert validate_file(chunked) == []


@pytest.mark.parametrize("fmt", ["skel", "both"])
def test_a_chunked_rig_bake_equals_the_single_file_bake(tmp_path, fmt):
    single = tmp_path / "single.usda"
    bake_scene(candy(30, rig_mesh=2), single, device="cpu", format=fmt)
    stage = Usd.Stage.Open(str(single))
    rotations = stage.GetAttributeAtPath("/candy/rig/animation.rotations")
    signs = [np.asarray(rotations.Get(f))[1, 3] for f in range(30)]
    assert min(signs) < -0.5 and max(signs) > 0.5  # the take crosses q ~ -q continuously
    scene = candy(30, rig_mesh=2)
    chunked = tmp_path / "take.usda"
    result = bake_scene(scene, chunked, device="cpu", format=fmt,
                        memory_budget=budget_for(scene, fmt, 3))
    assert result.chunks == 10
    assert_same_samples(chunked, single)


def test_flatten_writes_one_file_equal_to_the_single_file_bake(tmp_path):
    single = tmp_path / "single.usdc"
    bake_scene(spin(17), single, device="cpu")
    flat = tmp_path / "flat.usdc"
    scene = spin(17)
    result = bake_scene(scene, flat, device="cpu", memory_budget=budget_for(scene, "points", 5),
                        flatten=True)
    assert result.chunks > 1 and result.files == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flat.usdc", "single.usdc"]
    assert_same_samples(flat, single)


def test_a_one_file_bake_removes_an_earlier_takes_chunks(tmp_path):
    path = tmp_path / "out.usda"
    scene = spin(12)
    bake_scene(scene, path, device="cpu", memory_budget=budget_for(scene, "points", 3))
    assert chunk_folder(path).is_dir()
    bake_scene(spin(12), path, device="cpu")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.usda"]
    assert Usd.Stage.Open(str(path)).GetRootLayer().subLayerPaths == []


def test_a_second_chunked_bake_replaces_the_first_takes_chunks(tmp_path):
    path = tmp_path / "out.usdc"
    first = bake_scene(spin(12), path, device="cpu", memory_budget=20_000)
    second = bake_scene(spin(12), path, device="cpu", memory_budget=20_000)
    assert second.chunks == first.chunks > 1
    assert {p.name for p in chunk_folder(path).iterdir()} == {p.name for p in second.files}
    assert not {p.name for p in first.files} & {p.name for p in second.files}


def test_a_failing_chunked_bake_removes_its_chunks_and_keeps_the_old_output(tmp_path):
    path = tmp_path / "out.usda"
    bake_scene(spin(4), path, device="cpu")
    good = path.read_bytes()
    scene = spin(20)
    scene.objects[0].deformers.append(FailAt(15))
    with pytest.raises(RuntimeError, match="failed"):
        bake_scene(scene, path, device="cpu", memory_budget=budget_for(scene, "points", 3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.usda"]
    assert path.read_bytes() == good


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_the_device_frame_source_bakes_the_scene_evaluators_points(tmp_path, device, method):
    scene_path, frame_path = tmp_path / "scene.usdc", tmp_path / "frame.usdc"
    by_scene = bake_scene(candy(9, method), scene_path, device=device, format="points",
                          frame_source="scene")
    by_frame = bake_scene(candy(9, method), frame_path, device=device, format="points",
                          frame_source="device")
    assert (by_scene.frame_source, by_frame.frame_source) == ("scene", "device")
    a, b = Usd.Stage.Open(str(scene_path)), Usd.Stage.Open(str(frame_path))
    for name in ("points", "normals"):
        attr_a = a.GetAttributeAtPath(f"/candy/wrapper0/mesh.{name}")
        attr_b = b.GetAttributeAtPath(f"/candy/wrapper0/mesh.{name}")
        assert attr_a.GetTimeSamples() == attr_b.GetTimeSamples() == list(range(9))
        for f in range(9):
            # float32 clocks and a different influence order: float32 rounding apart
            np.testing.assert_allclose(np.asarray(attr_b.Get(f)), np.asarray(attr_a.Get(f)),
                                       atol=2e-6, err_msg=f"{name} at {f}")


def test_the_device_frame_source_is_auto_on_cuda_only(tmp_path, device):
    result = bake_scene(candy(3), tmp_path / "a.usdc", device=device, format="points")
    assert result.frame_source == ("device" if device.startswith("cuda") else "scene")
    with pytest.raises(SceneError, match="frame source 'device': ball: not skinned only"):
        bake_scene(spin(3), tmp_path / "b.usdc", device=device, frame_source="device")
    with pytest.raises(SceneError, match="unknown frame source"):
        bake_scene(spin(3), tmp_path / "c.usdc", device=device, frame_source="gpu")


def test_the_device_frame_source_refuses_non_finite_points(tmp_path, device):
    scene = candy(6)
    skinning = scene.objects[0].skinning
    from warpskin.animation import JointTrack
    from warpskin.params import Keyframes

    big = 3e38  # finite keys; the child's world translation (their sum) overflows float32
    for joint in ("base", "twist"):
        skinning.animation.tracks[skinning.skeleton.index(joint)] = JointTrack(
            translation=Keyframes([0.0, 0.1, 1.0], [[0, 0, 0], [0, 0, 0], [big, big, big]]))
    path = tmp_path / "bad.usdc"
    # which overflows first, a point or (from finite points near float32's limit) a normal,
    # depends on the device's rounding (CUDA contracts multiply-adds): both refuse the frame
    with pytest.raises(SceneError, match=r"frame \d+: object 'wrapper0': (skinning produced "
                                         r"non-finite points \(vertex \d+\)|non-finite vertex "
                                         r"normals)"):
        bake_scene(scene, path, device=device, format="points", frame_source="device")
    assert list(tmp_path.iterdir()) == []


def test_vec3f_array_fills_the_vt_array_with_the_exact_values(rng):
    values = rng.standard_normal((1001, 3))
    got = vec3f_array(values)
    assert got == Vt.Vec3fArray.FromNumpy(values.astype(np.float32))
    first = np.asarray(got).copy()
    vec3f_array(values * 2)  # a second array never writes into the first's storage
    assert np.array_equal(np.asarray(got), first)
    assert len(vec3f_array(np.zeros((0, 3)))) == 0


def test_deferred_signals_deliver_the_signal_after_the_block():
    reached = []
    with pytest.raises(KeyboardInterrupt):
        with deferred_signals():
            os.kill(os.getpid(), signal.SIGINT)
            reached.append("after the signal")
    assert reached == ["after the signal"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_deferred_signals_deliver_sigterm_as_terminated_and_nest():
    previous = raise_on_sigterm()
    try:
        with pytest.raises(Terminated):
            with deferred_signals():
                with deferred_signals():  # an inner block leaves the signal to the outer one
                    os.kill(os.getpid(), signal.SIGTERM)
                delivered_inside = False
            delivered_inside = True  # not reached: raised when the outer block ends
        assert delivered_inside is False
    finally:
        signal.signal(signal.SIGTERM, previous)


@pytest.mark.parametrize("signum, expected", [(signal.SIGINT, KeyboardInterrupt),
                                              (signal.SIGTERM, Terminated)])
def test_an_interrupt_inside_a_finalizer_is_raised_after_it(signum, expected):
    """Python drops what a ``__del__`` raises ("Exception ignored"): Warp frees its arrays in
    one, so a Ctrl-C handled there was lost (the interrupt stress test caught it)."""
    class Finalized:
        def __del__(self):
            signal.raise_signal(signum)  # the handler runs here, inside the finalizer
            finalized.append(True)

    finalized = []
    previous = raise_on_interrupts()
    try:
        with pytest.raises(expected) as raised:
            Finalized()  # dropped at once: __del__ runs
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline:
                time.sleep(0.01)
        assert type(raised.value) is expected
        assert finalized == [True]  # the finalizer ran to its end
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


def test_a_failed_write_removes_the_writers_own_temporaries_and_nothing_else(tmp_path):
    keep = [tmp_path / ".other.x1y2z3.usda", tmp_path / "out.usda", tmp_path / "out.x.usda"]
    for path in keep:
        path.write_text("keep")
    with pytest.raises(RuntimeError, match="USD failed"):
        with atomic_write_path(tmp_path / "out.usda") as tmp:
            (tmp.parent / f"{tmp.stem}.Ub02uH").write_text("USD's temporary")
            tmp.write_text("half")
            raise RuntimeError("USD failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in keep)
    assert (tmp_path / "out.usda").read_text() == "keep"


class NanAt(Deformer):
    """Test deformer: copies points, but NaN into vertex 7 at one frame."""

    name = "nan"

    def __init__(self, frame: int):
        self.frame = frame

    def apply(self, points_in, points_out, time):
        import warp as wp

        points = points_in.numpy().copy()
        if time.frame == self.frame:
            points[7] = np.nan
        wp.copy(points_out, wp.array(points, dtype=wp.vec3, device=points_out.device))


def frames_of(source, count: int) -> list[np.ndarray]:
    from warpskin.usd.frames import stream_frames

    scene_times = [source.model.timeline.at(f) for f in range(count)]
    return [np.concatenate([f.objects[0].points, f.objects[0].normals]).copy()
            for f in stream_frames(source, scene_times)]


def test_scene_frames_through_host_copies_equal_the_states_read_in_place(device):
    """The asynchronous path of CUDA scene bakes (pinned copies, events), run on any device."""
    from warpskin.scene import Evaluator
    from warpskin.usd.frames import ObjectNeeds, SceneFrames

    model = spin(7).finalize(device)
    evaluator = Evaluator(model)
    needs = [ObjectNeeds(points=True, bones=False)]
    in_place = frames_of(SceneFrames(model, evaluator, model.state(), needs, [],
                                     host_copies=False), 7)
    copied = frames_of(SceneFrames(model, evaluator, model.state(), needs, [],
                                   host_copies=True), 7)
    assert len(in_place) == len(copied) == 7
    for k, (a, b) in enumerate(zip(in_place, copied)):
        assert np.array_equal(a, b), k
    assert not np.array_equal(copied[0], copied[3])  # the frames differ: the slots alternate


def test_host_copies_report_non_finite_points_with_the_step_that_made_them(device):
    from warpskin.scene import Evaluator
    from warpskin.usd.frames import ObjectNeeds, SceneFrames

    scene = spin(6)
    scene.objects[0].deformers.append(NanAt(4))
    model = scene.finalize(device)
    source = SceneFrames(model, Evaluator(model), model.state(),
                         [ObjectNeeds(points=True, bones=False)], [], host_copies=True)
    with pytest.raises(SceneError, match=r"frame 4: object 'ball': deformer 1 \(nan\) "
                                         r"produced non-finite points \(vertex 7\)"):
        frames_of(source, 6)
