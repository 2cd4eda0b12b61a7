"""Importers of rigged characters and motion: glTF 2.0, UsdSkel, BVH → :class:`~warpskin.character.Character`."""
