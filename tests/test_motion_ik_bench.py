"""Tiny runs of tools/bench_ik.py and tools/fit_pose.py so they cannot rot (no timing asserted)."""

from __future__ import annotations

import importlib.util
import json
import sys

from conftest import ROOT, shared_file


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_bench_ik_runs_every_case_small(tmp_path):
    shared_file("rigged", "bcn_human.glb")
    shared_file("rigged", "cmu_01_01.bvh")
    bench = _load("bench_ik")
    out = tmp_path / "ik.json"
    bench.main(["--instances", "4", "--poses", "8", "--reference-chains", "8", "--frames", "1",
                "--cmu-frames", "60", "--fit-evaluations", "3", "--json", str(out)])
    result = json.loads(out.read_text())
    cases = [r["case"] for r in result["rows"]]
    assert len(cases) == 13 and all(r["ms"] > 0 for r in result["rows"])
    assert "max |Δlocal|" in result["rows"][2]["note"]
    assert result["general_ik"]["position_error_m"][0] < 1e-4
    assert result["cmu_01_01"]["frames"] == 60
    on_human = result["cmu_01_01_on_human"]  # foot locking of the retargeted clip
    assert on_human["frames"] == 60 and on_human["feet"] == ["B_Ankle_Left", "B_Ankle_Right"]


def test_fit_pose_tool_runs_both_examples(tmp_path):
    shared_file("rigged", "bcn_human.glb")
    tool = _load("fit_pose")
    out = tmp_path / "fit.json"
    tool.main(["--evaluations", "5", "--markers", "6", "--json", str(out)])
    result = json.loads(out.read_text())
    assert result["points_fit"]["evaluations"] <= 6
    assert result["marker_fit"]["markers"] == 6
    assert result["points_fit"]["max_error_over_diagonal"] < result["rest_error_over_diagonal"]
