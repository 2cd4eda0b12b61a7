"""Laplacian smoothing against numpy float64 references, trimesh, and the eigenvalue prediction."""

import warnings

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse
import trimesh
import trimesh.smoothing
import warp as wp
from surface_reference import adjacency, cotan_weights, reference_implicit, reference_step

from warpskin.errors import StabilityWarning
from warpskin.measures import enclosed_volume
from warpskin.mesh import Mesh
from warpskin.smoothing import (
    TAUBIN_GAIN_TOLERANCE,
    LaplacianSmoother,
    SmoothingError,
    check_lambda,
    smooth_mesh,
    smooth_points,
    taubin_max_gain,
    taubin_mu,
)


@pytest.fixture
def noisy(rng):
    sphere = trimesh.creation.icosphere(2, radius=1.0)
    points = sphere.vertices + 0.03 * rng.standard_normal(sphere.vertices.shape)
    return Mesh(points, sphere.faces)


def test_uniform_step_matches_reference(device, noisy):
    got = smooth_points(noisy, method="uniform", lam=0.7, iterations=1, device=device)
    expected = reference_step(noisy.points, adjacency(noisy), 0.7)
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_cotan_step_matches_reference(device, noisy):
    got = smooth_points(noisy, method="cotan", lam=0.6, iterations=1, device=device)
    expected = reference_step(noisy.points, cotan_weights(noisy.points, noisy.faces), 0.6)
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_cotan_weights_are_symmetric_and_clamped(device):
    # an obtuse configuration: a flat quad split along its long diagonal
    mesh = Mesh([[0, 0, 0], [4, 0, 0], [4.2, 1, 0], [0.2, 1, 0], [2, -3, 0]],
                [[0, 1, 2], [0, 2, 3], [0, 4, 1]])
    reference = cotan_weights(mesh.points, mesh.faces, clamp=False)
    assert reference.data.min() < 0  # the test mesh does have a negative weight
    for clamp in (True, False):
        smoother = LaplacianSmoother(mesh, method="cotan", clamp_negative=clamp, device=device)
        smoother._update_weights(mesh.to_device(device).points)
        w = smoother._ring_weights.numpy()
        topo = mesh.topology
        rows = np.repeat(np.arange(mesh.vertex_count), np.diff(topo.ring_offsets))
        expected = np.asarray(reference[rows, topo.ring_vertices]).ravel()
        np.testing.assert_allclose(w, np.maximum(expected, 0) if clamp else expected, atol=1e-5)
        got = scipy.sparse.coo_matrix((w, (rows, topo.ring_vertices))).toarray()
        np.testing.assert_array_equal(got, got.T)


def test_taubin_matches_reference(device, noisy):
    got = smooth_points(noisy, method="taubin", lam=0.5, mu=-0.53, iterations=3, device=device)
    w = adjacency(noisy)
    expected = noisy.points
    for _ in range(3):
        expected = reference_step(reference_step(expected, w, 0.5), w, -0.53)
    np.testing.assert_allclose(got, expected, atol=1e-5)


@pytest.mark.parametrize("weights", ["uniform", "cotan"])
def test_implicit_matches_sparse_solve(device, noisy, weights):
    smoother = LaplacianSmoother(noisy, method="implicit", weights=weights, tolerance=1e-7,
                                 device=device)
    points_in = wp.array(noisy.points.astype(np.float32), dtype=wp.vec3, device=device)
    points_out = wp.empty_like(points_in)
    smoother.smooth(points_in, points_out, lam=2.0)
    w = adjacency(noisy) if weights == "uniform" else cotan_weights(noisy.points, noisy.faces)
    np.testing.assert_allclose(points_out.numpy(), reference_implicit(noisy.points, w, 2.0),
                               atol=2e-5)
    iterations, residual, atol = smoother.last_solve
    assert 0 < iterations < 500 and residual <= atol


