"""``warpskin smooth``, ``warpskin offset`` and ``warpskin info --curvature``."""

import json

import numpy as np
import pytest
import trimesh
from conftest import PROJECT_DATA
from surface_reference import adjacency, reference_smooth

from warpskin.cli import main
from warpskin.io import save_mesh
from warpskin.measures import enclosed_volume
from warpskin.mesh import Mesh, load_mesh


@pytest.fixture
def sphere_off(tmp_path):
    sphere = trimesh.creation.icosphere(2, radius=1.0)
    path = tmp_path / "sphere.off"
    save_mesh(Mesh(sphere.vertices, sphere.faces), path)
    return path


@pytest.mark.parametrize("suffix", [".off", ".obj", ".ply"])
def test_smooth_writes_same_topology(tmp_path, capsys, suffix):
    source = PROJECT_DATA / "pig.off"
    out = tmp_path / f"pig{suffix}"
    assert main(["smooth", str(source), str(out), "--method", "taubin", "--iterations", "5"]) == 0
    printed = capsys.readouterr().out
    assert str(out) in printed
    assert "open mesh" in printed and "volume" not in printed.replace("no volume", "")
    original, smoothed = load_mesh(source), load_mesh(out)
    np.testing.assert_array_equal(smoothed.faces, original.faces)
    mu = 1 / (0.1 - 1 / 0.5)  # the default μ for λ = 0.5
    expected = reference_smooth(original.points, adjacency(original), 0.5, 5, mu=mu)
    np.testing.assert_allclose(smoothed.points, expected, atol=1e-5)


def test_smooth_reports_volume_of_closed_mesh(tmp_path, sphere_off, capsys):
    assert main(["smooth", str(sphere_off), str(tmp_path / "s.off"), "--iterations", "1"]) == 0
    printed = capsys.readouterr().out
    v0 = enclosed_volume(load_mesh(sphere_off))
    v1 = enclosed_volume(load_mesh(tmp_path / "s.off"))
    assert f"(volume {100 * (v1 / v0 - 1):+.2f} %)" in printed and "open mesh" not in printed


def test_smooth_methods_and_lambda(tmp_path, sphere_off):
    volumes = {}
    for method in ("uniform", "cotan", "taubin", "implicit"):
        out = tmp_path / f"{method}.off"
        args = ["smooth", str(sphere_off), str(out), "--method", method, "--lambda", "0.5",
                "--iterations", "20"]
        assert main(args) == 0
        volumes[method] = enclosed_volume(load_mesh(out))
    v0 = enclosed_volume(load_mesh(sphere_off))
    assert volumes["uniform"] < 0.8 * v0
    assert abs(volumes["taubin"] / v0 - 1) < abs(volumes["uniform"] / v0 - 1) / 3


def test_smooth_warns_out_of_range(tmp_path, sphere_off, capsys):
    assert main(["smooth", str(sphere_off), str(tmp_path / "x.off"), "--lambda", "1.5",
                 "--iterations", "1"]) == 0
    assert "outside [0, 1]" in capsys.readouterr().err


def test_offset_moves_sphere_outwards(tmp_path, sphere_off):
    out = tmp_path / "big.obj"
    assert main(["offset", str(sphere_off), str(out), "--distance", "0.25",
                 "--weighting", "angle"]) == 0
    moved = load_mesh(out)
    np.testing.assert_allclose(np.linalg.norm(moved.points, axis=1), 1.25, rtol=5e-4)
    np.testing.assert_array_equal(moved.faces, load_mesh(sphere_off).faces)


@pytest.mark.parametrize(
    "args, message",
    [
        (["smooth", "missing.off", "out.off"], "no such file"),
        (["smooth", "{src}", "out.xyz"], "cannot write"),
        (["smooth", "{src}", "out.off", "--method", "implicit", "--lambda", "-1"], "λ >= 0"),
        (["smooth", "{src}", "out.off", "--iterations", "-2"], "iterations"),
        (["smooth", "{src}", "out.off", "--device", "cuda:7"], "no Warp device"),
        (["offset", "{src}", "{tmp}/no/such/dir/out.off", "--distance", "1"], "does not exist"),
    ],
)
def test_errors_exit_2_with_one_line(tmp_path, sphere_off, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    args = [a.format(src=sphere_off, tmp=tmp_path) for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("warpskin: error:") and message in err[-1]


def test_info_curvature_json(sphere_off, capsys):
    assert main(["info", str(sphere_off), "--curvature", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["vertices"] == 162
    for key in ("gaussian_curvature", "mean_curvature"):
        assert set(info[key]) == {"min", "mean", "max"}
        assert info[key]["min"] <= info[key]["mean"] <= info[key]["max"]
    assert info["total_gaussian_curvature"] == pytest.approx(4 * np.pi, abs=1e-3)
    assert info["mean_curvature"]["mean"] == pytest.approx(1.0, rel=0.02)


def test_info_curvature_text_and_without_flag(sphere_off, capsys):
    assert main(["info", str(sphere_off), "--curvature"]) == 0
    text = capsys.readouterr().out
    assert "total gaussian curvature" in text
    assert main(["info", str(sphere_off), "--json"]) == 0
    assert "gaussian_curvature" not in json.loads(capsys.readouterr().out)
