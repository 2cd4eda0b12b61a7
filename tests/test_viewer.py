"""``warpskin view``: the server (127.0.0.1 only, fixed paths), USD → glTF on the fly, the CLI's
Ctrl-C, and the page itself in headless Chromium (skipped without chromium or playwright-core).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_file
from gltf_builder import reference_document, reference_morph_points

from warpskin.cli import main
from warpskin.viewer.asset import ViewerError, prepare_asset
from warpskin.viewer.server import STATIC, ViewerServer

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")
TIMEOUT = 60


class Serving:
    """A :class:`ViewerServer` on a free port in a thread, shut down on exit."""

    def __init__(self, asset):
        self.server = ViewerServer(asset, 0)
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)

    def __enter__(self) -> ViewerServer:
        self.thread.start()
        return self.server

    def __exit__(self, *exc) -> None:
        self.server.shutdown()
        self.server.server_close()
        self.thread.join(TIMEOUT)


def get(url: str) -> tuple[int, bytes, str]:
    try:
        with urllib.request.urlopen(url, timeout=TIMEOUT) as response:
            return response.status, response.read(), response.headers["Content-Type"]
    except urllib.error.HTTPError as exc:
        return exc.code, b"", ""


def bake(*args: str) -> None:
    assert main(["bake", *args, "--no-progress"]) == 0


@pytest.fixture(scope="module")
def human_glb(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("view") / "human.glb"
    bake(str(shared_file("rigged", "bcn_human.glb")), "-o", str(out))
    return out


def test_server_binds_localhost_and_serves_only_its_files(human_glb, tmp_path):
    asset = prepare_asset(human_glb, tmp_path)
    with Serving(asset) as server:
        assert server.server_address[0] == "127.0.0.1" and server.url.startswith("http://127.")
        status, body, kind = get(server.url)
        assert status == 200 and kind.startswith("text/html") and b'type="range"' in body
        status, body, _ = get(server.url + "info.json")
        assert json.loads(body) == {"name": "human.glb", "asset": "/asset/model.glb"}
        status, body, kind = get(server.url + "asset/model.glb")
        assert status == 200 and body == human_glb.read_bytes() and kind == "model/gltf-binary"
        status, body, _ = get(server.url + "vendor/three/build/three.module.js")
        assert status == 200 and b"three.core.js" in body
        for path in ("asset/human.glb", "vendor/../asset.py", "vendor/three/../../server.py",
                     "vendor/%2e%2e/viewer.js", "etc/passwd", "asset/../../x"):
            assert get(server.url + path)[0] == 404, path


def test_vendored_three_is_the_pinned_version_unchanged():
    vendor = STATIC / "vendor" / "three"
    assert (vendor / "LICENSE").read_text().startswith("The MIT License")
    assert "const REVISION = '187'" in (vendor / "build" / "three.core.js").read_text()
    source = ROOT / "node_modules" / "three"
    if not (source / "package.json").is_file():
        pytest.skip("node_modules/three is not installed")
    assert json.loads((source / "package.json").read_text())["version"] == "0.187.0"
    for path in vendor.rglob("*.js"):
        assert path.read_bytes() == (source / path.relative_to(vendor)).read_bytes(), path


def test_gltf_text_serves_its_bin_and_refuses_files_outside_its_folder(tmp_path):
    out = tmp_path / "wave.gltf"
    bake("vertex_wave", "--frames", "2", "-o", str(out))
    asset = prepare_asset(out, tmp_path)
    assert asset.files == {"model.gltf": out, "wave.bin": (tmp_path / "wave.bin").resolve()}
    with Serving(asset) as server:
        assert get(server.url + "asset/wave.bin")[1] == (tmp_path / "wave.bin").read_bytes()
    document = json.loads(out.read_text())
    document["buffers"][0]["uri"] = "../secret.bin"
    out.write_text(json.dumps(document))
    with pytest.raises(ViewerError, match="outside the file's folder"):
        prepare_asset(out, tmp_path)
    with pytest.raises(ViewerError, match="cannot view .obj"):
        prepare_asset(_touch(tmp_path / "x.obj"), tmp_path)


def _touch(path: Path) -> Path:
    path.write_text("")
    return path


def test_usd_point_cache_becomes_morph_targets_showing_each_time_code(tmp_path):
    from warpskin.usd.bake import baked_points

    usd = tmp_path / "wave.usda"
    bake("vertex_wave", "--frames", "4", "-o", str(usd))
    asset = prepare_asset(usd, tmp_path)
    glb = asset.files["model.glb"]
    doc, _ = reference_document(glb)
    assert len(doc["meshes"][0]["primitives"][0]["targets"]) == 4
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(usd))
    (mesh,) = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    world = np.array(UsdGeom.Xformable(mesh).ComputeLocalToWorldTransform(0)).T
    points = baked_points(usd, str(mesh.GetPath()))
    for f in (0, 3):
        (got,) = reference_morph_points(glb, f / 24).values()
        expected = points[f] @ world[:3, :3].T + world[:3, 3]
        assert np.abs(got - expected).max() < 1e-5


def test_usd_rig_becomes_a_skinned_gltf(tmp_path):
    usd = tmp_path / "wrapper.usdc"
    bake("candy_wrapper", "--frames", "3", "--method", "lbs", "-o", str(usd))
    doc, _ = reference_document(prepare_asset(usd, tmp_path).files["model.glb"])
    assert len(doc["skins"]) == 1 and doc["animations"]


def test_usd_dqs_rig_is_shown_as_morph_targets(tmp_path):
    usd = tmp_path / "wrapper.usdc"
    bake("candy_wrapper", "--frames", "3", "--method", "dqs", "-o", str(usd))
    doc, _ = reference_document(prepare_asset(usd, tmp_path).files["model.glb"])
    assert "skins" not in doc
    assert len(doc["meshes"][0]["primitives"][0]["targets"]) == 3


def test_cli_prints_the_url_and_stops_cleanly_on_ctrl_c(human_glb):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    process = subprocess.Popen([sys.executable, "-m", "warpskin", "view", str(human_glb),
                                "--port", "0", "--no-browser"], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    try:
        line = process.stdout.readline()
        url = line.split(" at ")[1].split()[0]
        assert url.startswith("http://127.0.0.1:"), line
        assert get(url)[0] == 200
        process.send_signal(signal.SIGINT)
        code = process.wait(TIMEOUT)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(TIMEOUT)
    err = process.stderr.read()
    assert code in (0, 130) and "Traceback" not in err, err


def test_cli_refuses_a_busy_port_with_one_line(human_glb, capsys, tmp_path):
    with Serving(prepare_asset(human_glb, tmp_path)) as server:
        code = main(["view", str(human_glb), "--port", str(server.port), "--no-browser"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "cannot serve on 127.0.0.1" in err


# -- the page in headless Chromium ----------------------------------------------------------


def run_page(url: str, out: Path, frames: tuple[int, int]) -> dict:
    node = shutil.which("node")
    if node is None or not Path(CHROMIUM).exists():
        pytest.skip("node or chromium is not installed")
    if not (ROOT / "node_modules" / "playwright-core" / "package.json").is_file():
        pytest.skip("npm package playwright-core is not installed")
    done = subprocess.run([node, str(ROOT / "tests" / "js" / "view_page.mjs"), url, str(out),
                           *map(str, frames)], capture_output=True, text=True, timeout=300,
                          cwd=ROOT, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


def changed_fraction(a: Path, b: Path) -> float:
    from PIL import Image

    first = np.asarray(Image.open(a).convert("RGB"), dtype=np.int32)
    second = np.asarray(Image.open(b).convert("RGB"), dtype=np.int32)
    return float((np.abs(first - second).sum(axis=2) > 24).mean())


@pytest.mark.parametrize("kind", ["glb", "usd"])
def test_page_plays_in_headless_chromium(kind, human_glb, tmp_path):
    if kind == "glb":
        source, frames = human_glb, (0, 50)
    else:
        source = tmp_path / "pig.usdc"
        bake("skeleton_auto_weights", "--method", "lbs", "--frames", "24", "-o", str(source))
        frames = (0, 6)
    with Serving(prepare_asset(source, tmp_path)) as server:
        report = run_page(server.url, tmp_path, frames)
    errors = [m for m in report["console"] if m["type"] == "error"]
    assert not errors and not report["pageErrors"], (errors, report["pageErrors"])
    assert all(url.startswith(server.url) for url in report["requests"])  # no network
    a, b = (str(f) for f in frames)
    assert report["frames"][a]["frame"] == frames[0] and report["frames"][b]["frame"] == frames[1]
    assert report["frames"][b]["label"].startswith(f"frame {frames[1]} / ")
    assert report["loaded"]["fpsLabel"] == ("30 fps" if kind == "glb" else "24 fps")
    assert report["afterSpace"]["playing"] and not report["afterSecondSpace"]["playing"]
    assert changed_fraction(tmp_path / f"frame_{a}.png", tmp_path / f"frame_{b}.png") > 0.005
    assert changed_fraction(tmp_path / f"frame_{b}.png", tmp_path / "toggles.png") > 0.005
