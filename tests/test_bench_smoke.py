"""A tiny run of ``tools/bench.py`` (10k icosphere, 1 repetition) so the benchmark cannot rot.

Also checks the float64 references the bench judges every peer against, on cases with known
answers, and that its checker rejects a wrong result. Peers whose library is missing are
skipped by the bench itself (reported under "not run"). No timing is asserted.
"""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest
from conftest import ROOT


def _load(name: str):
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


bench = _load("bench")
bp = sys.modules["bench_peers"]

TETRA_POINTS = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
TETRA_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int32)


def _skin(indices, weights, matrices) -> bp.SkinData:
    return bp.SkinData(len(matrices), np.asarray(indices, np.int32),
                       np.asarray(weights, np.float32), np.asarray(matrices, np.float64))


def _rigid(axis, angle, translation) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    m = np.eye(4)
    m[:3, :3] = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)
    m[:3, 3] = translation
    return m


def test_reference_adjacency_of_a_tetrahedron_links_every_pair():
    offsets, neighbours = bp.reference_adjacency(TETRA_FACES, 4)
    assert offsets.tolist() == [0, 3, 6, 9, 12]
    for v in range(4):
        assert neighbours[offsets[v] : offsets[v + 1]].tolist() == [u for u in range(4) if u != v]


def test_reference_normals_of_a_sphere_are_radial():
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=2.0)
    points = np.asarray(sphere.vertices)
    radial = points / np.linalg.norm(points, axis=1, keepdims=True)
    for weighting in ("area", "angle"):
        normals = bp.reference_normals(points, np.asarray(sphere.faces), weighting)
        assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
        assert np.abs(normals - radial).max() < 1e-2  # discretisation error of the icosphere


def test_reference_laplacian_moves_toward_the_one_ring_barycentre():
    offsets, neighbours = bp.reference_adjacency(TETRA_FACES, 4)
    assert np.allclose(bp.reference_laplacian(TETRA_POINTS, offsets, neighbours, 0.0), TETRA_POINTS)
    full = bp.reference_laplacian(TETRA_POINTS, offsets, neighbours, 1.0)
    for v in range(4):
        others = [u for u in range(4) if u != v]
        assert np.allclose(full[v], TETRA_POINTS[others].mean(axis=0))
    half = bp.reference_laplacian(TETRA_POINTS, offsets, neighbours, 0.5)
    assert np.allclose(half, 0.5 * (TETRA_POINTS + full))


def test_reference_skinning_rigid_cases(rng):
    points = rng.normal(size=(50, 3))
    m = _rigid([1, 2, 3], 1.1, [0.3, -0.2, 0.5])
    moved = points @ m[:3, :3].T + m[:3, 3]
    # every influence on joint 1: both LBS and DQS are that joint's rigid motion
    one = _skin(np.ones((50, 4)), np.full((50, 4), 0.25), [np.eye(4), m])
    assert np.allclose(bp.reference_lbs(points, one), moved)
    assert np.allclose(bp.reference_dqs(points, one), moved)
    # identity matrices leave the points where they are
    rest = _skin(rng.integers(0, 3, (50, 4)), np.full((50, 4), 0.25), [np.eye(4)] * 3)
    assert np.allclose(bp.reference_lbs(points, rest), points)
    assert np.allclose(bp.reference_dqs(points, rest), points)
    # blending two translations: DQS and LBS both give the weighted translation
    a, b = np.eye(4), np.eye(4)
    a[:3, 3], b[:3, 3] = [1, 0, 0], [0, 2, 0]
    half = _skin(np.tile([0, 1, 0, 1], (50, 1)), np.tile([0.3, 0.2, 0.3, 0.2], (50, 1)), [a, b])
    expected = points + [0.6, 0.8, 0.0]
    assert np.allclose(bp.reference_lbs(points, half), expected)
    assert np.allclose(bp.reference_dqs(points, half), expected)


def test_dual_quaternion_round_trip():
    m = _rigid([0, 1, 1], 0.7, [1, 2, 3])
    dq = bp.matrix_to_dual_quaternion(m)
    assert np.isclose(np.linalg.norm(dq[:4]), 1.0)
    assert np.isclose(dq[:4] @ dq[4:], 0.0)  # unit dual quaternion: real ⟂ dual
    t = 2.0 * bp._quat_mul(dq[4:], dq[:4] * [-1, -1, -1, 1])
    assert np.allclose(t[:3], [1, 2, 3]) and np.isclose(t[3], 0.0)


