"""Blend shapes (morph targets) of a mesh, their animated weights, and their device form.

A :class:`BlendShape` moves some vertices of a mesh by fixed offsets (sparse: the vertices it
moves and their ``(N, 3)`` point offsets, optionally normal offsets). A frame's shaped points
are ``rest + Σ_s w_s · offset_s`` (glTF 2.0 §3.7.2.2 morph targets; UsdSkel ``BlendShape``
with one target, no in-betweens); skinning then deforms the shaped points.

:class:`MorphWeights` animates the ``S`` weights of one mesh: keys at times (seconds), LINEAR,
STEP or CUBICSPLINE between them (glTF's Appendix C), held outside the key range.

:class:`DeviceBlendShapes` is what the skinning deformer runs per frame: the offsets of all
shapes gathered per moved vertex (CSR, built once), and
:meth:`DeviceBlendShapes.apply` writing the shaped points of the moved vertices only, so the
cost is proportional to the vertices the shapes move (:mod:`warpskin.kernels.blendshapes`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from .errors import WarpskinError
from .kernels import blendshapes as kernels
from .launch import launch_elements

__all__ = ["BlendShape", "BlendShapeError", "DeviceBlendShapes", "MorphWeights",
           "shaped_points"]

#: Interpolations of :class:`MorphWeights` (glTF's).
INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")


class BlendShapeError(WarpskinError, ValueError):
    """A blend shape or a weight animation that cannot be used (shapes, counts, values)."""


@dataclass(frozen=True, eq=False)
class BlendShape:
    """A named offset of some vertices of a mesh.

    Attributes:
        name: Shape name (unique within its mesh).
        indices: ``(N,)`` int32 increasing vertex indices the shape moves.
        offsets: ``(N, 3)`` float64 point offsets of those vertices (scene units).
        normal_offsets: ``(N, 3)`` float64 normal offsets, or None.
    """

    name: str
    indices: np.ndarray
    offsets: np.ndarray
    normal_offsets: np.ndarray | None = None

    def __post_init__(self) -> None:
        indices = np.asarray(self.indices, dtype=np.int64).reshape(-1)
        offsets = np.asarray(self.offsets, dtype=np.float64)
        if offsets.shape != (len(indices), 3):
            raise BlendShapeError(f"blend shape {self.name!r}: {len(indices)} indices need "
                                  f"({len(indices)}, 3) offsets, got {offsets.shape}")
        if len(indices) and (indices.min() < 0 or (np.diff(indices) <= 0).any()):
            raise BlendShapeError(f"blend shape {self.name!r}: vertex indices must be "
                                  "non-negative and increasing")
        if not np.isfinite(offsets).all():
            bad = int(np.argmin(np.isfinite(offsets).all(axis=1)))
            raise BlendShapeError(f"blend shape {self.name!r}: offset of vertex "
                                  f"{int(indices[bad])} is not finite")
        normals = self.normal_offsets
        if normals is not None:
            normals = np.asarray(normals, dtype=np.float64)
            if normals.shape != offsets.shape or not np.isfinite(normals).all():
                raise BlendShapeError(f"blend shape {self.name!r}: normal offsets must be "
                                      f"finite with shape {offsets.shape}")
        object.__setattr__(self, "indices", indices.astype(np.int32))
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "normal_offsets", normals)

    @classmethod
    def from_dense(cls, name: str, offsets: Any, normal_offsets: Any = None) -> BlendShape:
        """The shape of ``(V, 3)`` dense offsets: the vertices with a non-zero offset.

        A vertex whose normal offset alone is non-zero is kept too.
        """
        offsets = np.asarray(offsets, dtype=np.float64)
        moved = np.any(offsets != 0, axis=1)
        normals = None
        if normal_offsets is not None:
            normals = np.asarray(normal_offsets, dtype=np.float64)
            if normals.shape != offsets.shape:
                raise BlendShapeError(f"blend shape {name!r}: normal offsets {normals.shape} "
                                      f"for point offsets {offsets.shape}")
            moved |= np.any(normals != 0, axis=1)
            normals = normals[moved]
        indices = np.flatnonzero(moved)
        return cls(name, indices, offsets[moved], normals)

    def dense(self, vertex_count: int, *, normals: bool = False) -> np.ndarray:
        """``(V, 3)`` float64 offsets of every vertex (zero where the shape does not move).

        With ``normals``: the normal offsets instead (zeros when the shape has none).
        """
        out = np.zeros((vertex_count, 3))
        values = self.normal_offsets if normals else self.offsets
        if values is not None:
            out[self.indices] = values
        return out


def shaped_points(points: Any, shapes: Sequence[BlendShape], weights: Any) -> np.ndarray:
    """``rest + Σ_s w_s · offset_s`` in float64 on the host (a reference, and for previews).

    Args:
        points: ``(V, 3)`` rest points.
        shapes: The mesh's blend shapes.
        weights: ``(S,)`` weights.
    """
    out = np.array(points, dtype=np.float64)
    for shape, w in zip(shapes, np.asarray(weights, dtype=np.float64), strict=True):
        out[shape.indices] += w * shape.offsets
    return out


@dataclass(frozen=True, eq=False)
class MorphWeights:
    """Animated weights of a mesh's ``S`` blend shapes.

    Attributes:
        times: ``(K,)`` increasing key times (seconds from the clip's start).
        values: ``(K, S)`` weights, or ``(3K, S)`` for CUBICSPLINE (in-tangent, value,
            out-tangent per key, glTF's layout).
        interpolation: ``"LINEAR"``, ``"STEP"`` or ``"CUBICSPLINE"``.
    """

    times: np.ndarray
    values: np.ndarray
    interpolation: str = "LINEAR"

    def __post_init__(self) -> None:
        times = np.asarray(self.times, dtype=np.float64).reshape(-1)
        values = np.asarray(self.values, dtype=np.float64)
        if self.interpolation not in INTERPOLATIONS:
            raise BlendShapeError(f"unknown weight interpolation {self.interpolation!r}; "
                                  f"expected one of {', '.join(INTERPOLATIONS)}")
        per_key = 3 if self.interpolation == "CUBICSPLINE" else 1
        if times.size == 0 or values.ndim != 2 or values.shape[0] != per_key * times.size:
            raise BlendShapeError(f"{times.size} weight keys need {per_key * times.size} rows "
                                  f"of values, got shape {values.shape}")
        if not (np.isfinite(times).all() and np.isfinite(values).all()):
            raise BlendShapeError("morph weight keys must be finite")
        if (np.diff(times) <= 0).any():
            raise BlendShapeError("morph weight key times must increase")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "values", values)

    @property
    def shape_count(self) -> int:
        return self.values.shape[1]

    def key_values(self) -> np.ndarray:
        """``(K, S)`` the weights at the keys (CUBICSPLINE: the values between the tangents)."""
        if self.interpolation == "CUBICSPLINE":
            return self.values[1::3]
        return self.values

    def sample(self, time: float) -> np.ndarray:
        """``(S,)`` float64 weights at ``time`` (seconds); held before and after the keys."""
        times = self.times
        keys = self.key_values()
        if time <= times[0] or len(times) == 1:
            return keys[0].copy()
        if time >= times[-1]:
            return keys[-1].copy()
        k = int(np.searchsorted(times, time, side="right")) - 1
        dt = times[k + 1] - times[k]
        u = (time - times[k]) / dt
        if self.interpolation == "STEP":
            return keys[k].copy()
        if self.interpolation == "LINEAR":
            return (1 - u) * keys[k] + u * keys[k + 1]
        out_tangent = self.values[3 * k + 2] * dt
        in_tangent = self.values[3 * (k + 1)] * dt
        u2, u3 = u * u, u * u * u
        return ((2 * u3 - 3 * u2 + 1) * keys[k] + (u3 - 2 * u2 + u) * out_tangent
                + (-2 * u3 + 3 * u2) * keys[k + 1] + (u3 - u2) * in_tangent)


class DeviceBlendShapes:
    """A mesh's blend shapes on a Warp device, applied per frame without allocation.

    Args:
        shapes: The blend shapes (each index below ``vertex_count``).
        rest_points: ``(V,)`` ``wp.vec3`` rest points on the device.

    Attributes:
        shaped: ``(V,)`` ``wp.vec3`` the shaped points: the rest points, with the moved
            vertices rewritten by every :meth:`apply`.
        weights: ``(S,)`` ``wp.float32`` device weights :meth:`apply` reads.
    """

    def __init__(self, shapes: Sequence[BlendShape], rest_points: wp.array):
        device = rest_points.device
        count = rest_points.shape[0]
        for shape in shapes:
            if len(shape.indices) and int(shape.indices[-1]) >= count:
                raise BlendShapeError(f"blend shape {shape.name!r}: vertex "
                                      f"{int(shape.indices[-1])} of a {count}-vertex mesh")
        self.shape_count = len(shapes)
        vertex = np.concatenate([s.indices for s in shapes] or [np.zeros(0, np.int32)])
        shape = np.concatenate([np.full(len(s.indices), k, np.int32)
                                for k, s in enumerate(shapes)] or [np.zeros(0, np.int32)])
        offset = np.concatenate([s.offsets for s in shapes] or [np.zeros((0, 3))])
        order = np.lexsort((shape, vertex))  # by vertex, then shape: a fixed summation order
        vertex, shape, offset = vertex[order], shape[order], offset[order]
        moved, first = np.unique(vertex, return_index=True)
        starts = np.append(first, len(vertex)).astype(np.int32)
        self.moved_count = len(moved)
        self.entry_count = len(vertex)
        self._moved = wp.array(moved.astype(np.int32), dtype=wp.int32, device=device)
        self._starts = wp.array(starts, dtype=wp.int32, device=device)
        self._shape = wp.array(shape, dtype=wp.int32, device=device)
        self._offset = wp.array(offset.astype(np.float32), dtype=wp.vec3, device=device)
        self.weights = wp.zeros(max(self.shape_count, 1), dtype=wp.float32, device=device)
        self.shaped = wp.clone(rest_points)
        self._rest = rest_points

    def apply(self) -> wp.array:
        """Write the shaped points of the moved vertices for the current :attr:`weights`.

        Returns:
            :attr:`shaped`.
        """
        launch_elements(
            kernels.apply_blend_shapes_kernel,
            self.moved_count,
            inputs=[self._rest, self._moved, self._starts, self._shape, self._offset,
                    self.weights],
            outputs=[self.shaped],
            device=self._rest.device,
        )
        return self.shaped
