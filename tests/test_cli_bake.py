"""``warpskin bake`` and ``warpskin scenes``: outputs, summaries, options and exit codes."""

from __future__ import annotations

import io

import pytest
from pxr import Usd, UsdSkel

from warpskin.cli import main
from warpskin.cli.bake import ProgressBar, parse_bytes, parse_options
from warpskin.report import format_bytes
from warpskin.scenes import list_scenes

BROKEN_SCENES = {
    "syntax.py": '"""Broken."""\ndef build_scene(:\n',
    "raises.py": '"""Raises."""\ndef build_scene():\n    raise RuntimeError("no pig today")\n',
    "not_a_scene.py": '"""Returns a number."""\ndef build_scene():\n    return 42\n',
    "no_builder.py": '"""Defines nothing."""\nX = 1\n',
}


def bake(capsys, *args: str) -> tuple[int, str, str]:
    code = main(["bake", *args, "--no-progress"])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_bake_writes_the_file_and_a_summary(tmp_path, capsys):
    out = tmp_path / "rotation.usda"
    code, stdout, stderr = bake(capsys, "global_rotation", "-o", str(out), "--frames", "3",
                                "--fps", "30")
    assert code == 0, stderr
    assert f"wrote {out}" in stdout
    assert "3 frames at 30 fps" in stdout and "468 vertices" in stdout and "ms/frame" in stdout
    stage = Usd.Stage.Open(str(out))
    assert stage.GetEndTimeCode() == 2 and stage.GetTimeCodesPerSecond() == 30


@pytest.mark.parametrize("count, text", [
    (0, "0 B"), (999, "999 B"), (1000, "1.0 kB"), (1024, "1.0 kB"), (240_600_000, "240.6 MB"),
    (1_048_576, "1.0 MB"), (5_500_000_000, "5.5 GB"),
])
def test_file_sizes_are_printed_in_decimal_units_as_in_the_docs(count, text):
    assert format_bytes(count) == text


def test_summary_prints_the_file_size_in_decimal_units(tmp_path, capsys):
    out = tmp_path / "rotation.usdc"
    code, stdout, stderr = bake(capsys, "global_rotation", "-o", str(out), "--frames", "2")
    assert code == 0, stderr
    size = out.stat().st_size
    assert 1000 <= size < 10**6
    assert f"{size / 1000:.1f} kB)" in stdout


def test_bake_skeletal_scene_method_and_format(tmp_path, capsys):
    out = tmp_path / "pig.usdc"
    code, stdout, stderr = bake(capsys, "skeleton_auto_weights", "-o", str(out), "--frames", "2",
                                "--method", "dqs", "--format", "both")
    assert code == 0, stderr
    assert "(both," in stdout
    stage = Usd.Stage.Open(str(out))
    binding = UsdSkel.BindingAPI(stage.GetPrimAtPath("/skeleton_auto_weights/pig_dqs/mesh"))
    assert binding.GetSkinningMethodAttr().Get() == "dualQuaternion"
    assert stage.GetPrimAtPath("/skeleton_auto_weights/pig_dqs/baked")
    assert not stage.GetPrimAtPath("/skeleton_auto_weights/pig_lbs")


def test_bake_passes_scene_options(tmp_path, capsys):
    out = tmp_path / "smooth.usda"
    code, _, stderr = bake(capsys, "laplacian_smoothing", "-o", str(out), "--frames", "2",
                           "--set", "compare_taubin=False", "--set", "method=cotan")
    assert code == 0, stderr
    stage = Usd.Stage.Open(str(out))
    assert stage.GetPrimAtPath("/laplacian_smoothing/pig/mesh")
    code, _, stderr = bake(capsys, "twist", "-o", str(out), "--set", "colour=red")
    assert code == 2 and "unknown option(s) colour" in stderr


def test_bake_preview_writes_an_image(tmp_path, capsys):
    out = tmp_path / "bend.usda"
    code, stdout, stderr = bake(capsys, "pig_front_bend", "-o", str(out), "--frames", "2",
                                "--preview")
    assert code == 0, stderr
    image = tmp_path / "bend.png"
    assert f"preview: {image}" in stdout
    assert image.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["no_such_scene"], "no scene named 'no_such_scene'"),
        (["missing/file.py"], "does not exist"),
        (["twist", "--device", "cuda:9"], "no Warp device 'cuda:9'"),
        (["twist", "--device", "banana"], "no Warp device 'banana'"),
        (["twist", "--method", "dqs"], "has no skinning method option"),
        (["twist", "--frames", "0"], "frame count must be >= 1"),
        (["twist", "--set", "novalue"], "--set expects KEY=VALUE"),
    ],
)
def test_bake_usage_errors_exit_2(tmp_path, capsys, args, message):
    code, stdout, stderr = bake(capsys, args[0], "-o", str(tmp_path / "x.usda"), *args[1:])
    assert code == 2
    assert message in stderr and stderr.startswith("warpskin: error:")
    assert not (tmp_path / "x.usda").exists()


