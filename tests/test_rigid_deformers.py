"""Rotate, Twist, Bend and PositionRotation against numpy float64 references."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from conftest import PROJECT_DATA
from scipy.spatial.transform import Rotation

from warpskin.deform.base import DeformerStack
from warpskin.deform.rigid import Bend, DeformerError, PositionRotation, Rotate, Twist
from warpskin.errors import WarpskinError
from warpskin.mesh import Mesh
from warpskin.params import Keyframes

TOL = 2e-6  # float32 kernels on coordinates of size ~1


# -- references ------------------------------------------------------------------------------


def rot(axis, angle):
    """(3, 3) rotation by ``angle`` about ``axis`` (scipy, independent of warpskin)."""
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    return Rotation.from_rotvec(u * angle).as_matrix()


def rotate_each(points, axis, center, angles):
    """Rotate point k by angles[k] about the line through center along axis."""
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    mats = Rotation.from_rotvec(np.asarray(angles, float)[:, None] * u).as_matrix()
    return np.einsum("kij,kj->ki", mats, points - center) + center


def bend_reference(points, angle, length, origin, direction, axis):
    """Bend written as 'rotate the start-plane point about the line of curvature centres'."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    a = np.asarray(axis, float) - np.dot(axis, d) * d
    a /= np.linalg.norm(a)
    b = np.cross(a, d)
    out = np.array(points, float)
    if angle == 0:
        return out
    radius = length / angle
    centre = np.asarray(origin, float) + radius * b
    for k, x in enumerate(points):
        s = np.dot(x - origin, d)
        if s <= 0:
            continue
        sc = min(s, length)
        out[k] = centre + rot(a, sc / radius) @ (x - sc * d - centre)
    return out


@pytest.fixture(scope="module")
def pig():
    return Mesh.load(PROJECT_DATA / "pig.off")


def pairwise(points):
    return np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)


# -- Rotate -----------------------------------------------------------------------------------


def test_rotate_matches_reference_and_is_rigid(pig, device):
    axis, center, angle = (1.0, 2.0, -0.5), np.array([0.1, -0.2, 0.3]), 1.1
    got = Rotate(angle, axis, center).deform(pig, device=device)
    expected = (pig.points - center) @ rot(axis, angle).T + center
    np.testing.assert_allclose(got, expected, atol=TOL)
    np.testing.assert_allclose(pairwise(got), pairwise(pig.points), atol=1e-5)


def test_rotate_time_varying_angle_axis_center(pig, device):
    angle = Keyframes([0.0, 0.5, 1.0], [0.0, 1.0, -2.0])
    axis = lambda t: (np.cos(t), np.sin(t), 0.5)  # noqa: E731
    center = Keyframes([0.0, 1.0], [[0.0, 0.0, 0.0], [1.0, -1.0, 2.0]])
    deformer = Rotate(angle, axis, center)
    for t in (0.0, 0.3, 0.75, 1.0):
        got = deformer.deform(pig, t, device=device)
        theta = np.interp(t, [0.0, 0.5, 1.0], [0.0, 1.0, -2.0])
        c = np.array([1.0, -1.0, 2.0]) * t
        u = (np.cos(t), np.sin(t), 0.5)
        np.testing.assert_allclose(got, (pig.points - c) @ rot(u, theta).T + c, atol=4e-6)


def test_rotate_zero_angle_is_identity(pig, device):
    got = Rotate(0.0, (0, 0, 1), (0.3, 0.1, 0.0)).deform(pig, device=device)
    np.testing.assert_allclose(got, pig.points, atol=1e-7)


# -- Twist ------------------------------------------------------------------------------------


def test_twist_matches_reference(pig, device):
    axis, center, rate = np.array([0.0, 0.0, 2.0]), np.array([0.05, 0.0, -0.1]), 3.0
    got = Twist(rate, axis, center).deform(pig, device=device)
    s = (pig.points - center) @ (axis / 2.0)
    np.testing.assert_allclose(got, rotate_each(pig.points, axis, center, rate * s), atol=TOL)


