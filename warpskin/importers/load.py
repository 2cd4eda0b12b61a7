"""Import a rig file by its suffix: the one entry point over the importers.

:func:`load_character` picks the importer (:mod:`~warpskin.importers.gltf`,
:mod:`~warpskin.importers.bvh`, :mod:`~warpskin.importers.usdskel`), which builds a
:class:`~warpskin.character.Character`. It lives here, not in :mod:`warpskin.character`, so that
the data classes import no importer (the importers import them).
"""

from __future__ import annotations

import os
from pathlib import Path

from ..character import Character, CharacterError

__all__ = ["RIG_SUFFIXES", "is_rig_path", "load_character"]

#: The suffixes :func:`load_character` reads.
RIG_SUFFIXES = (".gltf", ".glb", ".vrm", ".bvh", ".usd", ".usda", ".usdc", ".usdz")


def is_rig_path(path: str | os.PathLike) -> bool:
    """True when ``path`` names a file :func:`load_character` reads (by suffix)."""
    return Path(path).suffix.lower() in RIG_SUFFIXES


def load_character(path: str | os.PathLike, *, allow_outside_uris: bool = False,
                   **options) -> Character:
    """Import a rigged character or motion capture: glTF (``.gltf``/``.glb``/``.vrm``), BVH, USD.

    Args:
        path: The rig file.
        allow_outside_uris: Read files outside the rig file's folder (absolute paths, ``..``):
            glTF buffers (and image URIs), USD sublayers, references and payloads; off by
            default, as rig files come from strangers.
        **options: Passed to the format's loader.

    Raises:
        CharacterError: For a missing, unreadable or invalid file (one line naming the file).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in RIG_SUFFIXES:
        raise CharacterError(
            f"{path}: not a rig file (expected one of {', '.join(RIG_SUFFIXES)})"
        )
    if not path.is_file():
        raise CharacterError(f"{path}: no such file")
    if suffix in (".gltf", ".glb", ".vrm"):
        from .gltf import load_gltf

        return load_gltf(path, allow_outside_uris=allow_outside_uris, **options)
    if suffix == ".bvh":
        from .bvh import load_bvh

        return load_bvh(path, **options)
    from .usdskel import load_usdskel

    return load_usdskel(path, allow_outside_uris=allow_outside_uris, **options)
