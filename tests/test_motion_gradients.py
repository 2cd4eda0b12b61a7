"""Gradients through FK + LBS (wp.Tape) against numpy float64 finite differences; pose fitting."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from conftest import shared_file
from motion_rigs import legs_skeleton, points_near_bones

from warpskin import transforms
from warpskin.motion.gradients import PoseModel, fit_pose, fk_batches, pose_local


def _lbs_reference(skel, local, points, weights) -> np.ndarray:
    """LBS in float64: ``Σ_k w_k (world_k · inverse_bind_k) p``."""
    skin = skel.world_transforms(local) @ skel.inverse_bind
    idx, w = weights.joint_indices, weights.joint_weights.astype(np.float64)
    blend = np.einsum("vk,vkij->vij", w, skin[idx])
    return np.einsum("vij,vj->vi", blend[:, :3, :3], points) + blend[:, :3, 3]


def _dqs_reference(skel, local, points, weights) -> np.ndarray:
    """DQS in float64: unit dual quaternions blended in the pivot's hemisphere, normalized."""
    skin = skel.world_transforms(local) @ skel.inverse_bind
    real = np.array([transforms.quat_from_matrix(m) for m in skin])
    dual = np.array([0.5 * transforms.quat_multiply(np.append(m[:3, 3], 0.0), q)
                     for m, q in zip(skin, real, strict=True)])
    out = np.empty_like(points)
    for v, (idx, w) in enumerate(zip(weights.joint_indices, weights.joint_weights, strict=True)):
        pivot = real[idx[np.argmax(w)]]
        sign = np.where(real[idx] @ pivot < 0, -1.0, 1.0) * w
        r, d = sign @ real[idx], sign @ dual[idx]
        norm = np.linalg.norm(r)
        r, d = r / norm, d / norm
        t = 2.0 * transforms.quat_multiply(d, r * [-1, -1, -1, 1])[:3]
        out[v] = transforms.matrix_from_quat(r) @ points[v] + t
    return out


def _quat_reference(base, delta):
    """``normalize(q_base ⊗ (δ/2, 1))`` written out on its own."""
    x, y, z, w = base
    a, b, c = 0.5 * np.asarray(delta)
    q = np.array([w * a + x + y * c - z * b, w * b - x * c + y + z * a,
                  w * c + x * b - y * a + z, w - x * a - y * b - z * c])
    return q / np.linalg.norm(q)


def _posed(model, rng, spread: float, root_offset) -> np.ndarray:
    """Random rotations of every joint and a root offset set on ``model``; its local poses."""
    delta = rng.normal(0, spread, (model.skeleton.joint_count, 3))
    translation = model.parameters()[1]
    translation[0] += root_offset
    model.set_parameters(delta, translation)
    model.forward()
    return model.local_transforms()


def _model(device, rng, count=60):
    skel = legs_skeleton()
    points, weights = points_near_bones(skel, rng, count)
    return skel, points, weights, PoseModel(skel, points, weights, device=device)


def test_fk_batches_put_parents_first_and_siblings_apart():
    skel = legs_skeleton()
    groups = fk_batches(skel.parents)
    seen: set[int] = set()
    for group in groups:
        parents = skel.parents[group]
        assert all(p < 0 or p in seen for p in parents)
        real = parents[parents >= 0]
        assert len(set(real.tolist())) == len(real)  # no two siblings in one launch
        seen |= set(group.tolist())
    assert seen == set(range(skel.joint_count))
    # the hips share the pelvis: hip_r waits one launch, beside twist_l
    names = [[skel.names[j] for j in group] for group in groups]
    assert names == [["pelvis"], ["hip_l"], ["twist_l", "hip_r"], ["knee_l", "knee_r"],
                     ["ankle_l", "ankle_r"], ["toe_l"]]


def test_the_parametrization_matches_an_independent_quaternion_formula(rng):
    skel = legs_skeleton()
    t, base, s = skel.rest_trs()
    delta = rng.normal(0, 0.7, (skel.joint_count, 3))
    local = pose_local(skel, base, delta, t, s)
    for j in range(skel.joint_count):
        expected = transforms.trs_matrix(t[j], _quat_reference(base[j], delta[j]), s[j])
        np.testing.assert_allclose(local[j], expected, atol=1e-12)