def test_uniform_matches_trimesh_filter_laplacian(device, noisy):
    # trimesh's lamb is our λ: vertices += lamb * (mean(neighbours) − vertices)
    tm = trimesh.Trimesh(noisy.points.copy(), noisy.faces.copy(), process=False)
    trimesh.smoothing.filter_laplacian(tm, lamb=0.4, iterations=8, volume_constraint=False,
                                       implicit_time_integration=False)
    got = smooth_points(noisy, method="uniform", lam=0.4, iterations=8, device=device)
    np.testing.assert_allclose(got, tm.vertices, atol=1e-5)


def test_implicit_matches_trimesh_implicit(device, noisy):
    tm = trimesh.Trimesh(noisy.points.copy(), noisy.faces.copy(), process=False)
    trimesh.smoothing.filter_laplacian(tm, lamb=3.0, iterations=2, volume_constraint=False,
                                       implicit_time_integration=True)
    got = smooth_points(noisy, method="implicit", lam=3.0, iterations=2, device=device)
    np.testing.assert_allclose(got, tm.vertices, atol=5e-5)


def test_highest_frequency_growth_matches_eigenvalue_prediction(device):
    sphere = trimesh.creation.icosphere(1, radius=1.0)
    mesh = Mesh(sphere.vertices, sphere.faces)
    a = adjacency(mesh).toarray()
    d = np.diag(a.sum(axis=1))
    mu_w, vectors = scipy.linalg.eigh(a, d)  # W = D⁻¹A has eigenvalues mu_w in [−1, 1]
    mode = vectors[:, 0] / np.abs(vectors[:, 0]).max()  # the highest frequency: smallest mu_w
    lam = 1.4
    predicted = 1 - lam * (1 - mu_w[0])
    assert abs(predicted) > 1  # λ beyond the range: this mode must grow
    points = np.outer(mode, [1.0, -0.5, 0.25])
    with pytest.warns(StabilityWarning, match=r"outside \[0, 1\]"):
        got = smooth_points(mesh, points, method="uniform", lam=lam, iterations=5, device=device)
    ratio = np.sum(got * points) / np.sum(points * points)
    assert ratio == pytest.approx(predicted**5, rel=1e-4)
    # in the range the same mode decays by the predicted factor
    got = smooth_points(mesh, points, method="uniform", lam=0.3, iterations=1, device=device)
    ratio = np.sum(got * points) / np.sum(points * points)
    assert ratio == pytest.approx(1 - 0.3 * (1 - mu_w[0]), rel=1e-5)


def test_beyond_range_diverges_and_implicit_is_stable_at_lambda_10(device, noisy):
    with pytest.warns(StabilityWarning):
        wild = smooth_points(noisy, method="uniform", lam=1.8, iterations=30, device=device)
    assert np.abs(wild).max() > 100 * np.abs(noisy.points).max()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        calm = smooth_points(noisy, method="implicit", lam=10.0, iterations=20, device=device)
    assert np.isfinite(calm).all()
    # (D + λ(D − W))⁻¹D is a non-negative matrix with unit row sums: y stays in the hull of x
    lo, hi = noisy.bounds
    assert np.all(calm >= lo - 1e-5) and np.all(calm <= hi + 1e-5)
    spread = np.linalg.norm(calm - calm.mean(axis=0), axis=1).max()
    assert spread < np.linalg.norm(noisy.points - noisy.points.mean(axis=0), axis=1).max()


def test_taubin_keeps_volume_far_better_than_uniform(device, rng):
    sphere = trimesh.creation.icosphere(3, radius=1.0)
    mesh = Mesh(sphere.vertices + 0.01 * rng.standard_normal(sphere.vertices.shape), sphere.faces)
    v0 = enclosed_volume(mesh)
    uniform = smooth_points(mesh, method="uniform", lam=0.5, iterations=50, device=device)
    taubin = smooth_points(mesh, method="taubin", lam=0.5, iterations=50, device=device)
    change_uniform = abs(1 - enclosed_volume(mesh, uniform) / v0)
    change_taubin = abs(1 - enclosed_volume(mesh, taubin) / v0)
    # measured: uniform loses 57 % of the volume, Taubin changes it by 4.7 % (its pass band
    # amplifies the lowest frequencies slightly)
    assert change_uniform > 0.5
    assert change_taubin < 0.06
    assert change_taubin < change_uniform / 10


