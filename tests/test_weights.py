"""Automatic weights against a dense numpy float64 reference; invariants; warnings; errors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from warpskin.errors import SkeletonError
from warpskin.mesh import Mesh
from warpskin.rigs import cylinder_mesh
from warpskin.skeleton import Skeleton
from warpskin.weights import (
    SkinWeights,
    WeightsWarning,
    bone_segments,
    compute_bone_distances,
    compute_skin_weights,
)


def segment_distance(p, a, b):
    """(N,) distances from points p (N, 3) to the segment [a, b]."""
    ab = b - a
    denom = ab @ ab
    s = np.zeros(len(p)) if denom == 0 else np.clip((p - a) @ ab / denom, 0, 1)
    return np.linalg.norm(p - (a + s[:, None] * ab), axis=1)


def reference_distances(points, skel, leaf_length=0.0):
    """Dense (V, J): joint j's bones are segments to its children, or a point / leaf segment."""
    pos = skel.bind_positions
    out = np.empty((len(points), skel.joint_count))
    for j in range(skel.joint_count):
        kids = [c for c in range(skel.joint_count) if skel.parents[c] == j]
        if kids:
            out[:, j] = np.min([segment_distance(points, pos[j], pos[c]) for c in kids], axis=0)
        else:
            end = pos[j]
            if leaf_length > 0 and skel.parents[j] >= 0:
                d = pos[j] - pos[skel.parents[j]]
                end = pos[j] + leaf_length * d / np.linalg.norm(d)
            out[:, j] = segment_distance(points, pos[j], end)
    return out


def raw_weights(dist, *, falloff="inverse_power", power=2.0, radius=None, eps=0.0):
    """(V, J) falloff weights before top-K and normalization."""
    r = np.full(dist.shape[1], np.inf) if radius is None else np.broadcast_to(radius, dist.shape[1])
    dmin = dist.min(axis=1, keepdims=True)
    if falloff == "compact":
        return np.where(dist < r, (1 - (dist / r) ** 2) ** 3, 0.0)
    return np.where(dist <= r, ((dmin + eps) / (dist + eps)) ** power, 0.0)


def assert_same_influences(w, idx_ref, w_ref, raw):
    """Indices equal, except where two joints tie (bones sharing an end point); weights close."""
    kept = w_ref > 0
    rows, cols = np.nonzero(kept & (w.joint_indices != idx_ref))
    got = raw[rows, w.joint_indices[rows, cols]]
    want = raw[rows, idx_ref[rows, cols]]
    np.testing.assert_allclose(got, want, rtol=1e-5)
    np.testing.assert_allclose(w.joint_weights, w_ref, atol=1e-5)


def reference_weights(dist, k, *, falloff="inverse_power", power=2.0, radius=None, eps=0.0):
    """Raw falloff weights, top-K (stable on ties), renormalized; nearest bone as fallback."""
    raw = raw_weights(dist, falloff=falloff, power=power, radius=radius, eps=eps)
    order = np.argsort(-raw, axis=1, kind="stable")[:, :k]
    top = np.take_along_axis(raw, order, axis=1)
    total = top.sum(axis=1, keepdims=True)
    empty = total[:, 0] <= 0
    top[empty] = 0
    top[empty, 0] = 1
    order[empty, 0] = np.argmin(dist[empty], axis=1)
    total[empty] = 1
    pad = k - order.shape[1]  # K > J: zero weights pointing at the first influence
    order = np.hstack([order, np.repeat(order[:, :1], pad, axis=1)])
    top = np.hstack([top, np.zeros((len(top), pad))])
    return order, top / total


@pytest.fixture
def tree():
    """A branching skeleton: root → a → (b, c), c → d (leaves b and d)."""
    return Skeleton.from_positions(
        ["root", "a", "b", "c", "d"],
        [None, "root", "a", "a", "c"],
        [[0, 0, 0], [0, 0.5, 0], [-0.4, 0.9, 0.1], [0.4, 0.8, -0.1], [0.7, 1.2, 0.2]],
    )


def cloud_mesh(rng, count=300):
    pts = rng.uniform([-0.8, -0.3, -0.5], [1.0, 1.5, 0.5], (count, 3))
    faces = np.arange(count - count % 3, dtype=np.int32).reshape(-1, 3)
    return Mesh(pts, faces)


