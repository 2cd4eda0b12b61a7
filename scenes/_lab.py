"""Shared pieces of the bundled scenes: the lab's pig, its placement, its head and snout."""

from __future__ import annotations

import numpy as np

from warpskin import Mesh
from warpskin.scenes import data_path
from warpskin.transforms import axis_angle_matrix4, translation_matrix

#: ``pig.off`` lies on its back (feet at +y ≈ 0.22, back at −y) facing −z. The prims carry this
#: half turn about z so viewers show it standing; the points keep the file's coordinates.
PIG_UPRIGHT = axis_angle_matrix4((0.0, 0.0, 1.0), np.pi)

#: Head and snout, in pig.off coordinates (metres): centre and radius of each influence sphere,
#: and the pivot each turns about (the recipes of docs/DEFORMERS.md). A positive nod angle about
#: +x turns the snout down for the standing pig.
HEAD_CENTER = (0.0, 0.0, -0.42)
HEAD_RADIUS = 0.30
NECK_PIVOT = (0.0, 0.06, -0.2)
SNOUT_CENTER = (0.0, 0.19, -0.48)
SNOUT_RADIUS = 0.085
SNOUT_PIVOT = (0.0, 0.18, -0.43)


def load_pig() -> Mesh:
    """The lab's pig (468 vertices), in its file's coordinates and vertex order."""
    return Mesh.load(data_path("pig.off"))


def auto_weights(mesh: Mesh, skeleton, weights: str = "heat", **options):
    """Automatic skinning weights of a bundled scene: ``weights="heat"`` (bone heat, the
    default since it follows artists' weights better, docs/WEIGHTS.md) or ``"distance"``.

    The lab's meshes are known (the pig is open: 55 boundary edges; its snout tip is a leaf
    point heat gives no vertex), so the heat method's warnings are not repeated here.
    """
    from warpskin.weights import compute_skin_weights

    return compute_skin_weights(mesh, skeleton, method=weights, device="cpu",
                                warn=weights != "heat", **options)


def beside(offset_x: float, base: np.ndarray | None = None) -> np.ndarray:
    """``base`` (the pig's upright placement by default) moved by ``offset_x`` metres along x."""
    return translation_matrix((offset_x, 0.0, 0.0)) @ (PIG_UPRIGHT if base is None else base)


def nod(amplitude: float = 0.5, cycles: float = 1.0):
    """A head nod angle ``amplitude · sin(2π · cycles · t)`` in radians, as a function of t."""
    return lambda t: amplitude * np.sin(2.0 * np.pi * cycles * t)