def test_smoothing_reduces_noise(device, noisy):
    radius = np.linalg.norm(noisy.points, axis=1)
    smoothed = smooth_points(noisy, method="taubin", iterations=10, device=device)
    assert np.linalg.norm(smoothed, axis=1).std() < 0.5 * radius.std()


def test_check_lambda_ranges():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_lambda("uniform", 0.0) and check_lambda("uniform", 1.0)
        assert check_lambda("cotan", 0.5)
        assert check_lambda("taubin", 0.5, -0.53)
        assert check_lambda("implicit", 1e6)
    with pytest.warns(StabilityWarning, match=r"1 − 2λ = -2"):
        assert not check_lambda("uniform", 1.5)
    with pytest.warns(StabilityWarning, match="outside"):
        assert not check_lambda("cotan", -0.2)
    with pytest.warns(StabilityWarning, match="Taubin"):
        assert not check_lambda("taubin", 1.0, -1.0)
    with pytest.warns(StabilityWarning, match="μ < −λ"):
        assert not check_lambda("taubin", 0.5, -0.3)
    with pytest.raises(SmoothingError, match="λ >= 0"):
        check_lambda("implicit", -0.1)
    with pytest.raises(SmoothingError, match="unknown smoothing method"):
        check_lambda("gaussian", 0.5)


def numpy_max_taubin_gain(lam, mu):
    """max |(1 − λk)(1 − μk)| on a fine k grid of [0, 2], float64."""
    k = np.linspace(0.0, 2.0, 200_001)
    gain = np.abs((1 - lam * k) * (1 - mu * k))
    return gain.max(), k[np.argmax(gain)]


@pytest.mark.parametrize("lam, gain", [(0.001, 2.056), (0.1, 1.648)])
def test_taubin_check_catches_small_lambda_with_fixed_mu(lam, gain):
    # μ = −0.53 suits λ = 0.5; with a small λ the pair amplifies the highest frequency k = 2
    assert numpy_max_taubin_gain(lam, -0.53)[0] == pytest.approx(gain, abs=1e-3)
    with pytest.warns(StabilityWarning, match=rf"reaches {gain} at k = 2 .*try μ = -"):
        assert not check_lambda("taubin", lam, -0.53)


def test_taubin_max_gain_matches_a_fine_grid():
    for lam, mu in [(0.5, -0.53), (0.001, -0.53), (0.3, -0.9), (0.63, -0.67), (0.2, -0.21)]:
        gain, peak = taubin_max_gain(lam, mu)
        grid_gain, grid_peak = numpy_max_taubin_gain(lam, mu)
        assert gain == pytest.approx(grid_gain, rel=1e-9)
        assert peak == pytest.approx(grid_peak, abs=1e-4)
    # the usual pair only bumps the pass band: 1.0008 at k = 0.0566, within the tolerance
    gain, peak = taubin_max_gain(0.5, -0.53)
    assert 1.0 < gain < 1.001 < TAUBIN_GAIN_TOLERANCE and peak == pytest.approx(0.0566, abs=1e-4)


def test_taubin_mu_pairs_are_accepted_without_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for lam in np.concatenate([np.geomspace(1e-4, 0.1, 13), np.linspace(0.1, 0.6, 26)]):
            mu = taubin_mu(lam)
            assert 1 / lam + 1 / mu == pytest.approx(0.1)  # the pass band
            assert mu < -lam
            assert check_lambda("taubin", lam, mu), lam
            assert check_lambda("taubin", lam), lam  # mu=None means taubin_mu(λ)
            assert numpy_max_taubin_gain(lam, mu)[0] <= TAUBIN_GAIN_TOLERANCE
    assert taubin_mu(0.5) == pytest.approx(1 / (0.1 - 2.0))
    assert taubin_mu(0.25, pass_band=0.2) == pytest.approx(1 / (0.2 - 4.0))
    with pytest.raises(SmoothingError, match="taubin_mu needs"):
        taubin_mu(10.0)
    with pytest.raises(SmoothingError, match="pass band"):
        taubin_mu(0.5, pass_band=0.0)


