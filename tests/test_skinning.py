"""LBS and DQS against numpy float64 references and OpenUSD's UsdSkel.SkinPoints.

Also: invariants, the candy wrapper, the Skinning deformer and the pig rig.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.linalg
import warp as wp
from conftest import shared_mesh
from pxr import Gf, UsdSkel, Vt
from scipy.spatial.transform import Rotation

from warpskin.animation import JointTrack, SkeletonAnimation
from warpskin.deform.skin import MirroredJointWarning, Skinning
from warpskin.errors import SkeletonError
from warpskin.launch import single_threaded
from warpskin.mesh import Mesh
from warpskin.params import Keyframes
from warpskin.rigs import candy_wrapper_weight_options, make_candy_wrapper, make_pig_rig
from warpskin.skeleton import Skeleton
from warpskin.skinning import (
    DualQuatBuffers,
    convert_skin_dual_quats,
    influence_views,
    launch_skin,
    matrices_are_rigid,
    quats_aligned,
    skin_mesh,
    skin_normals,
    skin_points,
)
from warpskin.timeline import Timeline
from warpskin.weights import SkinWeights, compute_skin_weights

# -- numpy float64 references ---------------------------------------------------------------


def lbs_reference(points, idx, w, mats):
    out = np.zeros_like(points)
    for k in range(idx.shape[1]):
        m = mats[idx[:, k]]
        out += w[:, k, None] * (np.einsum("vij,vj->vi", m[:, :3, :3], points) + m[:, :3, 3])
    return out


def lbs_normals_reference(normals, idx, w, mats):
    out = np.empty_like(normals)
    for v in range(len(normals)):
        blend = sum(w[v, k] * mats[idx[v, k], :3, :3] for k in range(idx.shape[1]))
        n = np.linalg.inv(blend).T @ normals[v]
        out[v] = n / np.linalg.norm(n)
    return out


def qmul(a, b):
    """Hamilton product of (x, y, z, w) quaternions."""
    av, aw, bv, bw = a[:3], a[3], b[:3], b[3]
    return np.append(aw * bv + bw * av + np.cross(av, bv), aw * bw - av @ bv)


def dual_quat_reference(m):
    """Rotation quaternion, dual part and stretch of a 4x4 (right polar decomposition)."""
    rot, stretch = scipy.linalg.polar(m[:3, :3], side="right")  # L = rot @ stretch
    q = Rotation.from_matrix(rot).as_quat()
    dual = 0.5 * qmul(np.append(m[:3, 3], 0.0), q)
    return q, dual, stretch


def dqs_blend_reference(v, idx, w, parts):
    """Vertex v's normalized blended (real, dual) and linearly blended stretch."""
    pivot = parts[idx[v, int(np.argmax(w[v]))]][0]
    real, dual, stretch = np.zeros(4), np.zeros(4), np.zeros((3, 3))
    for k in range(idx.shape[1]):
        q, d, s = parts[idx[v, k]]
        sign = -1.0 if q @ pivot < 0 else 1.0
        real += sign * w[v, k] * q
        dual += sign * w[v, k] * d
        stretch += w[v, k] * s
    norm = np.linalg.norm(real)
    return real / norm, dual / norm, stretch


def dqs_reference(points, idx, w, mats):
    parts = [dual_quat_reference(m) for m in mats]
    out = np.empty_like(points)
    for v, p in enumerate(points):
        real, dual, stretch = dqs_blend_reference(v, idx, w, parts)
        t = 2.0 * qmul(dual, real * [-1, -1, -1, 1])[:3]
        out[v] = Rotation.from_quat(real).apply(stretch @ p) + t
    return out


def dqs_normals_reference(normals, idx, w, mats):
    parts = [dual_quat_reference(m) for m in mats]
    out = np.empty_like(normals)
    for v, n in enumerate(normals):
        real, _, stretch = dqs_blend_reference(v, idx, w, parts)
        m = np.linalg.inv(stretch).T @ n
        out[v] = Rotation.from_quat(real).apply(m / np.linalg.norm(m))
    return out


