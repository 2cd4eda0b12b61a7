"""Spring bone kernels (warpskin.dynamics) against a float64 numpy reference and analytic truths."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from conftest import count_allocations
from spring_reference import ReferenceRig, compose

from warpskin import transforms
from warpskin.animation import JointTrack, SkeletonAnimation
from warpskin.dynamics import (
    Collider,
    ColliderGroup,
    SpringChain,
    SpringError,
    SpringModel,
    SpringSet,
    SpringSimulator,
    simulate_animation,
)
from warpskin.skeleton import Skeleton
from warpskin.timeline import Timeline

# nodes: 0 root (animated) → 1 hips → 2..5 hair (2, 3, 4 simulated; 5 the tail), 6 head,
# 7..9 a braid hanging from hair3 (a second stage), 10 center node
PARENTS = [-1, 0, 1, 2, 3, 4, 1, 4, 7, 8, 0]
REST = [
    ((0, 0, 0), (0, 0, 0, 1), (1, 1, 1)),
    ((0, 1, 0), (0, 0, 0, 1), (1, 1, 1)),
    ((0, 0.2, -0.05), transforms.quat_from_axis_angle((1, 0, 0), 2.5), (1, 1, 1)),
    ((0, 0.1, 0), transforms.quat_from_axis_angle((0, 0, 1), 0.2), (1, 1.3, 1)),
    ((0, 0.1 / 1.3, 0), (0, 0, 0, 1), (1, 1, 1)),
    ((0, 0.1, 0), (0, 0, 0, 1), (1, 1, 1)),
    ((0, 0.05, 0.1), (0, 0, 0, 1), (1, 1, 1)),
    ((0.02, 0.05, 0), transforms.quat_from_axis_angle((0, 0, 1), 0.5), (1, 1, 1)),
    ((0, 0.08, 0), (0, 0, 0, 1), (1, 1, 1)),
    ((0, 0.08, 0), (0, 0, 0, 1), (1, 1, 1)),
    ((0, 0.9, 0), (0, 0, 0, 1), (1, 1, 1)),
]
NAMES = [f"n{i}" for i in range(len(PARENTS))]
CHAIN = 0.3  # hair length (metres)
COLLIDERS = [
    dict(node=6, kind="sphere", offset=np.array([0, 0, -0.05]), radius=0.08),
    dict(node=1, kind="capsule", offset=np.array([0, 0.0, -0.1]),
         tail=np.array([0, 0.3, -0.1]), radius=0.03),
    dict(node=1, kind="plane", offset=np.array([0, 0.0, 0]), normal=np.array([0, 1, 0.3])),
    dict(node=1, kind="sphere", offset=np.array([0, 0.2, -0.05]), radius=0.25, inside=True),
    dict(node=1, kind="capsule", offset=np.array([0, -0.3, -0.1]),
         tail=np.array([0, 0.6, -0.1]), radius=0.5, inside=True),
]


def root_motion(t: float, stop: float = 3.0):
    a = min(t, stop)
    return (np.array([0.3 * np.sin(3 * a), 0.05 * np.sin(7 * a), 0.2 * np.sin(2 * a)]),
            transforms.quat_from_axis_angle((0, 1, 0), 0.8 * np.sin(2.5 * a)), np.ones(3))


def skeleton() -> Skeleton:
    return Skeleton(NAMES, PARENTS, np.stack([compose(*r) for r in REST]))


def animation(skel: Skeleton, stop: float = 3.0) -> SkeletonAnimation:
    return SkeletonAnimation(skel, {"n0": JointTrack(matrix=lambda t: root_motion(t, stop))},
                             time_unit="seconds")


def collider(c: dict) -> Collider:
    return Collider(NAMES[c["node"]], c["kind"], offset=c["offset"], radius=c.get("radius", 0),
                    tail=c.get("tail", (0, 0, 0)), normal=c.get("normal", (0, 0, 1)),
                    inside=c.get("inside", False))


HAIR = dict(joints=[2, 3, 4, 5], stiffness=0.8, drag=0.3, gravity_power=1.0,
            gravity_dir=[0, -1, 0], hit_radius=0.02, colliders=[0, 1, 2], center=None)
BRAID = dict(joints=[7, 8, 9], stiffness=0.4, drag=0.2, gravity_power=0.5,
             gravity_dir=[0.3, -1, 0], hit_radius=0.01, colliders=[3, 4], center=10)


def spring_set(specs: list[dict]) -> SpringSet:
    groups = [ColliderGroup(spec["colliders"]) for spec in specs]
    chains = [SpringChain([NAMES[j] for j in spec["joints"]], stiffness=spec["stiffness"],
                          drag=spec["drag"], gravity_power=spec["gravity_power"],
                          gravity_dir=spec["gravity_dir"], hit_radius=spec["hit_radius"],
                          collider_groups=[g],
                          center=None if spec["center"] is None else NAMES[spec["center"]])
              for g, spec in enumerate(specs)]
    return SpringSet(chains, [collider(c) for c in COLLIDERS], groups)


def run_both(device, specs, *, frames=300, dt=1 / 60, stop=3.0):
    """Kernel and reference joint positions ``(frames + 1, J, 3)`` each."""
    skel = skeleton()
    sim = SpringSimulator(skel, animation(skel, stop), spring_set(specs), device)
    ref = ReferenceRig(PARENTS, REST, [dict(s) for s in specs], COLLIDERS)
    sim.reset(0.0)
    ref.init({0: root_motion(0.0, stop)})
    got = [sim.world()[:, :3, 3]]
    want = [np.array([m[:3, 3] for m in ref.last_world])]
    for k in range(1, frames + 1):
        sim.step(k * dt, dt)
        world = ref.update({0: root_motion(k * dt, stop)}, dt)
        got.append(sim.world()[:, :3, 3])
        want.append(np.array([m[:3, 3] for m in world]))
    return np.array(got), np.array(want)


def test_step_matches_float64_reference(device):
    got, want = run_both(device, [HAIR, BRAID])
    assert np.abs(got - want).max() < 1e-4 * CHAIN
    skel = skeleton()
    anim = animation(skel)
    kinematic = np.array([skel.world_transforms(anim.sample_local(k / 60))[5, :3, 3]
                          for k in range(len(got))])
    assert np.abs(got[:, 5] - kinematic).max() > 0.1  # the tip really swings


def test_colliders_change_the_motion_and_match(device):
    free = [dict(HAIR, colliders=[]), dict(BRAID, colliders=[])]
    got_free, want_free = run_both(device, free, frames=200)
    got, want = run_both(device, [HAIR, BRAID], frames=200)
    assert np.abs(got_free - want_free).max() < 1e-4 * CHAIN
    assert np.abs(got - want).max() < 1e-4 * CHAIN
    assert np.abs(got - got_free).max() > 0.02  # the colliders did act


def test_bone_length_follows_the_child_as_of_the_last_update(device):
    """three-vrm re-measures each bone against its child's previous position: the tails drift."""
    skel = skeleton()
    spec = dict(HAIR, colliders=[])
    sim = SpringSimulator(skel, animation(skel), spring_set([spec]), device)
    ref = ReferenceRig(PARENTS, REST, [dict(spec)], COLLIDERS)
    sim.reset(0.0)
    ref.init({0: root_motion(0.0)})
    drift = []
    for k in range(1, 121):
        sim.step(k / 60, 1 / 60)
        ref.update({0: root_motion(k / 60)}, 1 / 60)
        tails = sim.state.tail.numpy()  # world space: the hair has no center
        want = np.array([joint["current"] for joint in ref.joints])
        assert np.abs(tails - want).max() < 1e-4 * CHAIN
        bone = sim.world()[2, :3, 3]
        drift.append(np.linalg.norm(tails[0] - bone) / 0.1 - 1.0)
    assert np.abs(drift).max() > 0.01  # not the spec's fixed length: over 1 % apart