def test_taubin_default_mu_follows_lambda(device, noisy):
    got = smooth_points(noisy, method="taubin", lam=0.3, iterations=2, device=device)
    w = adjacency(noisy)
    mu = 1 / (0.1 - 1 / 0.3)
    expected = noisy.points
    for _ in range(2):
        expected = reference_step(reference_step(expected, w, 0.3), w, mu)
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_implicit_warns_when_cg_stops_early(device, noisy):
    smoother = LaplacianSmoother(noisy, method="implicit", tolerance=1e-9, max_cg_iterations=2,
                                 device=device)
    points_in = wp.array(noisy.points.astype(np.float32), dtype=wp.vec3, device=device)
    points_out = wp.empty_like(points_in)
    pattern = r"λ = 5\): conjugate gradient stopped after 2 iteration\(s\) with residual .* > "
    with pytest.warns(StabilityWarning, match=pattern + r".*max_cg_iterations \(now 2\)"):
        smoother.smooth(points_in, points_out, lam=5.0)
    iterations, residual, atol = smoother.last_solve
    assert iterations == 2 and residual > atol
    # with the default cap the same solve converges and says nothing
    converged = LaplacianSmoother(noisy, method="implicit", device=device)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        converged.smooth(points_in, points_out, lam=5.0)


def test_lambda_as_function_of_t_and_zero_iterations(device, noisy):
    a = smooth_points(noisy, lam=lambda t: 0.2 + 0.6 * t, t=0.5, iterations=2, device=device)
    b = smooth_points(noisy, lam=0.5, iterations=2, device=device)
    np.testing.assert_array_equal(a, b)
    same = smooth_points(noisy, iterations=0, device=device)
    np.testing.assert_array_equal(same, noisy.points.astype(np.float32))
    smoothed = smooth_mesh(noisy, iterations=2, device=device)
    np.testing.assert_array_equal(smoothed.faces, noisy.faces)


def test_bad_arguments(noisy):
    with pytest.raises(SmoothingError, match="unknown smoothing method"):
        LaplacianSmoother(noisy, method="bilateral")
    with pytest.raises(SmoothingError, match="weights"):
        LaplacianSmoother(noisy, method="uniform", weights="cotan")
    with pytest.raises(SmoothingError, match="iterations"):
        smooth_points(noisy, iterations=-1)


def test_uniform_kernel_equals_weighted_kernel_with_unit_weights(device, noisy):
    from warpskin.kernels import smoothing as ks

    dm = noisy.to_device(device)
    ones = wp.ones(dm.ring_vertices.shape[0], dtype=wp.float32, device=device)
    weighted = wp.empty_like(dm.points)
    wp.launch(ks.smooth_points_kernel, dim=dm.vertex_count,
              inputs=[0, dm.points, dm.ring_offsets, dm.ring_vertices, ones, 0.35],
              outputs=[weighted], device=device)
    uniform = smooth_points(noisy, method="uniform", lam=0.35, device=device)
    np.testing.assert_array_equal(uniform, weighted.numpy())
    np.testing.assert_allclose(uniform, reference_step(noisy.points, adjacency(noisy), 0.35),
                               atol=1e-5)


