"""Automatic skinning weights: :func:`compute_skin_weights`, by distance or by bone heat.

``method="distance"`` (default) is :func:`warpskin.skin_weights.compute_distance_weights`
(falloffs of the distance to the bones, see :mod:`warpskin.skin_weights`); ``method="heat"`` is
:func:`warpskin.heat.compute_heat_weights` (bone heat diffused over the surface). The weights
layout (:class:`SkinWeights`, :data:`MAX_INFLUENCES`, :func:`bone_segments` ...) lives in
:mod:`warpskin.skin_weights`, below both methods, and is re-exported here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import warp as wp

from .errors import SkeletonError
from .mesh import Mesh
from .skeleton import Skeleton
from .skin_weights import (
    MAX_INFLUENCES,
    SkinWeights,
    WeightsWarning,
    bone_segments,
    check_influences,
    check_points,
    compute_bone_distances,
    compute_distance_weights,
)

__all__ = [
    "MAX_INFLUENCES",
    "WEIGHT_METHODS",
    "SkinWeights",
    "WeightsWarning",
    "bone_segments",
    "check_influences",
    "compute_bone_distances",
    "compute_skin_weights",
]

WEIGHT_METHODS = ("distance", "heat")


def compute_skin_weights(
    mesh: Mesh,
    skeleton: Skeleton,
    *,
    method: str = "distance",
    influences: int = 4,
    falloff: str = "inverse_power",
    power: float = 2.0,
    radius: float | Sequence[float] | Mapping[str, float] | None = None,
    leaf_length: float | Sequence[float] | Mapping[str, float] = 0.0,
    deforming: Sequence[str] | None = None,
    points: np.ndarray | None = None,
    device: wp.context.Device | str | None = None,
    warn: bool = True,
    **heat_options: Any,
) -> SkinWeights:
    """Automatic weights by ``method`` (see the module docstring).

    Args:
        mesh: The mesh in bind pose.
        skeleton: Its skeleton (bind pose = rest pose).
        method: ``"distance"`` (default) or ``"heat"`` (``falloff``, ``power`` and ``radius``
            then apply only to vertices heat cannot reach).
        influences, falloff, power, radius, leaf_length, deforming, points, device, warn: As
            for :func:`~warpskin.skin_weights.compute_distance_weights`.
        **heat_options: Options of the heat method only (``heat_c``, ``prune``,
            ``weld_tolerance``, ``ray_offset``, ``solver``, ``report``).

    Returns:
        :class:`SkinWeights` with ``(V, K)`` arrays.

    Raises:
        SkeletonError: On a bad option (unknown method or falloff, K out of range, missing
            radius ...) or ``points`` that are not finite ``(V, 3)`` positions of the mesh's
            ``V`` vertices.
    """
    if method not in WEIGHT_METHODS:
        raise SkeletonError(
            f"unknown weight method {method!r}; expected one of {list(WEIGHT_METHODS)}"
        )
    check_influences(influences)
    if method == "heat":
        from .heat import compute_heat_weights  # scipy and the solvers, only when asked

        fallback = {"falloff": falloff, "power": power, "radius": radius}
        return compute_heat_weights(
            mesh, skeleton, influences=influences, leaf_length=leaf_length,
            deforming=deforming, points=None if points is None else check_points(points, mesh),
            device=device, warn=warn, fallback=fallback, **heat_options,
        )
    if heat_options:
        raise SkeletonError(
            f"options {sorted(heat_options)} apply only to method='heat' (got method={method!r})"
        )
    return compute_distance_weights(
        mesh, skeleton, influences=influences, falloff=falloff, power=power, radius=radius,
        leaf_length=leaf_length, deforming=deforming, points=points, device=device, warn=warn,
    )
