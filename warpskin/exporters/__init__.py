"""Writers of formats other than USD: glTF 2.0 (:mod:`warpskin.exporters.gltf`).

This package's top level imports nothing heavy: the CLI asks :func:`is_gltf_path` while it
parses arguments.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["GLTF_SUFFIXES", "is_gltf_path"]

GLTF_SUFFIXES = (".glb", ".gltf")


def is_gltf_path(path: str | os.PathLike) -> bool:
    """True when ``path`` ends in ``.glb`` or ``.gltf`` (any case)."""
    return Path(path).suffix.lower() in GLTF_SUFFIXES
