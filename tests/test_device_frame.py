"""Device-side clip sampling (kernels/tracks.py) and the one-graph frame (warpskin.device_frame).

References are float64 numpy written here: linear keys, slerp, axis-angle, T·R·S, FK, LBS,
area-weighted vertex normals.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

from warpskin.animation import JointTrack, RotationKeys, SkeletonAnimation, axis_angle_rotation
from warpskin.device_frame import DeviceFrame, Oscillation, compile_clip
from warpskin.errors import SkeletonError
from warpskin.mesh import Mesh
from warpskin.params import Keyframes
from warpskin.skeleton import Skeleton
from warpskin.skinning import skin_points
from warpskin.timeline import Timeline
from warpskin.weights import SkinWeights

NAMES = ["root", "spine", "arm", "hand", "leg", "tail", "ear"]
PARENTS = [None, "root", "spine", "arm", "root", "root", "tail"]
ROT_KEYS = ([0.0, 0.3, 1.0], [[0, 0, 0, 1], [0, 0.6, 0, 0.8], [0.5, 0.5, 0.5, 0.5]])


def _quat(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.append(axis * math.sin(angle / 2), math.cos(angle / 2))


def _quat_matrix(q):
    x, y, z, w = np.asarray(q, float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _trs(t, q, s):
    m = np.eye(4)
    m[:3, :3] = _quat_matrix(q) * np.asarray(s, float)
    m[:3, 3] = t
    return m


def _qmul(a, b):
    av, aw, bv, bw = np.asarray(a[:3]), a[3], np.asarray(b[:3]), b[3]
    return np.append(aw * bv + bw * av + np.cross(av, bv), aw * bw - av @ bv)


def _lerp_keys(times, values, t):
    values = np.asarray(values, float).reshape(len(times), -1)
    return np.array([np.interp(t, times, values[:, d]) for d in range(values.shape[1])])


def _slerp_keys(times, quats, t):
    quats = np.asarray(quats, float)
    quats = quats / np.linalg.norm(quats, axis=1)[:, None]
    if t <= times[0]:
        return quats[0]
    if t >= times[-1]:
        return quats[-1]
    k = int(np.searchsorted(times, t, side="right")) - 1
    u = (t - times[k]) / (times[k + 1] - times[k])
    a, b = quats[k], quats[k + 1]
    if a @ b < 0:
        b = -b
    theta = math.acos(min(abs(a @ b), 1.0))
    if theta < 1e-6:
        return a
    return (math.sin((1 - u) * theta) * a + math.sin(u * theta) * b) / math.sin(theta)


def _rig():
    rng = np.random.default_rng(5)
    rest = np.tile(np.eye(4), (len(NAMES), 1, 1))
    rest[1:, :3, 3] = rng.uniform(-1, 1, (len(NAMES) - 1, 3))
    rest[2, :3, :3] = _quat_matrix(_quat([0, 0, 1], 0.6))
    skeleton = Skeleton(NAMES, PARENTS, rest)
    tracks = {
        "root": JointTrack(translation=Keyframes([0, 0.5, 1], [[0, 0, 0], [1, 2, 3], [0, 1, 0]])),
        "spine": JointTrack(rotation=RotationKeys(*ROT_KEYS), scale=Keyframes([0, 1], [1.0, 1.3])),
        "arm": JointTrack(
            rotation=axis_angle_rotation([1, 1, 0], Keyframes([0, 1], [0.0, 2.0])),
            relative_rotation=True,
        ),
        "hand": JointTrack(rotation=axis_angle_rotation([0, 0, 1], Oscillation(0.4, phase=1.0))),
        "leg": JointTrack(translation=lambda t: [t, 0.0, t * t]),  # a Python function: baked
        "tail": JointTrack(matrix=lambda t: _trs([t, 0, 0], _quat([0, 1, 0], t), [1, 1, 1])),
    }
    return skeleton, SkeletonAnimation(skeleton, tracks), rest


def _reference_local(rest, t):
    """(J, 4, 4) float64 local transforms of :func:`_rig`'s clip at normalized time ``t``."""
    local = rest.copy()
    local[0] = _trs(_lerp_keys([0, 0.5, 1], [[0, 0, 0], [1, 2, 3], [0, 1, 0]], t), [0, 0, 0, 1], 1)
    scale = np.interp(t, [0, 1], [1.0, 1.3])  # exact: never rounded to UsdSkel's half3
    local[1] = _trs(rest[1, :3, 3], _slerp_keys(np.array(ROT_KEYS[0]), ROT_KEYS[1], t), scale)
    q_arm = _qmul(_quat([0, 0, 1], 0.6), _quat([1, 1, 0], np.interp(t, [0, 1], [0.0, 2.0])))
    local[2] = _trs(rest[2, :3, 3], q_arm, 1)
    local[3] = _trs(rest[3, :3, 3], _quat([0, 0, 1], 0.4 * math.sin(2 * math.pi * t + 1)), 1)
    local[4] = _trs([t, 0, t * t], [0, 0, 0, 1], 1)
    local[5] = _trs([t, 0, 0], _quat([0, 1, 0], t), 1)
    return local