@pytest.mark.parametrize("name", sorted(BROKEN_SCENES))
def test_broken_scene_files_exit_2(tmp_path, capsys, name):
    scene = tmp_path / name
    scene.write_text(BROKEN_SCENES[name])
    code, _, stderr = bake(capsys, str(scene), "-o", str(tmp_path / "x.usda"))
    assert code == 2 and str(scene) in stderr
    assert not (tmp_path / "x.usda").exists()


def test_unwritable_outputs_exit_2(tmp_path, capsys):
    code, _, stderr = bake(capsys, "twist", "-o", str(tmp_path / "nope" / "x.usda"))
    assert code == 2 and "does not exist" in stderr
    code, _, stderr = bake(capsys, "twist", "-o", str(tmp_path / "x.obj"))
    assert code == 2 and "must end in .usda, .usdc or .usd" in stderr
    folder = tmp_path / "taken.usda"
    folder.mkdir()
    code, _, stderr = bake(capsys, "twist", "-o", str(folder))
    assert code == 2 and "is a folder" in stderr


def test_scenes_lists_every_bundled_scene(capsys):
    assert main(["scenes"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = [line.split()[0] for line in lines]
    assert names == [info.name for info in list_scenes()]
    for required in ("vertex_wave", "normal_offset", "laplacian_smoothing", "global_rotation",
                     "twist", "pig_front_bend", "pig_head_rigid", "pig_head_smooth",
                     "pig_head_snout", "skeleton_auto_weights", "candy_wrapper"):
        assert required in names
    assert all(len(line.split(maxsplit=1)) == 2 for line in lines)  # every scene has a summary


class FakeTerminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_only_on_a_terminal_after_a_second():
    quiet = io.StringIO()
    bar = ProgressBar("baking", stream=quiet)
    bar.start -= 5.0
    bar(1, 4)
    assert quiet.getvalue() == ""
    terminal = FakeTerminal()
    bar = ProgressBar("baking", stream=terminal)
    bar(1, 4)
    assert terminal.getvalue() == ""  # under a second: nothing yet
    bar.start -= 5.0
    bar(2, 4)
    bar(4, 4)
    text = terminal.getvalue()
    assert "2/4 frames" in text and text.endswith("4/4 frames   5.0 s\n")
    assert "[" + "#" * 30 + "]" in text


def test_parse_options():
    assert parse_options(["a=1", "b=x", "c=[1, 2]", "d=True"]) == {
        "a": 1, "b": "x", "c": [1, 2], "d": True}


@pytest.mark.parametrize("text, value", [
    ("1G", 10**9), ("500M", 500 * 10**6), ("2.5GB", 2_500_000_000), ("64k", 64_000),
    ("1e9", 10**9), ("4096", 4096),
])
def test_memory_budgets_are_read_in_decimal_units(text, value):
    assert parse_bytes(text) == value


@pytest.mark.parametrize("text", ["1x", "G", "5Q", "0", "0.1", "nan"])
def test_bad_memory_budgets_are_refused(tmp_path, capsys, text):
    code, _, stderr = bake(capsys, "twist", "-o", str(tmp_path / "x.usdc"), "--memory-budget",
                           text)
    assert code == 2 and stderr.startswith("warpskin: error: --memory-budget")
    assert len(stderr.splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_a_take_over_the_memory_budget_is_chunked_and_flatten_makes_one_file(tmp_path, capsys):
    out = tmp_path / "twist.usdc"  # 468 vertices x 25 B: 11.7 kB a frame, 4 frames a chunk
    code, stdout, stderr = bake(capsys, "twist", "-o", str(out), "--frames", "20",
                                "--memory-budget", "60k")
    assert code == 0, stderr
    folder = tmp_path / "twist.chunks"
    assert f"value-clip chunks in {folder}" in stdout
    chunks = sorted(p.name for p in folder.iterdir() if p.name.startswith("twist.0"))
    assert len(chunks) == 5 and chunks[0].startswith("twist.000000-000003.")
    stage = Usd.Stage.Open(str(out))
    points = stage.GetAttributeAtPath("/twist/pig/mesh.points")
    assert points.GetTimeSamples() == list(range(20))
    want = points.Get(13)
    del points, stage
    code, stdout, stderr = bake(capsys, "twist", "-o", str(out), "--frames", "20",
                                "--memory-budget", "60k", "--flatten")
    assert code == 0, stderr
    assert "value-clip chunks" not in stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["twist.usdc"]
    flat = Usd.Stage.Open(str(out))
    assert not flat.GetRootLayer().subLayerPaths
    flat_points = flat.GetAttributeAtPath("/twist/pig/mesh.points")
    assert flat_points.GetTimeSamples() == list(range(20))
    assert flat_points.Get(13) == want