def test_forward_matches_float64_fk_and_lbs(device, rng):
    skel, points, weights, model = _model(device, rng)
    local = _posed(model, rng, 0.4, [0.3, -0.1, 0.2])
    np.testing.assert_allclose(model.points_numpy(), _lbs_reference(skel, local, points, weights),
                               atol=2e-6)
    np.testing.assert_allclose(model.world.numpy(), skel.world_transforms(local), atol=2e-6)


def test_gradients_agree_with_float64_finite_differences(device, rng):
    skel, points, weights, model = _model(device, rng)
    delta = rng.normal(0, 0.4, (skel.joint_count, 3))
    _, translation = model.parameters()
    model.set_parameters(delta, translation)
    model.forward()
    seed = rng.normal(size=points.shape)  # dL/dpoints of L = Σ seed · points
    d_delta, d_translation = model.gradients({model.points: seed})
    base, scale = skel.rest_trs()[1], skel.rest_trs()[2]

    def loss(dl, tr):
        return float((_lbs_reference(skel, pose_local(skel, base, dl, tr, scale), points,
                                     weights) * seed).sum())

    h = 1e-6
    fd_delta = np.zeros_like(delta)
    fd_root = np.zeros(3)
    for j in range(skel.joint_count):
        for c in range(3):
            e = np.zeros_like(delta)
            e[j, c] = h
            fd_delta[j, c] = (loss(delta + e, translation) - loss(delta - e, translation)) / (2 * h)
    for c in range(3):
        e = np.zeros_like(translation)
        e[0, c] = h
        fd_root[c] = (loss(delta, translation + e) - loss(delta, translation - e)) / (2 * h)
    assert np.linalg.norm(d_delta - fd_delta) <= 1e-3 * np.linalg.norm(fd_delta)
    np.testing.assert_allclose(d_delta, fd_delta, rtol=1e-3, atol=1e-3 * np.abs(fd_delta).max())
    np.testing.assert_allclose(d_translation[0], fd_root, rtol=1e-3)
    # the root translation moves every point rigidly: dL/dt = Σ seed
    np.testing.assert_allclose(d_translation[0], seed.sum(axis=0), rtol=1e-4)


def test_dqs_forward_and_gradients_agree_with_float64_references(device, rng):
    from warpskin.skinning import skin_points

    skel = legs_skeleton()
    points, weights = points_near_bones(skel, rng, 60)
    model = PoseModel(skel, points, weights, method="dqs", device=device)
    local = _posed(model, rng, 0.6, [0.1, -0.2, 0.3])
    delta, translation = model.parameters()
    np.testing.assert_allclose(model.points_numpy(), _dqs_reference(skel, local, points, weights),
                               atol=2e-6)
    bind = wp.array(points.astype(np.float32), dtype=wp.vec3, device=device)
    kernel = skin_points(bind, weights.joint_indices, weights.joint_weights,
                         skel.skinning_matrices(local).astype(np.float32), method="dqs").numpy()
    np.testing.assert_allclose(model.points_numpy(), kernel, atol=2e-6)  # the forward kernels
    seed = rng.normal(size=points.shape)
    d_delta, d_translation = model.gradients({model.points: seed})
    base, scale = skel.rest_trs()[1], skel.rest_trs()[2]

    def loss(dl, tr):
        return float((_dqs_reference(skel, pose_local(skel, base, dl, tr, scale), points,
                                     weights) * seed).sum())

    fd = np.zeros_like(delta)
    for j in range(skel.joint_count):
        for c in range(3):
            e = np.zeros_like(delta)
            e[j, c] = 1e-6
            fd[j, c] = (loss(delta + e, translation) - loss(delta - e, translation)) / 2e-6
    assert np.linalg.norm(d_delta - fd) <= 1e-3 * np.linalg.norm(fd)
    np.testing.assert_allclose(d_translation[0], seed.sum(axis=0), rtol=1e-4)
    scaled = skel.rest_local.copy()
    scaled[2, :3, :3] *= 1.5
    with pytest.raises(Exception, match="rigid skinning matrices"):
        model.set_pose(scaled)


def test_gradients_are_deterministic_and_the_tape_rezeroed(device, rng):
    skel, points, _, model = _model(device, rng)
    model.set_parameters(rng.normal(0, 0.3, (skel.joint_count, 3)), model.parameters()[1])
    model.forward()
    seed = rng.normal(size=points.shape)
    first = model.gradients({model.points: seed})
    second = model.gradients({model.points: seed})
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])


