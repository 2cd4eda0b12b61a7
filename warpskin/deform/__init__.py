"""Deformers: each maps ``points_in → points_out`` at a frame time; they compose in a stack."""

from .base import Deformer, DeformerStack, SphereHelper

__all__ = ["Deformer", "DeformerStack", "SphereHelper"]
