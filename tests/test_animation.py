"""Joint tracks: slerped rotation keys, linear keys, procedural tracks, sampling for USD."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from warpskin.animation import (
    AxisAngleRotation,
    JointTrack,
    RotationKeys,
    SkeletonAnimation,
    axis_angle_rotation,
)
from warpskin.errors import SkeletonError, TransformError
from warpskin.params import Keyframes
from warpskin.skeleton import Skeleton
from warpskin.timeline import Timeline


def quat_z(angle):
    return np.array([0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)])


def same_rotation(a, b, tol=1e-12):
    return abs(abs(float(np.dot(a, b))) - 1.0) < tol


@pytest.fixture
def skel():
    return (
        Skeleton.builder()
        .joint("root", translation=(0, 1, 0))
        .joint("arm", "root", translation=(0.5, 0, 0), rotation=quat_z(0.2), scale=2.0)
        .joint("hand", "arm", translation=(0.3, 0, 0))
        .build()
    )


def test_rotation_keys_slerp_at_constant_angular_speed():
    keys = RotationKeys([0.0, 1.0], [quat_z(0.0), quat_z(2.0)])
    for u in (0.0, 0.25, 0.5, 0.9, 1.0):
        assert same_rotation(keys(u), quat_z(2.0 * u))
    assert same_rotation(keys(-1.0), quat_z(0.0))
    assert same_rotation(keys(5.0), quat_z(2.0))


def test_rotation_keys_take_the_short_arc():
    keys = RotationKeys([0.0, 1.0], [quat_z(0.0), -quat_z(1.0)])  # -q is the same rotation
    assert same_rotation(keys(0.5), quat_z(0.5))


def test_rotation_keys_three_keys_pick_the_right_interval():
    keys = RotationKeys([0.0, 0.5, 1.0], [quat_z(0.0), quat_z(1.0), quat_z(0.0)])
    assert same_rotation(keys(0.75), quat_z(0.5))


def test_missing_components_keep_rest_and_keys_interpolate(skel):
    anim = SkeletonAnimation(
        skel,
        {
            "arm": JointTrack(translation=Keyframes([0, 1], [[0, 0, 0], [1, 2, 3]])),
            "hand": JointTrack(rotation=RotationKeys([0, 1], [quat_z(0), quat_z(1.0)])),
        },
    )
    local = anim.sample_local(0.5)
    np.testing.assert_array_equal(local[skel.index("root")], skel.rest_local[skel.index("root")])
    arm = local[skel.index("arm")]
    np.testing.assert_allclose(arm[:3, 3], [0.5, 1.0, 1.5])
    expected_linear = Rotation.from_rotvec([0, 0, 0.2]).as_matrix() * 2.0  # rest rotation, scale
    np.testing.assert_allclose(arm[:3, :3], expected_linear, atol=1e-12)
    hand = local[skel.index("hand")]
    np.testing.assert_allclose(
        hand[:3, :3], Rotation.from_rotvec([0, 0, 0.5]).as_matrix(), atol=1e-12
    )
    np.testing.assert_allclose(hand[:3, 3], [0.3, 0, 0])


@pytest.mark.parametrize("counts", [(40, 25), (5000, 3001)])  # one scan / a search per row
def test_long_irregular_keys_interpolate_like_numpy(skel, counts):
    rng = np.random.default_rng(3)
    keys = {}
    for name, count in zip(("arm", "hand"), counts, strict=True):
        times = np.cumsum(rng.uniform(0.001, 0.01, count))
        keys[name] = (times, rng.uniform(-1, 1, (count, 3)))
    anim = SkeletonAnimation(
        skel, {n: JointTrack(translation=Keyframes(t, v)) for n, (t, v) in keys.items()}
    )
    last = max(t[-1] for t, _ in keys.values())
    probes = np.concatenate([[-1.0, 0.0, last + 1.0], keys["arm"][0][::97],
                             keys["hand"][0][::89], rng.uniform(0, last, 50)])
    for time in probes:
        local = anim.sample_local(time)
        for name, (t, v) in keys.items():  # reference: np.interp holds the ends
            expected = [np.interp(time, t, v[:, c]) for c in range(3)]
            np.testing.assert_allclose(local[skel.index(name)][:3, 3], expected, atol=1e-12)


def test_procedural_matrix_and_trs_tracks(skel):
    def matrix(t):
        m = np.eye(4)
        m[:3, 3] = [t, 0, 0]
        return m

    anim = SkeletonAnimation(
        skel,
        {
            "root": JointTrack(matrix=matrix),
            "hand": JointTrack(matrix=lambda t: ((0, t, 0), quat_z(t), 1.5)),
        },
    )
    local = anim.sample_local(0.25)
    np.testing.assert_array_equal(local[0], matrix(0.25))
    hand = local[skel.index("hand")]
    np.testing.assert_allclose(hand[:3, :3], Rotation.from_rotvec([0, 0, 0.25]).as_matrix() * 1.5)
    np.testing.assert_allclose(hand[:3, 3], [0, 0.25, 0])


def test_relative_rotation_composes_after_rest(skel):
    anim = SkeletonAnimation(
        skel, {"arm": JointTrack(rotation=quat_z(0.3), relative_rotation=True)}
    )
    arm = anim.sample_local(0.0)[skel.index("arm")]
    np.testing.assert_allclose(
        arm[:3, :3], Rotation.from_rotvec([0, 0, 0.5]).as_matrix() * 2, atol=1e-12
    )


def test_relative_rotation_is_stable_over_repeated_samples(skel):
    arm = skel.index("arm")
    rotations = (
        quat_z(0.3),
        axis_angle_rotation((0, 0, 1), 0.3),
        RotationKeys([0.0], [quat_z(0.3)]),
    )
    for rotation in rotations:
        track = JointTrack(rotation=rotation, relative_rotation=True)
        anim = SkeletonAnimation(skel, {"arm": track})
        for _ in range(3):  # q_rest ⊗ q every time, never compounded onto the previous sample
            assert same_rotation(anim.sample_trs(0.5)[1][arm], quat_z(0.5))
            np.testing.assert_allclose(
                anim.sample_local(0.5)[arm, :3, :3],
                Rotation.from_rotvec([0, 0, 0.5]).as_matrix() * 2,
                atol=1e-12,
            )


def test_relative_track_without_rotation_keeps_the_rest_rotation(skel):
    arm = skel.index("arm")
    anim = SkeletonAnimation(
        skel, {"arm": JointTrack(translation=(1.0, 0.0, 0.0), relative_rotation=True)}
    )
    for _ in range(3):
        assert same_rotation(anim.sample_trs(0.5)[1][arm], quat_z(0.2))  # not rest ⊗ rest
        np.testing.assert_allclose(
            anim.sample_local(0.5)[arm, :3, :3],
            Rotation.from_rotvec([0, 0, 0.2]).as_matrix() * 2,
            atol=1e-12,
        )


def test_time_units_seconds_and_normalized(skel):
    timeline = Timeline(frame_count=49, fps=24.0)
    time = timeline.at(24)  # 1 s, t = 0.5
    track = {"hand": JointTrack(rotation=axis_angle_rotation((0, 0, 1), lambda x: x))}
    by_t = SkeletonAnimation(skel, track).sample_local(time)[2]
    by_s = SkeletonAnimation(skel, track, time_unit="seconds").sample_local(time)[2]
    np.testing.assert_allclose(
        by_t[:3, :3], Rotation.from_rotvec([0, 0, 0.5]).as_matrix(), atol=1e-12
    )
    np.testing.assert_allclose(
        by_s[:3, :3], Rotation.from_rotvec([0, 0, 1.0]).as_matrix(), atol=1e-12
    )


def test_sample_trs_recomposes_to_sample_local(skel, rng):
    anim = SkeletonAnimation(
        skel,
        {
            "root": JointTrack(rotation=axis_angle_rotation((1, 1, 0), lambda t: 3 * t)),
            "arm": JointTrack(scale=Keyframes([0, 1], [[1, 1, 1], [2, 0.5, 1]])),
        },
    )
    for t in rng.uniform(0, 1, 5):
        tr, rot, sc = anim.sample_trs(t)
        local = anim.sample_local(t)
        for j in range(skel.joint_count):
            m = np.eye(4)
            m[:3, :3] = Rotation.from_quat(rot[j]).as_matrix() * sc[j]
            m[:3, 3] = tr[j]
            np.testing.assert_allclose(m, local[j], atol=1e-12)


def test_sample_timeline_keeps_quaternions_continuous(skel):
    anim = SkeletonAnimation(
        skel, {"hand": JointTrack(rotation=axis_angle_rotation((0, 0, 1), lambda t: 4 * np.pi * t))}
    )
    frames = anim.sample_timeline(Timeline(frame_count=33))
    rot = frames["rotations"][:, 2]
    assert frames["translations"].shape == (33, 3, 3)
    assert frames["local"].shape == (33, 3, 4, 4)
    assert (np.einsum("fk,fk->f", rot[1:], rot[:-1]) > 0).all()


def test_out_buffer_is_filled_in_place(skel):
    out = np.zeros((3, 4, 4), dtype=np.float32)
    result = SkeletonAnimation(skel).sample_local(0.0, out=out)
    assert result is out
    np.testing.assert_allclose(out, skel.rest_local, atol=1e-7)


def test_animation_errors(skel):
    with pytest.raises(SkeletonError, match="no joint named 'tail'"):
        SkeletonAnimation(skel, {"tail": JointTrack(rotation=quat_z(1))})
    with pytest.raises(SkeletonError, match="time_unit"):
        SkeletonAnimation(skel, time_unit="frames")
    with pytest.raises(SkeletonError, match="either matrix or components"):
        JointTrack(matrix=lambda t: np.eye(4), rotation=quat_z(1))
    with pytest.raises(SkeletonError, match="increase"):
        RotationKeys([0, 0], [quat_z(0), quat_z(1)])
    with pytest.raises(SkeletonError, match="non-zero"):
        RotationKeys([0], [[0, 0, 0, 0]])
    bad = SkeletonAnimation(skel, {"arm": JointTrack(matrix=lambda t: np.eye(3))})
    with pytest.raises(SkeletonError, match="joint 'arm': procedural track must return"):
        bad.sample_local(0.0)
    with pytest.raises(SkeletonError, match="out must have shape"):
        SkeletonAnimation(skel).sample_local(0.0, out=np.zeros((2, 4, 4)))


# -- vectorized sampling against a joint-by-joint float64 reference ----------------------------


def lerp_reference(times, values, t):
    """np.interp per component: held before the first and after the last key."""
    values = np.asarray(values, dtype=float).reshape(len(times), -1)
    return np.array([np.interp(t, times, values[:, d]) for d in range(values.shape[1])])


def slerp_reference(times, quats, t):
    """Shortest-arc slerp between the two keys around t (scipy), held outside the keys."""
    quats = np.asarray(quats, dtype=float)
    if t <= times[0]:
        return quats[0] / np.linalg.norm(quats[0])
    if t >= times[-1]:
        return quats[-1] / np.linalg.norm(quats[-1])
    k = np.searchsorted(times, t, side="right") - 1
    a, b = quats[k] / np.linalg.norm(quats[k]), quats[k + 1] / np.linalg.norm(quats[k + 1])
    if a @ b < 0:
        b = -b
    u = (t - times[k]) / (times[k + 1] - times[k])
    rel = Rotation.from_quat(b) * Rotation.from_quat(a).inv()
    return (Rotation.from_rotvec(u * rel.as_rotvec()) * Rotation.from_quat(a)).as_quat()


def trs_reference(t, q, s):
    """T · R · S, the scale exact (never rounded: what a point cache must reproduce)."""
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(q).as_matrix() * np.broadcast_to(s, (3,))
    m[:3, 3] = t
    return m


@pytest.fixture
def chain():
    """Twelve joints in a chain, each with a scaled, rotated rest transform."""
    rng = np.random.default_rng(7)
    builder = Skeleton.builder()
    for j in range(12):
        builder.joint(
            f"j{j}",
            None if j == 0 else f"j{j - 1}",
            translation=rng.uniform(-1, 1, 3),
            rotation=Rotation.random(random_state=j).as_quat(),
            scale=rng.uniform(0.5, 2.0, 3),
        )
    return builder.build()


def test_every_track_kind_sampled_at_once_matches_joint_by_joint_reference(chain):
    rest_t, rest_r, rest_s = chain.rest_trs()
    qa, qb, qc = (Rotation.random(random_state=s).as_quat() for s in (1, 2, 3))
    t3 = [0.1, 0.4, 0.9]
    tracks = {
        "j1": JointTrack(translation=Keyframes([0.2, 0.6], [[0, 0, 0], [1, 2, 3]])),
        "j2": JointTrack(
            translation=Keyframes(t3, [[0, 0, 0], [1, 0, 0], [1, 1, -1]]),
            scale=Keyframes([0.0, 1.0], [1.0, 3.0]),
        ),
        "j3": JointTrack(rotation=RotationKeys(t3, [qa, qb, -qc])),
        "j4": JointTrack(rotation=RotationKeys([0.5], [qb])),
        "j5": JointTrack(rotation=axis_angle_rotation((1, 2, 0), Keyframes([0, 1], [0.0, 2.0]))),
        "j6": JointTrack(rotation=axis_angle_rotation((0, 0, 3), 0.7), scale=2.0),
        "j7": JointTrack(
            rotation=axis_angle_rotation((0, 1, 1), lambda t: 5 * t), relative_rotation=True
        ),
        "j8": JointTrack(
            rotation=lambda t: (np.sin(t), 0.0, 0.0, 2.0),
            translation=lambda t: np.array([t, -t, 0.5]),
            scale=lambda t: (1.0, 1.0 + t, 2.0),
        ),
        "j9": JointTrack(
            rotation=qa * 3.0,
            relative_rotation=True,
            scale=Keyframes([0, 1], [[1, 2, 3], [3, 2, 1]]),
        ),
        "j10": JointTrack(matrix=lambda t: ((t, 0, 0), qc, (1, 2, 1))),
    }
    anim = SkeletonAnimation(chain, tracks)

    def reference(t):
        out = np.stack([trs_reference(*trs) for trs in zip(rest_t, rest_r, rest_s)])
        unit = lambda q: np.asarray(q, float) / np.linalg.norm(q)  # noqa: E731

        def axis_quat(axis, angle):
            return Rotation.from_rotvec(unit(axis) * angle).as_quat()

        def relative(j, q):
            return (Rotation.from_quat(rest_r[j]) * Rotation.from_quat(q)).as_quat()

        out[1] = trs_reference(
            lerp_reference([0.2, 0.6], [[0, 0, 0], [1, 2, 3]], t), rest_r[1], rest_s[1]
        )
        out[2] = trs_reference(
            lerp_reference(t3, [[0, 0, 0], [1, 0, 0], [1, 1, -1]], t),
            rest_r[2],
            np.interp(t, [0, 1], [1, 3]),
        )
        out[3] = trs_reference(rest_t[3], slerp_reference(t3, [qa, qb, -qc], t), rest_s[3])
        out[4] = trs_reference(rest_t[4], unit(qb), rest_s[4])
        out[5] = trs_reference(
            rest_t[5], axis_quat((1, 2, 0), np.interp(t, [0, 1], [0, 2])), rest_s[5]
        )
        out[6] = trs_reference(rest_t[6], axis_quat((0, 0, 3), 0.7), 2.0)
        out[7] = trs_reference(rest_t[7], relative(7, axis_quat((0, 1, 1), 5 * t)), rest_s[7])
        out[8] = trs_reference([t, -t, 0.5], unit((np.sin(t), 0, 0, 2)), (1, 1 + t, 2))
        out[9] = trs_reference(
            rest_t[9], relative(9, unit(qa)), lerp_reference([0, 1], [[1, 2, 3], [3, 2, 1]], t)
        )
        out[10] = trs_reference((t, 0, 0), qc, (1, 2, 1))
        return out

    for t in (-0.5, 0.0, 0.1, 0.25, 0.4, 0.5, 0.6, 0.77, 0.9, 1.0, 1.5):
        local = anim.sample_local(t)
        np.testing.assert_allclose(local, reference(t), atol=1e-12, err_msg=f"t = {t}")
        # rest joints: the rest transform itself
        np.testing.assert_array_equal(local[[0, 11]], chain.rest_local[[0, 11]])
        tr, rot, sc = anim.sample_trs(t)
        np.testing.assert_allclose(np.linalg.norm(rot, axis=1), 1.0, atol=1e-12)
        for j in range(chain.joint_count):
            np.testing.assert_allclose(trs_reference(tr[j], rot[j], sc[j]), local[j], atol=1e-12)


def test_rotation_keys_of_different_lengths_sampled_together(chain):
    keys = {
        "j0": RotationKeys([0.0], [quat_z(1.0)]),
        "j1": RotationKeys([0.0, 1.0], [quat_z(0.0), quat_z(2.0)]),
        "j2": RotationKeys([0.0, 0.5, 1.0], [quat_z(0.0), quat_z(1.0), quat_z(0.0)]),
        "j3": RotationKeys([0.2, 0.3, 0.4, 0.8], [quat_z(0), quat_z(1), quat_z(2), quat_z(3)]),
    }
    anim = SkeletonAnimation(chain, {n: JointTrack(rotation=k) for n, k in keys.items()})
    for t in (-1.0, 0.0, 0.25, 0.35, 0.5, 0.75, 0.8, 2.0):
        _, rot, _ = anim.sample_trs(t)
        for j, k in enumerate(keys.values()):
            assert same_rotation(rot[j], k(t), tol=1e-12), (t, j)


def test_tracks_changed_after_construction_are_used(skel):
    anim = SkeletonAnimation(skel)
    np.testing.assert_array_equal(anim.sample_local(0.5), skel.rest_local)
    anim.tracks[skel.index("hand")] = JointTrack(translation=(0.0, 0.0, 4.0))
    np.testing.assert_allclose(anim.sample_local(0.5)[2, :3, 3], [0, 0, 4])
    anim.tracks[skel.index("hand")] = JointTrack(translation=(0.0, 1.0, 0.0))  # replaced
    np.testing.assert_allclose(anim.sample_local(0.5)[2, :3, 3], [0, 1, 0])
    del anim.tracks[skel.index("hand")]
    np.testing.assert_array_equal(anim.sample_local(0.5), skel.rest_local)
    anim.tracks = {skel.index("root"): JointTrack(translation=(2.0, 0.0, 0.0))}  # a plain dict
    np.testing.assert_allclose(anim.sample_local(0.5)[0, :3, 3], [2, 0, 0])


def test_axis_angle_rotation_is_a_callable_with_a_unit_axis():
    rot = axis_angle_rotation((0, 0, 2), lambda t: 2 * t)
    assert isinstance(rot, AxisAngleRotation)
    np.testing.assert_allclose(rot.axis, [0, 0, 1])
    assert same_rotation(rot(0.5), quat_z(1.0))
    with pytest.raises(TransformError, match="zero vector"):
        axis_angle_rotation((0, 0, 0), 1.0)


def test_vectorized_sampling_errors_name_the_joint(skel):
    bad = SkeletonAnimation(skel, {"hand": JointTrack(rotation=lambda t: (0, 0, 0, 0))})
    with pytest.raises(SkeletonError, match="joint 'hand': non-finite or zero transform"):
        bad.sample_local(0.3)
    nan = SkeletonAnimation(skel, {"arm": JointTrack(translation=lambda t: (np.nan, 0, 0))})
    with pytest.raises(SkeletonError, match="joint 'arm': non-finite or zero transform"):
        nan.sample_local(0.3)
    shape = SkeletonAnimation(skel, {"arm": JointTrack(translation=lambda t: (1.0, 2.0))})
    with pytest.raises(SkeletonError, match=r"joint 'arm': translation must have shape \(3,\)"):
        shape.sample_local(0.3)
    with pytest.raises(SkeletonError, match="joint 'arm': translation keyframes need 3 values"):
        SkeletonAnimation(skel, {"arm": JointTrack(translation=Keyframes([0, 1], [0, 1]))})
    with pytest.raises(SkeletonError, match="joint 'root': rotation is not finite"):
        SkeletonAnimation(skel, {"root": JointTrack(rotation=(np.inf, 0, 0, 1))})


def test_scales_are_sampled_exactly_never_as_half_floats(skel):
    assert float(np.float16(1.3)) == 1.2998046875  # what a half3 would hold instead
    rest = (
        Skeleton.builder()
        .joint("root")
        .joint("arm", "root", translation=(1, 0, 0), scale=1.3)
        .build()
    )
    tracks = {"root": JointTrack(scale=Keyframes([0.0, 1.0], [1.0, 1.6]))}  # 1.3 at t = 0.5
    for anim in (
        SkeletonAnimation(rest, tracks),
        SkeletonAnimation(rest, {"root": JointTrack(matrix=lambda t: np.diag([1.3] * 3 + [1]))}),
        SkeletonAnimation(rest, {"root": JointTrack(matrix=lambda t: ((0, 0, 0), quat_z(0), 1.3))}),
    ):
        _, _, scales = anim.sample_trs(0.5)
        np.testing.assert_allclose(scales[0], 1.3, rtol=1e-15)  # the animated root, exact
        np.testing.assert_array_equal(scales[1], 1.3)
        # the rest arm's constant uniform 1.3 is folded by the rig writer (fixed_scales)
        np.testing.assert_array_equal(anim.fixed_scales()[1], 1.3)
        assert np.isnan(anim.fixed_scales()[0]).all()
        local = anim.sample_local(0.5)
        np.testing.assert_allclose(local[0, :3, :3], np.eye(3) * 1.3, rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(local[1, :3, :3], np.eye(3) * 1.3, atol=1e-15)
        np.testing.assert_array_equal(local[1, :3, 3], [1, 0, 0])


def test_scale_keys_constant_to_float32_jitter_are_a_fixed_scale():
    rest = Skeleton.builder().joint("root").joint("arm", "root", translation=(1, 0, 0)).build()
    value = np.float32(0.687415)
    ulp = np.spacing(value)
    jittered = np.array([value, value + ulp, value - ulp, value, value + 2 * ulp], np.float32)
    keys = Keyframes(np.linspace(0, 1, 5), np.repeat(jittered.astype(np.float64)[:, None], 3, 1))
    anim = SkeletonAnimation(rest, {"root": JointTrack(scale=keys)})
    np.testing.assert_array_equal(anim.fixed_scales()[0], float(value))  # the first key's
    # the points still see every key exactly as the file gives it
    np.testing.assert_array_equal(anim.sample_trs(0.25)[2][0], float(jittered[1]))
    # a real change (1e-5 relative, ~80 ulps) is animated, not fixed
    moving = jittered.astype(np.float64)
    moving[2] *= 1 + 1e-5
    anim = SkeletonAnimation(rest, {"root": JointTrack(scale=Keyframes(np.linspace(0, 1, 5),
                                                                          moving))})
    assert np.isnan(anim.fixed_scales()[0]).all()


def test_sheared_procedural_matrices_raise_at_sample_time(skel):
    sheared = np.eye(4)
    sheared[0, 1] = 0.3  # x gains 0.3 y: the x and y axes are no longer orthogonal

    anim = SkeletonAnimation(skel, {"hand": JointTrack(matrix=lambda t: sheared * (t > 0.5))})
    message = r"joint 'hand': procedural matrix at time 0.75 has shear 0.287"
    with pytest.raises(SkeletonError, match=message):
        anim.sample_local(0.75)
    with pytest.raises(SkeletonError, match=message):
        anim.sample_trs(0.75)
    fine = np.diag([2.0, 0.5, 1.0, 1.0])  # non-uniform scale is not shear
    anim = SkeletonAnimation(skel, {"hand": JointTrack(matrix=lambda t: fine)})
    np.testing.assert_allclose(anim.sample_local(0.75)[skel.index("hand")], fine, atol=1e-15)