def usd_skin_points(method, points, idx, w, mats):
    """OpenUSD's own skinning (row-vector Gf matrices: transpose ours)."""
    pts = Vt.Vec3fArray([Gf.Vec3f(*map(float, p)) for p in points])
    xforms = Vt.Matrix4dArray([Gf.Matrix4d(m.T.tolist()) for m in mats])
    token = UsdSkel.Tokens.classicLinear if method == "lbs" else UsdSkel.Tokens.dualQuaternion
    ok = UsdSkel.SkinPoints(
        token,
        Gf.Matrix4d(1),
        xforms,
        Vt.IntArray(idx.ravel().tolist()),
        Vt.FloatArray(w.ravel().tolist()),
        idx.shape[1],
        pts,
    )
    assert ok
    return np.array(pts, dtype=np.float64)


# -- fixtures ---------------------------------------------------------------------------------


def random_rigid(rng, count, *, scale=False):
    out = np.repeat(np.eye(4)[None], count, axis=0)
    rot = Rotation.random(count, random_state=rng.integers(1 << 31)).as_matrix()
    s = rng.uniform(0.6, 1.5, (count, 3)) if scale else np.ones((count, 3))
    out[:, :3, :3] = rot * s[:, None, :]
    out[:, :3, 3] = rng.uniform(-0.5, 0.5, (count, 3))
    return out


def random_influences(rng, vertex_count, joint_count, k):
    idx = np.stack([rng.choice(joint_count, k, replace=False) for _ in range(vertex_count)])
    w = rng.dirichlet(np.ones(k), vertex_count)
    order = np.argsort(-w, axis=1)
    return np.take_along_axis(idx, order, 1).astype(np.int32), np.take_along_axis(w, order, 1)


def upload(device, points, idx, w, mats):
    return (
        wp.array(points.astype(np.float32), dtype=wp.vec3, device=device),
        wp.array(idx, dtype=wp.int32, device=device),
        wp.array(w.astype(np.float32), dtype=wp.float32, device=device),
        wp.array(mats.astype(np.float32), dtype=wp.mat44, device=device),
    )


@pytest.fixture(scope="module")
def pig():
    return Mesh.load(shared_mesh("pig.off"))


# -- kernels against references -----------------------------------------------------------------


@pytest.mark.parametrize("scale", [False, True])
def test_lbs_points_match_numpy_and_usd(device, rng, scale):
    points = rng.uniform(-1, 1, (200, 3))
    idx, w = random_influences(rng, 200, 6, 3)
    mats = random_rigid(rng, 6, scale=scale)
    out = skin_points(*upload(device, points, idx, w, mats), method="lbs").numpy()
    np.testing.assert_allclose(out, lbs_reference(points, idx, w, mats), atol=1e-5)
    np.testing.assert_allclose(out, usd_skin_points("lbs", points, idx, w, mats), atol=1e-5)


@pytest.mark.parametrize("scale", [False, True])
def test_dqs_points_match_numpy_and_usd(device, rng, scale):
    points = rng.uniform(-1, 1, (200, 3))
    idx, w = random_influences(rng, 200, 6, 4)
    mats = random_rigid(rng, 6, scale=scale)
    out = skin_points(*upload(device, points, idx, w, mats), method="dqs").numpy()
    np.testing.assert_allclose(out, dqs_reference(points, idx, w, mats), atol=2e-5)
    np.testing.assert_allclose(out, usd_skin_points("dqs", points, idx, w, mats), atol=2e-5)


