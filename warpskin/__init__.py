"""warpskin: deform and animate triangle meshes with NVIDIA Warp; export time-sampled USD."""

from .character import Character
from .errors import (
    DeformerError,
    MeshError,
    MeshWarning,
    SceneError,
    SkeletonError,
    TransformError,
    WarpskinError,
)
from .importers import load_character
from .mesh import DeviceMesh, Mesh
from .params import Keyframes
from .skeleton import Skeleton
from .timeline import FrameTime, Timeline
from .topology import Topology, build_topology
from .weights import SkinWeights, compute_skin_weights

__version__ = "0.1.0"

__all__ = [
    "Character",
    "DeformerError",
    "DeviceMesh",
    "FrameTime",
    "Keyframes",
    "Mesh",
    "MeshError",
    "MeshWarning",
    "SceneError",
    "Skeleton",
    "SkeletonError",
    "SkinWeights",
    "Timeline",
    "Topology",
    "TransformError",
    "WarpskinError",
    "build_topology",
    "load_character",
    "compute_skin_weights",
]
