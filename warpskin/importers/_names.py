"""Names shared by the importers: identifiers and clashes made alike for glTF, BVH, UsdSkel."""

from __future__ import annotations

from ..names import identifier, unique_names

__all__ = ["identifier", "sanitize_names", "unique_names"]


def sanitize_names(names: list[str]) -> list[str]:
    """Unique identifiers for ``names``: other characters become ``_``; clashes get ``_2``, ``_3``.

    A name starting with a digit (or empty) is prefixed with ``_``.
    """
    return unique_names([identifier(name) for name in names])
