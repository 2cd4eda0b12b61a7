"""Names shared by the importers: identifiers and clashes made alike for glTF, BVH, UsdSkel."""

from __future__ import annotations

import re


def unique_names(names: list[str]) -> list[str]:
    """``names`` in order, a repeated one suffixed ``_2``, ``_3`` … until it is unused.

    Args:
        names: Candidate names (already identifiers, or whatever the caller keeps).

    Returns:
        As many names, all different; the first of each is unchanged.
    """
    seen: set[str] = set()
    out = []
    for name in names:
        candidate, k = name, 2
        while candidate in seen:
            candidate, k = f"{name}_{k}", k + 1
        seen.add(candidate)
        out.append(candidate)
    return out


def identifier(name: str) -> str:
    """``name`` made an identifier (letters, digits and ``_``).

    Every other character becomes ``_``; a name starting with a digit (or empty) is prefixed
    with ``_``.
    """
    base = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return "_" + base if not base or base[0].isdigit() else base


def sanitize_names(names: list[str]) -> list[str]:
    """Unique identifiers for ``names``: other characters become ``_``; clashes get ``_2``, ``_3``.

    A name starting with a digit (or empty) is prefixed with ``_``.
    """
    return unique_names([identifier(name) for name in names])
