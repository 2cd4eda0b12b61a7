"""Errors and warnings raised by warpskin.

Every error a user can trigger with bad input derives from :class:`WarpskinError`, so the CLI
can print one clear line and exit with status 2 instead of a traceback.
"""

from __future__ import annotations


class WarpskinError(Exception):
    """Base class of every error warpskin raises on bad input."""


class MeshError(WarpskinError, ValueError):
    """A mesh file or mesh arrays are invalid.

    Args:
        message: What is wrong and what was expected.
        path: The file the mesh came from, if any.
        line: 1-based line number in ``path`` where the problem was found, if known.
    """

    def __init__(self, message: str, *, path: str | None = None, line: int | None = None):
        self.path = path
        self.line = line
        self.reason = message
        where = ""
        if path is not None:
            where = f"{path}:{line}: " if line is not None else f"{path}: "
        super().__init__(where + message)


class SkeletonError(WarpskinError, ValueError):
    """A skeleton, its joints or its animation are invalid."""


class DeformerError(WarpskinError, ValueError):
    """A deformer was given an invalid parameter (zero axis, negative radius, ...)."""


class TransformError(WarpskinError, ValueError):
    """A rotation or transform was given invalid input (zero axis, non-finite values, ...)."""


class ParamError(WarpskinError, ValueError):
    """Keyframes or a timeline were given invalid values."""


class SceneError(WarpskinError):
    """A scene file cannot be loaded or evaluated."""


class DeviceError(WarpskinError, ValueError):
    """The requested Warp device does not exist on this machine (``"cuda:7"``, ``"gpu"``)."""


class OutputError(WarpskinError):
    """An output file cannot be written (missing folder, no permission, ...)."""


class MeshWarning(UserWarning):
    """A mesh is usable but suspicious (degenerate faces, unreferenced vertices, ...)."""


class StabilityWarning(UserWarning):
    """A parameter is outside the range where an explicit operator is stable."""
