"""Small rigs and random poses shared by the motion tests (IK, gradients, foot locking)."""

from __future__ import annotations

import numpy as np

from warpskin import transforms
from warpskin.skeleton import Skeleton
from warpskin.weights import SkinWeights


def legs_skeleton() -> Skeleton:
    """Pelvis with two legs (one with a twist joint between hip and knee), rest rotations."""
    q = transforms.quat_from_axis_angle
    return (
        Skeleton.builder()
        .joint("pelvis", translation=(0.0, 1.0, 0.0), rotation=q((0, 1, 0), 0.3))
        .joint("hip_l", "pelvis", translation=(0.1, -0.05, 0.0), rotation=q((1, 0, 0), 0.2))
        .joint("twist_l", "hip_l", translation=(0.0, -0.2, 0.0), rotation=q((0, 1, 0), 0.4))
        .joint("knee_l", "twist_l", translation=(0.0, -0.25, 0.02), rotation=q((1, 0, 0), -0.3))
        .joint("ankle_l", "knee_l", translation=(0.0, -0.4, 0.0), rotation=q((0, 0, 1), 0.1))
        .joint("toe_l", "ankle_l", translation=(0.0, -0.05, 0.12))
        .joint("hip_r", "pelvis", translation=(-0.1, -0.05, 0.0))
        .joint("knee_r", "hip_r", translation=(0.0, -0.45, 0.0), rotation=q((1, 0, 0), -0.2))
        .joint("ankle_r", "knee_r", translation=(0.0, -0.42, 0.0))
        .build()
    )


def random_poses(skel: Skeleton, rng, count: int, spread: float = 0.5) -> np.ndarray:
    """``(count, J, 4, 4)`` rest poses with every joint turned up to ``spread`` radians."""
    poses = np.repeat(skel.rest_local[None], count, axis=0).copy()
    for pose in poses:
        for j in range(skel.joint_count):
            turn = transforms.axis_angle_matrix4(rng.normal(size=3), rng.uniform(0, spread))
            pose[j] = pose[j] @ turn
    return poses


def points_near_bones(skel: Skeleton, rng, count: int, influences: int = 3):
    """``(count, 3)`` points scattered around the bind pose's bones and random skin weights."""
    pos = skel.bind_positions
    child = np.array([j for j in range(skel.joint_count) if skel.parents[j] >= 0])
    bone = rng.integers(0, len(child), count)
    u = rng.uniform(0, 1, (count, 1))
    a, b = pos[skel.parents[child[bone]]], pos[child[bone]]
    points = a + u * (b - a) + rng.normal(0, 0.03, (count, 3))
    idx = np.stack([rng.permutation(skel.joint_count)[:influences] for _ in range(count)])
    w = rng.uniform(0.1, 1.0, (count, influences))
    return points, SkinWeights(idx.astype(np.int32), (w / w.sum(1, keepdims=True)).astype(
        np.float32))
