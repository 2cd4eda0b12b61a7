"""Soft-tissue jiggle (warpskin.dynamics.Jiggle): a float64 reference, stability truths."""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

from warpskin.animation import JointTrack, SkeletonAnimation
from warpskin.deform.skin import Skinning
from warpskin.dynamics import Jiggle, joint_falloff
from warpskin.errors import DeformerError
from warpskin.rigs import cylinder_mesh
from warpskin.scene import Evaluator, Scene
from warpskin.skeleton import Skeleton
from warpskin.timeline import Timeline
from warpskin.weights import SkinWeights


def reference_jiggle(targets, weights, stiffness, damping, dt, substeps):
    """Float64: implicit Euler of x'' = k (s − x) + c (s' − x'), target linear within a frame."""
    x = targets[0].copy()
    v = np.zeros_like(x)
    out = [targets[0].copy()]
    h = dt / substeps
    for f in range(1, len(targets)):
        s0, s1 = targets[f - 1], targets[f]
        u = (s1 - s0) / dt
        for n in range(substeps):
            s = s0 + (s1 - s0) * (n + 1) / substeps
            v = (v + h * stiffness * (s - x) + h * damping * u) / (1 + h * damping
                                                                  + h * h * stiffness)
            x = x + h * v
        out.append(s1 + weights[:, None] * (x - s1))
    return np.array(out), x, v


class Driver:
    """A bound Jiggle fed host targets frame by frame."""

    def __init__(self, weights, device, **options):
        self.jiggle = Jiggle(weights, **options)
        points = np.zeros((len(weights), 3))
        faces = np.array([[0, 1, 2]], np.int32) if len(weights) >= 3 else None
        from warpskin.mesh import Mesh

        self.jiggle.bind(Mesh(points, faces), device)
        self.device = device

    def run(self, targets, fps):
        timeline = Timeline(len(targets), fps)
        out = []
        points_out = wp.empty(len(targets[0]), dtype=wp.vec3, device=self.device)
        for time, target in zip(timeline, targets, strict=True):
            points_in = wp.array(target.astype(np.float32), dtype=wp.vec3, device=self.device)
            self.jiggle.apply(points_in, points_out, time)
            out.append(points_out.numpy().astype(np.float64))
        return np.array(out)


