"""What the command line and the batch tell the user: bytes, warnings, disk space, progress.

Shared by :mod:`warpskin.cli` and :mod:`warpskin.batch` (the batch never imports the CLI).
"""

from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path

from .errors import OutputError

__all__ = ["ProgressBar", "format_bytes", "free_bytes", "require_free_space", "show_warning"]


def format_bytes(n: int) -> str:
    """A byte count in decimal units (1 kB = 1000 B, 1 MB = 10⁶ B), as in docs/LAB.md."""
    value = float(n)
    for unit in ("B", "kB", "MB"):
        if value < 1000:
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1000
    return f"{value:.1f} GB"


def show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A ``warnings.showwarning`` printing ``warpskin: warning: <message>`` on stderr."""
    print(f"warpskin: warning: {message}", file=sys.stderr)


def free_bytes(output: str | Path) -> tuple[Path, int | None]:
    """``(folder, free bytes)`` of the file system ``output`` will be written to.

    The folder is the nearest existing ancestor of ``output``'s folder (a bake creates missing
    folders); free is None when the file system cannot be asked.
    """
    folder = Path(output).parent  # "." for a bare file name
    existing = folder.absolute()
    while not existing.is_dir() and existing != existing.parent:
        existing = existing.parent
    try:
        return folder, shutil.disk_usage(existing).free
    except OSError:
        return folder, None


def require_free_space(output: str | Path, need: int, what: str) -> None:
    """Refuse writing about ``need`` bytes to ``output`` when its file system has less free.

    Args:
        output: The file to be written.
        need: Estimated bytes.
        what: What needs them, for the message (``"25 frames of 3 vertices"``).

    Raises:
        OutputError: ``<output>: <what> need about <need>, but <folder> has only <free> free``.
    """
    folder, free = free_bytes(output)
    if free is not None and need > free:
        raise OutputError(f"{output}: {what} need about {format_bytes(need)}, but {folder} has "
                          f"only {format_bytes(free)} free")


class ProgressBar:
    """A one-line progress bar on stderr, shown only on a terminal and after one second."""

    def __init__(self, label: str, *, enabled: bool = True, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = enabled and self.stream.isatty()
        self.label = label
        self.start = time.perf_counter()
        self.shown = False

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        if elapsed < 1.0 and done < total:
            return
        if not self.shown and done == total:
            return
        width = 30
        filled = int(width * done / max(total, 1))
        bar = "#" * filled + "-" * (width - filled)
        self.stream.write(f"\r{self.label} [{bar}] {done}/{total} frames {elapsed:5.1f} s")
        self.shown = True
        if done == total:
            self.stream.write("\n")
        self.stream.flush()