def test_rest_is_an_equilibrium_without_gravity(device):
    skel = skeleton()
    still = SkeletonAnimation(skel, time_unit="seconds")
    springs = SpringSet([SpringChain(["n2", "n3", "n4", "n5"], stiffness=2.0, drag=0.5)])
    sim = SpringSimulator(skel, still, springs, device)
    sim.reset(0.0)
    start = sim.world()[:, :3, 3]
    for k in range(1, 200):
        sim.step(k / 30, 1 / 30)
    assert np.abs(sim.world()[:, :3, 3] - start).max() < 1e-5


def test_gravity_alone_hangs_the_chain_down(device):
    skel = skeleton()
    still = SkeletonAnimation(skel, time_unit="seconds")
    springs = SpringSet([SpringChain(["n2", "n3", "n4", "n5"], stiffness=0.0, drag=0.6,
                                     gravity_power=1.0)])
    sim = SpringSimulator(skel, still, springs, device)
    sim.reset(0.0)
    rest = sim.world()[:, :3, 3]
    for k in range(1, 600):
        sim.step(k / 60, 1 / 60)
    p = sim.world()[:, :3, 3]
    tails = sim.state.tail.numpy() - p[[2, 3, 4]]
    assert np.allclose(tails / np.linalg.norm(tails, axis=1, keepdims=True), [0, -1, 0],
                       atol=1e-4)
    # the drawn bones point down too, except below n3's non-uniform scale (1, 1.3, 1): the
    # reference solves the rotation in the scaled frame, so that bone leans (kept, as played)
    for a, b in ((2, 3), (4, 5)):
        bone = p[b] - p[a]
        assert np.allclose(bone / np.linalg.norm(bone), [0, -1, 0], atol=1e-4)
    assert np.linalg.norm(p[3] - p[2]) == pytest.approx(np.linalg.norm(rest[3] - rest[2]),
                                                        rel=1e-5)


