"""Deformers: each maps ``points_in → points_out`` at a frame time; they compose in a stack."""

from ..errors import DeformerError
from .base import Deformer, DeformerStack, SphereHelper
from .influence import InfluenceHierarchy, InfluenceSphere
from .rigid import Bend, PositionRotation, Rotate, Twist
from .skin import Skinning
from .surface import NormalOffset, Smooth, Wave

__all__ = [
    "Bend",
    "Deformer",
    "DeformerError",
    "DeformerStack",
    "InfluenceHierarchy",
    "InfluenceSphere",
    "NormalOffset",
    "PositionRotation",
    "Rotate",
    "Skinning",
    "Smooth",
    "SphereHelper",
    "Twist",
    "Wave",
]