@pytest.mark.parametrize("run", [1, 4, 16, 1000])
def test_uniform_kernel_runs_of_vertices_give_the_same_bits(device, noisy, run):
    # one thread per run of vertices, the last run partial (V = 162: no multiple of 4 or 16)
    from warpskin.kernels import smoothing as ks

    dm = noisy.to_device(device)
    assert dm.vertex_count % 4 and dm.vertex_count % 16
    ones = wp.ones(dm.ring_vertices.shape[0], dtype=wp.float32, device=device)
    weighted = wp.empty_like(dm.points)
    wp.launch(ks.smooth_points_kernel, dim=dm.vertex_count,
              inputs=[0, dm.points, dm.ring_offsets, dm.ring_vertices, ones, 0.35],
              outputs=[weighted], device=device)
    uniform = wp.zeros_like(dm.points)
    wp.launch(ks.smooth_points_uniform_kernel, dim=-(-dm.vertex_count // run),
              inputs=[0, dm.points, dm.ring_offsets, dm.ring_vertices, 0.35, run,
                      dm.vertex_count],
              outputs=[uniform], device=device)
    np.testing.assert_array_equal(uniform.numpy(), weighted.numpy())
    np.testing.assert_allclose(uniform.numpy(),
                               reference_step(noisy.points, adjacency(noisy), 0.35), atol=1e-5)


def test_dot_blocks_match_numpy_block_sums(device, rng):
    from warpskin.kernels import smoothing as ks

    count = 3 * ks.REDUCTION_BLOCK + 17  # a partial last block
    a, b = rng.standard_normal((2, count, 3))
    partials = wp.zeros(4, dtype=wp.float64, device=device)
    wp.launch(ks.dot_blocks_kernel, dim=4,
              inputs=[0, wp.array(a, dtype=wp.vec3, device=device),
                      wp.array(b, dtype=wp.vec3, device=device), count],
              outputs=[partials], device=device)
    products = np.sum(a.astype(np.float32).astype(np.float64)
                      * b.astype(np.float32).astype(np.float64), axis=1)
    expected = [products[k * ks.REDUCTION_BLOCK:(k + 1) * ks.REDUCTION_BLOCK].sum()
                for k in range(4)]
    np.testing.assert_allclose(partials.numpy(), expected, rtol=1e-6)


def test_implicit_solve_converges_early_and_allocates_nothing(noisy, monkeypatch):
    smoother = LaplacianSmoother(noisy, method="implicit", tolerance=1e-6, device="cpu")
    points_in = wp.array(noisy.points.astype(np.float32), dtype=wp.vec3, device="cpu")
    points_out = wp.empty_like(points_in)
    smoother.smooth(points_in, points_out, lam=1.0)  # loads the kernels
    allocations = []
    original = wp.array._init_new
    monkeypatch.setattr(wp.array, "_init_new",
                        lambda self, *a, **k: allocations.append(1) or original(self, *a, **k))
    smoother.smooth(points_in, points_out, lam=1.0)
    monkeypatch.undo()
    assert allocations == []
    iterations, residual, atol = smoother.last_solve
    assert 0 < iterations < 60 and residual <= atol
    np.testing.assert_allclose(atol, 1e-6 * np.linalg.norm(  # ‖b‖ = ‖D x‖
        np.asarray(adjacency(noisy).sum(axis=1)) * noisy.points), rtol=1e-4)
    np.testing.assert_allclose(points_out.numpy(),
                               reference_implicit(noisy.points, adjacency(noisy), 1.0), atol=2e-5)


@pytest.mark.parametrize("method", ["uniform", "cotan", "taubin", "implicit"])
def test_one_and_two_cpu_threads_are_bit_identical(rng, method):
    from warpskin.launch import cpu_thread_count, set_cpu_thread_count

    sphere = trimesh.creation.icosphere(6, radius=1.0)  # 40962 vertices: launches are split
    points = sphere.vertices + 0.01 * rng.standard_normal(sphere.vertices.shape)
    mesh = Mesh(points, sphere.faces)
    before = cpu_thread_count()
    try:
        results = []
        for threads in (1, 2):
            set_cpu_thread_count(threads)
            results.append(smooth_points(mesh, method=method, lam=0.5, iterations=2,
                                         device="cpu"))
    finally:
        set_cpu_thread_count(before)
    np.testing.assert_array_equal(results[0], results[1])
    assert np.abs(results[0] - points).max() > 1e-4  # it did smooth
