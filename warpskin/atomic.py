"""Write outputs atomically: to a temporary file in the destination folder, then rename.

Interrupts: SIGINT (Ctrl-C) and SIGTERM (:func:`raise_on_sigterm`) become exceptions in the main
thread, which :class:`atomic_write_path` answers by removing its temporary file and every file
whose name starts with the temporary's stem (USD's save writes its own temporary,
``.<name>.<random>.XXXXXX``, beside ours and renames it onto ours). :func:`deferred_signals`
holds the two signals back over a span that must not be cut (a library's save, the rename) and
delivers them right after it.
"""

from __future__ import annotations

import os
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

from .errors import OutputError

__all__ = ["TEMPORARY_PART", "Terminated", "atomic_write_path", "deferred_signals",
           "raise_on_interrupts", "raise_on_sigterm", "remove_temporaries"]

#: Regular expression of the random part of a temporary name (``tempfile.mkstemp``'s eight
#: characters): :class:`atomic_write_path` writes ``.<stem>.<random><suffix>`` beside the output.
TEMPORARY_PART = r"[a-z0-9_]{8}"


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived (see :func:`raise_on_sigterm`).

    A ``KeyboardInterrupt``, so that everything cleaning up after Ctrl-C (``finally`` blocks,
    :class:`atomic_write_path` removing its temporary file) does so after ``kill`` too.
    """


def _in_finalizer(frame) -> bool:
    """Whether ``frame`` runs inside a ``__del__`` (Python ignores what a finalizer raises)."""
    while frame is not None:
        if frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


def _raise_later_if_finalizing(signum: int, frame) -> bool:
    """Send ``signum`` again when ``frame`` is inside a finalizer; True if it was sent.

    A handler raising inside a ``__del__`` (Warp frees its arrays in one, at any allocation)
    would have its exception printed as "Exception ignored" and dropped: the interrupt lost.
    A helper thread sends it again to the main thread a millisecond later
    (``signal.raise_signal`` here would run this handler again at once, recursively); once the
    finalizer has returned, it raises where it can reach the caller.
    """
    if not _in_finalizer(frame):
        return False
    import signal
    import threading

    main = threading.main_thread().ident

    def send_again() -> None:
        time.sleep(0.001)
        signal.pthread_kill(main, signum)

    threading.Thread(target=send_again, name="warpskin-signal", daemon=True).start()
    return True


def _raise_terminated(signum, frame) -> None:
    if not _raise_later_if_finalizing(signum, frame):
        raise Terminated(f"terminated by signal {signum}")


def _raise_interrupted(signum, frame) -> None:
    if not _raise_later_if_finalizing(signum, frame):
        raise KeyboardInterrupt


def raise_on_sigterm():
    """Make SIGTERM raise :class:`Terminated` in the main thread instead of ending the process.

    SIGTERM is what ``kill``, Dask and job schedulers send; by default it ends Python at once,
    leaving the temporary file of a write in progress behind. A signal arriving inside an
    object's finalizer is raised once the finalizer has returned (never dropped).

    Returns:
        The previous handler (to restore with ``signal.signal``), or None when called off the
        main thread (handlers can only be set there; nothing is changed).
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _raise_terminated)


def raise_on_interrupts() -> dict:
    """:func:`raise_on_sigterm`, and SIGINT raising ``KeyboardInterrupt`` the same way.

    Python's own SIGINT handler raises wherever the main thread is, a finalizer included,
    where the ``KeyboardInterrupt`` is dropped; this one raises it once the finalizer has
    returned. The command line installs both for the whole command.

    Returns:
        ``{signal number: previous handler}`` (to restore with ``signal.signal``); empty off
        the main thread (nothing is changed).
    """
    import signal

    previous = {}
    terminate = raise_on_sigterm()
    if terminate is not None:
        previous[signal.SIGTERM] = terminate
        previous[signal.SIGINT] = signal.signal(signal.SIGINT, _raise_interrupted)
    return previous


