"""CPU and CUDA agree on the motion kernels: two-bone IK, look-at, gradients, crowd foot locking.

Runs only where Warp sees a CUDA device (skipped elsewhere), like tests/test_cuda_agreement.py.
"""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from motion_rigs import legs_skeleton, points_near_bones, random_poses

from warpskin.motion import (
    LookAt,
    PoseModel,
    TwoBoneChain,
    solve_look_at,
    solve_two_bone_ik,
)

pytestmark = pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device")

DEVICES = ("cpu", "cuda:0")


def test_two_bone_ik_and_look_at_agree(rng):
    skel = legs_skeleton()
    chains = [TwoBoneChain.from_end(skel, "ankle_l"), TwoBoneChain.from_end(skel, "ankle_r")]
    poses = random_poses(skel, rng, 8)
    targets = rng.normal(0, 0.5, (8, 2, 3)) + [0.0, 0.3, 0.0]
    ik = [solve_two_bone_ik(skel, poses, chains, targets, device=d) for d in DEVICES]
    np.testing.assert_allclose(ik[0], ik[1], atol=1e-5)
    looks = [LookAt.of(skel, "toe_l")]
    aim = [solve_look_at(skel, poses, looks, targets[:, :1], device=d) for d in DEVICES]
    np.testing.assert_allclose(aim[0], aim[1], atol=1e-5)


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_pose_gradients_agree(rng, method):
    skel = legs_skeleton()
    points, weights = points_near_bones(skel, rng, 100)
    delta = rng.normal(0, 0.4, (skel.joint_count, 3))
    seed = rng.normal(size=points.shape)
    out = []
    for device in DEVICES:
        model = PoseModel(skel, points, weights, method=method, device=device)
        model.set_parameters(delta, model.parameters()[1])
        model.forward()
        out.append((model.points_numpy(), *model.gradients({model.points: seed})))
    np.testing.assert_allclose(out[0][0], out[1][0], atol=1e-5)
    for a, b in zip(out[0][1:], out[1][1:], strict=True):
        assert np.linalg.norm(a - b) <= 1e-4 * np.linalg.norm(a)


def test_crowd_foot_locking_agrees():
    from test_motion_ik_footlock import _bobbing_crowd

    from warpskin.crowd import CrowdInstance
    from warpskin.motion import CrowdFootLock
    from warpskin.transforms import translation_matrix

    worlds = []
    for device in DEVICES:
        _, crowd = _bobbing_crowd([CrowdInstance("legs", "bob", offset=0.2 * k,
                                                 transform=translation_matrix((k, 0.0, 0.0)))
                                   for k in range(4)])
        model = crowd.finalize(device)
        lock = CrowdFootLock(model)
        lock.step(0.37)
        worlds.append((model.joint_world.numpy(), model.all_points()))
    np.testing.assert_allclose(worlds[0][0], worlds[1][0], atol=1e-5)
    np.testing.assert_allclose(worlds[0][1], worlds[1][1], atol=1e-5)
