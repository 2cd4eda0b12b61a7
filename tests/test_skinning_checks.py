"""Issue 18, item 1: the public skinning checks its inputs on the device, capture-safe.

The check kernels (kernels/checks.py) against numpy, the device-side DQS flags against the
host's matrices_are_rigid / quats_aligned, the kernels that read those flags against the ones
they stand for (same bits), and the guarantee: a non-finite matrix or an out-of-range index
raises at the documented point (the call on the CPU, ``check()`` after a captured replay).
"""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from scipy.spatial.transform import Rotation
from test_skinning import (
    dqs_reference,
    opposite_hemisphere_rigid,
    random_influences,
    random_rigid,
    upload,
)
from warpskin.kernels import checks as check_kernels
from warpskin.kernels.checks import NO_ERROR

from warpskin.errors import SkeletonError
from warpskin.launch import launch_elements, single_threaded
from warpskin.skinning import (
    check,
    convert_skin_dual_quats,
    influence_views,
    launch_skin,
    matrices_are_rigid,
    quats_aligned,
    skin_normals,
    skin_points,
    update_dual_quat_flags,
)


def _record(device):
    return wp.full(1, NO_ERROR, dtype=wp.int32, device=device)


def _first_bad_matrix(device, mats):
    record = _record(device)
    with single_threaded():
        launch_elements(check_kernels.check_joint_skin_kernel, len(mats),
                        inputs=[wp.array(mats, dtype=wp.mat44, device=device)],
                        outputs=[record], device=device)
    return int(record.numpy()[0])


def test_matrix_check_kernel_finds_the_first_non_finite_matrix(device, rng):
    mats = rng.normal(size=(40, 4, 4)).astype(np.float32)
    assert _first_bad_matrix(device, mats) == NO_ERROR
    for bad in ([(31, 2, 1, np.inf)], [(17, 3, 3, np.nan), (9, 0, 0, -np.inf)],
                [(0, 1, 2, np.nan), (39, 0, 0, np.nan)]):
        m = mats.copy()
        for j, r, c, value in bad:
            m[j, r, c] = value
        want = int(np.argmin(np.isfinite(m.reshape(40, 16)).all(axis=1)))  # numpy reference
        assert _first_bad_matrix(device, m) == want
    big = mats.copy()
    big[5] = np.float32(3e38)  # finite, huge: not an error
    assert _first_bad_matrix(device, big) == NO_ERROR


def test_index_check_kernel_finds_the_first_out_of_range_influence(device, rng):
    idx = rng.integers(0, 12, (5000, 3)).astype(np.int32)
    idx[4000, 1] = 12
    idx[2500, 2] = -1
    idx[2500, 0] = 99  # the first influence of the first bad vertex is the one recorded
    record = _record(device)
    with single_threaded():
        launch_elements(check_kernels.check_joint_indices_kernel, len(idx),
                        inputs=[wp.array(idx, dtype=wp.int32, device=device), 12],
                        outputs=[record], device=device)
    bad = np.argwhere((idx < 0) | (idx >= 12))[0]  # numpy reference: row-major first
    assert int(record.numpy()[0]) == bad[0] * 3 + bad[1] == 2500 * 3


def test_device_flags_equal_the_host_checks(device, rng):
    small = Rotation.from_rotvec(rng.uniform(-0.5, 0.5, (6, 3))).as_matrix()
    aligned = random_rigid(rng, 6)
    aligned[:, :3, :3] = small
    scaled = aligned.copy()
    scaled[2, :3, :3] *= 1.01
    for mats in (aligned, scaled, random_rigid(rng, 6), opposite_hemisphere_rigid(rng, 6)):
        dq = convert_skin_dual_quats(wp.array(mats.astype(np.float32), dtype=wp.mat44,
                                              device=device))
        flags = update_dual_quat_flags(dq).numpy()
        assert flags[0] == matrices_are_rigid(mats) == dq.all_rigid()
        assert flags[1] == quats_aligned(dq.real.numpy()) == dq.aligned()


@pytest.mark.parametrize("k", [3, 4])
def test_public_dqs_gives_the_bits_of_the_kernel_it_stands_for(device, rng, k):
    points = rng.uniform(-1, 1, (400, 3))
    idx, w = random_influences(rng, 400, 6, k)
    small = random_rigid(rng, 6)
    small[:, :3, :3] = Rotation.from_rotvec(rng.uniform(-0.5, 0.5, (6, 3))).as_matrix()
    scaled = random_rigid(rng, 6, scale=True)
    for mats in (small, random_rigid(rng, 6), opposite_hemisphere_rigid(rng, 6), scaled):
        args = upload(device, points, idx, w, mats)
        dq = convert_skin_dual_quats(args[3])
        vi, vw = influence_views(args[1], args[2])
        rigid, aligned = dq.all_rigid(), k == 4 and dq.aligned()
        for mode in (None, False, True):
            want = wp.empty_like(args[0])
            launch_skin(args[0], vi, vw, args[3], want, method="dqs", dual_quats=dq,
                        rigid=rigid if mode is None else mode, aligned=aligned)
            got = skin_points(*args, method="dqs", dual_quats=dq, rigid=mode).numpy()
            np.testing.assert_array_equal(got, want.numpy())
            if mode is None:  # the automatic choice is also right: the float64 reference
                np.testing.assert_allclose(got, dqs_reference(points, idx, w, mats), atol=5e-5)


