"""The one naming rule: any text made an identifier (a USD prim name, a UsdSkel joint name).

Used for scene objects, mesh files and every importer alike.
"""

from __future__ import annotations

import re

__all__ = ["identifier", "unique_names"]


def identifier(text: str) -> str:
    """``text`` made an identifier: letters, digits and ``_``, not starting with a digit.

    Every other character becomes ``_``; a name starting with a digit (or empty) is prefixed
    with ``_`` (``"pig head"`` → ``pig_head``, ``"3torus"`` → ``_3torus``, ``""`` → ``_``).
    """
    base = re.sub(r"[^A-Za-z0-9_]", "_", str(text))
    return "_" + base if not base or base[0].isdigit() else base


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