@pytest.mark.parametrize("k", [1, 2, 4, 8])
def test_inverse_power_weights_match_dense_reference(device, rng, tree, k):
    mesh = cloud_mesh(rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", WeightsWarning)
        w = compute_skin_weights(mesh, tree, influences=k, device=device)
    eps = 1e-6 * mesh.diagonal
    dist = reference_distances(mesh.points, tree)
    idx_ref, w_ref = reference_weights(dist, k, eps=eps)
    assert w.joint_indices.shape == (mesh.vertex_count, k)
    assert_same_influences(w, idx_ref, w_ref, raw_weights(dist, eps=eps))
    if k > tree.joint_count:  # padding: weight 0, index of the first influence
        assert (w.joint_weights[:, tree.joint_count :] == 0).all()
        np.testing.assert_array_equal(w.joint_indices[:, -1], w.joint_indices[:, 0])


def test_weights_are_nonnegative_normalized_sorted_and_keep_the_largest(device, rng, tree):
    mesh = cloud_mesh(rng)
    w = compute_skin_weights(mesh, tree, influences=3, power=3.0, device=device, warn=False)
    assert (w.joint_weights >= 0).all()
    np.testing.assert_allclose(w.joint_weights.sum(axis=1), 1.0, atol=1e-6)
    assert (np.diff(w.joint_weights, axis=1) <= 0).all()
    dist = reference_distances(mesh.points, tree)
    # every kept joint is at least as near as every dropped joint
    for v in range(mesh.vertex_count):
        kept = set(w.joint_indices[v].tolist())
        dropped = [j for j in range(tree.joint_count) if j not in kept]
        assert dist[v, list(kept)].max() <= dist[v, dropped].min() + 1e-6


def test_compact_falloff_and_radius_fallback(device, rng, tree):
    mesh = cloud_mesh(rng)
    radius = 0.3
    w = compute_skin_weights(
        mesh, tree, falloff="compact", radius=radius, influences=4, device=device, warn=False
    )
    dist = reference_distances(mesh.points, tree)
    idx_ref, w_ref = reference_weights(dist, 4, falloff="compact", radius=radius)
    raw = raw_weights(dist, falloff="compact", radius=radius)
    assert_same_influences(w, idx_ref, w_ref, raw)
    far = dist.min(axis=1) >= radius
    assert far.any()
    nearest = dist[far, w.joint_indices[far, 0]]  # the nearest joint (up to ties)
    np.testing.assert_allclose(nearest, dist[far].min(axis=1), rtol=1e-5)
    np.testing.assert_array_equal(w.joint_weights[far, 0], 1.0)


def test_per_joint_radius_limits_influence(device, rng, tree):
    mesh = cloud_mesh(rng)
    w = compute_skin_weights(mesh, tree, radius={"d": 0.05}, device=device, warn=False)
    dist = reference_distances(mesh.points, tree)
    d = tree.index("d")
    influenced = (w.joint_indices == d) & (w.joint_weights > 0)
    rows = np.flatnonzero(influenced.any(axis=1))
    assert (dist[rows, d] <= 0.05 + 1e-6).all()


def test_leaf_length_extends_the_leaf_bone(device, tree):
    offsets, starts, ends = bone_segments(tree, leaf_length=0.25)
    b = tree.index("b")
    seg = slice(offsets[b], offsets[b + 1])
    np.testing.assert_allclose(np.linalg.norm(ends[seg] - starts[seg], axis=1), [0.25])
    point = tree.bind_positions[b] + 0.2 * (
        tree.bind_positions[b] - tree.bind_positions[1]
    ) / np.linalg.norm(tree.bind_positions[b] - tree.bind_positions[1])
    mesh = Mesh(np.array([point, point + 0.01, point - 0.01]), [[0, 1, 2]])
    w = compute_skin_weights(mesh, tree, leaf_length=0.25, influences=1, device=device, warn=False)
    assert w.joint_indices[0, 0] == b


def test_normalized_distances(device, rng, tree):
    mesh = cloud_mesh(rng, 60)
    raw = compute_bone_distances(mesh, tree, normalized=False, device=device)
    np.testing.assert_allclose(raw, reference_distances(mesh.points, tree), atol=2e-6)
    norm = compute_bone_distances(mesh, tree, device=device)
    np.testing.assert_allclose(norm.min(axis=1), 1.0, atol=1e-6)
    assert (norm >= 1.0 - 1e-6).all()


def test_deforming_subset_and_idle_bone_warning(device, tree):
    mesh = cylinder_mesh(length=0.5, radius=0.05, sides=8, rings=5)
    with pytest.warns(WeightsWarning, match="influence no vertex"):
        compute_skin_weights(mesh, tree, influences=1, device=device)
    w = compute_skin_weights(
        mesh, tree, deforming=["root", "a"], influences=4, device=device, warn=False
    )
    assert set(np.unique(w.joint_indices[w.joint_weights > 0])) <= {0, 1}


def test_several_pieces_warning(device):
    a = cylinder_mesh(sides=6, rings=3)
    pts = np.vstack([a.points, a.points + [0, 1, 0]])
    faces = np.vstack([a.faces, a.faces + a.vertex_count])
    mesh = Mesh(pts, faces)
    skel = Skeleton.from_positions(["r", "c"], [None, "r"], [[0, 0, 0], [0, 1, 0]])
    with pytest.warns(WeightsWarning, match="2 separate pieces"):
        compute_skin_weights(mesh, skel, device=device)


def test_vertex_on_a_bone_is_bound_to_it(device, tree):
    mesh = Mesh(np.array([[0, 0.25, 0], [0.01, 0.25, 0], [0, 0.25, 0.01]]), [[0, 1, 2]])
    w = compute_skin_weights(mesh, tree, device=device, warn=False)
    assert w.joint_indices[0, 0] == 0
    assert w.joint_weights[0, 0] > 0.999


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"falloff": "gauss"}, "unknown falloff"),
        ({"influences": 9}, "influences must be in"),
        ({"influences": 0}, "influences must be in"),
        ({"power": -1.0}, "power must be > 0"),
        ({"falloff": "compact"}, "needs an influence radius"),
        ({"radius": {"a": -1.0}}, "joint 'a': influence radius must be > 0"),
        ({"radius": [1.0, 2.0]}, "one value per joint"),
        ({"deforming": []}, "no deforming joint"),
        ({"deforming": ["zz"]}, "no joint named 'zz'"),
    ],
)
def test_weight_option_errors(tree, kwargs, message):
    mesh = cylinder_mesh(sides=6, rings=3)
    with pytest.raises(SkeletonError, match=message):
        compute_skin_weights(mesh, tree, **kwargs)


