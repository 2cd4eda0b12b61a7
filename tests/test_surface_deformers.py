"""NormalOffset, Wave and Smooth deformers against numpy references and analytic truths."""

import warnings

import numpy as np
import pytest
import trimesh
import warp as wp
from surface_reference import adjacency, reference_implicit, reference_smooth

from warpskin.curvature import compute_curvature
from warpskin.deform.base import DeformerStack
from warpskin.deform.surface import DeformerError, NormalOffset, Smooth, Wave
from warpskin.errors import MeshWarning, StabilityWarning
from warpskin.mesh import Mesh
from warpskin.params import Keyframes
from warpskin.timeline import FrameTime, Timeline


def area_normals(points, faces):
    """Area-weighted vertex normals, float64."""
    p = np.asarray(points, dtype=np.float64)
    cross = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    total = np.zeros_like(p)
    for c in range(3):
        np.add.at(total, faces[:, c], cross)
    return total / np.linalg.norm(total, axis=1, keepdims=True)


def waveform(name, theta):
    """Reference waveforms of period 2π in phase with sin."""
    phase = np.mod(theta / (2 * np.pi), 1.0)
    return {
        "sin": np.sin(theta),
        "cos": np.cos(theta),
        "square": np.where(phase < 0.5, 1.0, -1.0),
        "triangle": 2 / np.pi * np.arcsin(np.sin(theta)),
        "sawtooth": np.where(phase < 0.5, 2 * phase, 2 * phase - 2),
    }[name]


@pytest.fixture
def bumpy(rng):
    sphere = trimesh.creation.icosphere(2, radius=1.0)
    points = sphere.vertices * (1 + 0.05 * rng.standard_normal((len(sphere.vertices), 1)))
    return Mesh(points, sphere.faces)


def at(t, fps=24.0, frames=25):
    return Timeline(frames, fps).at_t(t)


def test_normal_offset_matches_reference(device, bumpy):
    got = NormalOffset(0.2).deform(bumpy, device=device)
    expected = bumpy.points + 0.2 * area_normals(bumpy.points, bumpy.faces)
    np.testing.assert_allclose(got, expected, atol=1e-5)


@pytest.mark.parametrize("lam", [-0.5, 0.3, 1.5])
def test_icosphere_offset_radius_and_curvature(device, lam):
    r = 1.0
    sphere = trimesh.creation.icosphere(3, radius=r)
    mesh = Mesh(sphere.vertices, sphere.faces)
    got = NormalOffset(lam).deform(mesh, device=device)
    # the discrete normals are radial up to O(h²): measured max relative error 1.4e-4 (λ = −0.5)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), r + lam, rtol=2e-4)
    # curvature is a second difference: the normals' small tangential error shows more in K;
    # angle-weighted normals keep it within 1 % (area weighting: 2.1 % at λ = −0.5)
    got = NormalOffset(lam, weighting="angle").deform(mesh, device=device)
    curvature = compute_curvature(mesh, got, device=device)
    np.testing.assert_allclose(curvature.gaussian, 1 / (r + lam) ** 2, rtol=1e-2)
    np.testing.assert_allclose(curvature.mean, 1 / (r + lam), rtol=2e-3)
    assert curvature.total_gaussian == pytest.approx(4 * np.pi, abs=1e-6 * mesh.vertex_count)


def test_distance_as_keyframes_and_function(device, bumpy):
    keys = NormalOffset(Keyframes([0.0, 1.0], [0.0, 0.4]))
    fn = NormalOffset(lambda t: 0.4 * t)
    a = keys.deform(bumpy, 0.25, device=device)
    b = fn.deform(bumpy, 0.25, device=device)
    np.testing.assert_array_equal(a, b)
    expected = bumpy.points + 0.1 * area_normals(bumpy.points, bumpy.faces)
    np.testing.assert_allclose(a, expected, atol=1e-5)


def test_rest_normals_add_linearly_in_a_stack(device, bumpy):
    stack = DeformerStack([NormalOffset(0.1, normals="rest"), NormalOffset(0.2, normals="rest")])
    got = stack.deform(bumpy, device=device)
    expected = bumpy.points + 0.3 * area_normals(bumpy.points, bumpy.faces)
    np.testing.assert_allclose(got, expected, atol=1e-5)
    # current normals are recomputed from the first offset's output: a different result
    current = DeformerStack([NormalOffset(0.1), NormalOffset(0.2)]).deform(bumpy, device=device)
    assert np.abs(current - got).max() > 1e-4


def test_apply_reuses_buffers(device, bumpy):
    offset = NormalOffset(lambda t: t)
    offset.bind(bumpy, device)
    buffer = offset._normals
    points_in = wp.array(bumpy.points.astype(np.float32), dtype=wp.vec3, device=device)
    points_out = wp.empty_like(points_in)
    for frame in Timeline(3):
        offset.apply(points_in, points_out, frame)
        assert offset._normals is buffer
    np.testing.assert_allclose(points_out.numpy(),
                               bumpy.points + area_normals(bumpy.points, bumpy.faces), atol=1e-5)


