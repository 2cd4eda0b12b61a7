"""Two-bone IK and look-at on the device against the numpy float64 reference and analytic truths."""

from __future__ import annotations

import numpy as np
import pytest
from motion_rigs import legs_skeleton, random_poses

from warpskin.motion import (
    IKError,
    LookAt,
    TwoBoneChain,
    look_at_reference,
    solve_look_at,
    solve_two_bone_ik,
    two_bone_ik_reference,
)
from warpskin.skeleton import Skeleton


def _chains(skel: Skeleton) -> list[TwoBoneChain]:
    return [TwoBoneChain.from_joints(skel, "hip_l", "knee_l", "ankle_l"),
            TwoBoneChain.from_end(skel, "ankle_r")]


def _positions(skel: Skeleton, local: np.ndarray) -> np.ndarray:
    return skel.world_transforms(local)[:, :3, 3]


def test_two_bone_ik_matches_the_float64_reference(device, rng):
    skel = legs_skeleton()
    chains = _chains(skel)
    poses = random_poses(skel, rng, 6)
    targets = np.stack([[_positions(skel, p)[c.end] + rng.normal(0, 0.3, 3) for c in chains]
                        for p in poses])  # some in reach, some not
    poles = targets + rng.normal(0, 0.5, targets.shape)
    out = solve_two_bone_ik(skel, poses, chains, targets, poles=poles, device=device)
    for i, pose in enumerate(poses):
        expected = pose
        for k, chain in enumerate(chains):
            expected = two_bone_ik_reference(skel, expected, chain, targets[i, k],
                                             pole=poles[i, k])
        np.testing.assert_allclose(out[i], expected, atol=2e-5)


def test_reachable_targets_are_reached_to_1e_4_of_the_limb(device, rng):
    skel = legs_skeleton()
    chains = _chains(skel)
    poses = random_poses(skel, rng, 16)
    targets = np.empty((16, 2, 3))
    for i, pose in enumerate(poses):  # targets strictly inside the reach of each limb
        pos = _positions(skel, pose)
        for k, c in enumerate(chains):
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            l1 = np.linalg.norm(pos[c.mid] - pos[c.upper])
            l2 = np.linalg.norm(pos[c.end] - pos[c.mid])
            targets[i, k] = pos[c.upper] + direction * rng.uniform(abs(l1 - l2) + 0.02,
                                                                   l1 + l2 - 0.02)
    out = solve_two_bone_ik(skel, poses, chains, targets, device=device)
    for i in range(16):
        pos = _positions(skel, out[i])
        for k, c in enumerate(chains):
            assert np.linalg.norm(pos[c.end] - targets[i, k]) <= 1e-4 * c.length(skel)
        # bones keep their lengths: only rotations change
        np.testing.assert_allclose(out[i][:, :3, 3], poses[i][:, :3, 3], atol=1e-6)


def test_a_target_at_the_end_effector_leaves_the_pose_unchanged(device, rng):
    skel = legs_skeleton()
    chains = _chains(skel)
    poses = random_poses(skel, rng, 4)
    targets = np.stack([[_positions(skel, p)[c.end] for c in chains] for p in poses])
    out = solve_two_bone_ik(skel, poses, chains, targets, device=device)
    np.testing.assert_allclose(out, poses, atol=2e-5)
    rest = solve_two_bone_ik(skel, skel.rest_local, chains,
                             [skel.bind_positions[c.end] for c in chains], device=device)
    np.testing.assert_allclose(rest, skel.rest_local, atol=2e-5)


def test_an_unreachable_target_straightens_the_limb_toward_it(device):
    skel = legs_skeleton()
    chain = _chains(skel)[0]
    pos = skel.bind_positions
    direction = np.array([0.3, -1.0, 0.5]) / np.linalg.norm([0.3, -1.0, 0.5])
    target = pos[chain.upper] + 5.0 * direction
    out = solve_two_bone_ik(skel, skel.rest_local, [chain], [target], device=device)
    p = _positions(skel, out)
    upper = p[chain.mid] - p[chain.upper]
    lower = p[chain.end] - p[chain.mid]
    cos = np.dot(upper, lower) / np.linalg.norm(upper) / np.linalg.norm(lower)
    assert cos > 1 - 1e-6  # straight
    reach = np.linalg.norm(pos[chain.mid] - pos[chain.upper]) + np.linalg.norm(
        pos[chain.end] - pos[chain.mid])
    np.testing.assert_allclose(p[chain.end], pos[chain.upper] + reach * direction, atol=1e-5)