@contextmanager
def deferred_signals():
    """Hold SIGINT and SIGTERM back inside the block; deliver the first one after it.

    Inside, an arriving signal is only recorded. On leaving (normally or by an exception),
    the previous handlers come back and a recorded signal is delivered to them: Python's
    default SIGINT handler raises ``KeyboardInterrupt``, :func:`raise_on_sigterm`'s raises
    :class:`Terminated`, a default (``SIG_DFL``) handler ends the process as the signal would
    have, an ignored one stays ignored. Off the main thread (where Python cannot set handlers
    and signals are not delivered to Python code anyway) this does nothing. Re-entrant: an
    inner block leaves the signals to the outer one.
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread() or _deferring:
        yield
        return
    arrived: list[int] = []

    def record(signum, frame) -> None:
        arrived.append(signum)

    wanted = (signal.SIGINT, signal.SIGTERM)
    previous = {}
    mark = object()
    try:
        # inside the try: a signal landing right here must not leave the mark behind, which
        # would turn every later deferral of the process into a no-op
        _deferring.append(mark)
        for signum in wanted:
            previous[signum] = signal.signal(signum, record)
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if mark in _deferring:
            _deferring.remove(mark)
        if arrived:
            _deliver(arrived[0], previous.get(arrived[0]))


#: Non-empty while a :func:`deferred_signals` block is open (main thread only).
_deferring: list[object] = []


def _deliver(signum: int, handler) -> None:
    """Run what ``handler`` (a ``signal.signal`` value) would have done for ``signum``."""
    import signal

    if callable(handler):
        handler(signum, None)
    elif handler == signal.SIG_DFL:
        os.kill(os.getpid(), signum)  # the handler is back: ends the process as it would have
    # SIG_IGN (or None: a handler set outside Python): nothing to do


def remove_temporaries(tmp: Path) -> None:
    """Delete ``tmp`` and every file beside it whose name is ``tmp``'s stem plus ``.…``.

    Those are the temporaries a library writing ``tmp`` made next to it (USD's save writes
    ``<stem>.XXXXXX`` and renames it onto ``tmp``). The stem carries
    :func:`tempfile.mkstemp`'s random part, so no other file matches.
    """
    tmp.unlink(missing_ok=True)
    for leftover in tmp.parent.glob(f"{tmp.stem}.*"):
        if leftover.is_file():
            leftover.unlink(missing_ok=True)


class atomic_write_path:  # noqa: N801 - used like open()
    """Context manager yielding a temporary path that is renamed onto ``path`` on success.

    On an exception (``KeyboardInterrupt`` and :class:`Terminated` included) the temporary
    file and the temporaries of whatever wrote it (:func:`remove_temporaries`) are removed and
    ``path`` is left as it was. The final fsync and rename run under
    :func:`deferred_signals`: an interrupt arriving there is raised once ``path`` is whole.

    Raises:
        OutputError: If the destination folder does not exist or is not writable.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.tmp: Path | None = None

    def __enter__(self) -> Path:
        folder = self.path.parent if str(self.path.parent) else Path(".")
        if not folder.is_dir():
            raise OutputError(f"{self.path}: output folder {folder} does not exist")
        # an interrupt never lands between making the temporary and knowing its name; one
        # delivered as the deferral ends leaves no temporary (__exit__ will not run then)
        try:
            with deferred_signals():
                try:
                    fd, tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.",
                                               suffix=self.path.suffix, dir=folder)
                except OSError as exc:
                    raise OutputError(f"{self.path}: cannot write: {exc.strerror}") from None
                os.close(fd)
                self.tmp = Path(tmp)
        except BaseException:
            if self.tmp is not None:
                remove_temporaries(self.tmp)
                self.tmp = None
            raise
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> None:
        if self.tmp is None:  # interrupted before the temporary existed: nothing to undo
            return
        if exc_type is not None:
            remove_temporaries(self.tmp)
            return
        try:
            with deferred_signals():
                self._commit()
        except BaseException:
            remove_temporaries(self.tmp)  # the rename did not happen (or the signal came after)
            raise

    def _commit(self) -> None:
        # mkstemp creates 0600 files: give the output the permissions open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(self.tmp, 0o666 & ~umask)
        with open(self.tmp, "rb") as written:  # on disk before it replaces the old file
            os.fsync(written.fileno())
        os.replace(self.tmp, self.path)