@pytest.mark.parametrize("shape", ["sin", "cos", "square", "triangle", "sawtooth"])
def test_wave_matches_reference(device, bumpy, shape):
    t = 0.3
    wave = Wave(0.1, 2.0, phase=0.4, wavenumber=3.0, direction=(0, 0, 2), waveform=shape,
                travel_direction=(1, 0, 0))
    got = wave.deform(bumpy, t, device=device)
    theta = 2 * np.pi * 2.0 * t + 0.4 - 3.0 * bumpy.points[:, 0]  # θ = ωτ + φ − k·(x·u)
    expected = bumpy.points + np.outer(0.1 * waveform(shape, theta), [0, 0, 1])
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_waveform_values_at_quarter_periods(device):
    mesh = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    expected = {
        "sin": [0, 1, 0, -1], "cos": [1, 0, -1, 0], "square": [1, 1, -1, -1],
        "triangle": [0, 1, 0, -1], "sawtooth": [0, 0.5, -1, -0.5],
    }
    for shape, values in expected.items():
        for quarter, value in enumerate(values):
            # the square wave jumps at 0 and π: sample it a little after each quarter
            phase = quarter * np.pi / 2 + (0.1 if shape == "square" else 0.0)
            wave = Wave(1.0, 0.0, phase=phase, direction=(1, 0, 0), waveform=shape)
            got = wave.deform(mesh, device=device)
            assert got[0, 0] == pytest.approx(value, abs=1e-6), (shape, quarter)


def test_wave_selection_indices_mask_and_weights(device, bumpy):
    v = bumpy.vertex_count
    picked = [0, 5, 17]
    mask = np.zeros(v, dtype=bool)
    mask[picked] = True
    by_index = Wave(0.2, 1.0, phase=np.pi / 2, vertices=picked).deform(bumpy, device=device)
    by_mask = Wave(0.2, 1.0, phase=np.pi / 2, vertices=mask).deform(bumpy, device=device)
    np.testing.assert_array_equal(by_index, by_mask)
    moved = np.abs(by_index - bumpy.points.astype(np.float32)).max(axis=1) > 0
    np.testing.assert_array_equal(moved, mask)
    np.testing.assert_allclose(by_index[picked] - bumpy.points[picked], [[0, 0.2, 0]] * 3,
                               atol=1e-6)
    weights = np.linspace(0, 1, v)
    weighted = Wave(0.2, 1.0, phase=np.pi / 2, vertices=weights).deform(bumpy, device=device)
    np.testing.assert_allclose(weighted[:, 1] - bumpy.points[:, 1], 0.2 * weights, atol=1e-6)


def test_wave_along_normal_and_in_seconds(device, bumpy):
    wave = Wave(0.1, 0.5, direction="normal", time_unit="seconds", normals="rest")
    time = FrameTime(frame=12, seconds=0.5, t=0.25)
    wave.bind(bumpy, device)
    points_in = wp.array(bumpy.points.astype(np.float32), dtype=wp.vec3, device=device)
    points_out = wp.empty_like(points_in)
    wave.apply(points_in, points_out, time)
    amount = 0.1 * np.sin(2 * np.pi * 0.5 * 0.5)
    expected = bumpy.points + amount * area_normals(bumpy.points, bumpy.faces)
    np.testing.assert_allclose(points_out.numpy(), expected, atol=1e-5)


def test_travelling_wave_moves_with_time(device):
    x = np.linspace(0, 1, 11)
    points = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    points = np.vstack([points, [[0, 1, 0]]])
    faces = [[i, i + 1, 11] for i in range(10)]
    mesh = Mesh(points, faces)
    k, nu = 2 * np.pi, 1.0  # wavelength 1 m, one cycle per unit t: speed 1 m per unit t
    # k > 0 travels towards +u: the profile at t = 0.1 is the one at t = 0 shifted 0.1 m along
    # +x; k < 0 travels towards −u
    for wavenumber, shift in ((k, 1), (-k, -1)):
        wave = Wave(0.1, nu, wavenumber=wavenumber, direction=(0, 0, 1),
                    travel_direction=(1, 0, 0))
        a = wave.deform(mesh, 0.0, device=device)[:11, 2]
        b = wave.deform(mesh, 0.1, device=device)[:11, 2]
        assert np.abs(a).max() > 0.09  # a profile that can show a shift
        if shift > 0:
            np.testing.assert_allclose(b[1:], a[:-1], atol=1e-6)
        else:
            np.testing.assert_allclose(b[:-1], a[1:], atol=1e-6)


def test_smooth_deformer_matches_numpy_reference(device, bumpy):
    w = adjacency(bumpy)
    mu = 1 / (0.1 - 1 / 0.5)  # the default μ: taubin_mu(λ), pass band 0.1
    implicit = bumpy.points
    for _ in range(3):
        implicit = reference_implicit(implicit, w, 0.5)
    expected = {
        "uniform": reference_smooth(bumpy.points, w, 0.5, 3),
        "taubin": reference_smooth(bumpy.points, w, 0.5, 3, mu=mu),
        "implicit": implicit,
    }
    for method, reference in expected.items():
        got = Smooth(0.5, method=method, iterations=3).deform(bumpy, device=device)
        np.testing.assert_allclose(got, reference, atol=2e-5, err_msg=method)


