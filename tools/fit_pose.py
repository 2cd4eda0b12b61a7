"""Fit the shared human's pose by gradient descent through FK + LBS (wp.Tape gradients).

Two examples (docs/MOTION_IK.md):

* ``points`` — every one of the human's 3,014 skinned points at a frame of its own clip is a
  target; the fit starts from the rest pose and optimizes every joint's rotation and the
  root's translation (:func:`warpskin.motion.fit_pose`, L-BFGS on the tape's gradients, or
  ``--method gradient``: Adam). The pose is recovered when the largest point error is below
  1e-4 of the mesh's diagonal.
* ``markers`` — only ``--markers`` points (spread over the body by farthest-point sampling)
  have targets, as a mocap solver sees a marker set; a small pull toward the rest pose
  (``--regularization``) picks one pose among those that fit. Reported: the markers' error
  and the error of every point (which the markers do not pin down entirely).

    python tools/fit_pose.py --device cpu --time 1.0 --json fit.json
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from motion_data import load_quietly, rigged, write_json  # noqa: E402


def farthest_points(points: np.ndarray, count: int) -> np.ndarray:
    """``count`` indices of ``points`` spread by farthest-point sampling (from the highest)."""
    chosen = [int(np.argmax(points[:, 1]))]
    distance = np.linalg.norm(points - points[chosen[0]], axis=1)
    for _ in range(count - 1):
        chosen.append(int(np.argmax(distance)))
        distance = np.minimum(distance, np.linalg.norm(points - points[chosen[-1]], axis=1))
    return np.array(chosen)


def run(args) -> dict:
    import warp as wp

    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    wp.init()
    from warpskin.motion import PoseModel, fit_pose

    human = load_quietly(args.human)
    model = PoseModel.from_character(human, device=args.device)
    clip = human.clip(args.clip)
    target = model.points_at(clip.animation.sample_local(args.time))
    rest = model.points_at(human.skeleton.rest_local)
    diagonal = float(np.linalg.norm(rest.max(0) - rest.min(0)))
    out = {"device": args.device, "clip": clip.name, "time": args.time,
           "points": model.vertex_count, "joints": human.joint_count, "diagonal_m": diagonal,
           "rest_error_over_diagonal": float(np.linalg.norm(rest - target, axis=1).max()
                                             / diagonal),
           "load_average": os.getloadavg(),
           "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    if "points" in args.examples:
        start = time.perf_counter()
        fit = fit_pose(model, target, iterations=args.evaluations, method=args.method,
                       learning_rate=args.learning_rate, tolerance=1e-4 * diagonal)
        out["points_fit"] = {
            "method": args.method, "evaluations": fit.evaluations,
            "seconds": time.perf_counter() - start,
            "max_error_over_diagonal": fit.max_error / diagonal,
            "rms_error_over_diagonal": fit.rms_error / diagonal,
            "recovered": bool(fit.max_error <= 1e-4 * diagonal)}
        print(f"points:  {fit.evaluations} evaluations, {out['points_fit']['seconds']:.1f} s, "
              f"max error {fit.max_error / diagonal:.2e} of the diagonal", flush=True)
    if "markers" in args.examples:
        markers = farthest_points(rest, args.markers)
        model.set_pose(human.skeleton.rest_local)
        start = time.perf_counter()
        fit = fit_pose(model, target[markers], vertices=markers, iterations=args.evaluations,
                       regularization=args.regularization, tolerance=1e-4 * diagonal)
        model.forward()
        every = np.linalg.norm(model.points_numpy() - target, axis=1)
        out["marker_fit"] = {
            "markers": len(markers), "evaluations": fit.evaluations,
            "seconds": time.perf_counter() - start, "regularization": args.regularization,
            "marker_max_error_over_diagonal": fit.max_error / diagonal,
            "all_points_max_error_over_diagonal": float(every.max() / diagonal),
            "all_points_rms_error_over_diagonal": float(np.sqrt((every**2).mean()) / diagonal)}
        print(f"markers: {len(markers)} markers, {fit.evaluations} evaluations, marker error "
              f"{fit.max_error / diagonal:.2e}, all points {every.max() / diagonal:.2e} of the "
              "diagonal", flush=True)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--human", type=Path, default=None,
                        help="default: the shared bcn_human.glb")
    parser.add_argument("--clip", default=None)
    parser.add_argument("--time", type=float, default=1.0, help="clip time of the target")
    parser.add_argument("--method", choices=["lbfgs", "gradient"], default="lbfgs")
    parser.add_argument("--learning-rate", type=float, default=0.01)
    parser.add_argument("--evaluations", type=int, default=3000)
    parser.add_argument("--markers", type=int, default=40)
    parser.add_argument("--regularization", type=float, default=1e-6)
    parser.add_argument("--examples", nargs="*", default=["points", "markers"],
                        choices=["points", "markers"])
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    args.human = args.human or rigged("bcn_human.glb")
    out = run(args)
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
