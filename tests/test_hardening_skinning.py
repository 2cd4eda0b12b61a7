"""Issue 15, item 1: skinning inputs are checked where they enter (skin_points / skin_mesh)."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from warpskin.errors import SkeletonError
from warpskin.mesh import Mesh
from warpskin.skeleton import Skeleton
from warpskin.skinning import check, skin_mesh, skin_normals, skin_points
from warpskin.weights import SkinWeights


def _inputs(device, *, joints=2, index=1, matrices=None):
    points = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    idx = np.array([[0, index], [0, 1], [1, 0]], dtype=np.int32)
    w = np.array([[0.5, 0.5], [1.0, 0.0], [1.0, 0.0]], dtype=np.float32)
    if matrices is None:
        matrices = np.tile(np.eye(4, dtype=np.float32), (joints, 1, 1))
    return (
        wp.array(points, dtype=wp.vec3, device=device),
        wp.array(idx, dtype=wp.int32, device=device),
        wp.array(w, dtype=wp.float32, device=device),
        wp.array(matrices, dtype=wp.mat44, device=device),
    )


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_joint_index_past_the_matrices_is_refused(device, method):
    points, idx, w, mats = _inputs(device, index=5)
    with pytest.raises(SkeletonError, match=r"vertex 0 influence 1: joint index 5 .*2 skinning"):
        skin_points(points, idx, w, mats, method=method)
    with pytest.raises(SkeletonError, match="joint index 5"):
        skin_normals(points, idx, w, mats, method=method)


def test_negative_joint_index_is_refused(device):
    points, idx, w, mats = _inputs(device, index=-1)
    with pytest.raises(SkeletonError, match="joint index -1"):
        skin_points(points, idx, w, mats)


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_non_finite_matrix_is_refused(device, method):
    mats = np.tile(np.eye(4, dtype=np.float32), (2, 1, 1))
    mats[1, 0, 3] = np.nan
    points, idx, w, mats = _inputs(device, matrices=mats)
    with pytest.raises(SkeletonError, match=r"skinning matrix 1 .*non-finite"):
        skin_points(points, idx, w, mats, method=method)  # the CPU raises here
        check(device)  # CUDA checks on the device and raises where the host waits


def test_valid_inputs_still_skin(device):
    mats = np.tile(np.eye(4, dtype=np.float32), (2, 1, 1))
    mats[1, :3, 3] = [0.0, 0.0, 2.0]
    points, idx, w, mats = _inputs(device, matrices=mats)
    out = skin_points(points, idx, w, mats).numpy()
    # numpy reference: vertex 0 is half joint 0 (identity), half joint 1 (+2 z)
    np.testing.assert_allclose(out, [[0, 0, 1], [1, 0, 0], [0, 1, 2]], atol=1e-6)


def test_numpy_inputs_work(device):
    points = np.array([[0.0, 0, 0], [1, 0, 0]])
    idx = np.array([[0], [1]], dtype=np.int32)
    w = np.ones((2, 1), dtype=np.float32)
    mats = np.tile(np.eye(4), (2, 1, 1))
    mats[1, :3, 3] = [0.0, 3.0, 0.0]
    out = skin_points(points, idx, w, mats, method="lbs")
    np.testing.assert_allclose(out.numpy(), [[0, 0, 0], [1, 3, 0]], atol=1e-6)


def test_wrong_kind_of_input_says_so():
    with pytest.raises(SkeletonError, match="joint_skin must be a wp.array or a numpy"):
        skin_points(np.zeros((2, 3)), np.zeros((2, 1), np.int32), np.ones((2, 1)), "matrices")
    with pytest.raises(SkeletonError, match=r"joint_skin .*\(J, 4, 4\)"):
        skin_points(np.zeros((2, 3)), np.zeros((2, 1), np.int32), np.ones((2, 1)),
                    np.zeros((2, 3, 3)))


def test_skin_mesh_rejects_non_finite_local_transforms():
    mesh = Mesh([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    skeleton = Skeleton(["root"], [-1], np.eye(4)[None])
    weights = SkinWeights(np.zeros((3, 1), np.int32), np.ones((3, 1), np.float32))
    local = np.eye(4)[None].copy()
    local[0, 1, 1] = np.inf
    with pytest.raises(SkeletonError, match="local transform 0 .*non-finite"):
        skin_mesh(mesh, skeleton, weights, local, device="cpu")
