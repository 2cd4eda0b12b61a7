"""Importers of rigged characters and motion (glTF 2.0, UsdSkel, BVH).

Each returns a :class:`~warpskin.character.Character`; :func:`load_character` picks one by the
file's suffix.
"""

from .load import RIG_SUFFIXES, is_rig_path, load_character

__all__ = ["RIG_SUFFIXES", "is_rig_path", "load_character"]