def simulated_tails(device, specs, frames=240, stop=3.0):
    """``(frames, L, 3)`` world tails (no center in ``specs``) and the per-frame rest FK."""
    skel = skeleton()
    anim = animation(skel, stop)
    sim = SpringSimulator(skel, anim, spring_set(specs), device)
    sim.reset(0.0)
    tails, worlds = [], []
    for k in range(1, frames + 1):
        sim.step(k / 60, 1 / 60)
        tails.append(sim.state.tail.numpy().copy())  # a view of a ping-pong buffer
        worlds.append(skel.world_transforms(anim.sample_local(k / 60)))
    return np.array(tails), worlds


def sphere_gap(tails, worlds, node, offset, radius):
    """Per frame and tail: distance to the sphere's centre minus its radius."""
    centres = np.array([transforms.transform_points(w[node], np.array([offset]))[0]
                        for w in worlds])
    return np.linalg.norm(tails - centres[:, None], axis=2) - radius


def test_sphere_collider_keeps_the_tails_out(device):
    hair = dict(HAIR, colliders=[0], gravity_power=2.0)
    tails, worlds = simulated_tails(device, [hair])
    gap = sphere_gap(tails, worlds, 6, [0, 0, -0.05], 0.08) - 0.02  # hit radius 0.02
    free, _ = simulated_tails(device, [dict(hair, colliders=[])])
    free_gap = sphere_gap(free, worlds, 6, [0, 0, -0.05], 0.08) - 0.02
    # one push per collider, then back to the bone length from the joint (as the reference
    # does): a tail whose joint is near the sphere may stay a little inside
    assert (free_gap < -0.003).mean() > 0.05  # without the collider the hair goes in
    assert (gap < -0.003).mean() < 0.2 * (free_gap < -0.003).mean()


def test_inside_sphere_keeps_the_tails_in(device):
    hair = dict(HAIR, colliders=[3], gravity_power=4.0, stiffness=0.0)
    tails, worlds = simulated_tails(device, [hair])
    gap = sphere_gap(tails, worlds, 1, [0, 0.2, -0.05], 0.25) + 0.02
    free, _ = simulated_tails(device, [dict(hair, colliders=[])])
    free_gap = sphere_gap(free, worlds, 1, [0, 0.2, -0.05], 0.25) + 0.02
    assert free_gap.max() > 0.08  # without it the tip hangs out of the sphere
    # with it: pulled in each step against gravity, re-projected to the bone length (as the
    # reference does), the tip settles a little outside
    assert gap[:, :2].max() < 0.003
    assert gap[-60:].max() < 0.4 * free_gap[-60:].max()  # settled (the root stops at 3 s)


def test_plane_keeps_the_tails_above(device):
    hang = dict(HAIR, stiffness=0.0, gravity_power=3.0, colliders=[2])
    tails, worlds = simulated_tails(device, [hang], frames=200)
    free, _ = simulated_tails(device, [dict(hang, colliders=[])], frames=200)
    normal = np.array([0, 1, 0.3]) / np.linalg.norm([0, 1, 0.3])

    def heights(t):
        out = []
        for k, w in enumerate(worlds):
            point = w[1][:3, 3]
            out.append((t[k] - point) @ (w[1][:3, :3] @ normal) - 0.02)
        return np.array(out)

    assert heights(free).min() < -0.03  # without it the hair hangs through the plane
    # with it: one push a step, re-projected to the bone length (the reference's way): the
    # penetration is cut, not removed
    assert heights(tails).min() > 0.5 * heights(free).min()
    assert heights(tails)[:, 0].min() > -0.003