def test_skin_weights_container_checks():
    with pytest.raises(SkeletonError, match=r"\(V, K\)"):
        SkinWeights(np.zeros((3, 9), np.int32), np.zeros((3, 9)))
    with pytest.raises(SkeletonError, match=">= 0"):
        SkinWeights(np.zeros((2, 1), np.int32), -np.ones((2, 1)))
    w = SkinWeights.rigid([0, 1, 5])
    with pytest.raises(SkeletonError, match="vertex 2 influence 0: joint index 5 out of range"):
        w.check(3, 2)
    with pytest.raises(SkeletonError, match="3 rows for a mesh of 4"):
        w.check(4, 6)
    np.testing.assert_array_equal(w.dense(6)[2], [0, 0, 0, 0, 0, 1])
    with pytest.raises(SkeletonError, match="vertex 1 has no positive skin weight"):
        SkinWeights(np.zeros((2, 2), np.int32), [[1, 0], [0, 0]]).check(2, 1)


def test_points_option_is_used_and_checked_against_the_mesh(tree):
    mesh = cylinder_mesh(sides=6, rings=3)
    moved = mesh.points.copy()
    moved[:] = [0.55, 1.0, 0.05]  # every vertex mid-way along c → d: bound to c's bone
    w = compute_skin_weights(mesh, tree, points=moved, influences=1, warn=False)
    np.testing.assert_array_equal(w.joint_indices[:, 0], tree.index("c"))
    v = mesh.vertex_count
    for bad, message in (
        (moved[:-1], rf"points must have the mesh's shape \({v}, 3\) \({v} vertices\), got "
         rf"\({v - 1}, 3\)"),
        (moved[:, :2], rf"got \({v}, 2\)"),
        (moved.ravel(), rf"got \({3 * v},\)"),
        ([["a", "b", "c"]] * v, "points must be a"),
    ):
        with pytest.raises(SkeletonError, match=message):
            compute_skin_weights(mesh, tree, points=bad, warn=False)
    moved[4, 1] = np.nan
    with pytest.raises(SkeletonError, match=r"points\[4\] is not finite"):
        compute_skin_weights(mesh, tree, points=moved, warn=False)