def test_too_close_a_target_folds_the_limb_to_its_shortest_reach(device):
    skel = legs_skeleton()
    chain = _chains(skel)[1]
    pos = skel.bind_positions
    target = pos[chain.upper] + np.array([0.0, 0.0, 0.001])
    out = solve_two_bone_ik(skel, skel.rest_local, [chain], [target], device=device)
    p = _positions(skel, out)
    l1 = np.linalg.norm(pos[chain.mid] - pos[chain.upper])
    l2 = np.linalg.norm(pos[chain.end] - pos[chain.mid])
    assert np.linalg.norm(p[chain.end] - p[chain.upper]) == pytest.approx(abs(l1 - l2), abs=1e-5)


def test_the_mid_joint_bends_toward_the_pole(device):
    skel = legs_skeleton()
    chain = _chains(skel)[1]
    pos = skel.bind_positions
    target = pos[chain.upper] + np.array([0.0, -0.6, 0.1])
    pole = pos[chain.upper] + np.array([1.0, -0.3, 0.0])  # knee out to the side
    out = solve_two_bone_ik(skel, skel.rest_local, [chain], [target], poles=[pole],
                            device=device)
    p = _positions(skel, out)
    a, t = p[chain.upper], target
    normal = np.cross(t - a, pole - a)
    assert abs(np.dot(p[chain.mid] - a, normal / np.linalg.norm(normal))) < 1e-5  # in the plane
    axis = (t - a) / np.linalg.norm(t - a)
    side = pole - a - np.dot(pole - a, axis) * axis
    assert np.dot(p[chain.mid] - a, side) > 0  # on the pole's side


def test_end_rotation_weights_and_errors(device, rng):
    skel = legs_skeleton()
    chains = _chains(skel)
    pose = random_poses(skel, rng, 1)[0]
    world = skel.world_transforms(pose)
    targets = np.stack([world[c.end][:3, 3] + [0.05, 0.1, 0.0] for c in chains])
    kept = skel.world_transforms(solve_two_bone_ik(skel, pose, chains, targets, device=device))
    for c in chains:
        np.testing.assert_allclose(kept[c.end][:3, :3], world[c.end][:3, :3], atol=1e-5)
    half = solve_two_bone_ik(skel, pose, chains, targets, weights=[0.5, 0.0], device=device)
    p = _positions(skel, half)
    np.testing.assert_allclose(p[chains[0].end], 0.5 * (world[chains[0].end][:3, 3]
                                                        + targets[0]), atol=1e-5)
    np.testing.assert_allclose(half[list(chains[1].joints)], pose[list(chains[1].joints)],
                               atol=2e-5)
    with pytest.raises(IKError, match="not a chain"):
        TwoBoneChain.from_joints(skel, "hip_l", "knee_r", "ankle_r")
    with pytest.raises(IKError, match="share"):
        solve_two_bone_ik(skel, pose, [chains[0], chains[0]], np.zeros((2, 3)), device=device)
    with pytest.raises(IKError, match="grandparent"):
        TwoBoneChain.from_end(skel, "hip_l")


def test_look_at_matches_the_reference_and_aims(device, rng):
    skel = legs_skeleton()
    looks = [LookAt.of(skel, "toe_l", (0.0, 0.0, 1.0)),
             LookAt.of(skel, "ankle_r", (1.0, 0.0, 0.0), max_angle=0.2)]
    poses = random_poses(skel, rng, 3)
    targets = rng.normal(0, 2.0, (3, 2, 3))
    out = solve_look_at(skel, poses, looks, targets, device=device)
    for i, pose in enumerate(poses):
        np.testing.assert_allclose(out[i], look_at_reference(skel, look_at_reference(
            skel, pose, looks[0], targets[i, 0]), looks[1], targets[i, 1]), atol=2e-5)
        world = skel.world_transforms(out[i])
        aim = world[looks[0].joint][:3, :3] @ looks[0].axis
        to = targets[i, 0] - world[looks[0].joint][:3, 3]
        assert np.dot(aim, to) / np.linalg.norm(aim) / np.linalg.norm(to) > 1 - 1e-6
        before = skel.world_transforms(pose)[looks[1].joint][:3, :3]
        turn = world[looks[1].joint][:3, :3] @ np.linalg.inv(before)
        angle = np.arccos(np.clip((np.trace(turn) - 1) / 2, -1, 1))
        assert angle <= 0.2 + 1e-5