def test_dual_quat_conversion_matches_reference(device, rng):
    mats = random_rigid(rng, 8, scale=True)
    dq = convert_skin_dual_quats(wp.array(mats.astype(np.float32), dtype=wp.mat44, device=device))
    for j, m in enumerate(mats):
        q, d, s = dual_quat_reference(m)
        sign = np.sign(dq.real.numpy()[j] @ q)
        np.testing.assert_allclose(dq.real.numpy()[j], sign * q, atol=2e-6)
        np.testing.assert_allclose(dq.dual.numpy()[j], sign * d, atol=2e-6)
        np.testing.assert_allclose(dq.stretch.numpy()[j], s, atol=1e-5)


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_normals_match_reference_and_are_unit(device, rng, method):
    normals = rng.normal(size=(100, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    idx, w = random_influences(rng, 100, 5, 2)
    mats = random_rigid(rng, 5, scale=True)
    out = skin_normals(*upload(device, normals, idx, w, mats), method=method).numpy()
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-6)
    if method == "lbs":
        np.testing.assert_allclose(out, lbs_normals_reference(normals, idx, w, mats), atol=1e-5)
    else:
        np.testing.assert_allclose(out, dqs_normals_reference(normals, idx, w, mats), atol=1e-5)
        # single-joint vertices: the exact inverse transpose of the joint's 3x3
        one = np.zeros_like(w)
        one[:, 0] = 1
        out1 = skin_normals(*upload(device, normals, idx, one, mats), method="dqs").numpy()
        np.testing.assert_allclose(out1, lbs_normals_reference(normals, idx, one, mats), atol=1e-5)


def test_dqs_equals_lbs_when_influences_agree(device, rng):
    points = rng.uniform(-1, 1, (150, 3))
    idx, w = random_influences(rng, 150, 6, 3)
    mats = random_rigid(rng, 6)
    # vertices 0..49: all influences on joints 0 and 1, which get the same matrix
    mats[1] = mats[0]
    idx[:50] = [0, 1, 0]
    # vertices 50..99: a single influence
    w[50:100] = [1, 0, 0]
    args = upload(device, points, idx, w, mats)
    lbs = skin_points(*args, method="lbs").numpy()
    dqs = skin_points(*args, method="dqs").numpy()
    np.testing.assert_allclose(dqs[:100], lbs[:100], atol=2e-6)
    assert np.abs(dqs[100:] - lbs[100:]).max() > 1e-3  # blended vertices do differ


# -- invariants on a real mesh ------------------------------------------------------------------


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_identity_pose_returns_the_rest_mesh(device, pig, method):
    skel, _ = make_pig_rig()
    weights = compute_skin_weights(pig, skel, device=device)
    out = skin_mesh(pig, skel, weights, skel.rest_local, method=method, device=device)
    assert np.abs(out - pig.points).max() <= 1e-6


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_rigid_pose_of_all_joints_moves_the_mesh_rigidly(device, pig, rng, method):
    skel, _ = make_pig_rig()
    weights = compute_skin_weights(pig, skel, device=device)
    g = random_rigid(rng, 1)[0]
    local = skel.rest_local.copy()
    local[0] = g @ local[0]  # move the root: every skinning matrix becomes g
    out = skin_mesh(pig, skel, weights, local, method=method, device=device)
    expected = pig.points @ g[:3, :3].T + g[:3, 3]
    assert np.abs(out - expected).max() <= 5e-6


# -- the candy wrapper ----------------------------------------------------------------------


def signed_volume(points, faces):
    a, b, c = points[faces[:, 0]], points[faces[:, 1]], points[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def ring_areas(points, rings, sides):
    """Area of each side ring projected on the plane x = const (shoelace in y, z)."""
    ring = points[: rings * sides].reshape(rings, sides, 3)
    y, z = ring[..., 1], ring[..., 2]
    return 0.5 * np.abs((y * np.roll(z, -1, axis=1) - np.roll(y, -1, axis=1) * z).sum(axis=1))


def test_candy_wrapper_dqs_keeps_the_cross_section_where_lbs_collapses(device):
    mesh, skel, anim = make_candy_wrapper(sides=24, rings=21)
    weights = compute_skin_weights(mesh, skel, device=device, **candy_wrapper_weight_options())
    rest_volume = signed_volume(mesh.points, mesh.faces)
    rest_area = ring_areas(mesh.points, 21, 24).min()
    assert rest_volume > 0
    local = anim.sample_local(1.0)  # twist by pi
    lbs = skin_mesh(mesh, skel, weights, local, method="lbs", device=device).astype(float)
    dqs = skin_mesh(mesh, skel, weights, local, method="dqs", device=device).astype(float)
    assert ring_areas(lbs, 21, 24).min() < 0.01 * rest_area
    assert ring_areas(dqs, 21, 24).min() > 0.98 * rest_area
    assert signed_volume(lbs, mesh.faces) < 0.75 * rest_volume
    assert abs(signed_volume(dqs, mesh.faces) / rest_volume - 1) < 0.02
    # the twisted end is rotated by pi about x: (x, y, z) -> (x, -y, -z)
    end = mesh.points[:, 0] > 0.99
    np.testing.assert_allclose(dqs[end], mesh.points[end] * [1, -1, -1], atol=1e-5)


@pytest.mark.parametrize("degrees", [30.0, 90.0, 150.0])
def test_candy_wrapper_lbs_middle_ring_shrinks_as_cos_squared(device, degrees):
    """At the 50/50 ring, LBS maps p to (p + R p) / 2: radius r cos(θ/2), area × cos²(θ/2)."""
    mesh, skel, anim = make_candy_wrapper(sides=24, rings=21)
    weights = compute_skin_weights(mesh, skel, device=device, **candy_wrapper_weight_options())
    middle = slice(10 * 24, 11 * 24)  # the ring at x = 0.5
    np.testing.assert_allclose(weights.joint_weights[middle, :2], 0.5, atol=1e-6)
    theta = np.radians(degrees)
    lbs = skin_mesh(mesh, skel, weights, anim.sample_local(theta / np.pi), device=device)
    area = ring_areas(lbs.astype(float), 21, 24)[10] / ring_areas(mesh.points, 21, 24)[10]
    assert abs(area - np.cos(theta / 2) ** 2) < 1e-5


# -- the deformer -------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_skinning_deformer_matches_one_shot_and_allocates_nothing(device, pig, method):
    skel, anim = make_pig_rig()
    deformer = Skinning(skel, anim, method=method)
    deformer.bind(pig, device)
    points_in = pig.to_device(device).points
    points_out = wp.empty_like(points_in)
    timeline = Timeline(frame_count=9)
    buffers = [
        deformer.device_skeleton.local,
        deformer.device_skeleton.world,
        deformer.device_skeleton.skin,
    ]
    ptrs = [b.ptr for b in buffers]
    for time in timeline:
        deformer.apply(points_in, points_out, time)
        expected = skin_mesh(
            pig, skel, deformer.weights, anim.sample_local(time), method=method, device=device
        )
        np.testing.assert_allclose(points_out.numpy(), expected, atol=1e-6)
    assert [b.ptr for b in buffers] == ptrs
    moved = np.abs(points_out.numpy() - pig.points).max()
    assert moved < 1e-6  # the loop ends where it started (t = 1 ~ t = 0)
    deformer.apply(points_in, points_out, timeline.at(2))
    assert np.abs(points_out.numpy() - pig.points).max() > 0.02
    assert len(deformer.joint_positions(timeline.at(2))) == skel.joint_count


def test_pig_rig_has_five_levels_and_weights_everywhere(pig):
    skel, anim = make_pig_rig()
    assert skel.depths.max() >= 4
    assert "body/spine/head/snout/snout_tip" in skel.joint_paths
    weights = compute_skin_weights(pig, skel)
    dominant = {skel.names[j] for j in np.unique(weights.joint_indices[:, 0])}
    assert {"body", "spine", "head", "snout", "ear_l", "ear_r", "leg_fl", "leg_rr"} <= dominant
    snout_tip = pig.points[:, 2] < -0.47
    assert set(weights.joint_indices[snout_tip, 0]) <= {
        skel.index("snout"),
        skel.index("snout_tip"),
    }


def test_skinning_errors(pig):
    skel, anim = make_pig_rig()
    with pytest.raises(SkeletonError, match="unknown skinning method 'cubic'"):
        Skinning(skel, anim, method="cubic")
    other = Skeleton.from_positions(["a"], [None], [[0, 0, 0]])
    with pytest.raises(SkeletonError, match="another skeleton"):
        Skinning(other, anim)
    with pytest.raises(SkeletonError, match="rows for a mesh"):
        Skinning(skel, weights=SkinWeights.rigid([0, 0, 0])).bind(pig, "cpu")
    with pytest.raises(SkeletonError, match="bind must be called"):
        Skinning(skel).pose(Timeline().at(0))


# -- the specialised paths: four influences, rigid joints, aligned quaternions -----------------


def opposite_hemisphere_rigid(rng, count):
    """Rigid matrices whose quaternions are spread over both hemispheres (flips happen)."""
    mats = random_rigid(rng, count)
    mats[1, :3, :3] = Rotation.from_rotvec([0, 0, 3.0]).as_matrix()  # ~172 degrees
    mats[2, :3, :3] = Rotation.from_rotvec([0, 0, -3.0]).as_matrix()
    return mats


def test_influence_views_pack_only_contiguous_four_influences(device, rng):
    idx4, w4 = random_influences(rng, 20, 6, 4)
    _, ia, wa, _ = upload(device, np.zeros((20, 3)), idx4, w4, np.eye(4)[None])
    vi, vw = influence_views(ia, wa)
    assert vi.dtype == wp.vec4i and vw.dtype == wp.vec4 and vi.shape == (20,)
    assert vi.ptr == ia.ptr and vw.ptr == wa.ptr  # zero-copy
    np.testing.assert_array_equal(vi.numpy(), idx4)
    idx3, w3 = random_influences(rng, 20, 6, 3)
    _, ib, wb, _ = upload(device, np.zeros((20, 3)), idx3, w3, np.eye(4)[None])
    assert influence_views(ib, wb) == (ib, wb)
    wide = wp.array(np.tile(idx4, (1, 2)), dtype=wp.int32, device=device)
    strided_i, strided_w = (
        wide[:, :4],
        wp.array(np.tile(w4, (1, 2)), dtype=wp.float32, device=device)[:, :4],
    )
    assert influence_views(strided_i, strided_w)[0].dtype == wp.int32  # not contiguous


@pytest.mark.parametrize("k", [1, 2, 4, 5, 8])
@pytest.mark.parametrize("scale", [False, True])
def test_lbs_points_and_normals_every_influence_count(device, rng, k, scale):
    points = rng.uniform(-1, 1, (120, 3))
    idx, w = random_influences(rng, 120, 9, k)
    mats = random_rigid(rng, 9, scale=scale)
    args = upload(device, points, idx, w, mats)
    out = skin_points(*args, method="lbs").numpy()
    np.testing.assert_allclose(out, lbs_reference(points, idx, w, mats), atol=1e-5)
    normals = points / np.linalg.norm(points, axis=1, keepdims=True)
    nargs = upload(device, normals, idx, w, mats)
    n_out = skin_normals(*nargs, method="lbs").numpy()
    np.testing.assert_allclose(n_out, lbs_normals_reference(normals, idx, w, mats), atol=1e-5)


def test_four_influence_kernels_equal_the_general_kernels(device, rng):
    points = rng.uniform(-1, 1, (300, 3))
    idx, w = random_influences(rng, 300, 7, 4)
    w[:40, 2:] = 0.0  # zero weights
    w[:40] /= w[:40].sum(axis=1, keepdims=True)
    w[40:60] = [0.4, 0.4, 0.2, 0.0]  # a tie for the pivot
    for mats in (random_rigid(rng, 7, scale=True), opposite_hemisphere_rigid(rng, 7)):
        p, ia, wa, m = upload(device, points, idx, w, mats)
        vi, vw = influence_views(ia, wa)
        dq = convert_skin_dual_quats(m)
        for method in ("lbs", "dqs"):
            for normals in (False, True):
                general, packed = wp.empty_like(p), wp.empty_like(p)
                launch_skin(p, ia, wa, m, general, method=method, normals=normals, dual_quats=dq)
                launch_skin(p, vi, vw, m, packed, method=method, normals=normals, dual_quats=dq)
                np.testing.assert_allclose(packed.numpy(), general.numpy(), atol=2e-6)


@pytest.mark.parametrize("k", [3, 4])
def test_dqs_rigid_fast_path_matches_references_and_usd(device, rng, k):
    points = rng.uniform(-1, 1, (200, 3))
    idx, w = random_influences(rng, 200, 6, k)
    for mats in (random_rigid(rng, 6), opposite_hemisphere_rigid(rng, 6)):
        args = upload(device, points, idx, w, mats)
        dq = convert_skin_dual_quats(args[3])
        assert dq.all_rigid()
        np.testing.assert_array_equal(dq.stretch.numpy(), np.broadcast_to(np.eye(3), (6, 3, 3)))
        fast = skin_points(*args, method="dqs", dual_quats=dq).numpy()  # detects rigid
        slow = skin_points(*args, method="dqs", dual_quats=dq, rigid=False).numpy()
        np.testing.assert_allclose(fast, slow, atol=2e-6)
        np.testing.assert_allclose(fast, dqs_reference(points, idx, w, mats), atol=2e-5)
        np.testing.assert_allclose(fast, usd_skin_points("dqs", points, idx, w, mats), atol=2e-5)


def test_dqs_aligned_quaternions_skip_the_pivot_with_the_same_result(device, rng):
    points = rng.uniform(-1, 1, (200, 3))
    idx, w = random_influences(rng, 200, 6, 4)
    mats = random_rigid(rng, 6)
    small = Rotation.from_rotvec(rng.uniform(-0.5, 0.5, (6, 3)))  # all within 90 degrees of I
    mats[:, :3, :3] = small.as_matrix()
    args = upload(device, points, idx, w, mats)
    dq = convert_skin_dual_quats(args[3])
    assert dq.aligned()
    vi, vw = influence_views(args[1], args[2])
    pivot, skipped = wp.empty_like(args[0]), wp.empty_like(args[0])
    for rigid in (False, True):
        launch_skin(args[0], vi, vw, args[3], pivot, method="dqs", dual_quats=dq, rigid=rigid)
        launch_skin(
            args[0],
            vi,
            vw,
            args[3],
            skipped,
            method="dqs",
            dual_quats=dq,
            rigid=rigid,
            aligned=True,
        )
        np.testing.assert_allclose(skipped.numpy(), pivot.numpy(), atol=1e-6)
        np.testing.assert_allclose(skipped.numpy(), dqs_reference(points, idx, w, mats), atol=2e-5)
    spread = convert_skin_dual_quats(
        upload(device, points, idx, w, opposite_hemisphere_rigid(rng, 6))[3]
    )
    assert not spread.aligned()


def test_scaled_or_mirrored_joints_are_not_rigid_and_keep_their_stretch(device, rng):
    mats = random_rigid(rng, 5)
    mats[1, :3, :3] *= 1.001  # a slight uniform scale
    mats[3, :3, :3] = mats[3, :3, :3] @ np.diag([-1.0, 1.0, 1.0])  # a mirror
    dq = convert_skin_dual_quats(wp.array(mats.astype(np.float32), dtype=wp.mat44, device=device))
    np.testing.assert_array_equal(dq.rigid.numpy(), [1, 0, 1, 0, 1])
    assert not dq.all_rigid()
    q, d, stretch = dual_quat_reference(mats[1])
    sign = np.sign(dq.real.numpy()[1] @ q)
    np.testing.assert_allclose(dq.real.numpy()[1], sign * q, atol=2e-6)
    np.testing.assert_allclose(dq.stretch.numpy()[1], stretch, atol=1e-5)
    # the mirror: a proper rotation times a stretch of negative determinant
    rot = Rotation.from_quat(dq.real.numpy()[3]).as_matrix()
    assert np.linalg.det(dq.stretch.numpy()[3]) < 0
    np.testing.assert_allclose(rot @ dq.stretch.numpy()[3], mats[3, :3, :3], atol=1e-5)
    packed = dq.packed.numpy()
    np.testing.assert_array_equal(packed[:, :4], dq.real.numpy())
    np.testing.assert_array_equal(packed[:, 4:], dq.dual.numpy())
    # a scaled joint through the public call: the stretch path, as OpenUSD
    mats[3] = random_rigid(rng, 1)[0]
    points = rng.uniform(-1, 1, (100, 3))
    idx, w = random_influences(rng, 100, 5, 4)
    out = skin_points(*upload(device, points, idx, w, mats), method="dqs").numpy()
    np.testing.assert_allclose(out, usd_skin_points("dqs", points, idx, w, mats), atol=2e-5)


def test_rigidity_and_alignment_checks_on_the_host():
    rot = Rotation.from_rotvec([[0.3, -1.0, 2.0], [0.0, 0.0, 0.0]]).as_matrix()
    mats = np.repeat(np.eye(4)[None], 2, axis=0)
    mats[:, :3, :3] = rot
    assert matrices_are_rigid(mats) and matrices_are_rigid(mats.astype(np.float32))
    assert matrices_are_rigid(np.zeros((0, 4, 4)))
    nudged = mats.copy()
    nudged[0, 0, 0] += 1e-7
    assert matrices_are_rigid(nudged)
    for bad in (np.diag([1.0, 1.0, 1.001]), np.diag([-1.0, 1.0, 1.0]), np.full((3, 3), np.nan)):
        m = mats.copy()
        m[1, :3, :3] = bad
        assert not matrices_are_rigid(m)
    z = Rotation.from_rotvec([[0, 0, 0.5], [0, 0, 2.0]]).as_quat()
    assert quats_aligned(z)
    assert not quats_aligned(np.array([[0, 0, 0, 1.0], [0, 0, 1.0, 0.0]]))  # dot 0: no margin
    assert not quats_aligned(np.array([[0, 0, 0, 1.0], [0, 0, 0.1, -0.99]]))


def test_skinning_deformer_dqs_switches_between_rigid_and_stretch_paths(device, pig):
    skel, anim = make_pig_rig()
    tracks = dict(anim.tracks)
    tracks[skel.index("head")] = JointTrack(scale=Keyframes([0.0, 0.5, 1.0], [1.0, 1.6, 1.0]))
    grown = SkeletonAnimation(skel, {skel.names[j]: t for j, t in tracks.items()})
    deformer = Skinning(skel, grown, method="dqs")
    deformer.bind(pig, device)
    # the CUDA decision (from the host's local and inverse bind transforms), here on any device
    host_check = Skinning(skel, grown, weights=deformer.weights, method="dqs")
    host_check.bind(pig, device)
    host_check._rigid_view = host_check._real_view = None
    points_in = pig.to_device(device).points
    points_out = wp.empty_like(points_in)
    host_out = wp.empty_like(points_in)
    timeline = Timeline(frame_count=5)
    for frame, rigid in ((0, True), (1, False), (2, False)):
        time = timeline.at(frame)
        deformer.apply(points_in, points_out, time)
        host_check.apply(points_in, host_out, time)
        assert deformer.last_rigid is rigid
        assert host_check.last_rigid is rigid
        np.testing.assert_allclose(host_out.numpy(), points_out.numpy(), atol=1e-6)
        local = grown.sample_local(time)
        expected = dqs_reference(
            pig.points,
            deformer.weights.joint_indices,
            deformer.weights.joint_weights.astype(float),
            skel.skinning_matrices(local),
        )
        np.testing.assert_allclose(points_out.numpy(), expected, atol=2e-5)


def test_captured_dqs_frame_replays_a_non_rigid_pose_correctly(pig):
    skel, anim = make_pig_rig()
    tracks = dict(anim.tracks)
    tracks[skel.index("head")] = JointTrack(scale=Keyframes([0.0, 0.5, 1.0], [1.0, 1.6, 1.0]))
    grown = SkeletonAnimation(skel, {skel.names[j]: t for j, t in tracks.items()})
    deformer = Skinning(skel, grown, method="dqs")
    deformer.bind(pig, "cpu")
    points_in = pig.to_device("cpu").points
    points_out = wp.empty_like(points_in)
    timeline = Timeline(frame_count=5)
    deformer.apply(points_in, points_out, timeline.at(0))  # rigid: flags say so, kernels loaded
    assert deformer.last_rigid is True
    with single_threaded(), wp.ScopedCapture(device="cpu") as capture:
        deformer.apply(points_in, points_out, timeline.at(0))  # a rigid pose, recorded
    assert deformer.last_rigid is False  # the general kernel is what was recorded
    deformer.pose(timeline.at(1))  # a scaled head: the replay must blend the stretch
    wp.capture_launch(capture.graph)
    expected = dqs_reference(
        pig.points,
        deformer.weights.joint_indices,
        deformer.weights.joint_weights.astype(float),
        skel.skinning_matrices(grown.sample_local(timeline.at(1))),
    )
    np.testing.assert_allclose(points_out.numpy(), expected, atol=2e-5)


def test_dqs_of_a_mirrored_pose_warns_once(pig):
    skel, anim = make_pig_rig()
    tracks = dict(anim.tracks)
    tracks[skel.index("head")] = JointTrack(scale=Keyframes([0.0, 1.0], [1.0, -1.0]))
    mirrored = SkeletonAnimation(skel, {skel.names[j]: t for j, t in tracks.items()})
    points_in = pig.to_device("cpu").points
    points_out = wp.empty_like(points_in)
    lbs = Skinning(skel, mirrored, method="lbs")
    lbs.bind(pig, "cpu")
    dqs = Skinning(skel, mirrored, weights=lbs.weights, method="dqs")
    dqs.bind(pig, "cpu")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dqs.apply(points_in, points_out, 0.25)  # scale 0.5: not mirrored, no warning
        lbs.apply(points_in, points_out, 1.0)  # LBS matches OpenUSD for mirrors: no warning
    with pytest.warns(MirroredJointWarning, match="'head'.*negative determinant"):
        dqs.apply(points_in, points_out, 1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dqs.apply(points_in, points_out, 1.0)  # once per deformer


def test_dual_quat_buffers_are_reused(device, rng):
    mats = wp.array(random_rigid(rng, 4).astype(np.float32), dtype=wp.mat44, device=device)
    out = DualQuatBuffers.allocate(4, device)
    ptrs = [a.ptr for a in (out.real, out.dual, out.stretch, out.rigid, out.packed)]
    assert convert_skin_dual_quats(mats, out=out) is out
    assert [a.ptr for a in (out.real, out.dual, out.stretch, out.rigid, out.packed)] == ptrs
    assert out.all_rigid()


def test_binding_a_long_chain_takes_memory_linear_in_the_joints():
    """Skinning.bind of a 3000-joint chain: no (J, J) table (3000² int64 would be 72 MB)."""
    import tracemalloc

    count = 3000
    rest = np.repeat(np.eye(4)[None], count, axis=0)
    rest[:, 1, 3] = 0.001
    names = [f"j{k}" for k in range(count)]
    skel = Skeleton(names, [None] + names[:-1], rest)
    mesh = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    weights = SkinWeights(np.array([[0], [1], [count - 1]]), np.ones((3, 1)))
    deformer = Skinning(skel, weights=weights, method="dqs")
    tracemalloc.start()
    try:
        deformer.bind(mesh, "cpu")
        points_in = mesh.to_device("cpu").points
        points_out = wp.empty_like(points_in)
        deformer.apply(points_in, points_out, Timeline(2, 24).at(1))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 * 1024**2, f"peak {peak / 1024**2:.1f} MiB"
    # rest pose; float32 FK sums 3000 offsets of 0.001 (rounding grows with the depth)
    np.testing.assert_allclose(points_out.numpy(), mesh.points, atol=2e-6 * count)


def test_dqs_mirror_warning_reads_the_parity_of_every_ancestor(pig):
    """A mirror on the root flips every joint below it: the warning names descendants too."""
    skel, anim = make_pig_rig()
    root = skel.names[skel.roots[0]]
    mirrored = SkeletonAnimation(skel, {root: JointTrack(scale=(-1.0, 1.0, 1.0))})
    deformer = Skinning(skel, mirrored, method="dqs")
    deformer.bind(pig, "cpu")
    points_in = pig.to_device("cpu").points
    with pytest.warns(MirroredJointWarning) as caught:
        deformer.apply(points_in, wp.empty_like(points_in), 0.0)
    assert len(caught) == 1
    names = ", ".join(repr(n) for n in skel.names[:5])  # every joint mirrored; the first five
    assert f"DQS of mirrored joints ({names}:" in str(caught[0].message)
