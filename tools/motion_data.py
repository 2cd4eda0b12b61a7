"""What the motion tools share: the shared data folder, quiet character loading, JSON output.

Used by ``bench_retarget.py``, ``bench_ik.py``, ``motion_figures.py``, ``plot_footlock.py`` and
``fit_pose.py``.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def shared_data() -> Path:
    """The shared data folder: ``$WARPSKIN_SHARED_DATA``, else ``../shared/data`` near the tree."""
    env = os.environ.get("WARPSKIN_SHARED_DATA")
    for candidate in ([Path(env)] if env else []) + [ROOT.parent / "shared" / "data",
                                                      ROOT.parents[1] / "shared" / "data"]:
        if (candidate / "rigged").is_dir():
            return candidate
    raise SystemExit("shared data not found: set WARPSKIN_SHARED_DATA")


def rigged(name: str) -> Path:
    """``shared_data() / "rigged" / name``."""
    return shared_data() / "rigged" / name


def load_quietly(path: Path):
    """A character loaded without its import warnings (materials are not imported ...)."""
    from warpskin.importers import load_character

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_character(path)


def write_json(path: Path | str, value) -> None:
    """``value`` as indented JSON, written atomically (temp file, then rename)."""
    from warpskin.atomic import atomic_write_path

    with atomic_write_path(Path(path)) as tmp:
        tmp.write_text(json.dumps(value, indent=2) + "\n")
