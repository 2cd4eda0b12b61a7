"""Issue 15, item 8: BOM, preview sizes, .usd outputs, polygons kept, boundary pinning."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PROJECT_DATA

from warpskin.cli import main
from warpskin.errors import OutputError
from warpskin.io import save_mesh
from warpskin.mesh import Mesh, load_mesh, parse_off
from warpskin.preview import MeshRenderer, PreviewError
from warpskin.smoothing import SmoothingError, smooth_mesh
from warpskin.usd.stage import check_usd_path

QUADS = "OFF\n6 2 0\n0 0 0\n1 0 0\n2 0 0\n0 1 0\n1 1 0\n2 1 0\n4 0 1 4 3\n4 1 2 5 4\n"


def test_off_with_a_utf8_byte_order_mark_loads(tmp_path):
    path = tmp_path / "bom.off"
    path.write_bytes(b"\xef\xbb\xbf" + QUADS.encode())
    mesh = load_mesh(path)
    assert mesh.vertex_count == 6 and mesh.face_count == 4


def test_preview_size_errors_quote_the_size_asked_for():
    with pytest.raises(PreviewError, match=r"image size 6000x6000 is too large.*2x2"):
        MeshRenderer(np.array([[0, 1, 2]]), 3, camera=None, size=(6000, 6000), supersample=2)


def test_usd_extension_accepted_consistently(tmp_path):
    assert check_usd_path(tmp_path / "x.usd").suffix == ".usd"
    with pytest.raises(OutputError, match=r"\.usda, \.usdc or \.usd"):
        check_usd_path(tmp_path / "x.obj")


def test_bake_to_dot_usd(tmp_path, capsys):
    out = tmp_path / "rot.usd"
    assert main(["bake", "global_rotation", "-o", str(out), "--frames", "2",
                 "--no-progress"]) == 0
    assert out.read_bytes()[:8] == b"PXR-USDC"  # .usd is written as binary crate
    assert str(out) in capsys.readouterr().out


@pytest.mark.parametrize("command", [["smooth", "--iterations", "2"],
                                     ["offset", "--distance", "0.1"]])
def test_smooth_and_offset_keep_polygons_in_off_output(tmp_path, command):
    source = tmp_path / "quads.off"
    source.write_text(QUADS)
    out = tmp_path / "out.off"
    assert main([command[0], str(source), str(out), *command[1:]]) == 0
    lines = out.read_text().split("\n")
    assert lines[1].split()[:2] == ["6", "2"]  # two quads, not four triangles
    assert lines[8:10] == ["4 0 1 4 3", "4 1 2 5 4"]
    back = load_mesh(out)
    assert back.face_count == 4 and back.polygon_of_face.tolist() == [0, 0, 1, 1]


def test_polygons_survive_weld_and_drop_on_face_edit():
    mesh = parse_off(QUADS)
    assert mesh.polygons[0].tolist() == [0, 4, 8]
    assert mesh.weld().polygons[1].tolist() == [0, 1, 4, 3, 1, 2, 5, 4]
    mesh.set_face(0, [0, 1, 3])
    assert mesh.polygons is None


def test_cube_quad_round_trip_keeps_quads(tmp_path):
    mesh = load_mesh(PROJECT_DATA / "cube_quad.off")
    save_mesh(mesh, tmp_path / "c.off")
    assert (tmp_path / "c.off").read_text().split("\n")[1].split()[:2] == ["8", "6"]
    assert np.array_equal(load_mesh(tmp_path / "c.off").faces, mesh.faces)


def _disc():
    # a fan disc: centre 0, rim 1..12 on the unit circle (open boundary)
    angles = np.linspace(0, 2 * np.pi, 13)[:-1]
    points = np.vstack([[0, 0, 0], np.c_[np.cos(angles), np.sin(angles), np.zeros(12)]])
    faces = [[0, 1 + k, 1 + (k + 1) % 12] for k in range(12)]
    return Mesh(points, faces)


def test_open_boundary_shrinks_unless_pinned():
    disc = _disc()
    free = smooth_mesh(disc, iterations=5, device="cpu")
    radius = np.linalg.norm(free.points[1:], axis=1)
    assert radius.max() < 0.99  # the rim is pulled inwards
    pinned = smooth_mesh(disc, iterations=5, pin_boundary=True, device="cpu")
    np.testing.assert_allclose(pinned.points[1:], disc.points[1:], atol=1e-6)
    # numpy reference of the interior: centre stays at the mean of the fixed rim (the origin)
    np.testing.assert_allclose(pinned.points[0], [0, 0, 0], atol=1e-6)
    with pytest.raises(SmoothingError, match="pin_boundary"):
        smooth_mesh(disc, method="cotan", pin_boundary=True, device="cpu")


def test_pinned_interior_matches_a_numpy_reference():
    disc = _disc()
    moved = disc.points.copy()
    moved[0] = [0.3, -0.2, 0.5]
    mesh = disc.with_points(moved)
    got = smooth_mesh(mesh, iterations=3, lam=0.5, pin_boundary=True, device="cpu").points
    x = moved.copy()
    for _ in range(3):  # reference: rim fixed, centre x0 ← 0.5 x0 + 0.5 mean(rim)
        x[0] = 0.5 * x[0] + 0.5 * x[1:].mean(axis=0)
    np.testing.assert_allclose(got, x, atol=1e-6)


def test_cli_pin_boundary(tmp_path, capsys):
    save_mesh(_disc(), tmp_path / "disc.off")
    assert main(["smooth", str(tmp_path / "disc.off"), str(tmp_path / "o.off"),
                 "--pin-boundary"]) == 0
    assert "boundary pinned" in capsys.readouterr().out
    np.testing.assert_allclose(load_mesh(tmp_path / "o.off").points[1:], _disc().points[1:],
                               atol=1e-6)