def test_deterministic_bits(device):
    a, _ = run_both(device, [HAIR, BRAID], frames=60)
    b, _ = run_both(device, [HAIR, BRAID], frames=60)
    assert np.array_equal(a, b)


def timeline_run(device, fps: float, substeps: int, seconds: float = 4.0):
    skel = skeleton()
    timeline = Timeline(int(round(seconds * fps)) + 1, fps)
    _, worlds = simulate_animation(skel, animation(skel), spring_set([HAIR, BRAID]), timeline,
                                   substeps=substeps, device=device, record_world=True)
    return worlds[:, :, :3, 3]


def test_substeps_make_the_frame_rate_irrelevant(device):
    fine = timeline_run(device, 120.0, 1)
    coarse = timeline_run(device, 24.0, 5)
    common = fine[::5]
    assert np.abs(coarse - common).max() < 1e-3 * CHAIN
    plain = timeline_run(device, 24.0, 1)  # without substeps the motion differs
    assert np.abs(plain - common).max() > 1e-2 * CHAIN


def test_no_explosion_at_15_fps(device):
    skel = skeleton()
    fast = SkeletonAnimation(skel, {"n0": JointTrack(matrix=lambda t: (
        np.array([1.5 * np.sin(9 * t), 0, 0]), transforms.quat_from_axis_angle(
            (0, 1, 0), 2.0 * np.sin(6 * t)), np.ones(3)))}, time_unit="seconds")
    timeline = Timeline(151, 15.0)
    _, worlds = simulate_animation(skel, fast, spring_set([HAIR, BRAID]), timeline,
                                   device=device, record_world=True)
    p = worlds[:, :, :3, 3]
    assert np.isfinite(p).all()
    for a, b in ((2, 3), (3, 4), (4, 5), (7, 8), (8, 9)):
        rest = np.linalg.norm(np.asarray(REST[b][0]) * (1.3 if a == 3 else 1.0))
        lengths = np.linalg.norm(p[:, b] - p[:, a], axis=1)
        assert lengths.max() < 3.0 * rest  # bounded: re-measured lengths stretch, never blow up


def test_energy_decays_after_the_root_stops(device):
    fps = 60.0
    p = timeline_run(device, fps, 1, seconds=9.0)
    speed = np.linalg.norm(np.diff(p[:, 5], axis=0), axis=1) * fps  # tip speed, m/s
    stop = int(3.0 * fps)
    windows = [speed[stop + int(a * fps): stop + int(b * fps)].max()
               for a, b in ((0.0, 0.2), (0.3, 0.5), (2.0, 6.0))]
    moving = speed[:stop].max()
    assert moving > 0.5
    assert windows[0] > windows[1] > windows[2]
    assert windows[2] < 1e-3 * moving  # at rest again (float noise)


def test_model_layout_and_stages(device):
    model = SpringModel(skeleton(), spring_set([BRAID, HAIR]), device)
    assert model.chain_count == 2 and model.link_count == 5
    assert model.stages == [(0, 1), (1, 1)]  # the braid hangs from the hair: one stage later
    assert [model.skeleton.names[j] for j in model.link_joints] == ["n2", "n3", "n4", "n7", "n8"]
    assert model.collider_count == 5
    state = model.state()
    assert state.tail.shape == (5,) and state.rotation.dtype == wp.quat


@pytest.mark.parametrize("chain, message", [
    (SpringChain(["n2", "n4"]), "not a child"),
    (SpringChain(["n2", "nope"]), "no joint named 'nope'"),
])
def test_bad_chains_are_refused(chain, message):
    with pytest.raises(SpringError, match=message):
        SpringModel(skeleton(), SpringSet([chain]), "cpu")


def test_joint_in_two_springs_is_refused():
    with pytest.raises(SpringError, match="already simulated"):
        SpringModel(skeleton(), SpringSet([SpringChain(["n2", "n3"]),
                                           SpringChain(["n2", "n3", "n4"])]), "cpu")


@pytest.mark.parametrize("kwargs, message", [
    (dict(joints=["a"]), "at least 2 joints"),
    (dict(joints=["a", "b"], drag=1.5), "drag"),
    (dict(joints=["a", "b"], stiffness=[1, 2]), "stiffness"),
    (dict(joints=["a", "b"], gravity_dir=(0, np.nan, 0)), "gravity_dir"),
    (dict(joints=["a"], tip=(0, 0, 0)), "tip is zero"),
])
def test_bad_settings_are_refused(kwargs, message):
    with pytest.raises(SpringError, match=message):
        SpringChain(**kwargs)