def test_twist_limits_clamp_the_angle_and_ends_move_rigidly(pig, device):
    axis, center, rate, limits = (0.0, 0.0, 1.0), np.zeros(3), 4.0, (-0.2, 0.1)
    got = Twist(rate, axis, center, limits=limits).deform(pig, device=device)
    s = np.clip(pig.points[:, 2], *limits)
    np.testing.assert_allclose(got, rotate_each(pig.points, axis, center, rate * s), atol=TOL)
    beyond = pig.points[:, 2] > 0.1
    assert beyond.sum() > 20
    np.testing.assert_allclose(pairwise(got[beyond]), pairwise(pig.points[beyond]), atol=1e-5)
    # the height along the axis and the distance to it never change
    np.testing.assert_allclose(got[:, 2], pig.points[:, 2], atol=1e-6)
    np.testing.assert_allclose(
        np.linalg.norm(got[:, :2], axis=1), np.linalg.norm(pig.points[:, :2], axis=1), atol=1e-6
    )


def test_twist_callable_rate(pig, device):
    deformer = Twist(lambda t: 5.0 * t, (0, 1, 0))
    got = deformer.deform(pig, 0.4, device=device)
    s = pig.points[:, 1]
    expected = rotate_each(pig.points, (0, 1, 0), np.zeros(3), 2.0 * s)
    np.testing.assert_allclose(got, expected, atol=TOL)


# -- Bend -------------------------------------------------------------------------------------

BEND = dict(length=0.35, origin=np.array([0.0, 0.05, -0.1]), direction=(0.0, 0.0, -1.0),
            axis=(1.0, 0.0, 0.0))


@pytest.mark.parametrize("angle", [1.2, -0.7, 1e-5])
def test_bend_matches_reference(pig, device, angle):
    got = Bend(angle, **BEND).deform(pig, device=device)
    expected = bend_reference(pig.points, angle, **BEND)
    np.testing.assert_allclose(got, expected, atol=4e-6)


def test_bend_keeps_body_exactly_and_moves_the_end_rigidly(pig, device):
    got = Bend(1.0, **BEND).deform(pig, device=device)
    s = (pig.points - BEND["origin"]) @ np.array(BEND["direction"])
    behind, end = s <= 0, s > BEND["length"]
    assert behind.sum() > 100 and end.sum() >= 10
    np.testing.assert_array_equal(got[behind], pig.points[behind].astype(np.float32))
    np.testing.assert_allclose(pairwise(got[end]), pairwise(pig.points[end]), atol=1e-5)
    # the end part is turned by the full angle about the bend axis
    e = np.flatnonzero(end)
    before, after = pig.points[e[1]] - pig.points[e[0]], got[e[1]] - got[e[0]]
    np.testing.assert_allclose(after, rot(BEND["axis"], 1.0) @ before, atol=1e-5)


def test_bend_centre_line_lies_on_the_arc(device):
    angle, length = 1.5, 0.4
    origin, d, a = np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    s = np.linspace(0.0, length, 41)
    line = s[:, None] * d
    mesh = Mesh(line, np.array([[0, 1, 2]]))
    got = Bend(angle, length, origin, d, a).deform(mesh, device=device)
    radius = length / angle
    centre = radius * np.cross(a, d)  # positive angle bends d towards a × d
    np.testing.assert_allclose(np.linalg.norm(got - centre, axis=1), radius, atol=2e-6)
    # arc length is kept: the chord between samples is 2 R sin(Δφ/2)
    chords = np.linalg.norm(np.diff(got, axis=0), axis=1)
    np.testing.assert_allclose(chords, 2 * radius * np.sin(np.diff(s) / radius / 2), atol=2e-6)
    np.testing.assert_allclose(got[-1], centre + rot(a, angle) @ -centre, atol=2e-6)


def test_bend_keyframed_angle_and_callable_origin(pig, device):
    angle = Keyframes([0.0, 1.0], [0.0, -1.0])
    origin = lambda t: (0.0, 0.05, -0.1 + 0.1 * t)  # noqa: E731
    deformer = Bend(angle, BEND["length"], origin, BEND["direction"], BEND["axis"])
    got = deformer.deform(pig, 0.6, device=device)
    expected = bend_reference(pig.points, -0.6, BEND["length"], np.array([0.0, 0.05, -0.04]),
                              BEND["direction"], BEND["axis"])
    np.testing.assert_allclose(got, expected, atol=4e-6)


def test_bend_zero_angle_is_identity(pig, device):
    got = Bend(0.0, **BEND).deform(pig, device=device)
    np.testing.assert_allclose(got, pig.points, atol=1e-7)


# -- PositionRotation ----------------------------------------------------------------------------