def test_jacobian_rows_of_a_joint_position_agree_with_finite_differences(device, rng):
    skel = legs_skeleton()
    model = PoseModel(skel, device=device)
    delta = rng.normal(0, 0.3, (skel.joint_count, 3))
    model.set_parameters(delta, model.parameters()[1])
    model.forward()
    jac = model.jacobian_rows(model.world_positions(), skel.joint_count)
    base, scale = skel.rest_trs()[1], skel.rest_trs()[2]
    translation = model.parameters()[1]
    ankle = skel.index("ankle_l")
    knee = skel.index("knee_l")
    for c in range(3):
        e = np.zeros_like(delta)
        e[knee, c] = 1e-6
        plus = skel.world_transforms(pose_local(skel, base, delta + e, translation, scale))
        minus = skel.world_transforms(pose_local(skel, base, delta - e, translation, scale))
        fd = (plus[ankle, :3, 3] - minus[ankle, :3, 3]) / 2e-6
        np.testing.assert_allclose(jac[3 * ankle:3 * ankle + 3, knee, c], fd, atol=1e-5)
    assert np.abs(jac[3 * knee:3 * knee + 3, ankle]).max() == 0.0  # a child cannot move its parent


def test_fit_recovers_a_random_pose_of_a_small_rig(device, rng):
    skel, points, weights, model = _model(device, rng, count=200)
    delta = rng.normal(0, 0.5, (skel.joint_count, 3))
    translation = model.parameters()[1]
    translation[0] += [0.2, 0.0, -0.1]
    target = _lbs_reference(skel, pose_local(skel, *skel.rest_trs()[1:2], delta, translation,
                                             skel.rest_trs()[2]), points, weights)
    diagonal = np.linalg.norm(points.max(0) - points.min(0))
    result = fit_pose(model, target, iterations=400, tolerance=1e-5 * diagonal)
    assert result.max_error <= 1e-4 * diagonal
    fitted = _lbs_reference(skel, result.local, points, weights)
    assert np.linalg.norm(fitted - target, axis=1).max() <= 1e-4 * diagonal
    assert result.history[-1] < result.history[0]


def test_fit_to_markers_moves_them_onto_their_targets(device, rng):
    skel, points, weights, model = _model(device, rng, count=200)
    delta = rng.normal(0, 0.3, (skel.joint_count, 3))
    target = _lbs_reference(skel, pose_local(skel, skel.rest_trs()[1], delta,
                                             skel.rest_trs()[0], skel.rest_trs()[2]),
                            points, weights)
    markers = rng.choice(len(points), 12, replace=False)
    rest_error = np.linalg.norm(points[markers] - target[markers], axis=1).max()
    result = fit_pose(model, target[markers], vertices=markers, iterations=300,
                      regularization=1e-4)
    assert result.max_error < 0.05 * rest_error
    all_error = np.linalg.norm(_lbs_reference(skel, result.local, points, weights) - target,
                               axis=1).max()
    assert all_error < np.linalg.norm(points - target, axis=1).max()


def test_fit_the_human_from_rest_to_a_frame_of_its_clip():
    from warpskin.importers import load_character

    with pytest.warns(UserWarning):
        human = load_character(shared_file("rigged", "bcn_human.glb"))
    model = PoseModel.from_character(human, device="cpu")
    target = model.points_at(human.clips[0].animation.sample_local(1.0))
    rest = model.points_at(human.skeleton.rest_local)
    diagonal = np.linalg.norm(rest.max(0) - rest.min(0))
    result = fit_pose(model, target, iterations=3000, tolerance=1e-4 * diagonal)
    assert result.max_error <= 1e-4 * diagonal


def test_errors():
    skel = legs_skeleton()
    with pytest.raises(Exception, match="need skin weights"):
        PoseModel(skel, np.zeros((3, 3)))
    model = PoseModel(skel)
    with pytest.raises(Exception, match="no points"):
        fit_pose(model, np.zeros((3, 3)))
    with pytest.raises(Exception, match="forward"):
        model.gradients({model.world: np.zeros((skel.joint_count, 4, 4))})