def moving_targets(rng, frames, fps, count=64, stop=None):
    base = rng.normal(size=(count, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(count, 1))
    t = np.arange(frames) / fps
    if stop is not None:
        t = np.minimum(t, stop)
    return np.array([base + 0.2 * np.sin(5 * tt + phase) * np.array([1.0, 0.5, 0.2])
                     for tt in t])


def test_kernel_matches_float64_reference(device, rng):
    weights = rng.uniform(0, 1, size=64)
    targets = moving_targets(rng, 60, 30.0)
    driver = Driver(weights, device, frequency=2.0, damping_ratio=0.2, substeps=3)
    got = driver.run(targets, 30.0)
    k = (2 * math.pi * 2.0) ** 2
    c = 2 * 0.2 * 2 * math.pi * 2.0
    want, _, _ = reference_jiggle(targets, weights, k, c, 1 / 30, 3)
    assert np.abs(got - want).max() < 1e-5
    assert np.abs(got - targets).max() > 0.02  # it does lag behind the skin


def test_zero_weight_is_exactly_skinned(device, rng):
    weights = np.zeros(64)
    weights[::2] = 1.0
    targets = moving_targets(rng, 20, 24.0)
    got = Driver(weights, device).run(targets, 24.0)
    want = targets.astype(np.float32).astype(np.float64)
    assert np.array_equal(got[:, 1::2], want[:, 1::2])
    assert not np.allclose(got[:, ::2], want[:, ::2], atol=1e-3)


def energy(x, v, s, k):
    return 0.5 * (v * v).sum() + 0.5 * k * ((x - s) ** 2).sum()


def test_energy_decays_when_the_motion_stops(device, rng):
    weights = np.ones(64)
    fps = 30.0
    targets = moving_targets(rng, 120, fps, stop=1.0)
    driver = Driver(weights, device, frequency=3.0, damping_ratio=0.1, substeps=2)
    driver.run(targets[:31], fps)  # moving until 1 s
    k = driver.jiggle.stiffness
    energies = []
    timeline = Timeline(120, fps)
    points_out = wp.empty(64, dtype=wp.vec3, device=device)
    rest = wp.array(targets[-1].astype(np.float32), dtype=wp.vec3, device=device)
    for f in range(31, 120):
        driver.jiggle.apply(rest, points_out, timeline.at(f))
        x = driver.jiggle.position.numpy().astype(np.float64)
        v = driver.jiggle.velocity.numpy().astype(np.float64)
        energies.append(energy(x, v, targets[-1], k))
    energies = np.array(energies)
    assert energies[0] > 1e-3
    assert (np.diff(energies) <= 1e-12 * energies[0]).all()  # never grows
    assert energies[-1] < 1e-3 * energies[0]


@pytest.mark.parametrize("fps", [24.0, 60.0, 120.0])
def test_stiff_springs_stay_stable_at_any_frame_rate(device, rng, fps):
    """30 Hz springs at 24 fps: an explicit step would explode; implicit Euler stays bounded."""
    weights = np.ones(64)
    frames = int(4 * fps)
    targets = moving_targets(rng, frames, fps)
    got = Driver(weights, device, frequency=30.0, damping_ratio=0.05, substeps=1).run(
        targets, fps)
    assert np.isfinite(got).all()
    assert np.abs(got - targets).max() < 0.3  # within the target's own travel


def test_substeps_make_the_frame_rate_nearly_irrelevant(device, rng):
    weights = np.ones(64)
    fine_targets = moving_targets(rng, 481, 120.0)
    coarse_targets = fine_targets[::5]
    fine = Driver(weights, device, frequency=2.0, damping_ratio=0.3, substeps=1).run(
        fine_targets, 120.0)
    coarse = Driver(weights, device, frequency=2.0, damping_ratio=0.3, substeps=5).run(
        coarse_targets, 24.0)
    lag = np.abs(fine - fine_targets).max()
    # the coarse run sees the target linearly between its frames: a small difference
    assert np.abs(coarse - fine[::5]).max() < 0.1 * lag
    plain = Driver(weights, device, frequency=2.0, damping_ratio=0.3, substeps=1).run(
        coarse_targets, 24.0)
    assert np.abs(plain - fine[::5]).max() > np.abs(coarse - fine[::5]).max()


def test_a_jump_in_time_restarts_at_rest(device, rng):
    targets = moving_targets(rng, 10, 24.0)
    driver = Driver(np.ones(64), device)
    driver.run(targets, 24.0)
    points_out = wp.empty(64, dtype=wp.vec3, device=device)
    target = wp.array(targets[3].astype(np.float32), dtype=wp.vec3, device=device)
    driver.jiggle.apply(target, points_out, Timeline(10, 24.0).at(3))  # back to frame 3
    assert np.array_equal(points_out.numpy(), target.numpy())
    assert not driver.jiggle.velocity.numpy().any()


def test_jiggle_after_skinning_in_a_scene(device):
    mesh = cylinder_mesh(length=1.0, radius=0.1, sides=12, rings=11)
    skeleton = Skeleton.from_positions(["base"], [None], [[0.0, 0.0, 0.0]])
    animation = SkeletonAnimation(skeleton, {"base": JointTrack(
        translation=lambda t: (0.0, 0.3 * math.sin(2 * math.pi * 2 * t), 0.0))},
        time_unit="seconds")
    weights = joint_falloff(mesh.points, [1.0, 0.0, 0.0], 0.6)
    scene = Scene("jiggle", timeline=Timeline(48, 24.0))
    skinning = Skinning(skeleton, animation, SkinWeights.rigid(np.zeros(mesh.vertex_count, int)))
    scene.add(mesh, skinning=skinning, deformers=[Jiggle(weights, frequency=1.5)])
    lags = jiggle_lags(scene, device, weights == 0)
    assert lags[0] == 0.0 and max(lags) > 0.01


def jiggle_lags(scene, device, still: np.ndarray) -> list[float]:
    """Per frame: how far the jiggle moves the skinned points (``still`` ones: exactly 0)."""
    model = scene.finalize(device)
    state = model.state()
    evaluator = Evaluator(model)
    lags = []
    for time in scene.timeline:
        evaluator.step(state, time)
        moved = state.objects[0].points.numpy() - state.objects[0].skinned.numpy()
        assert not moved[still].any()
        lags.append(np.abs(moved).max())
    return lags


def test_joint_falloff_values_and_errors():
    points = np.array([[0.0, 0, 0], [0.5, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    assert np.allclose(joint_falloff(points, [0, 0, 0], 1.0), [1.0, 0.25, 0.0, 0.0])
    assert np.allclose(joint_falloff(points, [0, 0, 0], 1.0, power=1.0), [1.0, 0.5, 0.0, 0.0])
    with pytest.raises(DeformerError, match="radius"):
        joint_falloff(points, [0, 0, 0], 0.0)


@pytest.mark.parametrize("kwargs, message", [
    (dict(weights=[0.5, 1.5]), r"\[0, 1\]"),
    (dict(weights=[0.5], frequency=0.0), "frequency"),
    (dict(weights=[0.5], substeps=0), "substeps"),
    (dict(weights=[0.5], damping_ratio=-1.0), "damping"),
])
def test_bad_parameters(kwargs, message):
    with pytest.raises(DeformerError, match=message):
        Jiggle(**kwargs)


def test_weights_painted_in_a_gltf_vertex_attribute(tmp_path, device):
    """A ``_JIGGLE`` attribute of a glTF primitive becomes the jiggle weight map."""
    from gltf_builder import GltfBuilder

    from warpskin.dynamics import add_jiggle
    from warpskin.importers import load_character

    mesh = cylinder_mesh(length=1.0, radius=0.1, sides=8, rings=6)
    b = GltfBuilder()
    root = b.node("base", translation=(0, 0, 0))
    count = mesh.vertex_count
    joints = np.zeros((count, 4), np.uint16)
    weights = np.zeros((count, 4))
    weights[:, 0] = 1.0
    m = b.mesh(mesh.points, mesh.faces, joints=[joints], weights=[weights], name="tube")
    paint = np.clip(mesh.points[:, 0], 0.0, 1.0)  # 0 at the base, 1 at the far end
    b.doc["meshes"][m]["primitives"][0]["attributes"]["_JIGGLE"] = b.accessor(paint)
    b.node("tube", mesh=m, skin=b.skin([root]))
    times = np.arange(25) / 24.0
    b.animation([(root, "translation", times,
                  np.stack([np.zeros(25), 0.3 * np.sin(2 * np.pi * 2 * times), np.zeros(25)],
                           axis=1), "LINEAR")])
    character = load_character(b.write(tmp_path / "tube.glb"))
    assert np.allclose(character.meshes[0].attributes["_JIGGLE"], paint, atol=1e-6)
    scene = character.scene(fps=24.0)
    assert add_jiggle(scene, character, frequency=1.5) == 1
    assert max(jiggle_lags(scene, device, paint == 0)) > 0.01
