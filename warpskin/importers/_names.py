"""Names shared by the importers: clashes made unique the same way for glTF, BVH and UsdSkel."""

from __future__ import annotations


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