def test_a_tip_simulates_the_last_joint(device):
    skel = skeleton()
    still = SkeletonAnimation(skel, time_unit="seconds")
    springs = SpringSet([SpringChain(["n2", "n3", "n4", "n5"], tip=(0, 0.1, 0),
                                     stiffness=0.0, gravity_power=1.0, drag=0.6)])
    assert SpringModel(skel, springs, device).link_count == 4
    sim = SpringSimulator(skel, still, springs, device)
    sim.reset(0.0)
    for k in range(1, 400):
        sim.step(k / 60, 1 / 60)
    world = sim.world()
    tip = transforms.transform_points(world[5], np.array([[0, 0.1, 0]]))[0]
    bone = tip - world[5][:3, 3]
    assert np.allclose(bone / np.linalg.norm(bone), [0, -1, 0], atol=1e-3)


def test_step_allocates_nothing_and_replays_from_a_capture(monkeypatch):
    """A step records into a graph (CPU capture here; CUDA in the device frame) and replays."""
    from warpskin.launch import single_threaded

    skel = skeleton()
    springs = spring_set([HAIR, BRAID])
    model = SpringModel(skel, springs, "cpu")
    dev = skel.to_device("cpu")
    a, b = model.state(), model.state()
    model.init(a, dev)
    rest = dev.world.numpy().copy()
    allocations = count_allocations(monkeypatch)
    with single_threaded(), wp.ScopedCapture(device="cpu") as capture:
        model.step(a, b, 1 / 60, dev)
        a.assign(b)
    monkeypatch.undo()
    assert allocations == []
    for _ in range(30):
        wp.capture_launch(capture.graph)
    replayed = dev.world.numpy().copy()
    assert np.abs(replayed - rest).max() > 0.01  # the replays stepped (gravity pulls the hair)
    c, d = model.state(), model.state()
    model.init(c, dev)
    for _ in range(30):
        model.step(c, d, 1 / 60, dev)
        c.assign(d)
    assert np.array_equal(dev.world.numpy(), replayed)


def test_several_characters_in_one_model_equal_each_alone(device):
    from warpskin.dynamics import simulate_animations

    first, second = skeleton(), skeleton()
    slow = animation(first)
    fast = SkeletonAnimation(second, {"n0": JointTrack(matrix=lambda t: root_motion(2.0 * t))},
                             time_unit="seconds")
    timeline = Timeline(61, 30.0)
    rigs = [(first, slow, spring_set([HAIR, BRAID])), (second, fast, spring_set([BRAID]))]
    together = simulate_animations(rigs, timeline, substeps=2, device=device)
    for (skel, clip, springs), joined in zip(rigs, together, strict=True):
        alone = simulate_animation(skel, clip, springs, timeline, substeps=2, device=device)
        assert joined.skeleton is skel
        for frame in (0, 17, 60):
            t = frame / 30.0
            assert np.allclose(joined.sample_local(t), alone.sample_local(t), atol=1e-6)
    assert not np.allclose(together[0].sample_local(1.0), together[1].sample_local(1.0))


def test_a_simulation_too_long_to_keep_is_refused():
    skel = skeleton()
    with pytest.raises(SpringError, match="rotation keys; bake fewer frames"):
        simulate_animation(skel, animation(skel), spring_set([HAIR]), Timeline(20_000_000, 24.0))


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device")
def test_cpu_and_cuda_agree():
    cpu, _ = run_both("cpu", [HAIR, BRAID], frames=200)
    cuda, _ = run_both("cuda:0", [HAIR, BRAID], frames=200)
    assert np.abs(cpu - cuda).max() < 1e-4 * CHAIN


def test_the_specs_fixed_length_would_play_differently(device):
    """Matching three-vrm (length re-measured) is a choice: the spec's fixed length is apart."""
    got, want = run_both(device, [dict(HAIR, colliders=[])], frames=300)
    fixed = ReferenceRig(PARENTS, REST, [dict(HAIR, colliders=[])], COLLIDERS, fixed_length=True)
    fixed.init({0: root_motion(0.0)})
    spec = [fixed.last_world[5][:3, 3]]
    for k in range(1, 301):
        spec.append(fixed.update({0: root_motion(k / 60)}, 1 / 60)[5][:3, 3])
    assert np.abs(got[:, 5] - want[:, 5]).max() < 1e-4 * CHAIN
    assert np.linalg.norm(got[:, 5] - np.array(spec), axis=1).max() > 0.01 * CHAIN
