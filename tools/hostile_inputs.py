"""Time and peak memory of ``warpskin info`` / ``bake`` on the hostile files of issue 22.

Each case is made here (a small valid rig with one thing changed, or a huge take) and run in a
fresh process under ``/usr/bin/time -v`` (wall time, maximum resident set size), so the figures
include the interpreter and Warp's start (~0.3 s, ~200 MB). ``--pythonpath`` measures another
checkout (e.g. the code before the fixes, unpacked with ``git archive``) with this venv::

    .venv/bin/python tools/hostile_inputs.py --out /tmp/hostile            # this checkout
    .venv/bin/python tools/hostile_inputs.py --out /tmp/hostile --pythonpath /tmp/base
    .venv/bin/python tools/hostile_inputs.py --out /tmp/hostile --big      # + the 200 MB cases

Prints one line per case: name, command, exit status, wall and CPU seconds (user + system:
less dependent on a shared machine's load), peak RSS, the first stderr line.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from gltf_builder import GltfBuilder  # noqa: E402


def _chain(b: GltfBuilder) -> None:
    """Three joints and a 10-point strip (tests/test_gltf.py's chain rig)."""
    from test_gltf import chain_rig

    chain_rig(b)


def zeros_accessor(out: Path) -> Path:
    """A 2 kB glTF whose WEIGHTS_0 declares 150,000,000 elements without a bufferView."""
    b = GltfBuilder()
    _chain(b)
    weights = b.doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"]
    b.doc["accessors"][weights].pop("bufferView")
    b.doc["accessors"][weights]["count"] = 150_000_000
    return b.write(out / "zeros150M.gltf")


def nested_json(out: Path, megabytes: int) -> Path:
    """The rig with ``megabytes`` MB of nested JSON arrays (500 deep, repeated) in extras."""
    b = GltfBuilder()
    _chain(b)
    path = b.write(out / f"nested{megabytes}MB.gltf")
    text = path.read_text()
    block = "[" * 500 + "]" * 500
    count = megabytes * 1_000_000 // (len(block) + 1)
    with open(path, "w") as stream:
        stream.write(text[:-1] + ', "extras": [')
        for k in range(count):
            stream.write(block if k == 0 else "," + block)
        stream.write("]}")
    return path


def deep_json(out: Path) -> Path:
    b = GltfBuilder()
    _chain(b)
    path = b.write(out / "deep100k.gltf")
    text = path.read_text()
    path.write_text(text[:-1] + ', "extras": ' + "[" * 100_000 + "]" * 100_000 + "}")
    return path


def empty_nodes(out: Path) -> Path:
    b = GltfBuilder()
    _chain(b)
    first = len(b.doc["nodes"])
    b.doc["nodes"].extend({} for _ in range(200_000))
    b.doc["scenes"][0]["nodes"].extend(range(first, first + 200_000))
    path = out / "nodes200k.gltf"
    doc = b._document("data:application/octet-stream;base64,"
                      + base64.b64encode(bytes(b.blob)).decode())
    path.write_text(json.dumps(doc, separators=(",", ":")))
    return path


def long_take(out: Path, megabytes: int) -> Path:
    """A 31-joint BVH (96 channels, CMU-like) at 120 fps, ``megabytes`` MB of frames."""
    from test_hardening_importers_bvh import chain_header

    path = out / f"take{megabytes}MB.bvh"
    rng = np.random.default_rng(1)
    block = np.round(rng.uniform(-90, 90, (1000, 96)), 6)
    text = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in block) + "\n"
    repeats = max(1, megabytes * 1_000_000 // len(text))
    with open(path, "w") as stream:
        stream.write(chain_header(31, 1000 * repeats))
        for _ in range(repeats):
            stream.write(text)
    return path


def binary_usda(out: Path) -> Path:
    path = out / "binary.usda"
    path.write_bytes(b'#usda 1.0\ndef Xform "\xff\xfe\xc3" {}\n')
    return path


def measure(command: list[str], env: dict) -> tuple[int, float, float, float, str]:
    """``(exit status, wall seconds, CPU seconds, peak RSS MB, first stderr line)``."""
    result = subprocess.run(["/usr/bin/time", "-v", *command], capture_output=True, text=True,
                            env=env, check=False, cwd="/")  # not the checkout: PYTHONPATH wins
    err = result.stderr
    seconds = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", err).group(1)
    parts = [float(p) for p in seconds.split(":")]
    wall = parts[-1] + 60 * parts[-2] + (3600 * parts[-3] if len(parts) == 3 else 0)
    rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", err).group(1)) / 1024
    cpu = sum(float(re.search(rf"{kind} time \(seconds\): (\S+)", err).group(1))
              for kind in ("User", "System"))
    first = next((line for line in err.splitlines() if line.startswith(("warpskin", "Trace"))),
                 err.strip().splitlines()[0] if err.strip() else "")
    return result.returncode, wall, cpu, rss, first[:150]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for the crafted files")
    parser.add_argument("--pythonpath", help="measure this checkout instead (PYTHONPATH)")
    parser.add_argument("--big", action="store_true", help="also the 200 MB cases")
    parser.add_argument("--only", help="run only the cases whose name contains this")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    if args.pythonpath:
        env["PYTHONPATH"] = args.pythonpath
    cases = [("zeros accessor 150M", lambda: zeros_accessor(args.out), ["info"]),
             ("nested JSON 20 MB", lambda: nested_json(args.out, 20), ["info"]),
             ("JSON 100,000 deep", lambda: deep_json(args.out), ["info"]),
             ("200,000 empty nodes", lambda: empty_nodes(args.out), ["info"]),
             ("200,000 empty nodes", lambda: empty_nodes(args.out), ["bake"]),
             ("BVH take 20 MB", lambda: long_take(args.out, 20), ["info"]),
             ("BVH take 20 MB", lambda: long_take(args.out, 20), ["bake"]),
             ("binary .usda", lambda: binary_usda(args.out), ["info"])]
    if args.big:
        cases += [("nested JSON 200 MB", lambda: nested_json(args.out, 200), ["info"]),
                  ("BVH take 200 MB", lambda: long_take(args.out, 200), ["info"]),
                  ("BVH take 200 MB", lambda: long_take(args.out, 200), ["bake"])]
    made: dict[str, Path] = {}
    for name, make, command in cases:
        if args.only and args.only not in name:
            continue
        if name not in made:
            made[name] = make()
        path = made[name]
        argv = [sys.executable, "-m", "warpskin", command[0], str(path)]
        if command[0] == "bake":
            argv += ["-o", str(args.out / (path.stem + ".usda")), "--no-progress"]
        code, wall, cpu, rss, first = measure(argv, env)
        size = path.stat().st_size / 1e6
        print(f"{name:<22} {command[0]:<5} {size:8.2f} MB  exit {code:>3}  {wall:7.2f} s  "
              f"cpu {cpu:7.2f} s  {rss:8.0f} MB  {first}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
