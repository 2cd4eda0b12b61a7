"""warpskin: deform and animate triangle meshes with NVIDIA Warp; export time-sampled USD."""

from .errors import MeshError, MeshWarning, SceneError, SkeletonError, WarpskinError
from .mesh import DeviceMesh, Mesh
from .topology import Topology, build_topology

__version__ = "0.1.0"

__all__ = [
    "DeviceMesh",
    "Mesh",
    "MeshError",
    "MeshWarning",
    "SceneError",
    "SkeletonError",
    "Topology",
    "WarpskinError",
    "build_topology",
]
