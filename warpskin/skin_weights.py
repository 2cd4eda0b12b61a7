"""Skinning weights: their layout (:class:`SkinWeights`) and weights by distance to the bones.

:func:`compute_distance_weights` computes them from the distances between vertices and the
skeleton's bones.

The public entry point is :func:`warpskin.weights.compute_skin_weights` (distance or bone
heat); this module is below both methods (:mod:`warpskin.heat` uses it too).

Bones. Joint ``j`` owns one segment to each child joint (bind positions). A leaf joint owns a
point at its position, or, with ``leaf_length > 0``, a segment of that length continuing its
parent's bone. The distance ``d_j(x)`` of a vertex to joint ``j`` is the distance to the
nearest of its segments.

Falloff (normalized distances). With ``d_min(x) = min_j d_j(x)``:

* ``"inverse_power"`` (default): the normalized distance is ``d̂_j = (d_j + ε) / (d_min + ε)``
  (1 for the nearest bone, ``ε`` = 1e-6 × the mesh diagonal) and the raw weight
  ``w_j = d̂_j^(−p)`` (default ``p = 2``), zero beyond the joint's influence radius.
  Normalizing by ``d_min`` does not change the final weights (they are renormalized), but
  keeps numbers in ``(0, 1]`` and makes a vertex on a bone exact.
* ``"compact"``: the normalized distance is ``d_j / r_j`` with ``r_j`` the influence radius
  (required) and ``w_j = (1 − (d_j / r_j)²)³`` inside it, 0 outside: smooth (C²) and local.

Per vertex the ``K`` largest raw weights are kept (default 4, at most 8), then divided by their
sum; a vertex that no bone reaches gets its nearest joint with weight 1. A Warp kernel does it
with one thread per vertex keeping the ``K`` best while it visits the joints — no ``V × J``
matrix. The result is the UsdSkel layout: ``(V, K)`` int32 joint indices and float32 weights,
sorted by decreasing weight; unused slots repeat the first joint with weight 0.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from .errors import MeshWarning, SkeletonError
from .kernels import weights as weight_kernels
from .launch import launch_elements
from .mesh import Mesh, get_device
from .skeleton import Skeleton

__all__ = [
    "MAX_INFLUENCES",
    "SkinWeights",
    "WeightsWarning",
    "bone_segments",
    "check_influences",
    "check_points",
    "compute_bone_distances",
    "compute_distance_weights",
]

MAX_INFLUENCES = weight_kernels.MAX_INFLUENCES
_FALLOFFS = {
    "inverse_power": weight_kernels.FALLOFF_INVERSE_POWER,
    "compact": weight_kernels.FALLOFF_COMPACT,
}
_NO_RADIUS = 1.0e30


class WeightsWarning(MeshWarning):
    """Skinning weights are usable but suspicious (a bone with no vertex, several pieces ...)."""


@dataclass(frozen=True, eq=False)
class SkinWeights:
    """Per-vertex joint influences in the UsdSkel layout.

    Attributes:
        joint_indices: ``(V, K)`` int32 stored joint index of each influence.
        joint_weights: ``(V, K)`` float32 weights, rows ≥ 0 summing to 1, decreasing.
    """

    joint_indices: np.ndarray
    joint_weights: np.ndarray

    def __post_init__(self) -> None:
        idx = np.ascontiguousarray(self.joint_indices, dtype=np.int32)
        w = np.ascontiguousarray(self.joint_weights, dtype=np.float32)
        if idx.ndim != 2 or idx.shape != w.shape or not 1 <= idx.shape[1] <= MAX_INFLUENCES:
            raise SkeletonError(
                f"joint indices and weights must both be (V, K) with 1 <= K <= {MAX_INFLUENCES}, "
                f"got {idx.shape} and {w.shape}"
            )
        if not np.isfinite(w).all() or (w < 0).any():
            raise SkeletonError("skin weights must be finite and >= 0")
        object.__setattr__(self, "joint_indices", idx)
        object.__setattr__(self, "joint_weights", w)

    @property
    def vertex_count(self) -> int:
        return int(self.joint_indices.shape[0])

    @property
    def influence_count(self) -> int:
        """``K``, the influences per vertex (UsdSkel ``elementSize``)."""
        return int(self.joint_indices.shape[1])

    def check(self, vertex_count: int, joint_count: int) -> None:
        """Raise :class:`SkeletonError` unless the weights fit ``vertex_count`` × ``joint_count``.

        Every row needs a positive weight, every index must name a joint.
        """
        if self.vertex_count != vertex_count:
            raise SkeletonError(
                f"skin weights have {self.vertex_count} rows for a mesh of {vertex_count} vertices"
            )
        empty = ~(self.joint_weights > 0).any(axis=1)
        if empty.any():
            raise SkeletonError(f"vertex {int(np.argmax(empty))} has no positive skin weight")
        bad = (self.joint_indices < 0) | (self.joint_indices >= joint_count)
        if bad.any():
            v, k = np.argwhere(bad)[0]
            raise SkeletonError(
                f"vertex {v} influence {k}: joint index {self.joint_indices[v, k]} out of range "
                f"[0, {joint_count})"
            )

    def to_device(self, device: wp.context.Device | str | None = None) -> tuple[wp.array, wp.array]:
        """``(joint_indices, joint_weights)`` as ``(V, K)`` Warp arrays on ``device``."""
        device = wp.get_device(device)
        return (
            wp.array(self.joint_indices, dtype=wp.int32, device=device),
            wp.array(self.joint_weights, dtype=wp.float32, device=device),
        )

    def dense(self, joint_count: int) -> np.ndarray:
        """``(V, J)`` float64 dense weight matrix (for plots and tests)."""
        out = np.zeros((self.vertex_count, joint_count))
        rows = np.repeat(np.arange(self.vertex_count), self.influence_count)
        np.add.at(out, (rows, self.joint_indices.ravel()), self.joint_weights.ravel())
        return out

    @classmethod
    def rigid(cls, joints: Any) -> SkinWeights:
        """Each vertex bound to one joint: ``joints`` ``(V,)`` stored joint indices."""
        joints = np.asarray(joints, dtype=np.int32).reshape(-1, 1)
        return cls(joints, np.ones(joints.shape, dtype=np.float32))


def _per_joint(
    skeleton: Skeleton, value: float | Sequence[float] | Mapping[str, float] | None, default: float
) -> np.ndarray:
    out = np.full(skeleton.joint_count, default, dtype=np.float64)
    if value is None:
        return out
    if isinstance(value, Mapping):
        for name, v in value.items():
            out[skeleton.index(name)] = v
        return out
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        out[:] = arr
        return out
    if arr.shape != (skeleton.joint_count,):
        raise SkeletonError(
            f"expected one value per joint ({skeleton.joint_count}), got shape {arr.shape}"
        )
    return arr.copy()


def bone_segments(
    skeleton: Skeleton,
    *,
    leaf_length: float | Sequence[float] | Mapping[str, float] = 0.0,
    deforming: Sequence[str] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bone segments of each joint in the bind pose.

    Args:
        skeleton: The skeleton.
        leaf_length: Length (metres) of a leaf joint's bone along its parent bone's direction;
            0 makes it a point. A number, one per joint, or ``{name: length}``.
        deforming: Names of the joints that may influence vertices; all when None. Others
            own no segment.

    Returns:
        ``(offsets (J + 1,) int32, starts (S, 3), ends (S, 3))``: joint ``j`` owns segments
        ``offsets[j]:offsets[j + 1]``.
    """
    pos = skeleton.bind_positions
    leaf = _per_joint(skeleton, leaf_length, 0.0)
    bad = ~(np.isfinite(leaf) & (leaf >= 0))
    if bad.any():
        j = int(np.argmax(bad))
        raise SkeletonError(f"joint {skeleton.names[j]!r}: leaf_length must be a finite number "
                            f">= 0, got {leaf[j]}")
    allowed = np.ones(skeleton.joint_count, dtype=bool)
    if deforming is not None:
        allowed[:] = False
        for name in deforming:
            allowed[skeleton.index(name)] = True
    offsets = [0]
    starts: list[np.ndarray] = []
    ends: list[np.ndarray] = []
    for j in range(skeleton.joint_count):
        if allowed[j]:
            children = skeleton.children(j)
            for c in children:
                starts.append(pos[j])
                ends.append(pos[c])
            if not children:
                end = pos[j]
                p = skeleton.parents[j]
                direction = pos[j] - pos[p] if p >= 0 else np.zeros(3)
                norm = np.linalg.norm(direction)
                if leaf[j] > 0 and norm > 0:
                    end = pos[j] + direction / norm * leaf[j]
                starts.append(pos[j])
                ends.append(end)
        offsets.append(len(starts))
    if not starts:
        raise SkeletonError("no deforming joint: at least one joint must influence the mesh")
    return np.asarray(offsets, dtype=np.int32), np.asarray(starts), np.asarray(ends)


