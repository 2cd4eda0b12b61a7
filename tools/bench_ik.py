"""IK benchmark: two-bone IK throughput, crowd foot locking per frame, general IK, pose fitting.

Cases (``--device cpu`` or ``cuda:0``):

* ``two-bone IK`` — :class:`warpskin.motion.TwoBoneIK` over ``N`` poses of the shared human,
  both legs and both arms (``4 N`` chains in one launch); side by side with the numpy float64
  reference (:func:`warpskin.motion.two_bone_ik_reference`, a Python loop over chains): chains
  per second and the ratio;
* ``crowd foot locking`` — :class:`warpskin.motion.CrowdFootLock` on ``--instances`` humans
  (default 1,000) playing the human's clip: ms per frame for the crowd's pose (sampling + FK,
  2 launches), the lock (pins + IK + FK, 3 launches), the whole locked frame (pose, lock, LBS)
  against the unlocked frame;
* ``foot locking CMU 01_01`` — :func:`warpskin.motion.lock_feet` on the whole BVH clip (2,752
  frames: device sampling, one launch per frame; one FK, one IK, one FK launch over all
  frames), seconds and sliding before / after; the same for the clip retargeted onto the
  shared human (``--skip twobone crowd solver gradient`` runs only these two);
* ``general IK`` — :func:`warpskin.motion.solve_ik`, both hands of the human to targets
  (Jacobians from ``wp.Tape``): ms per solve and iterations;
* ``pose gradient`` — :class:`warpskin.motion.PoseModel` forward + backward over the human's
  3,014 points (ms), and :func:`warpskin.motion.fit_pose` from rest to a frame of the clip
  (evaluations, seconds, error / diagonal).

    python tools/bench_ik.py --device cpu --json out.json
    python tools/bench_ik.py --device cuda:0 --instances 1000 --json out.json
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
from bench_crowd import lscpu_model, timed  # noqa: E402
from motion_data import load_quietly, rigged, write_json  # noqa: E402


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--instances", type=int, default=1000, help="crowd instances")
    parser.add_argument("--poses", type=int, default=1000, help="poses of the two-bone case")
    parser.add_argument("--reference-chains", type=int, default=400,
                        help="chains timed through the numpy reference")
    parser.add_argument("--frames", type=int, default=20, help="timed frames / repetitions")
    parser.add_argument("--cmu-frames", type=int, default=None, help="frames of CMU 01_01")
    parser.add_argument("--fit-evaluations", type=int, default=3000)
    parser.add_argument("--skip", nargs="*", default=[], choices=["twobone", "crowd", "cmu",
                                                                  "solver", "gradient"])
    parser.add_argument("--json", type=Path, default=None)
    return parser.parse_args(argv)


def human():
    return load_quietly(rigged("bcn_human.glb"))


def limb_chains(skeleton):
    from warpskin.motion import TwoBoneChain

    ends = ["B_Ankle_Left", "B_Ankle_Right", "B_Hand_Left", "B_Hand_Right"]
    return [TwoBoneChain.from_end(skeleton, e) for e in ends]


def bench_two_bone(args, device, sync, character, rows):
    import warp as wp

    from warpskin.motion import TwoBoneIK, two_bone_ik_reference
    from warpskin.motion.ik import FlatPoses

    skel = character.skeleton
    chains = limb_chains(skel)
    clip = character.clips[0]
    times = np.linspace(0.0, clip.duration, args.poses)
    local = np.stack([clip.animation.sample_local(float(t)) for t in times])
    poses = FlatPoses.upload(skel, local, device)
    poses.forward()
    world = poses.world.numpy().reshape(local.shape).astype(np.float64)
    rng = np.random.default_rng(0)
    targets = np.stack([[world[i, c.end, :3, 3] for c in chains] for i in range(len(local))])
    targets += rng.normal(0, 0.05, targets.shape)
    solver = TwoBoneIK(skel, chains, joint_start=poses.joint_start, device=device)
    solver.targets.assign(targets.reshape(-1, 3).astype(np.float32))
    saved = wp.clone(poses.local)

    def ik(_):
        solver.apply(poses.world, poses.local)

    def ik_fk(_):
        solver.apply(poses.world, poses.local)
        poses.forward()

    count = solver.count
    seconds = timed(ik, sync, args.frames)
    rows.append(row("two-bone IK (1 launch)", seconds, count, "chains"))
    rows.append(row("two-bone IK + FK (2 launches)", timed(ik_fk, sync, args.frames), count,
                    "chains"))
    wp.copy(poses.local, saved)
    poses.forward()
    solver.apply(poses.world, poses.local)
    device_local = poses.local.numpy().reshape(local.shape)
    n = min(args.reference_chains, count)
    start = time.perf_counter()
    worst = 0.0
    for k in range(n):
        i, c = divmod(k, len(chains))
        out = two_bone_ik_reference(skel, local[i], chains[c], targets[i, c])
        joints = list(chains[c].joints)
        worst = max(worst, float(np.abs(out[joints] - device_local[i, joints]).max()))
    ref_seconds = (time.perf_counter() - start) / n * count
    rows.append(row("numpy float64 reference (loop)", ref_seconds, count, "chains",
                    f"{n} chains timed, scaled; ratio ×{ref_seconds / seconds:.0f}; "
                    f"max |Δlocal| {worst:.1e}"))


def bench_crowd_lock(args, device, sync, character, rows):
    from bench_crowd import make_crowd

    from warpskin.crowd import CrowdRig
    from warpskin.motion import CrowdFootLock

    rig = CrowdRig.from_character(character, name="human")
    crowd, _ = make_crowd(rig, args.instances)
    crowd.normals = False
    model = crowd.finalize(device)
    start = time.perf_counter()
    lock = CrowdFootLock(model)
    setup = time.perf_counter() - start
    fps = 30.0
    chains = lock.solver.count
    rows.append(row("crowd pose (sample + FK)", timed(lambda f: model.pose(f / fps), sync,
                                                      args.frames), chains, "legs",
                    f"{args.instances} instances"))
    rows.append(row("crowd lock (pins + IK + FK)", timed(lambda f: lock.lock(f / fps), sync,
                                                         args.frames), chains, "legs",
                    f"3 launches; setup {setup:.2f} s"))
    rows.append(row("crowd frame, feet locked", timed(lambda f: lock.step(f / fps), sync,
                                                      args.frames), chains, "legs",
                    "6 launches, LBS of every vertex included"))
    rows.append(row("crowd frame, unlocked", timed(lambda f: model.step(f / fps), sync,
                                                   args.frames), chains, "legs", "3 launches"))


def bench_cmu(args, device, rows, result):
    import warp as wp

    from warpskin.importers import load_character
    from warpskin.motion import lock_feet, retarget
    from warpskin.motion.footlock import sample_poses

    walk = load_character(rigged("cmu_01_01.bvh"))
    lock_feet(walk, frames=10, device=device)  # compile / load the kernels
    start = time.perf_counter()
    out = lock_feet(walk, frames=args.cmu_frames, device=device)
    seconds = time.perf_counter() - start
    frames = out.local.shape[0]
    clip = walk.clips[0]
    start = time.perf_counter()
    sample_poses(clip.animation, clip.timeline(frames=frames), device)  # lock_feet's first step
    wp.synchronize_device(device)
    sampling = time.perf_counter() - start
    rows.append(row("foot locking CMU 01_01 (whole clip)", seconds, frames, "frames",
                    f"of which clip sampling {sampling:.2f} s (one launch per frame)"))
    result["cmu_01_01"] = {"frames": frames, "seconds": seconds, "sampling_seconds": sampling,
                           **lock_figures(out)}
    # CMU 01_01 retargeted onto the shared human (issue 19 items 1 and 3)
    human = load_quietly(rigged("bcn_human.glb"))
    on_human = retarget(walk, human)
    start = time.perf_counter()
    out = lock_feet(human, on_human, frames=args.cmu_frames, device=device)
    seconds = time.perf_counter() - start
    rows.append(row("foot locking CMU 01_01 on the human", seconds, out.local.shape[0],
                    "frames", "retargeted clip"))
    result["cmu_01_01_on_human"] = {"frames": out.local.shape[0], "seconds": seconds,
                                    **lock_figures(out)}


def lock_figures(out) -> dict:
    """Contacts and sliding of a :class:`~warpskin.motion.FootLockResult`, JSON-ready."""
    contacts = out.contacts
    seconds = contacts.contact.sum(axis=0) / contacts.fps
    return {
        "feet": contacts.feet,
        "contacts": [len(contacts.intervals(k)) for k in range(len(contacts.feet))],
        "contact_fraction": contacts.contact.mean(axis=0).tolist(),
        "sliding_before_leg_lengths": out.sliding_before.tolist(),
        "sliding_after_leg_lengths": out.sliding_after.tolist(),
        "sliding_before_leg_per_s": (out.sliding_before / seconds).tolist(),
        "sliding_after_leg_per_s": (out.sliding_after / seconds).tolist(),
        "pin_error_over_leg": (out.pin_error / contacts.leg_length).tolist(),
        "leg_length_m": contacts.leg_length.tolist(),
    }


def bench_solver(args, device, character, rows, result):
    from warpskin.motion import IKTarget, solve_ik

    skel = character.skeleton
    local = character.clips[0].animation.sample_local(1.0)
    world = skel.world_transforms(local)
    targets = [IKTarget("B_Hand_Left", position=world[skel.index("B_Hand_Left"), :3, 3]
                        + [0.1, 0.15, 0.1]),
               IKTarget("B_Hand_Right", position=world[skel.index("B_Hand_Right"), :3, 3]
                        + [-0.05, 0.2, 0.1])]
    solve_ik(skel, local, targets, device=device)
    samples, result_ik = [], None
    for _ in range(max(3, args.frames // 4)):
        start = time.perf_counter()
        result_ik = solve_ik(skel, local, targets, device=device)
        samples.append(time.perf_counter() - start)
    rows.append(row("general IK (2 hands, DLS)", statistics.median(samples), 1, "solves",
                    f"{result_ik.iterations} iterations, error "
                    f"{result_ik.position_error.max():.1e} m"))
    result["general_ik"] = {"iterations": result_ik.iterations,
                            "position_error_m": result_ik.position_error.tolist()}
    n = max(2, min(args.poses, 100))
    clip = character.clips[0]
    poses = np.stack([clip.animation.sample_local(float(t))
                      for t in np.linspace(0.0, clip.duration, n)])
    hands = [skel.index("B_Hand_Left"), skel.index("B_Hand_Right")]
    goals = np.stack([skel.world_transforms(p)[hands, :3, 3] for p in poses])
    goals += np.array([[0.1, 0.15, 0.1], [-0.05, 0.2, 0.1]])
    batch_targets = [IKTarget("B_Hand_Left", position=goals[:, 0]),
                     IKTarget("B_Hand_Right", position=goals[:, 1])]
    start = time.perf_counter()
    batch = solve_ik(skel, poses, batch_targets, device=device)
    seconds = time.perf_counter() - start
    rows.append(row(f"general IK, {n} poses together", seconds, n, "poses",
                    f"{batch.iterations} iterations, error {batch.position_error.max():.1e} m"))


def bench_gradient(args, device, sync, character, rows, result):
    from warpskin.motion import PoseModel, fit_pose

    model = PoseModel.from_character(character, device=device)
    target = model.points_at(character.clips[0].animation.sample_local(1.0))
    seed = np.ones((model.vertex_count, 3))

    def step(_):
        model.forward()
        model.gradients({model.points: seed})

    rows.append(row("pose gradient (FK + LBS, fwd + bwd)", timed(step, sync, args.frames),
                    model.vertex_count, "points"))
    rest = model.points_at(character.skeleton.rest_local)
    diagonal = float(np.linalg.norm(rest.max(0) - rest.min(0)))
    start = time.perf_counter()
    fit = fit_pose(model, target, iterations=args.fit_evaluations, tolerance=1e-4 * diagonal)
    seconds = time.perf_counter() - start
    rows.append(row("fit human rest -> clip frame (L-BFGS)", seconds, 1, "fits",
                    f"{fit.evaluations} evaluations, max error {fit.max_error / diagonal:.1e}"
                    " of the diagonal"))
    result["fit"] = {"evaluations": fit.evaluations, "seconds": seconds,
                     "max_error_over_diagonal": fit.max_error / diagonal,
                     "rms_error_over_diagonal": fit.rms_error / diagonal}


def row(case: str, seconds: float, count: int, unit: str, note: str = "") -> dict:
    print(f"{case:40s} {1e3 * seconds:10.3f} ms {count / seconds:14.1f} {unit}/s {note}",
          flush=True)
    return {"case": case, "ms": 1e3 * seconds, "count": count, "unit": unit,
            "per_second": count / seconds, "note": note}


def run(args) -> dict:
    import warp as wp

    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    wp.init()
    import warpskin.launch as launch

    device = wp.get_device(args.device)

    def sync():
        wp.synchronize_device(device)

    result = {"device": str(device), "device_name": lscpu_model() if device.is_cpu
              else device.name, "cpu_threads": launch.cpu_thread_count(),
              "load_average_before": os.getloadavg(), "warp": wp.__version__,
              "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "rows": []}
    character = human()
    rows = result["rows"]
    if "twobone" not in args.skip:
        bench_two_bone(args, device, sync, character, rows)
    if "crowd" not in args.skip:
        bench_crowd_lock(args, device, sync, character, rows)
    if "cmu" not in args.skip:
        bench_cmu(args, device, rows, result)
    if "solver" not in args.skip:
        bench_solver(args, device, character, rows, result)
    if "gradient" not in args.skip:
        bench_gradient(args, device, sync, character, rows, result)
    result["load_average_after"] = os.getloadavg()
    return result


def main(argv=None) -> int:
    args = parse_args(argv)
    result = run(args)
    if args.json:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
