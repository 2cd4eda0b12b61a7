"""``warpskin info``: the summary of a mesh file, and one-line errors with exit status 2."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import PROJECT_DATA, ROOT, shared_mesh

from warpskin.cli import main

KEYS = ["vertices", "faces", "edges", "boundary_edges", "components", "manifold",
        "nonmanifold_vertices", "oriented", "coincident_vertices", "euler_characteristic",
        "bounds"]


def pig_bounds():
    rows = (PROJECT_DATA / "pig.off").read_text().splitlines()[2 : 2 + 468]
    points = np.array([[float(t) for t in row.split()] for row in rows])
    return [points.min(axis=0).tolist(), points.max(axis=0).tolist()]


def test_info_json_pig(capsys):
    assert main(["info", str(PROJECT_DATA / "pig.off"), "--json"]) == 0
    out = capsys.readouterr().out
    summary = json.loads(out)
    assert list(summary) == KEYS
    assert summary["vertices"] == 468
    assert summary["faces"] == 891
    assert summary["boundary_edges"] == 55  # the data README: 55 boundary edges (open)
    # a triangle mesh with B boundary edges has 3F = 2E - B face-edge incidences
    assert 3 * summary["faces"] == 2 * summary["edges"] - summary["boundary_edges"]
    assert summary["components"] == 1
    assert summary["manifold"] is True
    assert summary["euler_characteristic"] == 468 - summary["edges"] + 891
    assert np.allclose(summary["bounds"], pig_bounds())


def test_info_json_closed_and_polygon_meshes(capsys):
    cases = {"sphere.off": (162, 320, 2), "cube_quad.off": (8, 12, 2), "3torus.off": (19, 46, -4)}
    for name, (v, f, chi) in cases.items():
        assert main(["info", str(PROJECT_DATA / name), "--json"]) == 0
        summary = json.loads(capsys.readouterr().out)
        assert (summary["vertices"], summary["faces"]) == (v, f)
        assert summary["boundary_edges"] == 0
        assert summary["edges"] == 3 * f // 2  # closed: every edge has two faces
        assert summary["euler_characteristic"] == chi  # 2 - 2g: sphere/cube g=0, 3-torus g=3


def test_info_counts_pieces_touching_at_vertices_as_one(capsys):
    # pig_cartoon.stl: 17 open patches (the data README's "17 separate pieces") that touch one
    # another only at vertices, so the vertex graph of face edges is connected
    assert main(["info", str(shared_mesh("pig_cartoon.stl")), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["vertices"] == 8642 and summary["faces"] == 16848
    assert summary["components"] == 1
    assert summary["boundary_edges"] == 1296


def test_info_unreferenced_vertex_is_its_own_component(tmp_path, capsys):
    path = tmp_path / "two.off"
    path.write_text("OFF\n7 2 0\n0 0 0\n1 0 0\n0 1 0\n5 0 0\n6 0 0\n5 1 0\n9 9 9\n"
                    "3 0 1 2\n3 3 4 5\n")
    assert main(["info", str(path), "--json"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["components"] == 3
    assert summary["euler_characteristic"] == 7 - 6 + 2
    warning = f"{path}: 1 unreferenced vertex(es) (used by no face)"
    assert captured.err == f"warpskin: warning: {warning}\n"


def test_info_text(capsys):
    assert main(["info", str(PROJECT_DATA / "pig.off")]) == 0
    out = capsys.readouterr().out
    assert "vertices" in out and "468" in out and "manifold" in out and "yes" in out
    assert len(out.strip().splitlines()) == 1 + len(KEYS)


BAD = {
    "truncated.off": "OFF\n3 1 0\n0 0 0\n",
    "wrong_counts.off": "OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
    "out_of_range.off": "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n",
    "negative.off": "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n",
    "nan.off": "OFF\n3 1 0\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n",
    "inf.off": "OFF\n3 1 0\n0 0 0\ninf 0 0\n0 1 0\n3 0 1 2\n",
    "empty.off": "OFF\n0 0 0\n",
    "unsupported.xyz": "0 0 0\n",
    "garbage.ply": "\x00\x01\x02 not a ply",
    "garbage.off": "\x00\x9f\x92\x96binary",
}


@pytest.mark.parametrize("name", [*BAD, "missing.off"])
def test_info_bad_file_one_line_exit_2(tmp_path, capsys, name):
    path = tmp_path / name
    if name in BAD:
        path.write_bytes(BAD[name].encode("latin-1"))
    assert main(["info", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"warpskin: error: {path}")


def test_console_script_exit_status(tmp_path):
    script = ROOT / ".venv" / "bin" / "warpskin"
    if not script.exists():
        script = None
    command = [str(script)] if script else [sys.executable, "-m", "warpskin"]
    bad = tmp_path / "bad.off"
    bad.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n")
    result = subprocess.run([*command, "info", str(bad)], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2
    assert result.stdout == ""
    assert result.stderr.strip() == (
        f"warpskin: error: {bad}:6: face 0: vertex index 5 out of range [0, 3)")
    good = subprocess.run([*command, "info", str(PROJECT_DATA / "pig.off"), "--json"],
                          capture_output=True, text=True, timeout=120)
    assert good.returncode == 0, good.stderr
    assert json.loads(good.stdout)["faces"] == 891