def test_checker_rejects_a_wrong_result():
    reference = np.zeros((4, 3))
    wrong = bp.Case("wrong", "1", lambda: None, lambda: np.full((4, 3), 1e-3))
    error, passed = bench.check_case(wrong, reference, "points", 1.0, None)
    assert not passed and np.isclose(error, 1e-3)
    right = bp.Case("right", "1", lambda: None, lambda: np.full((4, 3), 1e-7))
    assert bench.check_case(right, reference, "points", 1.0, None)[1]
    offsets, neighbours = bp.reference_adjacency(TETRA_FACES, 4)
    swapped = neighbours.copy()
    swapped[[0, 1]] = swapped[[1, 0]]
    csr = bp.Case("csr", "1", lambda: None, lambda: (offsets, swapped))
    assert not bench.check_case(csr, (offsets, neighbours), "exact", 1.0, None)[1]


def test_floor_bytes_of_lbs_is_56_bytes_per_vertex():
    mesh = bp.MeshData("tetra", TETRA_POINTS.astype(np.float32), TETRA_FACES)
    assert bench.floor_bytes("lbs", mesh) == 56 * 4
    assert bench.floor_bytes("normals", mesh) == 12 * 4 + 12 * 4 + 12 * 4


@pytest.fixture
def restore_threads():
    import warpskin.launch as launch

    before = launch.cpu_thread_count()
    torch = sys.modules.get("torch")
    torch_threads = None if torch is None else torch.get_num_threads()
    yield
    launch.set_cpu_thread_count(before)
    if torch_threads is not None:
        torch.set_num_threads(torch_threads)


def test_bench_runs_every_op_on_10k_and_writes_the_docs_table(tmp_path, restore_threads):
    args = bench.parse_args(["--sizes", "10k", "--repeat", "1", "--membw-mib", "16"])
    rows, info = bench.run_bench(args)
    assert rows
    broken = [s for s in info["skipped"] if " raised " in s]
    assert not broken, f"implementations raised: {broken}"
    failed = [(r.op, r.impl, r.error) for r in rows if not r.passed]
    assert not failed, f"implementations failed their float64 check: {failed}"
    ops = {r.op for r in rows}
    assert ops == {"adjacency", "normals", "laplacian", "lbs J=16", "lbs J=64", "dqs J=64",
                   "frame", "usd"}
    for op in ops:
        group = [r for r in rows if r.op == op]
        assert any(r.is_warpskin for r in group), f"no warpskin row for {op}"
        if any(not r.is_warpskin for r in group):
            assert all(r.ratio is not None and r.ratio > 0 for r in group)
            assert max(r.ratio for r in group if not r.is_warpskin) == pytest.approx(1.0)
    assert all(r.median_s > 0 and r.repeats == 1 for r in rows)
    assert info["bandwidth_gbs"] > 0

    docs = tmp_path / "BENCHMARKS_TABLES.md"
    bench.write_docs(rows, info, docs)
    bench.write_docs(rows, info, docs)  # a second run replaces the section
    text = docs.read_text()
    assert text.count("<!-- bench:cpu -->") == 1 and text.count("<!-- /bench:cpu -->") == 1
    assert bench.HEADER in text
    assert sum(line.startswith("| ") for line in text.splitlines()) == len(rows) + 1


def test_targets_report_met_and_missed():
    def row(op, mesh, impl, seconds, warpskin):
        return bench.Row(op, mesh, 1, impl, "2", seconds, 5, 0.0, True, 1.0, warpskin)

    rows = [
        row("normals", "650k", "warpskin", 0.010, True),
        row("normals", "650k", "warpskin 1t", 0.004, True),  # the split row is the one judged
        row("normals", "650k", "Open3D compute_vertex_normals", 0.030, False),
        row("adjacency", "2.6M", "warpskin build_topology", 0.500, True),
        row("adjacency", "2.6M", "scipy.sparse coo→csr", 0.688, False),
    ]
    text = bench.targets_text(rows, {"bandwidth_gbs": 1.0}).splitlines()
    assert len(text) == 2
    assert "3.00×" in text[0] and text[0].endswith(": met")
    assert "1.38×" in text[1] and text[1].endswith(": MISSED")