def test_smooth_mu_none_follows_lambda_each_frame(device, bumpy):
    smooth = Smooth(lambda t: 0.05 + 0.45 * t, method="taubin", iterations=2)
    smooth.bind(bumpy, device)
    points_in = wp.array(bumpy.points.astype(np.float32), dtype=wp.vec3, device=device)
    points_out = wp.empty_like(points_in)
    w = adjacency(bumpy)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # μ = taubin_mu(λ) is stable for every λ here
        for t in (0.0, 0.5, 1.0):
            smooth.apply(points_in, points_out, at(t))
            lam = 0.05 + 0.45 * t
            expected = reference_smooth(bumpy.points, w, lam, 2, mu=1 / (0.1 - 1 / lam))
            np.testing.assert_allclose(points_out.numpy(), expected, atol=1e-5)


def test_smooth_warns_once_per_deformer(device, bumpy):
    smooth = Smooth(lambda t: 1.5, iterations=1)
    smooth.bind(bumpy, device)
    points_in = wp.array(bumpy.points.astype(np.float32), dtype=wp.vec3, device=device)
    points_out = wp.empty_like(points_in)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for frame in Timeline(4):
            smooth.apply(points_in, points_out, frame)
    assert [w.category for w in caught] == [StabilityWarning]


def test_stack_offset_then_smooth(device, bumpy):
    stack = DeformerStack([NormalOffset(0.1), Smooth(0.5, iterations=2)])
    got = stack.deform(bumpy, device=device)
    offset = bumpy.points + 0.1 * area_normals(bumpy.points, bumpy.faces)
    expected = reference_smooth(offset, adjacency(bumpy), 0.5, 2)
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_bad_parameters(bumpy):
    with pytest.raises(DeformerError, match="unknown waveform"):
        Wave(waveform="sine")
    with pytest.raises(DeformerError, match="direction"):
        Wave(direction="up")
    with pytest.raises(DeformerError, match="out of range"):
        Wave(vertices=[0, 10_000]).deform(bumpy)
    with pytest.raises(DeformerError, match="zero vector"):
        Wave(direction=(0, 0, 0)).deform(bumpy)
    with pytest.raises(DeformerError, match="normals"):
        NormalOffset(0.1, normals="face")
    with pytest.raises(DeformerError, match="distance"):
        NormalOffset(lambda t: "far").deform(bumpy)


def test_first_apply_after_bind_allocates_nothing(bumpy, monkeypatch):
    """bind() builds the normals' vertex fans, so even the first frame can be captured."""
    points_in = wp.array(bumpy.points.astype(np.float32), dtype=wp.vec3, device="cpu")
    points_out = wp.empty_like(points_in)
    deformers = [NormalOffset(0.1), Wave(0.1, 1.0, direction="normal")]
    for deformer in deformers:
        deformer.bind(Mesh(bumpy.points, bumpy.faces), "cpu")  # a fresh mesh: no cached fans
    for deformer in deformers:  # load the kernels outside the count
        deformer.apply(deformer.device_mesh.points, points_out, at(0.0))
    fresh = [NormalOffset(0.1), Wave(0.1, 1.0, direction="normal")]
    for deformer in fresh:
        deformer.bind(Mesh(bumpy.points, bumpy.faces), "cpu")
    allocations = []
    original = wp.array._init_new
    monkeypatch.setattr(wp.array, "_init_new",
                        lambda self, *a, **k: allocations.append(1) or original(self, *a, **k))
    fresh[0].apply(points_in, points_out, at(0.5))
    offset = points_out.numpy().copy()
    fresh[1].apply(points_in, points_out, at(0.5))
    monkeypatch.undo()
    assert allocations == []
    np.testing.assert_allclose(offset, bumpy.points + 0.1 * area_normals(bumpy.points, bumpy.faces),
                               atol=1e-5)


def test_isolated_vertices_warn_once_at_bind(device):
    # two triangles and two vertices in no face
    mesh = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [5, 5, 5], [6, 6, 6]],
                [[0, 1, 2], [1, 3, 2]])
    for deformer in (NormalOffset(0.1), Wave(0.1, 1.0, phase=np.pi / 2, direction="normal")):
        with pytest.warns(MeshWarning, match=rf"{deformer.name}: 2 isolated vertex"):
            deformer.bind(mesh, device)
        points_in = mesh.to_device(device).points
        points_out = wp.empty_like(points_in)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # not again per frame
            deformer.apply(points_in, points_out, at(0.0))
        got = points_out.numpy()
        np.testing.assert_array_equal(got[4:], mesh.points[4:])  # zero normal: not moved
        np.testing.assert_allclose(got[:4, 2], 0.1, atol=1e-6)  # the others: +z by 0.1
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a fixed direction needs no normals: no warning
        Wave(0.1, 1.0, direction=(0, 0, 1)).bind(mesh, device)