def _sample(clip, time, device):
    clock = wp.array([time], dtype=wp.float32, device=device)
    out = wp.zeros(clip.joint_count, dtype=wp.mat44, device=device)
    clip.launch(clock, out)
    return out.numpy().astype(np.float64)


def test_compiled_clip_matches_reference_at_every_frame(device):
    skeleton, animation, rest = _rig()
    timeline = Timeline(9, 24.0)
    clip = compile_clip(animation, timeline=timeline, device=device)
    assert clip.baked == (4, 5)  # the Python-function joints
    for time in timeline:
        got = _sample(clip, time.t, device)
        np.testing.assert_allclose(got, _reference_local(rest, time.t), atol=2e-6)
        np.testing.assert_allclose(got, animation.sample_local(time), atol=2e-6)


def test_compiled_tracks_between_frames_and_outside_the_keys(device):
    skeleton, animation, rest = _rig()
    clip = compile_clip(animation, timeline=Timeline(9, 24.0), device=device)
    exact = [0, 1, 2, 3, 6]  # keyed, oscillating and rest joints: exact at any time
    for t in (-0.5, 0.07, 0.3, 0.61, 0.999, 1.7):
        got = _sample(clip, t, device)
        np.testing.assert_allclose(got[exact], _reference_local(rest, t)[exact], atol=2e-6)
    # a baked joint interpolates its per-frame keys between frames: near, not equal
    got = _sample(clip, 0.07, device)
    assert 1e-5 < np.abs(got[4] - _reference_local(rest, 0.07)[4]).max() < 1e-2


def test_clip_without_functions_needs_no_timeline(device):
    skeleton, animation, rest = _rig()
    del animation.tracks[skeleton.index("leg")], animation.tracks[skeleton.index("tail")]
    clip = compile_clip(animation, device=device)
    assert clip.baked == ()
    ref = _reference_local(rest, 0.42)
    ref[4], ref[5] = rest[4], rest[5]
    np.testing.assert_allclose(_sample(clip, 0.42, device), ref, atol=2e-6)


def test_function_track_without_timeline_is_refused():
    skeleton, animation, _ = _rig()
    with pytest.raises(SkeletonError, match="'leg'.*timeline"):
        compile_clip(animation, device="cpu")


def test_oscillation_checks_and_evaluates():
    assert Oscillation(0.5, omega=2.0, phase=0.1, offset=0.2)(0.3) == pytest.approx(
        0.2 + 0.5 * math.sin(0.7)
    )
    with pytest.raises(SkeletonError, match="finite"):
        Oscillation(float("nan"))


# -- the whole frame -----------------------------------------------------------------------------


def _tube(rings=12, around=10):
    """A closed-ish tube along y through the rig (rings × around vertices, capped by fans)."""
    theta = np.linspace(0, 2 * np.pi, around, endpoint=False)
    ys = np.linspace(-1.0, 1.5, rings)
    points = np.array([[0.4 * math.cos(a), y, 0.4 * math.sin(a)] for y in ys for a in theta])
    faces = []
    for r in range(rings - 1):
        for k in range(around):
            a, b = r * around + k, r * around + (k + 1) % around
            faces += [[a, a + around, b], [b, a + around, b + around]]
    return Mesh(points, np.array(faces, np.int32))


def _weights(vertex_count, joint_count):
    rng = np.random.default_rng(3)
    indices = np.stack([rng.permutation(joint_count)[:4] for _ in range(vertex_count)])
    raw = rng.random((vertex_count, 4)) + 0.05
    return SkinWeights(indices.astype(np.int32), (raw / raw.sum(1, keepdims=True)).astype("f4"))