def _rig(device, rng, joints=5):
    points = rng.uniform(-1, 1, (300, 3))
    idx, w = random_influences(rng, 300, joints, 4)
    mats = random_rigid(rng, joints)
    return upload(device, points, idx, w, mats), mats


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_cpu_call_raises_at_once_and_leaves_nothing_pending(rng, method):
    (points, idx, w, skin), mats = _rig("cpu", rng)
    bad = mats.astype(np.float32)
    bad[3, 1, 1] = np.nan
    skin.assign(bad)
    with pytest.raises(SkeletonError, match=r"^skinning matrix 3 has a non-finite entry$"):
        skin_points(points, idx, w, skin, method=method)
    check("cpu")  # raised once, at the call: nothing is left for check()
    skin.assign(mats.astype(np.float32))
    skin_points(points, idx, w, skin, method=method)
    check("cpu")


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_a_captured_call_raises_at_check_after_a_bad_replay(device, rng, method):
    (points, idx, w, skin), mats = _rig(device, rng)
    out = wp.empty_like(points)
    skin_points(points, idx, w, skin, method=method, out=out)  # loads every module
    wp.synchronize_device(device)
    with wp.ScopedCapture(device=device) as capture:
        skin_points(points, idx, w, skin, method=method, out=out)
        skin_normals(points, idx, w, skin, method=method)
    wp.capture_launch(capture.graph)
    check(device)
    np.testing.assert_array_equal(out.numpy(), skin_points(points, idx, w, skin,
                                                           method=method).numpy())
    bad = mats.astype(np.float32)
    bad[4, 0, 3] = np.inf
    skin.assign(bad)
    wp.capture_launch(capture.graph)
    with pytest.raises(SkeletonError, match=r"^skinning matrix 4 has a non-finite entry$"):
        check(device)
    check(device)  # the record was cleared
    skin.assign(mats.astype(np.float32))
    wp.capture_launch(capture.graph)
    check(device)


def test_first_use_of_an_index_array_under_capture_is_checked_at_replay(device, rng):
    (points, idx, w, skin), _ = _rig(device, rng)
    skin_points(points, idx, w, skin)  # modules loaded, records created
    host = idx.numpy()
    host[123, 2] = 7  # out of range for 5 matrices
    bad_idx = wp.array(host, dtype=wp.int32, device=device)
    with wp.ScopedCapture(device=device) as capture:
        skin_points(points, bad_idx, w, skin)  # checked into the graph, nothing raised
    check(device)  # not replayed yet: the record is still clean
    wp.capture_launch(capture.graph)
    with pytest.raises(SkeletonError,
                       match=r"^vertex 123 influence 2: joint index 7 out of range for 5 skinning"):
        check(device)
    with pytest.raises(SkeletonError, match="vertex 123 influence 2: joint index 7"):
        skin_points(points, bad_idx, w, skin)  # outside a capture: checked again, at once


def test_a_clean_check_costs_no_read_when_nothing_ran(device):
    check(device)  # never raises with nothing recorded


def test_a_first_call_inside_a_capture_sets_its_records_outside_the_graph(device, rng,
                                                                           monkeypatch):
    import warpskin.skinning as skinning

    (points, idx, w, skin), mats = _rig(device, rng)
    out = wp.empty_like(points)
    skin_points(points, idx, w, skin, out=out)  # modules loaded
    monkeypatch.setattr(skinning, "_device_checks", {})  # as in a fresh process
    monkeypatch.setattr(skinning, "_checked_indices", type(skinning._checked_indices)())
    with wp.ScopedCapture(device=device) as capture:
        skin_points(points, idx, w, skin, out=out)  # records created (capture paused)
    check(device)  # before any replay the records hold NO_ERROR, not uninitialized memory
    assert int(skinning._device_checks[str(wp.get_device(device))].records.numpy().min()) \
        == NO_ERROR
    bad = mats.astype(np.float32)
    bad[2, 2, 2] = np.nan
    skin.assign(bad)
    wp.capture_launch(capture.graph)
    with pytest.raises(SkeletonError, match=r"^skinning matrix 2 has a non-finite entry$"):
        check(device)
