"""SIGINT and SIGTERM at many points of a loop of bakes leave no temporary file behind.

A child process bakes again and again (a one-file take and a chunked one, in turn); for each
bake the test sends it one signal after a delay drawn over the bake's duration, half of them
aimed at USD's save (its window measured by a first bake). After each, the folder must hold only
complete outputs: no temporary (``.name.*``: warpskin's or USD's own), and a chunk folder holding
exactly the chunks its take reads.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

CHILD = textwrap.dedent('''
    import json, signal, sys, time
    from pathlib import Path

    import warp as wp
    wp.config.quiet = True

    import numpy as np
    from pxr import Usd

    import warpskin.usd.bake as bake
    from warpskin import Mesh, Timeline
    from warpskin.atomic import raise_on_interrupts
    from warpskin.deform.rigid import Rotate
    from warpskin.scene import Scene
    from warpskin.scenes import data_path

    folder = Path(sys.argv[1])
    SIGNALS = {signal.SIGINT, signal.SIGTERM}
    raise_on_interrupts()  # the command line's handlers
    window = []
    real_save = bake.save_stage

    def timed_save(*args):
        window.append(time.perf_counter())
        real_save(*args)
        window.append(time.perf_counter())

    bake.save_stage = timed_save

    def scene():
        s = Scene("cow", timeline=Timeline(30, 24.0))
        s.add(Mesh.load(data_path("cow.off")), deformers=[Rotate(lambda t: t, (0, 1, 0))])
        return s

    def run(k):
        if k % 2 == 0:
            bake.bake_scene(scene(), folder / "good.usda", device="cpu")
        else:  # chunked: about 6 chunks
            s = scene()
            bake.bake_scene(s, folder / "take.usda", device="cpu",
                            memory_budget=6 * bake.memory_frame_bytes(s, "points"))

    run(0)  # loads the kernels
    window.clear()
    start = time.perf_counter()
    run(0)
    total = time.perf_counter() - start
    print("ready", json.dumps([total, window[0] - start, window[1] - start]), flush=True)
    signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    k = 0
    for line in sys.stdin:
        if line.strip() == "quit":
            break
        k += 1
        status, where = "done", []
        try:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)
            print("start", flush=True)
            run(k)
            signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
        except KeyboardInterrupt as exc:
            signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
            status = type(exc).__name__
            tb, where = exc.__traceback__, []
            while tb is not None:
                where.append(tb.tb_frame.f_code.co_name)
                tb = tb.tb_next
        else:  # the signal comes after the bake: take it off the queue
            if signal.sigtimedwait(SIGNALS, 5.0) is None:
                status = "lost"  # it was raised and swallowed inside the bake
        files = sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))
        frames = {}
        for name in ("good.usda", "take.usda"):
            if (folder / name).exists():
                stage = Usd.Stage.Open(str(folder / name))
                attr = stage.GetAttributeAtPath("/cow/cow/mesh.points")
                frames[name] = len(attr.GetTimeSamples())
                if name == "take.usda":  # the files it reads: sublayer, manifest, clips
                    clips = Usd.ClipsAPI(stage.GetPrimAtPath("/cow"))
                    paths = list(stage.GetRootLayer().subLayerPaths)
                    paths.append(clips.GetClipManifestAssetPath("default").path)
                    paths += [a.path for a in clips.GetClipAssetPaths("default")]
                    frames["take_files"] = sorted(str(Path(p)) for p in paths)
        print("report", json.dumps({"status": status, "where": where, "files": files,
                                    "frames": frames}), flush=True)
''')


def _read(process, prefix: str) -> str:
    """The rest of the child's next line starting with ``prefix`` (Warp's banner skipped)."""
    while True:
        line = process.stdout.readline()
        assert line, process.stderr.read()
        if line.startswith(prefix):
            return line[len(prefix):].strip()


@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="needs POSIX signal masks")
def test_interrupts_anywhere_in_a_loop_of_bakes_leave_no_temporaries(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    script = tmp_path / "child.py"
    script.write_text(CHILD, encoding="utf-8")
    process = subprocess.Popen([sys.executable, str(script), str(out)], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=dict(os.environ))
    try:
        total, save_start, save_end = json.loads(_read(process, "ready"))
        rng = np.random.default_rng(18)
        reports = []
        deadline = time.monotonic() + 35.0
        k = 0
        while time.monotonic() < deadline and k < 60:
            k += 1
            if k % 2 == 1:  # aimed at the save (and the rename after it)
                delay = rng.uniform(save_start - 0.02, save_end + 0.02)
            else:
                delay = rng.uniform(0.0, 1.2 * total)
            process.stdin.write("go\n")
            process.stdin.flush()
            _read(process, "start")
            time.sleep(max(delay, 0.0))
            process.send_signal(signal.SIGINT if k % 3 else signal.SIGTERM)
            report = json.loads(_read(process, "report"))
            reports.append(report)
            assert report["status"] != "lost", report
            files = report["files"]
            assert not [f for f in files if os.path.basename(f).startswith(".")], report
            chunks = {f for f in files if f.startswith("take.chunks/")}
            take_files = set(report["frames"].get("take_files", [])) - {"take.usda"}
            assert chunks == take_files, report  # exactly the chunks the take reads
            assert set(files) - chunks <= {"good.usda", "take.usda", "take.chunks"}, report
            for name in ("good.usda", "take.usda"):
                if name in report["frames"]:
                    assert report["frames"][name] == 30, report
        process.stdin.write("quit\n")
        process.stdin.flush()
        assert process.wait(timeout=30) == 0, process.stderr.read()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    statuses = [r["status"] for r in reports]
    assert len(reports) >= 20
    assert statuses.count("KeyboardInterrupt") and statuses.count("Terminated")
    # held back over a save, a rename or the stitching, and delivered after it
    deferred = [r for r in reports if "_deliver" in r["where"]]
    assert deferred, "no signal landed inside a save"
    print(f"{len(reports)} interrupts: {len(deferred)} deferred, "
          f"{statuses.count('done')} after the bake, "
          f"{len(reports) - len(deferred) - statuses.count('done')} while evaluating/writing")
