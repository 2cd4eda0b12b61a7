"""Figure of foot locking on CMU 01_01: the left foot's drift during contacts, before and after.

Writes ``docs/img/footlock_cmu.png``: for the first ``--frames`` frames, the left foot's
horizontal distance from its contact's pin (0 where it does not slide) and its height, before
and after :func:`warpskin.motion.lock_feet`, contacts shaded. With ``--onto-human`` the clip is
first retargeted onto the shared human (:func:`warpskin.motion.retarget`) and the human's
left ankle is plotted (``docs/img/footlock_cmu_human.png``).

    python tools/plot_footlock.py --frames 900
    python tools/plot_footlock.py --frames 900 --onto-human --out docs/img/footlock_cmu_human.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
from motion_data import load_quietly, rigged  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=900)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "footlock_cmu.png")
    parser.add_argument("--onto-human", action="store_true",
                        help="lock the clip retargeted onto the shared human")
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from warpskin.atomic import atomic_write_path
    from warpskin.importers import load_character
    from warpskin.motion import lock_feet, retarget
    from warpskin.motion.footlock import pin_targets

    walk = load_character(rigged("cmu_01_01.bvh"))
    if args.onto_human:
        human = load_quietly(rigged("bcn_human.glb"))
        result = lock_feet(human, retarget(walk, human), device="cpu")
        title = "CMU 01_01 on the shared human"
    else:
        result = lock_feet(walk, device="cpu")
        title = "CMU 01_01"
    contacts = result.contacts
    pins, weights = pin_targets(contacts, 3)
    frames = np.arange(min(args.frames, len(result.times)))
    leg = contacts.leg_length[0]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    for a, b in contacts.intervals(0):
        if a < frames[-1]:
            for ax in (top, bottom):
                ax.axvspan(a, min(b, frames[-1]), color="0.9", lw=0)
    planted = np.where(weights[frames, 0] >= 1.0, 1.0, np.nan)
    for name, pos, style in (("clip", contacts.positions, "C3"),
                             ("locked", result.positions_after, "C0")):
        drift = np.linalg.norm(np.delete(pos[frames, 0] - pins[frames, 0], contacts.up, -1),
                               axis=-1) / leg
        top.plot(frames, drift * planted, style, label=name)
        bottom.plot(frames, pos[frames, 0, contacts.up] / leg, style, label=name)
    top.set_ylabel("drift from pin / leg")
    bottom.set_ylabel("foot height / leg")
    bottom.set_xlabel("frame (120 fps); grey: contacts")
    top.legend()
    top.set_title(f"{title}, {contacts.feet[0]}: sliding "
                  f"{result.sliding_before[0]:.2f} → {result.sliding_after[0]:.1e} leg lengths")
    fig.tight_layout()
    with atomic_write_path(args.out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
