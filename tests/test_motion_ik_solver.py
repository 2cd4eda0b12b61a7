"""General IK (damped least squares, Jacobians from wp.Tape): reach, orientation, limits."""

from __future__ import annotations

import numpy as np
import pytest
from motion_rigs import legs_skeleton, random_poses

from warpskin import transforms
from warpskin.motion.ik import IKError, TwoBoneChain
from warpskin.motion.ik_solver import IKTarget, quat_exp, quat_log, solve_ik


def _limb(skel):
    chain = TwoBoneChain.from_joints(skel, "hip_l", "knee_l", "ankle_l")
    return chain, chain.length(skel)


def test_quat_exp_and_log_are_inverse(rng):
    for v in rng.normal(0, 1.0, (20, 3)):
        v = v if np.linalg.norm(v) < np.pi else v / np.linalg.norm(v) * 3.0
        np.testing.assert_allclose(quat_log(quat_exp(v)), v, atol=1e-12)
        expected = transforms.quat_from_axis_angle(v, np.linalg.norm(v))
        np.testing.assert_allclose(quat_exp(v), expected, atol=1e-12)


def test_position_targets_are_reached_to_1e_4_of_the_limb(device, rng):
    skel = legs_skeleton()
    chain, length = _limb(skel)
    for pose in random_poses(skel, rng, 3, spread=0.3):
        world = skel.world_transforms(pose)
        goal = world[chain.upper][:3, 3] + 0.8 * length * np.array([0.3, -0.9, 0.3]) / np.sqrt(
            0.99)
        right = world[skel.index("ankle_r")][:3, 3] + [0.05, 0.1, -0.1]
        result = solve_ik(skel, pose, [IKTarget("ankle_l", position=goal),
                                       IKTarget("ankle_r", position=right)], device=device)
        assert result.position_error.max() <= 1e-4 * length
        out = skel.world_transforms(result.local)
        assert np.linalg.norm(out[chain.end][:3, 3] - goal) <= 1e-4 * length
        np.testing.assert_allclose(result.local[:, :3, 3], pose[:, :3, 3], atol=1e-12)


def test_position_and_orientation_targets(device):
    skel = legs_skeleton()
    chain, length = _limb(skel)
    world = skel.bind_world
    goal = world[chain.end][:3, 3] + [0.05, 0.15, 0.1]
    turn = transforms.axis_angle_matrix((1.0, 0.2, 0.0), 0.5) @ world[chain.end][:3, :3]
    result = solve_ik(skel, skel.rest_local,
                      [IKTarget("ankle_l", position=goal, rotation=turn)], device=device)
    assert result.position_error[0] <= 1e-4 * length
    assert result.rotation_error[0] <= 1e-4
    out = skel.world_transforms(result.local)[chain.end]
    np.testing.assert_allclose(out[:3, :3], turn, atol=1e-4)


def test_a_target_at_the_joint_leaves_the_pose_unchanged(device, rng):
    skel = legs_skeleton()
    pose = random_poses(skel, rng, 1)[0]
    world = skel.world_transforms(pose)
    ankle = skel.index("ankle_l")
    result = solve_ik(skel, pose, [IKTarget(ankle, position=world[ankle][:3, 3])], device=device)
    assert result.iterations == 0
    np.testing.assert_array_equal(result.local, pose)


def test_joint_limits_hold_and_an_unreachable_target_straightens_the_limb(device):
    skel = legs_skeleton()
    chain, length = _limb(skel)
    world = skel.bind_world
    # the right knee may only bend about its own x axis, up to 1.5 rad forward
    knee = skel.index("knee_r")
    limits = {"knee_r": ((-1.5, 0.0, 0.0), (0.0, 0.0, 0.0))}
    goal = world[skel.index("ankle_r")][:3, 3] + [0.0, 0.25, 0.2]
    result = solve_ik(skel, skel.rest_local, [IKTarget("ankle_r", position=goal)],
                      joints=["hip_r", "knee_r"], limits=limits, device=device)
    rest_q = skel.rest_trs()[1][knee]
    q = transforms.decompose_trs(result.local[knee])[1]
    rho = quat_log(transforms.quat_multiply(rest_q * [-1, -1, -1, 1], q))
    assert -1.5 - 1e-9 <= rho[0] <= 1e-9 and abs(rho[1]) < 1e-9 and abs(rho[2]) < 1e-9
    assert rho[0] < -0.1  # it did bend
    assert result.position_error[0] <= 1e-4 * length
    # beyond reach: the left leg points straight at the target
    far = world[chain.upper][:3, 3] + 3.0 * length * np.array([0.0, -0.6, 0.8])
    result = solve_ik(skel, skel.rest_local, [IKTarget("ankle_l", position=far)],
                      joints=["hip_l", "knee_l"], iterations=100, device=device)
    p = skel.world_transforms(result.local)[:, :3, 3]
    upper = p[chain.mid] - p[chain.upper]
    lower = p[chain.end] - p[chain.mid]
    to_goal = far - p[chain.upper]
    assert np.dot(upper, lower) / np.linalg.norm(upper) / np.linalg.norm(lower) > 1 - 1e-4
    assert np.dot(p[chain.end] - p[chain.upper], to_goal) / np.linalg.norm(
        p[chain.end] - p[chain.upper]) / np.linalg.norm(to_goal) > 1 - 1e-6


def test_many_poses_are_solved_together_as_each_alone(device, rng):
    skel = legs_skeleton()
    chain, length = _limb(skel)
    poses = random_poses(skel, rng, 4, spread=0.3)
    goals = np.stack([skel.world_transforms(p)[chain.end][:3, 3] for p in poses])
    goals += rng.normal(0, 0.08, goals.shape)
    turn = transforms.quat_from_axis_angle((0.0, 1.0, 0.0), 0.3)
    targets = [IKTarget("ankle_l", position=goals), IKTarget("ankle_r", rotation=turn)]
    together = solve_ik(skel, poses, targets, device=device)
    assert together.local.shape == poses.shape
    assert together.position_error.shape == (4, 2)
    assert together.position_error[:, 0].max() <= 1e-4 * length
    assert together.rotation_error[:, 1].max() <= 1e-4
    for i, pose in enumerate(poses):
        alone = solve_ik(skel, pose, [IKTarget("ankle_l", position=goals[i]),
                                      IKTarget("ankle_r", rotation=turn)], device=device)
        np.testing.assert_allclose(together.local[i], alone.local, atol=1e-6)


def test_solver_errors():
    skel = legs_skeleton()
    with pytest.raises(IKError, match="at least one target"):
        solve_ik(skel, skel.rest_local, [])
    with pytest.raises(IKError, match="above upper"):
        solve_ik(skel, skel.rest_local, [IKTarget("ankle_l", position=(0, 0, 0))],
                 limits={"knee_l": ((1, 0, 0), (0, 0, 0))})
    with pytest.raises(IKError, match="two IK targets on one joint"):
        solve_ik(skel, skel.rest_local, [IKTarget("ankle_l", position=(0, 0, 0)),
                                         IKTarget("ankle_l", rotation=np.eye(3))])
    with pytest.raises(IKError, match="rotation must have shape"):
        solve_ik(skel, skel.rest_local, [IKTarget("ankle_l", rotation=(1, 0))])
