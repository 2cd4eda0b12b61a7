"""Figure of foot locking on CMU 01_01: the left foot's drift during contacts, before and after.

Writes ``docs/img/footlock_cmu.png``: for the first ``--frames`` frames, the left foot's
horizontal distance from its contact's pin (0 where it does not slide) and its height, before
and after :func:`warpskin.motion.lock_feet`, contacts shaded.

    python tools/plot_footlock.py --frames 900
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("WARPSKIN_SHARED_DATA") or ROOT.parent / "shared" / "data")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=900)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "footlock_cmu.png")
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from warpskin.atomic import atomic_write_path
    from warpskin.character import load_character
    from warpskin.motion import lock_feet
    from warpskin.motion.footlock import pin_targets

    walk = load_character(SHARED / "rigged" / "cmu_01_01.bvh")
    result = lock_feet(walk, device="cpu")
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
    top.set_title("CMU 01_01, LeftFoot: sliding "
                  f"{result.sliding_before[0]:.2f} → {result.sliding_after[0]:.1e} leg lengths")
    fig.tight_layout()
    with atomic_write_path(args.out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