def test_position_rotation_rest_positions(pig, device):
    fn = lambda p, t: t * (2.0 * p[:, 2] + p[:, 0] ** 2)  # noqa: E731
    axis, center = (0.0, 1.0, 1.0), np.array([0.0, 0.1, 0.0])
    got = PositionRotation(fn, axis, center).deform(pig, 0.8, device=device)
    expected = rotate_each(pig.points, axis, center, fn(pig.points, 0.8))
    np.testing.assert_allclose(got, expected, atol=TOL)


def test_position_rotation_input_positions_follow_the_stack(pig, device):
    shift = Rotate(0.5, (0, 1, 0))
    fn = lambda p, t: 3.0 * p[:, 0]  # noqa: E731
    stack = DeformerStack([shift, PositionRotation(fn, (1, 0, 0), positions="input")])
    got = stack.deform(pig, device=device)
    moved = pig.points @ rot((0, 1, 0), 0.5).T
    expected = rotate_each(moved, (1, 0, 0), np.zeros(3), 3.0 * moved[:, 0])
    np.testing.assert_allclose(got, expected, atol=4e-6)


def test_position_rotation_rejects_bad_angles(pig, device):
    with pytest.raises(DeformerError, match="angles"):
        PositionRotation(lambda p, t: p[:5, 0]).deform(pig, device=device)
    with pytest.raises(DeformerError, match="vertex 3"):
        PositionRotation(lambda p, t: np.where(np.arange(len(p)) == 3, np.nan, 0.0)).deform(
            pig, device=device
        )


def test_apply_allocates_nothing_and_reuses_buffers(pig, device):
    deformer = PositionRotation(lambda p, t: t * p[:, 1], (0, 0, 1))
    deformer.bind(pig, device)
    points_in = wp.array(pig.points.astype(np.float32), dtype=wp.vec3, device=device)
    points_out = wp.empty_like(points_in)
    buffer = deformer._angles.array.ptr
    from warpskin.timeline import Timeline

    for frame in Timeline(3):
        deformer.apply(points_in, points_out, frame)
        assert deformer._angles.array.ptr == buffer
        expected = rotate_each(pig.points, (0, 0, 1), np.zeros(3), frame.t * pig.points[:, 1])
        np.testing.assert_allclose(points_out.numpy(), expected, atol=TOL)


# -- bad input --------------------------------------------------------------------------------


def test_error_class_is_a_warpskin_error():
    assert issubclass(DeformerError, WarpskinError) and issubclass(DeformerError, ValueError)


@pytest.mark.parametrize(
    "build, message",
    [
        (lambda: Rotate(1.0, (0, 0, 0)), "axis must not be the zero vector"),
        (lambda: Rotate(1.0, Keyframes([0, 1], [[1, 0, 0], [0, 0, 0]])), "zero vector .t=1"),
        (lambda: Rotate(float("nan")), "angle must be one finite number"),
        (lambda: Rotate(1.0, (1, 0)), "axis must be 3 finite numbers"),
        (lambda: Twist(1.0, (0, 0, 0)), "axis must not be the zero vector"),
        (lambda: Twist(1.0, limits=(0.2, 0.1)), "s_min < s_max"),
        (lambda: Bend(1.0, 0.0), "length must be > 0"),
        (lambda: Bend(1.0, -0.3), "length must be > 0"),
        (lambda: Bend(1.0, 0.3, direction=(0, 0, 1), axis=(0, 0, 2)), "parallel"),
        (lambda: Bend(1.0, 0.3, direction=(0, 0, 0)), "direction must not be the zero vector"),
        (lambda: PositionRotation(lambda p, t: p[:, 0], (0, 0, 0)), "zero vector"),
        (lambda: PositionRotation(3.0), "must be callable"),
        (lambda: PositionRotation(lambda p, t: p[:, 0], positions="world"), "'rest' or 'input'"),
    ],
)
def test_bad_parameters_raise_clear_errors(build, message):
    with pytest.raises(DeformerError, match=message):
        build()


def test_callable_axis_turning_zero_later_fails_at_that_frame(pig, device):
    deformer = Rotate(1.0, lambda t: (1.0 - t, 0.0, 0.0))
    deformer.deform(pig, 0.5, device=device)
    with pytest.raises(DeformerError, match="zero vector .t=1"):
        deformer.deform(pig, 1.0, device=device)
