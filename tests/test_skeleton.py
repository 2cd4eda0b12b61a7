"""Skeleton: ordering, validation, bind pose and forward kinematics against numpy float64."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from scipy.spatial.transform import Rotation

from warpskin.errors import SkeletonError
from warpskin.skeleton import (
    FK_WALK_DEPTH,
    MAX_JOINT_PATH_DEPTH,
    Skeleton,
    compute_joint_world,
    matrix_shear,
    sum_up_chain,
)


def random_trs(rng, count, *, scale=True):
    """``(count, 4, 4)`` random T·R·S matrices (float64 reference construction)."""
    out = np.repeat(np.eye(4)[None], count, axis=0)
    rot = Rotation.random(count, random_state=rng.integers(1 << 31)).as_matrix()
    s = rng.uniform(0.7, 1.3, (count, 3)) if scale else np.ones((count, 3))
    out[:, :3, :3] = rot * s[:, None, :]
    out[:, :3, 3] = rng.uniform(-1, 1, (count, 3))
    return out


def random_tree(rng, count):
    """Input joints in shuffled order: names, parent names, rest locals."""
    parent = [-1] + [int(rng.integers(0, k)) for k in range(1, count)]
    perm = rng.permutation(count)  # input slot of each tree node
    names = [None] * count
    parents = [None] * count
    for node in range(count):
        names[perm[node]] = f"j{node}"
    for node in range(count):
        parents[perm[node]] = None if parent[node] < 0 else f"j{parent[node]}"
    return names, parents, random_trs(rng, count)


def reference_world(names, parents, local):
    """Recursive float64 FK over the input order: world(j) = world(parent) @ local(j)."""
    index = {n: k for k, n in enumerate(names)}
    cache = {}

    def world(k):
        if k not in cache:
            p = parents[k]
            cache[k] = local[k] if p is None else world(index[p]) @ local[k]
        return cache[k]

    return np.stack([world(k) for k in range(len(names))])


def test_random_trees_are_stored_parent_first_with_mapping_back(rng):
    for count in (1, 2, 7, 40):
        names, parents, rest = random_tree(rng, count)
        skel = Skeleton(names, parents, rest)
        assert all(p < j for j, p in enumerate(skel.parents))
        for i in range(count):
            k = skel.stored_index[i]
            assert skel.names[k] == names[i]
            assert skel.source_index[k] == i
            np.testing.assert_array_equal(skel.rest_local[k], rest[i])
            expected_parent = -1 if parents[i] is None else skel.index(parents[i])
            assert skel.parents[k] == expected_parent


def test_valid_input_order_is_kept():
    skel = (
        Skeleton.builder()
        .joint("hip")
        .joint("spine", "hip", translation=(0, 1, 0))
        .joint("neck", "spine", translation=(0, 1, 0))
        .joint("leg", "hip", translation=(0, -1, 0))
        .build()
    )
    assert skel.names == ("hip", "spine", "neck", "leg")
    assert list(skel.parents) == [-1, 0, 1, 0]
    assert skel.joint_paths == ["hip", "hip/spine", "hip/spine/neck", "hip/leg"]
    assert list(skel.depths) == [0, 1, 2, 1]


def test_child_declared_before_parent_is_reordered():
    skel = (
        Skeleton.builder()
        .joint("head", "neck", translation=(0, 0.2, 0))
        .joint("neck", "root", translation=(0, 1, 0))
        .joint("root")
        .build()
    )
    assert skel.names == ("root", "neck", "head")
    assert list(skel.source_index) == [2, 1, 0]
    np.testing.assert_allclose(skel.bind_positions[2], [0, 1.2, 0])


def test_bind_and_inverse_bind_match_reference(rng):
    names, parents, rest = random_tree(rng, 12)
    skel = Skeleton(names, parents, rest)
    ref = reference_world(names, parents, rest)[skel.source_index]
    np.testing.assert_allclose(skel.bind_world, ref, atol=1e-12)
    eye = np.broadcast_to(np.eye(4), ref.shape)
    np.testing.assert_allclose(skel.bind_world @ skel.inverse_bind, eye, atol=1e-10)


def test_from_positions_puts_joints_at_positions():
    pos = np.array([[0, 0, 0.2], [0, 0, -0.1], [0.1, 0.2, -0.3]])
    skel = Skeleton.from_positions(["a", "b", "c"], [None, "a", "b"], pos)
    np.testing.assert_allclose(skel.bind_positions, pos, atol=1e-15)
    np.testing.assert_allclose(skel.rest_local[2, :3, 3], pos[2] - pos[1])


def test_device_fk_on_random_trees_matches_numpy(device, rng):
    for count in (1, 5, 33):
        names, parents, rest = random_tree(rng, count)
        skel = Skeleton(names, parents, rest)
        pose_input = random_trs(rng, count)
        local = pose_input[skel.source_index]
        world_ref = reference_world(names, parents, pose_input)[skel.source_index]
        skin_ref = world_ref @ np.linalg.inv(
            reference_world(names, parents, rest)[skel.source_index]
        )
        world, skin = compute_joint_world(
            wp.array(skel.parents, dtype=wp.int32, device=device),
            wp.array(local.astype(np.float32), dtype=wp.mat44, device=device),
            wp.array(skel.inverse_bind.astype(np.float32), dtype=wp.mat44, device=device),
        )
        depth = int(skel.depths.max()) + 1
        tol = 2e-6 * depth * max(1.0, np.abs(world_ref).max())
        np.testing.assert_allclose(world.numpy(), world_ref, atol=tol)
        np.testing.assert_allclose(skin.numpy(), skin_ref, atol=50 * tol)
        np.testing.assert_allclose(skel.world_transforms(local), world_ref, atol=1e-12)


def test_device_skeleton_update_writes_preallocated_buffers(device):
    skel = Skeleton.from_positions(["a", "b"], [None, "a"], [[1, 0, 0], [1, 1, 0]])
    dev = skel.to_device(device)
    ptrs = (dev.world.ptr, dev.skin.ptr)
    dev.update()
    assert (dev.world.ptr, dev.skin.ptr) == ptrs
    np.testing.assert_allclose(dev.world.numpy(), skel.bind_world, atol=1e-7)
    np.testing.assert_allclose(dev.skin.numpy(), np.broadcast_to(np.eye(4), (2, 4, 4)), atol=1e-7)


@pytest.mark.parametrize(
    ("names", "parents", "message"),
    [
        (["a", "a"], [None, "a"], "duplicate joint name 'a'"),
        (["a", "b"], [None, "c"], "unknown parent 'c'"),
        (["a", "b"], [None, "b"], "'b' is its own parent"),
        (["r", "a", "b", "c"], [None, "c", "a", "b"], "cycle"),
        (["a", "b"], [None, None], "one root joint, found 2"),
        (["a", "b/c"], [None, "a"], "not an identifier"),
        (["a", "b"], [None, 5], "out of range"),
    ],
)
def test_hierarchy_errors_name_the_problem(names, parents, message):
    with pytest.raises(SkeletonError, match=message.replace("(", r"\(")):
        Skeleton(names, parents, np.repeat(np.eye(4)[None], len(names), axis=0))


def test_several_roots_allowed_when_asked():
    skel = Skeleton(
        ["a", "b"], [None, None], np.repeat(np.eye(4)[None], 2, axis=0), single_root=False
    )
    assert skel.roots == [0, 1]


def test_cycle_error_lists_the_cycle():
    eye = np.repeat(np.eye(4)[None], 3, axis=0)
    with pytest.raises(SkeletonError, match="a -> c -> b -> a|b -> a -> c -> b|c -> b -> a -> c"):
        Skeleton(["a", "b", "c"], ["c", "a", "b"], eye)


@pytest.mark.parametrize(
    ("matrix", "message"),
    [
        (np.diag([1.0, 1.0, np.nan, 1.0]), "non-finite"),
        (np.diag([1.0, 0.0, 1.0, 1.0]), "not invertible"),
        (np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0.5, 0, 1.0]]), "not affine"),
    ],
)
def test_bad_transforms_are_rejected(matrix, message):
    with pytest.raises(SkeletonError, match=f"joint 'b': .*{message}"):
        Skeleton.builder().joint("a").joint("b", "a", matrix=matrix).build()


def test_builder_rejects_mixed_and_malformed_arguments():
    with pytest.raises(SkeletonError, match="either matrix or"):
        Skeleton.builder().joint("a", matrix=np.eye(4), translation=(1, 0, 0))
    with pytest.raises(SkeletonError, match="translation must have 3"):
        Skeleton.builder().joint("a", translation=(1, 0))
    with pytest.raises(SkeletonError, match="quaternion"):
        Skeleton.builder().joint("a", rotation=(0, 0, 1))
    with pytest.raises(SkeletonError, match="at least one joint"):
        Skeleton.builder().build()
    with pytest.raises(SkeletonError, match="no joint named 'x'"):
        Skeleton.builder().joint("a").build().index("x")


def test_builder_trs_matches_matrix():
    q = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_quat()  # scipy: (x, y, z, w)
    skel = Skeleton.builder().joint("a", translation=(1, 2, 3), rotation=q, scale=(1, 2, 3)).build()
    expected = np.eye(4)
    expected[:3, :3] = Rotation.from_quat(q).as_matrix() @ np.diag([1, 2, 3])
    expected[:3, 3] = [1, 2, 3]
    np.testing.assert_allclose(skel.rest_local[0], expected, atol=1e-12)
    t, r, s = skel.rest_trs()
    np.testing.assert_allclose(t[0], [1, 2, 3])
    np.testing.assert_allclose(s[0], [1, 2, 3], atol=1e-12)
    assert abs(abs(np.dot(r[0], q)) - 1) < 1e-12


def test_sheared_rest_transforms_are_rejected_with_the_joint_and_the_shear():
    sheared = np.eye(4)
    sheared[1, 2] = 0.5  # z gains 0.5 y: cos(y, z) = 0.5 / sqrt(1.25)
    rest = np.stack([np.eye(4), sheared])
    with pytest.raises(SkeletonError, match=r"joint 'b': rest transform has shear 0\.447"):
        Skeleton(["a", "b"], [None, "a"], rest)
    assert matrix_shear(sheared) == pytest.approx(0.5 / np.sqrt(1.25), abs=1e-15)
    # rotations, non-uniform and negative scales are T · R · S: accepted
    trs = np.eye(4)
    trs[:3, :3] = Rotation.from_rotvec([0.3, -0.2, 1.0]).as_matrix() @ np.diag([2.0, -0.5, 1.0])
    assert matrix_shear(trs) < 1e-15
    Skeleton(["a", "b"], [None, "a"], np.stack([trs, trs]))
    # a scaled parent above a rotated child shears the child's world rest (allowed: UsdSkel
    # composes local T · R · S transforms the same way)
    child = np.eye(4)
    child[:3, :3] = Rotation.from_rotvec([0, 0, 0.7]).as_matrix()
    skel = Skeleton(["a", "b"], [None, "a"], np.stack([np.diag([3.0, 1.0, 1.0, 1.0]), child]))
    assert matrix_shear(skel.bind_world[1]) > 0.1


def chain(count, rng):
    """A chain of ``count`` joints ``j0 → j1 → …``: small random rotations and offsets."""
    rest = np.repeat(np.eye(4)[None], count, axis=0)
    rest[:, :3, :3] = Rotation.from_rotvec(rng.normal(0.0, 0.02, (count, 3))).as_matrix()
    rest[:, :3, 3] = rng.uniform(-0.01, 0.01, (count, 3))
    names = [f"j{k}" for k in range(count)]
    return Skeleton(names, [None] + names[:-1], rest)


def reference_chain_world(local):
    """Float64 FK of a chain stored parent-first: ``world[k] = world[k - 1] @ local[k]``."""
    world = np.empty_like(local)
    world[0] = local[0]
    for k in range(1, len(local)):
        world[k] = world[k - 1] @ local[k]
    return world


@pytest.mark.parametrize("count", [FK_WALK_DEPTH + 1, FK_WALK_DEPTH + 2, 3 * FK_WALK_DEPTH])
def test_fk_of_chains_up_to_and_past_the_walk_limit_matches_numpy(device, rng, count):
    """Deeper than FK_WALK_DEPTH, FK runs one pass in parent-first order: same world/skin."""
    skel = chain(count, rng)
    pose = np.array(skel.rest_local)
    pose[:, :3, 3] += rng.uniform(-0.01, 0.01, (count, 3))
    world_ref = reference_chain_world(pose)
    skin_ref = world_ref @ np.linalg.inv(reference_chain_world(np.asarray(skel.rest_local)))
    dev = skel.to_device(device)
    assert dev.in_order == (count - 1 > FK_WALK_DEPTH)
    dev.local.assign(pose.astype(np.float32))
    dev.update()
    tol = 2e-6 * count * max(1.0, np.abs(world_ref).max())
    np.testing.assert_allclose(dev.world.numpy(), world_ref, atol=tol)
    np.testing.assert_allclose(dev.skin.numpy(), skin_ref, atol=tol)
    world, skin = compute_joint_world(dev.parents, dev.local, dev.inverse_bind)  # one-shot API
    np.testing.assert_array_equal(world.numpy(), dev.world.numpy())
    np.testing.assert_array_equal(skin.numpy(), dev.skin.numpy())


def test_depths_and_chain_sums_match_a_walk_to_the_root(rng):
    for count in (1, 6, 50):
        names, parents, rest = random_tree(rng, count)
        skel = Skeleton(names, parents, rest)
        values = rng.integers(0, 5, count)
        walk_sum = np.empty(count, dtype=np.int64)
        walk_depth = np.empty(count, dtype=np.int64)
        for j in range(count):
            total, depth, k = 0, -1, j
            while k >= 0:
                total += values[k]
                depth += 1
                k = skel.parents[k]
            walk_sum[j], walk_depth[j] = total, depth
        np.testing.assert_array_equal(sum_up_chain(skel.parents, values), walk_sum)
        np.testing.assert_array_equal(skel.depths, walk_depth)


def test_joint_paths_of_a_skeleton_deeper_than_usdskel_paths_allow_are_refused(rng):
    """UsdSkel names joints by their full paths: J joints deep need J²/2 path elements."""
    ok = chain(MAX_JOINT_PATH_DEPTH + 1, rng)  # deepest joint at depth MAX_JOINT_PATH_DEPTH
    assert ok.joint_paths[-1].count("/") == MAX_JOINT_PATH_DEPTH
    deep = chain(MAX_JOINT_PATH_DEPTH + 2, rng)
    depth = MAX_JOINT_PATH_DEPTH + 1
    message = f"j{depth}.*depth {depth}.*at most {MAX_JOINT_PATH_DEPTH}"
    with pytest.raises(SkeletonError, match=message):
        deep.joint_paths  # noqa: B018
    with pytest.raises(SkeletonError, match=r"^deep\.glb: .*at most"):
        deep.check_joint_path_depth("deep.glb")
