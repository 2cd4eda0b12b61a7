"""Influence spheres (rigid, matrix blend, rotation blend) and nested hierarchies."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from conftest import PROJECT_DATA
from scipy.spatial.transform import Rotation

from warpskin.deform.influence import InfluenceHierarchy, InfluenceSphere
from warpskin.deform.rigid import DeformerError
from warpskin.mesh import Mesh
from warpskin.params import Keyframes
from warpskin.timeline import Timeline

TOL = 2e-6


# -- references ------------------------------------------------------------------------------


def rot(axis, angle):
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    return Rotation.from_rotvec(u * angle).as_matrix()


def about(axis, angle, pivot):
    """(4, 4) x ↦ R(x − pivot) + pivot."""
    m = np.eye(4)
    m[:3, :3] = rot(axis, angle)
    m[:3, 3] = pivot - m[:3, :3] @ pivot
    return m


def falloff(points, center, radius, beta):
    d = np.linalg.norm(points - center, axis=1)
    return np.where(d <= radius, 1.0 - (np.minimum(d, radius) / radius) ** beta, 0.0)


def level_matrices(points, center, radius, angle, axis, pivot, mode, beta=2.0):
    """(N, 4, 4) per-point matrix of one level, written from the lab's formulas."""
    d = np.linalg.norm(points - center, axis=1)
    out = np.tile(np.eye(4), (len(points), 1, 1))
    m = about(axis, angle, pivot)
    f = falloff(points, center, radius, beta)
    for k in range(len(points)):
        if mode == "rigid":
            if d[k] <= radius:
                out[k] = m
        elif mode == "matrix":
            out[k] = f[k] * m + (1 - f[k]) * np.eye(4)
        else:
            out[k] = about(axis, f[k] * angle, pivot)
    return out


def apply_matrices(mats, points):
    return np.einsum("kij,kj->ki", mats[:, :3, :3], points) + mats[:, :3, 3]


