"""Retargeting benchmark: CMU 01_01 (31 joints, 2,752 frames at 120 fps) onto the shared human.

Side by side, on the CPU (numpy float64):

* ``warpskin.motion.retarget`` — :class:`warpskin.motion.Retargeter` set-up (joint map, rest
  alignments) plus :meth:`~warpskin.motion.Retargeter.clip`: sampling the source for all
  frames at once, the vectorized per-frame math, and building the target clip's keys;
* ``frame by frame`` — the same math (:meth:`Retargeter.target_samples`) called once per frame
  on a one-frame sample, the source sampled by :meth:`SkeletonAnimation.sample_trs`: what a
  per-frame loop costs (the ratio is what vectorizing over frames buys).

Also the load times of the two files. Figures: median of ``--repeat`` runs, seconds.

    python tools/bench_retarget.py --json out.json
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from motion_data import load_quietly, rigged, write_json  # noqa: E402


def timed(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--json", help="write the figures here")
    args = parser.parse_args()
    from warpskin.importers import load_character
    from warpskin.motion import Retargeter
    from warpskin.motion.sampling import ClipSamples

    load_bvh, cmu = timed(lambda: load_character(rigged("cmu_01_01.bvh")), args.repeat)
    load_glb, human = timed(lambda: load_quietly(rigged("bcn_human.glb")), args.repeat)
    clip = cmu.clips[0]
    frames = clip.default_frames(clip.frame_rate)
    setup, retargeter = timed(lambda: Retargeter(cmu, human), args.repeat)
    whole, _ = timed(lambda: Retargeter(cmu, human).clip(), args.repeat)

    def frame_by_frame():
        skel = cmu.skeleton
        for k in range(frames):
            t, r, s = clip.animation.sample_trs(k / clip.frame_rate)
            one = ClipSamples(skel, np.array([k / clip.frame_rate]), t[None], r[None], s[None])
            retargeter.target_samples(one)

    loop, _ = timed(frame_by_frame, max(1, args.repeat // 3))
    figures = {
        "frames": frames, "source_joints": cmu.joint_count, "target_joints": human.joint_count,
        "load_bvh_s": load_bvh, "load_glb_s": load_glb, "setup_s": setup,
        "retarget_s": whole, "frame_by_frame_s": loop, "ratio": loop / whole,
        "load": os.getloadavg()[0],
    }
    for key, value in figures.items():
        print(f"{key:18s} {value:.4g}" if isinstance(value, float) else f"{key:18s} {value}")
    if args.json:
        write_json(args.json, figures)


if __name__ == "__main__":
    main()