#: The automatic weight methods of :func:`compute_skin_weights`.
def check_influences(influences: Any) -> int:
    """``influences`` as the ``K`` of a weights computation: an integer in ``[1, MAX_INFLUENCES]``.

    Raises:
        SkeletonError: For a non-integer (``2.5``, ``True``, ``"4"``) or a count out of range.
    """
    if isinstance(influences, (bool, np.bool_)) or not isinstance(influences, (int, np.integer)):
        raise SkeletonError(f"influences must be an integer in [1, {MAX_INFLUENCES}], got "
                            f"{influences!r}")
    if not 1 <= int(influences) <= MAX_INFLUENCES:
        raise SkeletonError(f"influences must be in [1, {MAX_INFLUENCES}], got {influences}")
    return int(influences)


def compute_distance_weights(
    mesh: Mesh,
    skeleton: Skeleton,
    *,
    influences: int = 4,
    falloff: str = "inverse_power",
    power: float = 2.0,
    radius: float | Sequence[float] | Mapping[str, float] | None = None,
    leaf_length: float | Sequence[float] | Mapping[str, float] = 0.0,
    deforming: Sequence[str] | None = None,
    points: np.ndarray | None = None,
    device: wp.context.Device | str | None = None,
    warn: bool = True,
) -> SkinWeights:
    """Automatic weights from distances to the bones (see the module docstring for the maths).

    Args:
        mesh: The mesh in bind pose.
        skeleton: Its skeleton (bind pose = rest pose).
        influences: ``K`` influences kept per vertex, 1 to 8.
        falloff: ``"inverse_power"`` or ``"compact"``.
        power: Exponent ``p`` of the inverse-power falloff (> 0).
        radius: Influence radius of each joint's bones (metres): a number, one per joint or
            ``{name: radius}``; unlimited by default. Required for ``"compact"``.
        leaf_length: Bone length of leaf joints (see :func:`bone_segments`).
        deforming: Joints allowed to influence vertices (all by default).
        points: ``(V, 3)`` positions to use instead of the mesh's.
        device: Warp device for the kernel.
        warn: Warn (:class:`WeightsWarning`) about a mesh of several pieces and deforming
            joints that influence no vertex.

    Returns:
        :class:`SkinWeights` with ``(V, K)`` arrays.

    Raises:
        SkeletonError: On a bad option (unknown falloff, K out of range, missing radius ...)
            or ``points`` that are not finite ``(V, 3)`` positions of the mesh's ``V``
            vertices.
    """
    check_influences(influences)
    if falloff not in _FALLOFFS:
        raise SkeletonError(f"unknown falloff {falloff!r}; expected one of {sorted(_FALLOFFS)}")
    if not (np.isfinite(power) and power > 0):
        raise SkeletonError(f"falloff power must be > 0, got {power}")
    if falloff == "compact" and radius is None:
        raise SkeletonError("the compact falloff needs an influence radius")
    radii = _per_joint(skeleton, radius, _NO_RADIUS)
    if not (radii > 0).all() or np.isnan(radii).any():
        j = int(np.argmin(radii > 0))
        raise SkeletonError(f"joint {skeleton.names[j]!r}: influence radius must be > 0")
    if falloff == "compact" and (radii >= _NO_RADIUS).any():
        j = int(np.argmax(radii >= _NO_RADIUS))
        raise SkeletonError(f"joint {skeleton.names[j]!r}: the compact falloff needs a radius")
    offsets, starts, ends = bone_segments(skeleton, leaf_length=leaf_length, deforming=deforming)
    device = get_device(device)
    pts = mesh.points if points is None else check_points(points, mesh)
    count = pts.shape[0]
    k = int(influences)
    joint_indices = wp.empty((count, k), dtype=wp.int32, device=device)
    joint_weights = wp.empty((count, k), dtype=wp.float32, device=device)
    launch_elements(
        weight_kernels.compute_bone_weights_kernel,
        count,
        inputs=[
            wp.array(pts.astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(offsets, dtype=wp.int32, device=device),
            wp.array(starts.astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(ends.astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(
                np.minimum(radii, _NO_RADIUS).astype(np.float32), dtype=wp.float32, device=device
            ),
            _FALLOFFS[falloff],
            float(power),
            float(1e-6 * max(mesh.diagonal, 1e-12)),
            k,
        ],
        outputs=[joint_indices, joint_weights],
        device=device,
    )
    weights = SkinWeights(joint_indices.numpy(), joint_weights.numpy())
    if warn:
        _warn_about(mesh, skeleton, weights, offsets)
    return weights


def check_points(points: Any, mesh: Mesh) -> np.ndarray:
    """``points`` as ``(V, 3)`` float64, or SkeletonError naming the shape the mesh needs."""
    try:
        pts = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise SkeletonError(f"points must be a (V, 3) array of numbers: {exc}") from None
    expected = (mesh.vertex_count, 3)
    if pts.shape != expected:
        raise SkeletonError(
            f"points must have the mesh's shape {expected} ({mesh.vertex_count} vertices), "
            f"got {pts.shape}"
        )
    if not np.isfinite(pts).all():
        v = int(np.argmin(np.isfinite(pts).all(axis=1)))
        raise SkeletonError(f"points[{v}] is not finite: {pts[v].tolist()}")
    return pts


def _warn_about(mesh: Mesh, skeleton: Skeleton, weights: SkinWeights, offsets: np.ndarray) -> None:
    pieces = mesh.topology.component_count
    where = f"{mesh.source}: " if mesh.source else ""
    if pieces > 1:
        warnings.warn(
            f"{where}mesh has {pieces} separate pieces; distance-based weights ignore "
            "connectivity, so a bone may pull vertices of a piece it does not belong to",
            WeightsWarning,
            stacklevel=3,
        )
    used = np.zeros(skeleton.joint_count, dtype=bool)
    used[weights.joint_indices[weights.joint_weights > 0]] = True
    owns = np.diff(offsets) > 0
    idle = [skeleton.names[j] for j in np.flatnonzero(owns & ~used)]
    if idle:
        warnings.warn(
            f"{where}{len(idle)} joint(s) influence no vertex: {idle}",
            WeightsWarning,
            stacklevel=3,
        )


def compute_bone_distances(
    mesh: Mesh,
    skeleton: Skeleton,
    *,
    normalized: bool = True,
    leaf_length: float | Sequence[float] | Mapping[str, float] = 0.0,
    deforming: Sequence[str] | None = None,
    device: wp.context.Device | str | None = None,
) -> np.ndarray:
    """Dense ``(V, J)`` distances from each vertex to each joint's bones (for inspection).

    Args:
        mesh: The mesh in bind pose.
        skeleton: The skeleton.
        normalized: Divide each row by its smallest distance (the nearest bone gets 1), the
            normalization of the inverse-power falloff (``ε`` added as there).
        leaf_length: Bone length of leaf joints.
        deforming: Joints that own bones; the others get ``inf``.
        device: Warp device.

    Returns:
        ``(V, J)`` float64 distances in metres, or normalized (dimensionless).
    """
    offsets, starts, ends = bone_segments(skeleton, leaf_length=leaf_length, deforming=deforming)
    device = wp.get_device(device)
    count = mesh.vertex_count
    out = wp.empty((count, skeleton.joint_count), dtype=wp.float32, device=device)
    launch_elements(
        weight_kernels.compute_bone_distances_kernel,
        count,
        inputs=[
            wp.array(mesh.points.astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(offsets, dtype=wp.int32, device=device),
            wp.array(starts.astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(ends.astype(np.float32), dtype=wp.vec3, device=device),
        ],
        outputs=[out],
        device=device,
    )
    d = out.numpy().astype(np.float64)
    d[d >= 1e29] = np.inf
    if normalized:
        eps = 1e-6 * max(mesh.diagonal, 1e-12)
        d = (d + eps) / (d.min(axis=1, keepdims=True) + eps)
    return d
