"""Time and peak memory of ``warpskin bake`` on deep rigs (docs/SKINNING.md, issue 22 item 3).

Crafts the files in a temporary folder: a glTF chain of ``--joints`` joints (default 20,000, a
triangle bound to its first and last joints, one rotation channel; ~1.6 MB) and a BVH chain
``--bvh-depth`` joints deep (default 10,000; ~0.9 MB). Then runs, each in a fresh process,
``bake --format points``, ``bake --format skel`` and the default bake of the glTF, and the
default bake of the BVH, and prints wall seconds, peak RSS (GNU time's maximum resident set)
and the exit status with the first line of its output.

    .venv/bin/python tools/deep_rigs.py [--joints 20000] [--bvh-depth 10000] [--limit-gb 6]
    .venv/bin/python tools/deep_rigs.py --pythonpath /path/to/other/warpskin/parent  # before

``--limit-gb`` caps each run's address space (``ulimit -v``), so that a version taking
quadratic memory fails instead of swapping the machine. The load (``uptime``) is printed.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

# the crafted files of the tests (tests/test_hardening_limits.py), made bigger
from test_hardening_limits import chain_bvh, chain_glb  # noqa: E402


def run(args: list[str], limit_gb: float, folder: Path, pythonpath: str | None = None
        ) -> tuple[float, float, float, int, str]:
    """``(wall s, CPU s, peak RSS GB, exit status, first output line)`` of ``warpskin *args``.

    Measured by GNU time (``/usr/bin/time``: elapsed seconds, user + system CPU seconds, less
    dependent on a shared machine's load, and maximum resident set size).
    """
    limit = int(limit_gb * 1024**3)

    def cap() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    report = folder / "time.txt"
    env = dict(os.environ, **({"PYTHONPATH": pythonpath} if pythonpath else {}))
    done = subprocess.run(["/usr/bin/time", "-o", str(report), "-f", "%e %U %S %M", sys.executable,
                           "-m", "warpskin", *args, "--no-progress"], capture_output=True,
                          text=True, preexec_fn=cap, env=env, cwd=folder)
    seconds, user, system, kilobytes = report.read_text().split()[-4:]
    text = (done.stdout + done.stderr).strip().splitlines()
    first = next((line for line in text if not line.startswith(("Warp", "Command"))), "")
    return (float(seconds), float(user) + float(system), int(kilobytes) / 1024**2,
            done.returncode, first[:150])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--joints", type=int, default=20_000)
    parser.add_argument("--bvh-depth", type=int, default=10_000)
    parser.add_argument("--limit-gb", type=float, default=6.0)
    parser.add_argument("--only", help="run only the cases whose name contains this")
    parser.add_argument("--pythonpath", help="PYTHONPATH of the bakes: another warpskin "
                        "version (e.g. an extracted older commit) to compare with")
    args = parser.parse_args()
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        glb = chain_glb(folder / "chain.glb", args.joints)
        bvh = chain_bvh(folder / "deep.bvh", args.bvh_depth, frame_time=0.0333333)
        cases = [
            (f"glTF chain {args.joints}, points", [str(glb), "--format", "points"], ".usdc"),
            (f"glTF chain {args.joints}, skel", [str(glb), "--format", "skel"], ".usdc"),
            (f"glTF chain {args.joints}, default", [str(glb)], ".usdc"),
            (f"BVH chain {args.bvh_depth}, default", [str(bvh)], ".usda"),
        ]
        print(f"{'case':<32} {'wall s':>8} {'CPU s':>8} {'peak GB':>8} {'exit':>4}  output")
        for k, (name, bake, suffix) in enumerate(cases):
            if args.only and args.only not in name:
                continue
            out = folder / f"out{k}{suffix}"
            seconds, cpu, peak, code, first = run(["bake", *bake, "-o", str(out)], args.limit_gb,
                                             folder, args.pythonpath)
            size = f" ({out.stat().st_size / 1e6:.1f} MB)" if out.exists() else ""
            print(f"{name:<32} {seconds:8.2f} {cpu:8.2f} {peak:8.2f} {code:>4}  {first}{size}",
                  flush=True)
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")


if __name__ == "__main__":
    main()
