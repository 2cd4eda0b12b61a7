"""Host transforms against scipy's Rotation/Slerp (an independent float64 reference)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from warpskin import transforms as T
from warpskin.errors import ParamError, TransformError
from warpskin.params import Keyframes, evaluate
from warpskin.timeline import Timeline


def _same_rotation(q1, q2):
    return min(np.abs(q1 - q2).max(), np.abs(q1 + q2).max())


def test_axis_angle_matrix_matches_scipy_rotvec(rng):
    for _ in range(50):
        axis = rng.normal(size=3) * rng.uniform(0.1, 10)
        angle = rng.uniform(-2 * np.pi, 2 * np.pi)
        reference = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()
        np.testing.assert_allclose(T.axis_angle_matrix(axis, angle), reference, atol=1e-12)
        assert T.is_rotation(T.axis_angle_matrix4(axis, angle))


@pytest.mark.parametrize("axis", [(0, 0, 0), (np.nan, 0, 1), (1, 2)])
def test_bad_axis_is_rejected(axis):
    with pytest.raises(TransformError, match="axis"):
        T.axis_angle_matrix(axis, 0.5)


def test_quaternion_matrix_round_trip_including_half_turns(rng):
    for k in range(400):
        q = Rotation.random(random_state=k).as_quat()  # scipy is (x, y, z, w) too
        if k % 4 == 0:  # half turns: w = 0, where naive conversions divide by zero
            axis = rng.normal(size=3)
            q = np.append(axis / np.linalg.norm(axis), 0.0)
        m = Rotation.from_quat(q).as_matrix()
        np.testing.assert_allclose(T.matrix_from_quat(q), m, atol=1e-12)
        got = T.quat_from_matrix(m)
        assert got[3] >= 0
        assert _same_rotation(got, q) < 1e-12


def test_quat_multiply_composes_like_matrices():
    a, b = Rotation.random(2, random_state=7).as_quat()
    product = T.matrix_from_quat(T.quat_multiply(a, b))
    np.testing.assert_allclose(product, T.matrix_from_quat(a) @ T.matrix_from_quat(b), atol=1e-12)


@pytest.mark.parametrize("u", [0.0, 0.3, 0.7, 1.0])
def test_slerp_matches_scipy(u):
    a, b = Rotation.random(2, random_state=3).as_quat()
    reference = Slerp([0, 1], Rotation.from_quat([a, b]))(u).as_quat()
    assert _same_rotation(T.quat_slerp(a, b, u), reference) < 1e-9


def test_slerp_takes_the_short_arc():
    a = T.quat_from_axis_angle((0, 0, 1), 0.1)
    b = -T.quat_from_axis_angle((0, 0, 1), 0.3)  # same rotation as +q, other hemisphere
    half = T.quat_slerp(a, b, 0.5)
    assert _same_rotation(half, T.quat_from_axis_angle((0, 0, 1), 0.2)) < 1e-12


def test_rotation_about_a_centre_is_r_x_minus_c_plus_c(rng):
    centre, axis, angle = np.array([0.3, -1.0, 2.0]), np.array([1.0, 2.0, 3.0]), 0.7
    x = rng.normal(size=(20, 3))
    r = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()
    expected = (x - centre) @ r.T + centre
    got = T.transform_points(T.rotation_about(centre, axis, angle), x)
    np.testing.assert_allclose(got, expected, atol=1e-12)
    np.testing.assert_allclose(T.transform_points(T.rotation_about(centre, axis, angle),
                                                  centre[None]), centre[None], atol=1e-12)


def test_compose_applies_the_last_matrix_first(rng):
    x = rng.normal(size=(4, 3))
    move = T.translation_matrix((1.0, 0.0, 0.0))
    turn = T.axis_angle_matrix4((0, 0, 1), np.pi / 2)
    got = T.transform_points(T.compose(move, turn), x)
    expected = x @ Rotation.from_rotvec([0, 0, np.pi / 2]).as_matrix().T + [1.0, 0.0, 0.0]
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_trs_decomposition_round_trips_with_a_mirror():
    q = Rotation.random(random_state=5).as_quat()
    m = T.trs_matrix((1.0, 2.0, 3.0), q, (-2.0, 0.5, 3.0))
    t, q2, s = T.decompose_trs(m)
    np.testing.assert_allclose(T.trs_matrix(t, q2, s), m, atol=1e-12)
    assert s[0] < 0 and np.allclose(np.abs(s), [2.0, 0.5, 3.0])


def test_keyframes_interpolate_and_hold():
    keys = Keyframes([0.0, 0.5, 1.0], [0.0, 2.0, 1.0])
    assert evaluate(keys, 0.25) == pytest.approx(1.0)
    assert evaluate(keys, 0.75) == pytest.approx(1.5)
    assert evaluate(keys, -1.0) == 0.0 and evaluate(keys, 2.0) == 1.0
    vector = Keyframes([0.0, 1.0], [[0, 0, 0], [2, 4, 6]])
    np.testing.assert_allclose(vector(0.5), [1, 2, 3])
    assert evaluate(lambda t: 3 * t, 0.5) == 1.5 and evaluate(7.0, 0.3) == 7.0


@pytest.mark.parametrize(
    ("times", "values", "message"),
    [([], [], "at least one"), ([0, 1], [1], "key values"), ([0, 0], [1, 2], "increasing"),
     ([0, 1], [1, np.inf], "finite")],
)
def test_bad_keyframes_raise_param_error(times, values, message):
    with pytest.raises(ParamError, match=message):
        Keyframes(times, values)


def test_timeline_frames_and_normalized_time():
    timeline = Timeline(frame_count=25, fps=24.0)
    times = list(timeline)
    assert len(times) == 25 and times[0].t == 0.0 and times[-1].t == 1.0
    assert times[12].seconds == pytest.approx(0.5) and timeline.duration == pytest.approx(1.0)
    assert Timeline(frame_count=1).at(0).t == 0.0
    with pytest.raises(ParamError, match="frame count"):
        Timeline(frame_count=0)
    with pytest.raises(ParamError, match="fps"):
        Timeline(fps=0)


def test_align_quat_signs_flips_only_rows_in_the_other_hemisphere():
    reference = np.array([[0, 0, 0, 1.0], [0, 0, 0, 1.0], [1.0, 0, 0, 0]])
    quats = np.array([[0, 0, 0.6, -0.8], [0, 0, 0.6, 0.8], [-1.0, 0, 0, 0]])
    got = T.align_quat_signs(quats, reference)
    np.testing.assert_array_equal(got, [[0, 0, -0.6, 0.8], [0, 0, 0.6, 0.8], [1.0, 0, 0, 0]])
    assert np.einsum("jk,jk->j", got, reference).min() >= 0


def test_quat_sign_continuous_keeps_neighbouring_frames_in_one_hemisphere():
    angles = np.linspace(0, 3 * np.pi, 40)
    quats = np.array([T.quat_from_axis_angle((0, 1, 0), a) for a in angles])
    quats[::3] *= -1  # random-looking sign flips, same rotations
    got = T.quat_sign_continuous(quats)
    assert (np.einsum("fk,fk->f", got[1:], got[:-1]) > 0).all()
    for q, original in zip(got, quats):
        np.testing.assert_allclose(T.matrix_from_quat(q), T.matrix_from_quat(original), atol=1e-12)