def signed_volume(points, faces):
    a, b, c = (points[faces[:, k]].astype(np.float64) for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


@pytest.fixture(scope="module")
def pig():
    return Mesh.load(PROJECT_DATA / "pig.off")


@pytest.fixture(scope="module")
def ball():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    return Mesh(np.asarray(sphere.vertices), np.asarray(sphere.faces))


HEAD = dict(center=np.array([0.0, 0.05, -0.42]), radius=0.3, angle=0.9, axis=(1.0, 0.2, 0.0),
            pivot=np.array([0.0, 0.05, -0.2]))


def head(**overrides):
    kwargs = {**HEAD, **overrides}
    return InfluenceSphere(kwargs.pop("center"), kwargs.pop("radius"), kwargs.pop("angle"),
                           kwargs.pop("axis"), kwargs.pop("pivot"), **kwargs)


# -- one sphere -------------------------------------------------------------------------------


def test_rigid_sphere_matches_reference(pig, device):
    got = head().deform(pig, device=device)
    mats = level_matrices(pig.points, HEAD["center"], HEAD["radius"], HEAD["angle"],
                          HEAD["axis"], HEAD["pivot"], "rigid")
    np.testing.assert_allclose(got, apply_matrices(mats, pig.points), atol=TOL)


def test_rigid_region_moves_rigidly_and_outside_is_untouched(pig, device):
    got = head().deform(pig, device=device)
    d = np.linalg.norm(pig.points - HEAD["center"], axis=1)
    inside, outside = d <= HEAD["radius"], d > HEAD["radius"]
    assert 50 < inside.sum() < len(d) - 50
    pin, pout = pig.points[inside], got[inside]
    dist = lambda p: np.linalg.norm(p[:, None] - p[None], axis=-1)  # noqa: E731
    np.testing.assert_allclose(dist(pout), dist(pin), atol=1e-5)
    np.testing.assert_array_equal(got[outside], pig.points[outside].astype(np.float32))


@pytest.mark.parametrize("blend", ["matrix", "rotation"])
@pytest.mark.parametrize("beta", [2.0, 0.7, 6.0])
def test_smooth_sphere_matches_reference(pig, device, blend, beta):
    got = head(falloff="smooth", blend=blend, beta=beta).deform(pig, device=device)
    mats = level_matrices(pig.points, HEAD["center"], HEAD["radius"], HEAD["angle"],
                          HEAD["axis"], HEAD["pivot"], blend, beta)
    np.testing.assert_allclose(got, apply_matrices(mats, pig.points), atol=TOL)
    d = np.linalg.norm(pig.points - HEAD["center"], axis=1)
    out = d > HEAD["radius"]
    np.testing.assert_array_equal(got[out], pig.points[out].astype(np.float32))


@pytest.mark.parametrize("blend", ["matrix", "rotation"])
def test_smooth_falloff_is_continuous_across_the_boundary(device, blend):
    center, radius = np.zeros(3), 0.5
    direction = np.array([0.3, 0.8, -0.52]) / np.linalg.norm([0.3, 0.8, -0.52])
    gaps = np.array([1e-1, 1e-2, 1e-3, 1e-4])
    d = np.concatenate([radius * (1 - gaps), [radius], radius * (1 + gaps)])
    points = d[:, None] * direction
    mesh = Mesh(points, np.array([[0, 1, 2]]))
    common = dict(angle=2.0, axis=(0.0, 0.0, 1.0), pivot=np.array([0.2, 0.0, 0.0]))
    smooth = InfluenceSphere(center, radius, falloff="smooth", blend=blend, **common)
    rest = points.astype(np.float32)
    moved = np.linalg.norm(smooth.deform(mesh, device=device) - rest, axis=1)
    inner = moved[:4]
    assert np.all(np.diff(inner) < 0)  # displacement shrinks towards the sphere ...
    assert inner[-1] < 2e-4  # ... to (nearly) zero, like its gap
    assert moved[4] < 1e-6  # on the sphere (up to float32 rounding of |x − c|)
    np.testing.assert_array_equal(moved[5:], 0.0)  # outside: not moved at all
    # the rigid mode jumps at the boundary: what the smooth falloff removes
    rigid = InfluenceSphere(center, radius, falloff="rigid", **common)
    jump = np.linalg.norm(rigid.deform(mesh, device=device) - rest, axis=1)
    assert jump[3] > 0.3 and jump[5] == 0.0


def jacobians(deformer, points, device, h=1e-3):
    """(N, 3, 3) central finite-difference Jacobians of the device deformation at points."""
    offsets = np.concatenate([h * np.eye(3), -h * np.eye(3)])
    probes = (points[:, None, :] + offsets[None]).reshape(-1, 3)
    mesh = Mesh(probes, np.array([[0, 1, 2]]))
    y = deformer.deform(mesh, device=device).astype(np.float64).reshape(len(points), 6, 3)
    return np.transpose((y[:, :3] - y[:, 3:]) / (2 * h), (0, 2, 1))


def test_rotation_blend_about_the_centre_keeps_det_one(device, rng):
    center, radius = np.array([0.1, -0.2, 0.3]), 1.0
    dirs = rng.normal(size=(200, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    points = center + dirs * rng.uniform(0.1, 0.95, size=(200, 1))
    kwargs = dict(angle=2.5, axis=(0.3, 1.0, 0.2), falloff="smooth")
    rotation = InfluenceSphere(center, radius, blend="rotation", **kwargs)
    det_rotation = np.linalg.det(jacobians(rotation, points, device))
    np.testing.assert_allclose(det_rotation, 1.0, atol=2e-3)
    matrix = InfluenceSphere(center, radius, blend="matrix", **kwargs)
    det_matrix = np.linalg.det(jacobians(matrix, points, device))
    assert det_matrix.min() < 0.6  # the lab's linear blend loses volume


def test_rotation_blend_with_an_offset_pivot_has_the_analytic_jacobian(device, rng):
    """det J = 1 + θ ∇f · (u × (c − x0)) for y = R(f θ)(x − x0) + x0 (J = R (I + θ K r ∇fᵀ))."""
    center, radius, beta, theta = np.zeros(3), 1.0, 2.0, 1.3
    u, pivot = np.array([0.0, 0.0, 1.0]), np.array([0.4, 0.0, 0.0])
    points = rng.uniform(-0.5, 0.5, size=(100, 3))
    sphere = InfluenceSphere(center, radius, theta, u, pivot, falloff="smooth", beta=beta,
                             blend="rotation")
    det = np.linalg.det(jacobians(sphere, points, device))
    d = np.linalg.norm(points - center, axis=1)
    grad_f = -beta * d[:, None] ** (beta - 2) / radius**beta * (points - center)
    expected = 1.0 + theta * grad_f @ np.cross(u, center - pivot)
    np.testing.assert_allclose(det, expected, atol=2e-3)
    assert np.ptp(expected) > 0.5  # far from volume-preserving point by point


def test_per_vertex_matrices_of_the_blends(rng):
    """Rotation blend: rotations. Matrix blend: det = 1 − 2f(1 − f)(1 − cos θ), analytic."""
    theta = 2.2
    points = rng.uniform(-1, 1, size=(300, 3)) * 0.6
    for blend in ("rotation", "matrix"):
        sphere = InfluenceSphere((0, 0, 0), 1.0, theta, (0, 1, 0), falloff="smooth", blend=blend)
        level = sphere.level(0.0)
        mats = level.blended_matrices(points)[:, :3, :3]
        f = falloff(points, np.zeros(3), 1.0, 2.0)
        gram = np.einsum("kji,kjl->kil", mats, mats) - np.eye(3)
        if blend == "rotation":
            np.testing.assert_allclose(np.linalg.det(mats), 1.0, atol=1e-12)
            np.testing.assert_allclose(gram, 0.0, atol=1e-12)
        else:
            shrink = 2 * f * (1 - f) * (1 - np.cos(theta))
            np.testing.assert_allclose(np.linalg.det(mats), 1 - shrink, atol=1e-12)
            np.testing.assert_allclose(np.linalg.norm(gram, axis=(1, 2)), np.sqrt(2) * shrink,
                                       atol=1e-12)


def test_volume_of_a_ball_rotation_blend_keeps_it_matrix_blend_loses_it(ball, device):
    rest = signed_volume(ball.points, ball.faces)
    kwargs = dict(angle=np.pi, axis=(0, 0, 1), falloff="smooth", beta=2.0)
    spin = InfluenceSphere((0, 0, 0), 1.2, blend="rotation", **kwargs).deform(ball, device=device)
    lerp = InfluenceSphere((0, 0, 0), 1.2, blend="matrix", **kwargs).deform(ball, device=device)
    assert abs(signed_volume(spin, ball.faces) / rest - 1) < 1e-3
    assert signed_volume(lerp, ball.faces) / rest < 0.8


def test_time_varying_sphere_parameters_and_helper(pig, device):
    center = Keyframes([0.0, 1.0], [[0.0, 0.0, -0.5], [0.0, 0.1, -0.3]])
    sphere = InfluenceSphere(center, lambda t: 0.2 + 0.1 * t, Keyframes([0, 1], [0.0, 1.0]),
                             (1, 0, 0), falloff="smooth", blend="rotation", beta=3.0)
    t = 0.25
    got = sphere.deform(pig, t, device=device)
    c = np.array([0.0, 0.025, -0.45])
    mats = level_matrices(pig.points, c, 0.225, 0.25, (1, 0, 0), c, "rotation", 3.0)
    np.testing.assert_allclose(got, apply_matrices(mats, pig.points), atol=TOL)
    (helper,) = sphere.helpers(Timeline(5).at_t(t))
    np.testing.assert_allclose(helper.center, c, atol=1e-12)
    assert helper.radius == pytest.approx(0.225) and helper.name == "sphere"


# -- hierarchy --------------------------------------------------------------------------------

C1, C2 = np.array([0.0, 0.05, -0.2]), np.array([0.0, 0.19, -0.44])
S1 = dict(center=np.array([0.0, 0.05, -0.42]), radius=0.3)
S2 = dict(center=np.array([0.0, 0.19, -0.47]), radius=0.09)


def nested(mode, beta=2.0, a1=0.7, a2=-1.1):
    kw = dict(falloff="rigid") if mode == "rigid" else dict(falloff="smooth", blend=mode, beta=beta)
    parent = InfluenceSphere(S1["center"], S1["radius"], a1, (1, 0, 0), C1, name="head", **kw)
    child = InfluenceSphere(S2["center"], S2["radius"], a2, (0, 1, 0.3), C2, name="snout", **kw)
    return InfluenceHierarchy([parent, child])


def test_nested_rigid_equals_the_explicit_formula(pig, device):
    got = nested("rigid").deform(pig, device=device)
    x = pig.points
    r1, r2 = rot((1, 0, 0), 0.7), rot((0, 1, 0.3), -1.1)
    in1 = np.linalg.norm(x - S1["center"], axis=1) <= S1["radius"]
    in2 = np.linalg.norm(x - S2["center"], axis=1) <= S2["radius"]
    both, only1, neither = in1 & in2, in1 & ~in2, ~in1 & ~in2
    assert both.sum() >= 5 and only1.sum() > 50 and neither.sum() > 50
    y_both = (r2 @ (x[both] - C2).T).T + C2 - C1
    np.testing.assert_allclose(got[both], y_both @ r1.T + C1, atol=TOL)
    np.testing.assert_allclose(got[only1], (x[only1] - C1) @ r1.T + C1, atol=TOL)
    np.testing.assert_array_equal(got[neither], x[neither].astype(np.float32))


@pytest.mark.parametrize("mode", ["matrix", "rotation"])
def test_nested_smooth_each_level_blends_its_own_matrix(pig, device, mode):
    got = nested(mode, beta=1.5).deform(pig, device=device)
    x = pig.points
    b1 = level_matrices(x, S1["center"], S1["radius"], 0.7, (1, 0, 0), C1, mode, 1.5)
    b2 = level_matrices(x, S2["center"], S2["radius"], -1.1, (0, 1, 0.3), C2, mode, 1.5)
    np.testing.assert_allclose(got, apply_matrices(b1 @ b2, x), atol=TOL)


def test_three_levels_compose_in_order(pig, device):
    spheres = [InfluenceSphere(np.zeros(3), 2.0, 0.4, (0, 1, 0), (0.1, 0, 0)),
               InfluenceSphere(S1["center"], S1["radius"], 0.7, (1, 0, 0), C1),
               InfluenceSphere(S2["center"], S2["radius"], -1.1, (0, 1, 0.3), C2)]
    got = InfluenceHierarchy(spheres).deform(pig, device=device)
    x = pig.points
    mats = [level_matrices(x, s.center, s.radius, s.angle, s.axis, s.pivot, "rigid")
            for s in spheres]
    np.testing.assert_allclose(got, apply_matrices(mats[0] @ mats[1] @ mats[2], x), atol=TOL)


@pytest.mark.parametrize("mode", [dict(falloff="rigid"), dict(falloff="smooth", blend="matrix"),
                                  dict(falloff="smooth", blend="rotation", beta=3.0)])
def test_single_level_hierarchy_equals_the_sphere_exactly(pig, device, mode):
    sphere = head(**mode)
    np.testing.assert_array_equal(
        InfluenceHierarchy([sphere]).deform(pig, 0.5, device=device),
        sphere.deform(pig, 0.5, device=device),
    )


def test_child_helper_moves_with_the_parent():
    hierarchy = nested("rigid")
    head_helper, snout_helper = hierarchy.helpers(Timeline(2).at(0))
    np.testing.assert_allclose(head_helper.center, S1["center"])
    expected = rot((1, 0, 0), 0.7) @ (S2["center"] - C1) + C1
    np.testing.assert_allclose(snout_helper.center, expected, atol=1e-12)
    assert (head_helper.name, snout_helper.name) == ("head", "snout")
    assert snout_helper.radius == S2["radius"]


def test_repeated_sphere_names_give_distinct_helper_names():
    spheres = [InfluenceSphere((0, 0, 0), 1.0, 0.1), InfluenceSphere((0, 0, 0), 0.5, 0.1)]
    names = [h.name for h in InfluenceHierarchy(spheres).helpers(Timeline(2).at(0))]
    assert names == ["sphere_0", "sphere_1"]


def test_siblings_under_one_parent(pig, device):
    ears = [InfluenceSphere((0.25, 0.0, -0.4), 0.07, 0.8, (0, 0, 1), name="ear_l"),
            InfluenceSphere((-0.25, 0.0, -0.4), 0.07, -0.8, (0, 0, 1), name="ear_r")]
    root = head()
    got = InfluenceHierarchy([root, *ears], parents=[-1, 0, 0]).deform(pig, device=device)
    x = pig.points
    b = [level_matrices(x, s.center, s.radius, s.angle, s.axis, s.center if s.pivot is None
                        else s.pivot, "rigid") for s in [root, *ears]]
    np.testing.assert_allclose(got, apply_matrices(b[0] @ b[1] @ b[2], x), atol=TOL)


def tree_levels():
    """Four overlapping levels on the pig: head (0) → snout (1) → tip (3), and a cheek root (2).

    The cheek (2) overlaps the snout and its tip but is not their ancestor.
    """
    return [
        InfluenceSphere(S1["center"], S1["radius"], 0.7, (1, 0, 0), C1, name="head"),
        InfluenceSphere(S2["center"], 0.16, -1.1, (0, 1, 0.3), C2, name="snout"),
        InfluenceSphere((0.08, 0.12, -0.45), 0.15, 0.9, (0, 0, 1), (0.08, 0.0, -0.4),
                        falloff="smooth", blend="rotation", name="cheek"),
        InfluenceSphere((0.0, 0.17, -0.5), 0.08, 0.6, (1, 0, 0), (0.0, 0.17, -0.45),
                        falloff="smooth", blend="matrix", beta=1.5, name="tip"),
    ]


def tree_matrices(x, spheres):
    modes = {0: "rigid", 1: "matrix", 2: "rotation"}
    return [level_matrices(x, s.center, s.radius, s.angle, s.axis, s.pivot, modes[s.mode],
                           s.beta) for s in spheres]


def test_a_level_is_carried_only_by_its_ancestors(pig, device):
    spheres = tree_levels()
    hierarchy = InfluenceHierarchy(spheres, parents=[-1, 0, -1, 1])
    assert hierarchy.order == [3, 1, 0, 2]
    got = hierarchy.deform(pig, device=device)
    x = pig.points
    b = tree_matrices(x, spheres)
    # chain head → snout → tip, then the separate cheek root carries the result (list order)
    expected = apply_matrices(b[2] @ (b[0] @ b[1] @ b[3]), x)
    np.testing.assert_allclose(got, expected, atol=TOL)
    # list-order composition would let the cheek carry the tip: really different here
    interleaved = apply_matrices(b[0] @ b[1] @ b[2] @ b[3], x)
    assert np.abs(interleaved - expected).max() > 1e-2


def test_overlapping_sibling_subtrees_apply_in_list_order(pig, device):
    head_, snout, cheek, tip = tree_levels()
    spheres = [head_, snout, cheek, tip]  # snout (with its tip) and cheek are both under the head
    hierarchy = InfluenceHierarchy(spheres, parents=[-1, 0, 0, 1])
    assert hierarchy.order == [3, 1, 2, 0]
    got = hierarchy.deform(pig, device=device)
    x = pig.points
    b = tree_matrices(x, spheres)
    expected = apply_matrices(b[0] @ b[2] @ b[1] @ b[3], x)  # y = B_head B_cheek (B_snout B_tip) x
    np.testing.assert_allclose(got, expected, atol=TOL)
    both = (np.linalg.norm(x - snout.center, axis=1) <= snout.radius) & (
        np.linalg.norm(x - cheek.center, axis=1) < cheek.radius)
    assert both.sum() >= 5  # the siblings really overlap
    other_order = apply_matrices(b[0] @ b[1] @ b[3] @ b[2], x)
    assert np.abs(other_order - expected).max() > 1e-2


def test_post_order_of_trees():
    def order(parents):
        spheres = [InfluenceSphere((0, 0, 0), 1.0, 0.1) for _ in parents]
        return InfluenceHierarchy(spheres, parents=parents).order

    assert order([-1]) == [0]
    assert order([-1, 0, 1, 2]) == [3, 2, 1, 0]  # a chain: deepest first, as B_0 B_1 B_2 B_3
    assert order([-1, 0, 0]) == [1, 2, 0]
    assert order([-1, 0, 1, 0, 3, -1]) == [2, 1, 4, 3, 0, 5]


# -- bad input --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "build, message",
    [
        (lambda: InfluenceSphere((0, 0, 0), -0.1, 1.0), "radius must be > 0"),
        (lambda: InfluenceSphere((0, 0, 0), 0.0, 1.0), "radius must be > 0"),
        (lambda: InfluenceSphere((0, 0, 0), 1.0, 1.0, (0, 0, 0)), "axis must not be the zero"),
        (lambda: InfluenceSphere((0, 0, 0), 1.0, 1.0, falloff="smooth", beta=0.0), "beta must"),
        (lambda: InfluenceSphere((0, 0, 0), 1.0, 1.0, falloff="smooth", beta=-2), "beta must"),
        (lambda: InfluenceSphere((0, 0, 0), 1.0, 1.0, falloff="soft"), "falloff must be one of"),
        (lambda: InfluenceSphere((0, 0, 0), 1.0, 1.0, blend="quat"), "blend must be one of"),
        (lambda: InfluenceSphere((0, 0), 1.0, 1.0), "center must be 3 finite numbers"),
        (lambda: InfluenceSphere((0, 0, 0), Keyframes([0, 1], [1.0, -1.0]), 1.0),
         "radius must be > 0 at t=1"),
        (lambda: InfluenceHierarchy([]), "at least one"),
        (lambda: InfluenceHierarchy([head(), head()], parents=[-1, 1]), "parent 1"),
        (lambda: InfluenceHierarchy([head()], parents=[-1, 0]), "parent indices"),
        (lambda: InfluenceHierarchy([head(), "snout"]), "not an InfluenceSphere"),
    ],
)
def test_bad_parameters_raise_clear_errors(build, message):
    with pytest.raises(DeformerError, match=message):
        build()
