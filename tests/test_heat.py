"""Bone-heat weights against a dense numpy float64 reference of the same equations; invariants;
visibility against a numpy ray/triangle reference; the two-legged figure; robustness."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import Delaunay

from warpskin.errors import SkeletonError
from warpskin.heat import HeatReport, compute_heat_weights, find_visible_bones, weld_points
from warpskin.mesh import Mesh
from warpskin.rigs import cylinder_mesh, make_pig_rig
from warpskin.skeleton import Skeleton
from warpskin.weights import WeightsWarning, bone_segments, compute_skin_weights

# -- numpy references ---------------------------------------------------------------------


def reference_laplacian(points, faces):
    """Dense cotangent stiffness C (rows sum to 0) and mixed Voronoi areas (Meyer et al.)."""
    v = len(points)
    c = np.zeros((v, v))
    area = np.zeros(v)

    def cot(o, a, b):  # angle at o in triangle (o, a, b)
        u, w = points[a] - points[o], points[b] - points[o]
        return u @ w / np.linalg.norm(np.cross(u, w))

    for f in faces:
        e1, e2 = points[f[1]] - points[f[0]], points[f[2]] - points[f[0]]
        tri = 0.5 * np.linalg.norm(np.cross(e1, e2))
        for k in range(3):
            i, a, b = f[k], f[(k + 1) % 3], f[(k + 2) % 3]
            w = 0.5 * cot(i, a, b)  # the angle at i is opposite edge (a, b)
            c[a, b] -= w
            c[b, a] -= w
            c[a, a] += w
            c[b, b] += w
            angles_obtuse = [
                (points[a] - points[i]) @ (points[b] - points[i]) < 0,
                (points[i] - points[a]) @ (points[b] - points[a]) < 0,
                (points[i] - points[b]) @ (points[a] - points[b]) < 0,
            ]
            if angles_obtuse[0]:
                area[i] += tri / 2
            elif any(angles_obtuse):
                area[i] += tri / 4
            else:
                area[i] += (np.sum((points[a] - points[i]) ** 2) * cot(b, i, a)
                            + np.sum((points[b] - points[i]) ** 2) * cot(a, b, i)) / 8
    return c, area


def ray_hits_any_triangle(origin, direction, length, triangles):
    """Möller–Trumbore against all (F, 3, 3) triangles: does origin + t·direction cross one
    for 0 < t < length?"""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    e1, e2 = b - a, c - a
    h = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-14
    det = np.where(ok, det, 1.0)
    s = origin - a
    u = np.einsum("ij,ij->i", s, h) / det
    q = np.cross(s, e1)
    v = q @ direction / det
    t = np.einsum("ij,ij->i", e2, q) / det
    return bool(np.any(ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t < length)))


def closest_on_segment(p, a, b):
    ab = b - a
    s = 0.0 if ab @ ab == 0 else np.clip((p - a) @ ab / (ab @ ab), 0, 1)
    return a + s * ab


def reference_visible_bones(points, faces, skeleton, offset, tie=1e-4, vertices=None):
    """(n,) nearest visible distance (inf if none) and (n,) sets of tied joints of ``vertices``
    (all by default), brute force."""
    offsets, starts, ends = bone_segments(skeleton)
    owner = np.repeat(np.arange(skeleton.joint_count), np.diff(offsets))
    diag = np.linalg.norm(points.max(0) - points.min(0))
    vertices = np.arange(len(points)) if vertices is None else vertices
    best = np.full(len(vertices), np.inf)
    joints = []
    for i, p in enumerate(points[vertices]):
        per_joint = {}
        for s in range(len(starts)):
            q = closest_on_segment(p, starts[s], ends[s])
            d = np.linalg.norm(q - p)
            visible = True
            if d > 2 * offset:
                direction = (q - p) / d
                o = p + offset * direction
                visible = not ray_hits_any_triangle(o, direction, d - 2 * offset,
                                                    points[faces])
            if visible:
                per_joint[owner[s]] = min(per_joint.get(owner[s], np.inf), d)
        if per_joint:
            best[i] = min(per_joint.values())
        bound = best[i] * (1 + tie) + 1e-6 * diag
        joints.append({j for j, d in per_joint.items() if d <= bound})
    return best, joints


def reference_heat(points, faces, skeleton, offset, heat_c=1.0):
    """Dense (V, J) weights: solve (C + M H) W = M H P, clip to [0, 1], renormalize."""
    c, area = reference_laplacian(points, faces)
    best, joints = reference_visible_bones(points, faces, skeleton, offset)
    h = np.where(np.isfinite(best), heat_c / np.where(np.isfinite(best), best, 1.0) ** 2, 0.0)
    p = np.zeros((len(points), skeleton.joint_count))
    for i, tied in enumerate(joints):
        for j in tied:
            p[i, j] = 1.0 / len(tied)
    mh = area * h
    w = np.linalg.solve(c + np.diag(mh), mh[:, None] * p)
    w = np.clip(w, 0, 1)
    return w / w.sum(axis=1, keepdims=True)


# -- test meshes and rigs -------------------------------------------------------------------


def chain(points):
    names = [f"j{k}" for k in range(len(points))]
    parents = [None] + names[:-1]
    return Skeleton.from_positions(names, parents, np.asarray(points, dtype=float))


def tee(length=1.0):
    """A root in the middle of [0, length] on x with one child at each end: mirror-symmetric."""
    positions = np.array([[length / 2, 0, 0], [0.1, 0, 0], [length - 0.1, 0, 0]])
    return Skeleton.from_positions(["root", "a", "b"], [None, "root", "root"], positions)


def two_legged_figure(*, radius=0.1, gap=0.02, sides=24, leg_rings=31, torso_rings=13):
    """A closed figure: a torso (stadium section) on two legs whose surfaces are ``gap`` apart.

    Legs are cylinders along −y of ``radius``, centred at ``x = ±(radius + gap/2)``, from the
    hip (y = 0) to y = −0.9; the torso rises to y = 0.6. The hip's underside is a flat cap with
    two holes (the legs), triangulated by Delaunay. Returns (mesh, skeleton, leg vertex masks).
    """
    cx = radius + gap / 2
    big = 1.3 * radius
    angles = 2 * np.pi * np.arange(sides) / sides
    circle = np.column_stack([np.cos(angles), np.sin(angles)]) * radius
    # stadium: two half circles of radius `big` at x = ±cx joined by straight lines
    half = 2 * sides // 2
    t = np.linspace(-np.pi / 2, np.pi / 2, half, endpoint=False)
    right = np.column_stack([cx + big * np.cos(t), big * np.sin(t)])
    stadium = np.vstack([right, -right])
    points, faces = [], []

    def tube(section, ys):
        base = sum(len(p) for p in points)
        n = len(section)
        for y in ys:
            points.append(np.column_stack([section[:, 0], np.full(n, y), section[:, 1]]))
        for r in range(len(ys) - 1):
            for s in range(n):
                a, b = base + r * n + s, base + r * n + (s + 1) % n
                faces.extend([(a, b, b + n), (a, b + n, a + n)])
        return base

    torso = tube(stadium, np.linspace(0.0, 0.6, torso_rings))
    legs = [tube(circle + [sign * cx, 0.0], np.linspace(0.0, -0.9, leg_rings))
            for sign in (1.0, -1.0)]
    pts = np.vstack(points)
    # caps: torso top and foot fans
    top = len(pts)
    feet = [top + 1, top + 2]
    pts = np.vstack([pts, [[0.0, 0.6, 0.0], [cx, -0.9, 0.0], [-cx, -0.9, 0.0]]])
    ns = len(stadium)
    last_torso = torso + (torso_rings - 1) * ns
    faces += [(top, last_torso + (s + 1) % ns, last_torso + s) for s in range(ns)]
    for leg, foot in zip(legs, feet, strict=True):
        last = leg + (leg_rings - 1) * sides
        faces += [(foot, last + s, last + (s + 1) % sides) for s in range(sides)]
    # hip underside: stadium ring and the two leg top rings, holes removed
    ring = np.concatenate([torso + np.arange(ns)] + [leg + np.arange(sides) for leg in legs])
    flat = pts[ring][:, [0, 2]]
    for tri in Delaunay(flat).simplices:
        centre = flat[tri].mean(axis=0)
        if min(np.hypot(centre[0] - sign * cx, centre[1]) for sign in (1, -1)) > radius:
            faces.append(tuple(ring[tri]))
    mesh = Mesh(pts, np.asarray(faces, dtype=np.int32), name="two_legs")
    assert mesh.topology.is_closed and mesh.topology.is_manifold
    names = ["hips", "spine", "chest", "thigh_l", "knee_l", "ankle_l", "thigh_r", "knee_r",
             "ankle_r"]
    parents = [None, "hips", "spine", "hips", "thigh_l", "knee_l", "hips", "thigh_r", "knee_r"]
    joints = [(0, 0.08, 0), (0, 0.3, 0), (0, 0.55, 0),
              (cx, -0.02, 0), (cx, -0.45, 0), (cx, -0.85, 0),
              (-cx, -0.02, 0), (-cx, -0.45, 0), (-cx, -0.85, 0)]
    skeleton = Skeleton.from_positions(names, parents, np.array(joints, dtype=float))
    leg_mask = []
    for leg in legs:
        m = np.zeros(len(pts), dtype=bool)
        m[leg:leg + leg_rings * sides] = True
        m[feet[len(leg_mask)]] = True
        leg_mask.append(m)
    return mesh, skeleton, leg_mask


def quiet_heat(mesh, skeleton, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", WeightsWarning)
        return compute_heat_weights(mesh, skeleton, **kwargs)


# -- tests ----------------------------------------------------------------------------------


def test_heat_matches_dense_float64_reference(device):
    mesh = cylinder_mesh(length=1.0, radius=0.1, sides=12, rings=9)
    skeleton = chain([[0.05, 0, 0], [0.4, 0.01, 0], [0.75, -0.01, 0], [0.95, 0, 0]])
    offset = 1e-4 * mesh.diagonal
    ref = reference_heat(mesh.points, mesh.faces, skeleton, offset)
    got = quiet_heat(mesh, skeleton, influences=4, prune=0.0, device=device,
                     ray_offset=offset).dense(skeleton.joint_count)
    assert np.abs(got - ref).max() < 1e-4
    # heat_c scales the source term: a different c gives different (also matching) weights
    ref3 = reference_heat(mesh.points, mesh.faces, skeleton, offset, heat_c=3.0)
    got3 = quiet_heat(mesh, skeleton, influences=4, prune=0.0, heat_c=3.0, device=device,
                      ray_offset=offset).dense(skeleton.joint_count)
    assert np.abs(got3 - ref3).max() < 1e-4
    assert np.abs(ref3 - ref).max() > 1e-2


def test_weights_in_unit_interval_sum_to_one_sorted_and_pruned(device):
    mesh, skeleton, _ = two_legged_figure(sides=12, leg_rings=11, torso_rings=5)
    w = quiet_heat(mesh, skeleton, influences=4, device=device)
    assert w.joint_weights.shape == (mesh.vertex_count, 4)
    assert (w.joint_weights >= 0).all() and (w.joint_weights <= 1).all()
    np.testing.assert_allclose(w.joint_weights.sum(axis=1), 1.0, atol=1e-6)
    assert (np.diff(w.joint_weights, axis=1) <= 0).all()
    nonzero = w.joint_weights[w.joint_weights > 0]
    assert nonzero.min() >= 1e-3 * 0.999  # pruned below 1e-3, then renormalized (grows)
    unused = w.joint_weights == 0
    assert (w.joint_indices[unused] == np.broadcast_to(w.joint_indices[:, :1], unused.shape)
            [unused]).all()
    w.check(mesh.vertex_count, skeleton.joint_count)


def test_vertex_on_a_bone_gets_that_bone(device):
    mesh = cylinder_mesh(length=1.0, radius=0.1, sides=12, rings=9)
    # the cap centre (0, 0, 0) is vertex -2: it lies on j0's bone [(-0.1, 0, 0), (0.5, 0, 0)]
    skeleton = chain([[-0.1, 0, 0], [0.5, 0, 0], [0.9, 0, 0]])
    w = quiet_heat(mesh, skeleton, device=device)
    cap = mesh.vertex_count - 2
    assert np.allclose(mesh.points[cap], 0)
    assert w.joint_indices[cap, 0] == 0 and w.joint_weights[cap, 0] > 0.999


def test_mirror_symmetric_mesh_and_skeleton_give_mirrored_weights(device):
    rings, sides = 11, 12
    mesh = cylinder_mesh(length=1.0, radius=0.1, sides=sides, rings=rings)
    skeleton = tee()
    dense = quiet_heat(mesh, skeleton, prune=0.0, device=device).dense(3)
    # x -> 1 - x maps ring r to ring rings-1-r (same angle) and swaps the cap centres
    mirror = np.empty(mesh.vertex_count, dtype=int)
    r, s = np.divmod(np.arange(rings * sides), sides)
    mirror[: rings * sides] = (rings - 1 - r) * sides + s
    mirror[-2], mirror[-1] = mesh.vertex_count - 1, mesh.vertex_count - 2
    np.testing.assert_allclose(mesh.points[mirror] * [-1, 1, 1] + [1, 0, 0], mesh.points,
                               atol=1e-12)
    np.testing.assert_allclose(dense[mirror][:, [0, 2, 1]], dense, atol=1e-4)
    # not trivially symmetric: each end follows its own leaf joint
    assert np.abs(dense[:, 1] - dense[:, 2]).max() > 0.3


def wall_scene():
    """Two pieces: a sheet at z = 0 and a wider wall sheet at z = 0.5 (9 × 9 vertices each)."""
    n = 9
    xs = np.linspace(-1, 1, n)
    grid = np.array([(x, y) for y in xs for x in xs])
    quads = [(r * n + c, r * n + c + 1, (r + 1) * n + c + 1, (r + 1) * n + c)
             for r in range(n - 1) for c in range(n - 1)]
    tris = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    sheet = np.column_stack([grid * 0.6, np.zeros(len(grid))])
    wall = np.column_stack([grid * 1.5, np.full(len(grid), 0.5)])
    points = np.vstack([sheet, wall])
    faces = np.vstack([tris, np.asarray(tris) + len(grid)]).astype(np.int32)
    return Mesh(points, faces, name="wall"), len(grid)


def test_bone_hidden_behind_a_wall_gets_nothing_on_the_far_side(device):
    mesh, sheet_count = wall_scene()
    # bone a → a_end at z = 0.8: behind the wall seen from the sheet, and nearer than
    # bone b → b_end at z = -1.2 (in front of the sheet); two roots
    skeleton = Skeleton.from_positions(
        ["a", "a_end", "b", "b_end"], [None, "a", None, "b"],
        np.array([[-0.5, 0, 0.8], [0.5, 0, 0.8], [-0.5, 0, -1.2], [0.5, 0, -1.2]]),
        single_root=False)
    sheet = np.arange(sheet_count)
    heat = quiet_heat(mesh, skeleton, device=device).dense(4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", WeightsWarning)
        dist = compute_skin_weights(mesh, skeleton, device=device).dense(4)
    behind = heat[sheet][:, [0, 1]].sum(axis=1)  # the joints whose bones lie behind the wall
    assert behind.max() == 0.0
    assert dist[sheet][:, [0, 1]].sum(axis=1).min() > 0.5  # distance weights follow them
    assert heat[sheet][:, [2, 3]].sum(axis=1).min() > 0.999  # bone b and its leaf
    assert heat[sheet_count:][:, 0].mean() > 0.5  # the wall itself sees bone a


def test_visibility_kernel_matches_numpy_ray_triangle_reference(device):
    """The lab's pig (open, concave) and its 17-joint rig: many vertices' nearest bone by
    distance alone is hidden behind the surface."""
    mesh = Mesh.load(Path(__file__).resolve().parents[1] / "data" / "pig.off")
    skeleton, _ = make_pig_rig()
    offsets, starts, ends = bone_segments(skeleton)
    offset = 1e-4 * mesh.diagonal
    d, tied = find_visible_bones(mesh, offsets, starts, ends, ray_offset=offset, device=device)
    every = np.arange(0, mesh.vertex_count, 2)  # the reference is slow: every other vertex
    ref_d, ref_tied = reference_visible_bones(mesh.points, mesh.faces, skeleton, offset,
                                              vertices=every)
    got_tied = [set(t[t >= 0].tolist()) for t in tied[every]]
    d = d[every]
    # float32 rays against float64 ones: a grazing ray may flip; allow one vertex in 100
    differ = [i for i in range(every.size)
              if got_tied[i] != ref_tied[i] or not np.isclose(d[i], ref_d[i], rtol=1e-5)]
    assert len(differ) <= every.size // 100, differ
    same = np.setdiff1d(np.arange(every.size), differ)
    np.testing.assert_allclose(d[same], ref_d[same], rtol=1e-5)
    # not trivial: the nearest bone by distance alone is hidden for many vertices
    owner = np.repeat(np.arange(skeleton.joint_count), np.diff(offsets))
    nearest_any = [owner[np.argmin([np.linalg.norm(closest_on_segment(p, a, b) - p)
                                    for a, b in zip(starts, ends, strict=True)])]
                   for p in mesh.points[every]]
    hidden = [nearest_any[i] not in ref_tied[i] for i in range(every.size)]
    assert sum(hidden) > 10, sum(hidden)


def test_inner_thighs_do_not_follow_the_other_leg(device):
    """The figure's legs are 2 cm apart (radius 10 cm). On the left leg's inner thigh (the side
    facing the other leg, 15 to 45 cm below the hip): the total weight of the right leg's
    joints, and how far the inner thigh moves when the right leg swings 60° forward.
    Heat: at most 3 % everywhere and 1 cm; distance: at least 15 % everywhere and 5 cm."""
    mesh, skeleton, (left, _) = two_legged_figure()
    p = mesh.points
    cx = 0.11
    inner = left & (p[:, 0] < cx - 0.07) & (p[:, 1] < -0.15) & (p[:, 1] > -0.45)
    assert inner.sum() >= 20
    right_leg = [skeleton.index(n) for n in ("thigh_r", "knee_r", "ankle_r")]
    heat = quiet_heat(mesh, skeleton, device=device).dense(skeleton.joint_count)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", WeightsWarning)
        dist = compute_skin_weights(mesh, skeleton, device=device).dense(skeleton.joint_count)
    assert heat[inner][:, right_leg].sum(axis=1).max() < 0.03
    assert dist[inner][:, right_leg].sum(axis=1).min() > 0.15
    # LBS of the swing: the right leg's joints turn 60° about x through the right hip joint
    pivot = skeleton.bind_positions[skeleton.index("thigh_r")]
    angle = np.pi / 3
    rot = np.array([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)],
                    [0, np.sin(angle), np.cos(angle)]])
    moved = (p - pivot) @ rot.T + pivot - p  # (V, 3) displacement under the right leg's joints

    def motion(weights):
        share = weights[:, right_leg].sum(axis=1)
        return np.linalg.norm(share[:, None] * moved, axis=1)[inner].max()

    assert motion(heat) < 0.01
    assert motion(dist) > 0.05


def test_method_heat_through_compute_skin_weights_and_errors(device):
    mesh = cylinder_mesh(length=1.0, radius=0.1, sides=8, rings=5)
    skeleton = chain([[0.1, 0, 0], [0.5, 0, 0], [0.9, 0, 0]])
    report = HeatReport()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", WeightsWarning)
        a = compute_skin_weights(mesh, skeleton, method="heat", device=device, report=report)
    b = quiet_heat(mesh, skeleton, device=device)
    np.testing.assert_array_equal(a.joint_weights, b.joint_weights)
    assert report.solved_joints >= 2 and report.seconds["total"] > 0
    with pytest.raises(SkeletonError, match="unknown weight method 'bones'"):
        compute_skin_weights(mesh, skeleton, method="bones")
    with pytest.raises(SkeletonError, match="apply only to method='heat'"):
        compute_skin_weights(mesh, skeleton, heat_c=2.0)
    with pytest.raises(SkeletonError, match="heat_c must be"):
        compute_heat_weights(mesh, skeleton, heat_c=0.0)
    with pytest.raises(SkeletonError, match="unknown heat solver"):
        compute_heat_weights(mesh, skeleton, solver="lapack")


def test_solvers_agree(device):
    mesh = cylinder_mesh(length=1.0, radius=0.1, sides=10, rings=9)
    skeleton = chain([[0.1, 0, 0], [0.5, 0, 0], [0.9, 0, 0]])
    a = quiet_heat(mesh, skeleton, solver="splu", prune=0.0, device=device).dense(3)
    b = quiet_heat(mesh, skeleton, solver="cholespy", prune=0.0, device=device).dense(3)
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_seams_pieces_boundaries_and_unlit_pieces_never_nan(device):
    """A cylinder cut along a seam (duplicated vertices), a far tetrahedron, a lone vertex."""
    cyl = cylinder_mesh(length=1.0, radius=0.1, sides=12, rings=9)
    # duplicate ring seam: vertices of angle 0 get a copy used by the faces on one side
    pts = cyl.points.copy()
    faces = cyl.faces.copy()
    seam = np.arange(0, 9 * 12, 12)
    copies = np.arange(len(pts), len(pts) + seam.size)
    pts = np.vstack([pts, pts[seam]])
    side = [(f[0] % 12 == 11 or f[1] % 12 == 11 or f[2] % 12 == 11) for f in faces[: 2 * 8 * 12]]
    for fi in np.flatnonzero(side):
        for k in range(3):
            hit = np.flatnonzero(seam == faces[fi, k])
            if hit.size:
                faces[fi, k] = copies[hit[0]]
    # a closed tetrahedron far away, and an isolated vertex
    tet = np.array([[5, 0, 0], [5.2, 0, 0], [5, 0.2, 0], [5, 0, 0.2]])
    base = len(pts)
    pts = np.vstack([pts, tet, [[9.0, 9.0, 9.0]]])
    faces = np.vstack([faces, base + np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])])
    mesh = Mesh(pts, faces.astype(np.int32))
    skeleton = chain([[0.1, 0, 0], [0.5, 0, 0], [0.9, 0, 0]])
    report = HeatReport()
    with pytest.warns(WeightsWarning, match="welded 9 coincident vertices") as caught:
        w = compute_heat_weights(mesh, skeleton, device=device, report=report)
    messages = " ".join(str(c.message) for c in caught)
    assert "2 separate pieces" in messages
    assert np.isfinite(w.joint_weights).all()
    np.testing.assert_allclose(w.joint_weights.sum(axis=1), 1.0, atol=1e-6)
    # welded copies carry exactly their originals' weights
    np.testing.assert_array_equal(w.joint_weights[copies], w.joint_weights[seam])
    np.testing.assert_array_equal(w.joint_indices[copies], w.joint_indices[seam])
    assert report.fallback_vertices >= 1  # the isolated vertex
    assert report.welded_vertices == mesh.vertex_count - seam.size


def test_piece_that_sees_no_bone_falls_back_to_distance_weights(device):
    """A small closed box inside a closed shell, the bone outside the shell (inside an outer
    box): the shell hides the bone from the small box, which gets distance weights."""
    def box(lo, hi, flip=False):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                            for z in (lo[2], hi[2])])
        quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4),
                 (1, 5, 7, 3)]
        tris = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
        return corners, np.array(tris)[:, ::-1] if flip else np.array(tris)

    inner_p, inner_f = box([-0.1] * 3, [0.1] * 3)
    shell_p, shell_f = box([-0.3] * 3, [0.3] * 3)
    outer_p, outer_f = box([-3.0, -0.3, -0.3], [3.0, 0.3, 0.3])
    # the bone lies between the shell and the outer box, at x in [1, 2]
    pts = np.vstack([inner_p, shell_p, outer_p])
    faces = np.vstack([inner_f, shell_f + 8, outer_f + 16]).astype(np.int32)
    mesh = Mesh(pts, faces)
    skeleton = chain([[1.0, 0, 0], [2.0, 0, 0]])
    report = HeatReport()
    with pytest.warns(WeightsWarning, match="use distance weights"):
        w = compute_heat_weights(mesh, skeleton, device=device, report=report)
    assert report.fallback_vertices == 8 and report.unseen_vertices >= 8
    assert np.isfinite(w.joint_weights).all()
    np.testing.assert_allclose(w.joint_weights.sum(axis=1), 1.0, atol=1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", WeightsWarning)
        dist = compute_skin_weights(mesh, skeleton, method="distance", device=device)
    # the same kernel on the same inputs (the fallback's epsilon is the whole mesh's): same bits
    np.testing.assert_array_equal(w.joint_indices[:8], dist.joint_indices[:8])
    np.testing.assert_array_equal(w.joint_weights[:8], dist.joint_weights[:8])


def test_weld_points_keeps_order_and_merges_within_tolerance():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 1e-9, 0], [2, 0, 0]], dtype=float)
    rep, inv = weld_points(pts, 1e-6)
    assert rep.tolist() == [0, 1, 4]
    assert inv.tolist() == [0, 1, 0, 1, 2]
    rep0, inv0 = weld_points(pts, 0.0)
    assert rep0.tolist() == [0, 1, 3, 4] and inv0.tolist() == [0, 1, 0, 2, 3]


@pytest.mark.parametrize("tolerance", [0.0, 0.01])
def test_weld_points_equals_a_unique_rows_reference(rng, tolerance):
    pts = np.round(rng.random((5000, 3)) * 8) / 8  # many exact and near duplicates
    pts[::7] += 1e-4
    rep, inv = weld_points(pts, tolerance)
    # reference: unique quantized rows, numbered by their first occurrence
    keys = pts if tolerance <= 0 else np.round(pts / tolerance)
    first_of = {}
    want_inv = np.array([first_of.setdefault(tuple(row), len(first_of)) for row in keys])
    want_rep = np.array([int(np.flatnonzero(want_inv == g)[0]) for g in range(len(first_of))])
    np.testing.assert_array_equal(inv, want_inv)
    np.testing.assert_array_equal(rep, want_rep)
    np.testing.assert_array_equal(weld_points(pts[:0], tolerance)[0], np.zeros(0))


def test_meshes_of_one_character_are_solved_as_one_welded_surface(device):
    """A cylinder cut into two meshes at a ring (the ring duplicated): the shared solve equals
    the solve of the whole cylinder; each half alone differs (its cut is a boundary)."""
    from warpskin.heat import compute_shared_heat_weights

    rings, sides = 13, 12
    whole = cylinder_mesh(length=1.0, radius=0.1, sides=sides, rings=rings)
    skeleton = chain([[0.1, 0, 0], [0.5, 0, 0], [0.9, 0, 0]])
    cut = 6  # ring shared by both halves
    side_faces = whole.faces[: 2 * (rings - 1) * sides]
    caps = whole.faces[2 * (rings - 1) * sides:]
    first_ring = side_faces.max(axis=1) < (cut + 1) * sides
    halves = []
    for keep, cap_centre in ((first_ring, rings * sides), (~first_ring, rings * sides + 1)):
        faces = np.vstack([side_faces[keep], caps[(caps == cap_centre).any(axis=1)]])
        used = np.unique(faces)
        remap = np.full(whole.vertex_count, -1)
        remap[used] = np.arange(used.size)
        halves.append((Mesh(whole.points[used], remap[faces].astype(np.int32)), used))
    shared = compute_shared_heat_weights([m for m, _ in halves], skeleton, device=device,
                                         warn=False)
    reference = quiet_heat(whole, skeleton, device=device).dense(3)
    for (_, used), weights in zip(halves, shared, strict=True):
        np.testing.assert_allclose(weights.dense(3), reference[used], atol=1e-5)
    alone = quiet_heat(halves[0][0], skeleton, device=device).dense(3)
    assert np.abs(alone - reference[halves[0][1]]).max() > 1e-3


def test_character_scene_and_bake_with_heat_weights(tmp_path, capsys):
    from conftest import shared_file

    from warpskin.character import WEIGHT_SOURCES
    from warpskin.cli import main
    from warpskin.importers import load_character

    path = shared_file("rigged", "simple_skin.gltf")
    assert "heat" in WEIGHT_SOURCES
    character = load_character(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = character.scene(weights="heat", frames=2)
        model = scene.finalize("cpu")
    weights = model.objects[0].skinning.weights
    assert np.isfinite(weights.joint_weights).all()
    np.testing.assert_allclose(weights.joint_weights.sum(axis=1), 1.0, atol=1e-6)
    out = tmp_path / "skin.usda"
    code = main(["bake", str(path), "--weights", "heat", "-o", str(out), "--frames", "2",
                 "--no-progress"])
    assert code == 0 and out.exists()
    with pytest.raises(SystemExit) as refused:  # argparse: choices from WEIGHT_SOURCES
        main(["bake", str(path), "--weights", "bones", "-o", str(out)])
    assert refused.value.code == 2
    assert "invalid choice: 'bones'" in capsys.readouterr().err


def test_non_manifold_book_is_solved_and_warned_about(device):
    """Three pages (4 × 3 vertex grids) sharing their spine edges: non-manifold edges."""
    spine = np.array([[0.0, 0.0, z] for z in np.linspace(0, 1, 4)])
    points, faces = [spine], []
    for page in range(3):
        angle = 2 * np.pi * page / 3
        direction = np.array([np.cos(angle), np.sin(angle), 0.0])
        base = sum(len(p) for p in points)
        points.append(np.vstack([spine + direction * r for r in (0.3, 0.6)]))
        rows = [np.arange(4)] + [base + 4 * r + np.arange(4) for r in range(2)]
        for a, b in zip(rows, rows[1:], strict=False):
            for k in range(3):
                faces += [(a[k], b[k], b[k + 1]), (a[k], b[k + 1], a[k + 1])]
    mesh = Mesh(np.vstack(points), np.asarray(faces, dtype=np.int32))
    assert mesh.topology.nonmanifold_edges.shape[0] == 3
    skeleton = chain([[0.45, 0.05, 0.1], [0.45, 0.05, 0.9], [-0.3, 0.4, 0.5]])
    with pytest.warns(WeightsWarning, match="3 non-manifold edges"):
        w = compute_heat_weights(mesh, skeleton, device=device)
    assert np.isfinite(w.joint_weights).all()
    np.testing.assert_allclose(w.joint_weights.sum(axis=1), 1.0, atol=1e-6)
    assert (w.joint_weights >= 0).all() and (w.joint_weights <= 1).all()


@pytest.mark.parametrize("influences", [2.5, True, "4", 0, 9])
def test_heat_refuses_influence_counts_as_the_distance_weights_do(influences):
    """``influences=2.5`` is not silently truncated to 2: both entry points refuse it alike."""
    mesh = cylinder_mesh(rings=4, sides=6)
    skeleton = Skeleton.from_positions(["a", "b"], [None, "a"], [[0, 0, 0], [0.5, 0, 0]])
    with pytest.raises(SkeletonError) as distance:
        compute_skin_weights(mesh, skeleton, influences=influences)
    with pytest.raises(SkeletonError) as heat:
        compute_heat_weights(mesh, skeleton, influences=influences)
    assert str(heat.value) == str(distance.value)
    assert "influences must be" in str(heat.value)
