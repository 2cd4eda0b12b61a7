"""Write outputs atomically: to a temporary file in the destination folder, then rename."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import OutputError

__all__ = ["TEMPORARY_PART", "Terminated", "atomic_write_path", "raise_on_sigterm"]

#: Regular expression of the random part of a temporary name (``tempfile.mkstemp``'s eight
#: characters): :class:`atomic_write_path` writes ``.<stem>.<random><suffix>`` beside the output.
TEMPORARY_PART = r"[a-z0-9_]{8}"


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived (see :func:`raise_on_sigterm`).

    A ``KeyboardInterrupt``, so that everything cleaning up after Ctrl-C (``finally`` blocks,
    :class:`atomic_write_path` removing its temporary file) does so after ``kill`` too.
    """


def _raise_terminated(signum, frame) -> None:
    raise Terminated(f"terminated by signal {signum}")


def raise_on_sigterm():
    """Make SIGTERM raise :class:`Terminated` in the main thread instead of ending the process.

    SIGTERM is what ``kill``, Dask and job schedulers send; by default it ends Python at once,
    leaving the temporary file of a write in progress behind.

    Returns:
        The previous handler (to restore with ``signal.signal``), or None when called off the
        main thread (handlers can only be set there; nothing is changed).
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _raise_terminated)


class atomic_write_path:  # noqa: N801 - used like open()
    """Context manager yielding a temporary path that is renamed onto ``path`` on success.

    On an exception the temporary file is removed and ``path`` is left as it was.

    Raises:
        OutputError: If the destination folder does not exist or is not writable.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def __enter__(self) -> Path:
        folder = self.path.parent if str(self.path.parent) else Path(".")
        if not folder.is_dir():
            raise OutputError(f"{self.path}: output folder {folder} does not exist")
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=self.path.suffix,
                                       dir=folder)
        except OSError as exc:
            raise OutputError(f"{self.path}: cannot write: {exc.strerror}") from None
        os.close(fd)
        self.tmp = Path(tmp)
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            # mkstemp creates 0600 files: give the output the permissions open() would.
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(self.tmp, 0o666 & ~umask)
            with open(self.tmp, "rb") as written:  # on disk before it replaces the old file
                os.fsync(written.fileno())
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)
