"""Importers of rigged characters and motion (glTF 2.0, UsdSkel, BVH).

Each returns a :class:`~warpskin.character.Character`.
"""