def _reference_frame(skeleton, rest, weights, points, faces, t):
    local = _reference_local(rest, t)
    world = np.empty_like(local)
    for j, p in enumerate(skeleton.parents):  # parents before children
        world[j] = local[j] if p < 0 else world[p] @ local[j]
    skin = world @ np.linalg.inv(skeleton.bind_world)
    w = weights.joint_weights.astype(np.float64)
    blend = np.einsum("vk,vkij->vij", w, skin[weights.joint_indices])
    posed = np.einsum("vij,vj->vi", blend[:, :3, :3], points) + blend[:, :3, 3]
    tri = posed[faces]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # |n| = 2 · area
    normals = np.zeros_like(posed)
    for c in range(3):
        np.add.at(normals, faces[:, c], face_n)
    return posed, normals / np.linalg.norm(normals, axis=1)[:, None]


@pytest.mark.parametrize("graph", [True, False])
def test_device_frame_steps_match_reference(device, graph):
    skeleton, animation, rest = _rig()
    mesh = _tube()
    weights = _weights(mesh.vertex_count, skeleton.joint_count)
    timeline = Timeline(7, 24.0)
    frame = DeviceFrame(mesh, skeleton, animation, weights, timeline=timeline, device=device,
                        graph=graph)
    assert frame.uses_graph == (graph and wp.get_device(device).is_cuda)
    size = np.linalg.norm(np.ptp(mesh.points, axis=0))
    for f in [0, 1, 2, 3, 4, 5, 6, 0, 1]:  # the clock wraps after the last frame
        frame.step()
        ref_points, ref_normals = _reference_frame(
            skeleton, rest, weights, mesh.points, mesh.faces, timeline.at(f).t
        )
        assert frame.clock_time.numpy()[0] == pytest.approx(timeline.at(f).t, abs=1e-7)
        assert np.abs(frame.points.numpy() - ref_points).max() <= 1e-5 * size
        assert np.abs(frame.normals.numpy() - ref_normals).max() <= 1e-4
    frame.seek(4)
    frame.step()
    ref_points, _ = _reference_frame(
        skeleton, rest, weights, mesh.points, mesh.faces, timeline.at(4).t
    )
    assert np.abs(frame.points.numpy() - ref_points).max() <= 1e-5 * size
    assert frame.clock_frame.numpy()[0] == 5


def test_device_frame_dqs_matches_skin_points(device):
    skeleton, animation, _ = _rig()
    mesh = _tube()
    weights = _weights(mesh.vertex_count, skeleton.joint_count)
    timeline = Timeline(5, 24.0)
    frame = DeviceFrame(mesh, skeleton, animation, weights, timeline=timeline, method="dqs",
                        normals=None, device=device)
    assert frame.normals is None
    frame.seek(3)
    frame.step()
    skin = wp.array(
        skeleton.skinning_matrices(animation.sample_local(timeline.at(3))).astype(np.float32),
        dtype=wp.mat44, device=device,
    )
    indices, values = weights.to_device(device)
    rest = wp.array(mesh.points.astype(np.float32), dtype=wp.vec3, device=device)
    want = skin_points(rest, indices, values, skin, method="dqs").numpy()
    np.testing.assert_allclose(frame.points.numpy(), want, atol=2e-5)


def test_device_frame_seconds_clock(device):
    skeleton, animation, _ = _rig()
    seconds = SkeletonAnimation(skeleton, dict(zip(
        [skeleton.names[j] for j in animation.tracks], animation.tracks.values(), strict=True
    )), time_unit="seconds")
    mesh = _tube(4, 5)
    timeline = Timeline(4, 10.0)
    frame = DeviceFrame(mesh, skeleton, seconds, _weights(mesh.vertex_count, 7),
                        timeline=timeline, normals=None, device=device)
    frame.seek(2)
    frame.step()
    assert frame.clock_time.numpy()[0] == pytest.approx(0.2, abs=1e-7)


def test_device_frame_rejects_bad_options():
    skeleton, animation, _ = _rig()
    mesh = _tube(4, 5)
    weights = _weights(mesh.vertex_count, 7)
    with pytest.raises(SkeletonError, match="unknown skinning method"):
        DeviceFrame(mesh, skeleton, animation, weights, timeline=Timeline(3), method="x",
                    device="cpu")
    with pytest.raises(Exception, match="weighting"):
        DeviceFrame(mesh, skeleton, animation, weights, timeline=Timeline(3), normals="cot",
                    device="cpu")
    other = Skeleton(["a"], [None], np.eye(4)[None])
    with pytest.raises(SkeletonError, match="another skeleton"):
        DeviceFrame(mesh, other, animation, weights, timeline=Timeline(3), device="cpu")
