"""Influence spheres: rotate only what lies in a sphere, rigidly or with a smooth falloff.

The lab's codes [9]–[11]. An :class:`InfluenceSphere` (centre c, radius r) carries a rotation
``M = T(x0) R(θ, u) T(−x0)`` about a centre of rotation ``x0`` (the *pivot*). With
``d = |x − c|`` measured on the deformer's input point x:

* ``falloff="rigid"`` (code [9]): ``y = M x`` for ``d ≤ r``, ``y = x`` outside.
* ``falloff="smooth"``: ``f(x) = 1 − (d / r)^β`` inside, 0 outside (``f = 1`` at c, 0 on the
  sphere), blended either

  - ``blend="matrix"`` (code [10]): ``y = (f M + (1 − f) I) x = (f R + (1 − f) I)(x − x0) + x0``
    — the lab's linear blend; the blended matrix is *not* a rotation for ``0 < f < 1``; or
  - ``blend="rotation"``: ``y = R(f θ, u)(x − x0) + x0`` — rotate by the fraction ``f`` of the
    angle about the same axis and pivot; always a rotation.

Points with ``d > r`` are returned bit-for-bit unchanged in every mode.

:class:`InfluenceHierarchy` nests spheres (code [11]) in a tree: along each chain root → … →
leaf, ``y = B_root(x) · … · B_leaf(x) · x``, each ``B_k`` the blended 4×4 of level k at x. For a
parent (head) and child (snout) in rigid mode, a point inside both gets ``y = M_1 M_2 x =
R_1(R_2(x − c_2) + c_2 − c_1) + c_1`` (pivots c_1, c_2), a point only in the parent ``M_1 x``.
Sibling subtrees are applied in list order (see :class:`InfluenceHierarchy`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import warp as wp

from .. import transforms
from ..kernels import rigid as rigid_kernels
from ..launch import launch_elements
from ..mesh import Mesh
from ..params import Param
from ..timeline import FrameTime
from .base import Deformer, SphereHelper
from .rigid import (
    DeformerError,
    StagedArray,
    _axis,
    _check_now,
    _mat44,
    _positive,
    _scalar,
    _vec,
    _vec3,
)

__all__ = [
    "InfluenceSphere",
    "InfluenceHierarchy",
    "SphereLevel",
    "FALLOFFS",
    "BLENDS",
]

#: Accepted ``falloff`` values.
FALLOFFS = ("rigid", "smooth")
#: Accepted ``blend`` values (used when ``falloff="smooth"``).
BLENDS = ("matrix", "rotation")

_MODE = {
    ("rigid", "matrix"): 0,
    ("rigid", "rotation"): 0,
    ("smooth", "matrix"): 1,
    ("smooth", "rotation"): 2,
}


class SphereLevel:
    """One sphere's values at one time (host float64), as the kernels receive them.

    Attributes:
        center: ``(3,)`` sphere centre, metres.
        radius: Sphere radius, metres (> 0).
        beta: Falloff exponent β (> 0).
        mode: 0 rigid, 1 matrix blend, 2 rotation blend (``warpskin.kernels.rigid`` constants).
        matrix: ``(4, 4)`` full rotation ``T(x0) R T(−x0)``.
        axis: ``(3,)`` unit rotation axis.
        pivot: ``(3,)`` centre of rotation x0.
        angle: Rotation angle θ, radians.
    """

    __slots__ = ("center", "radius", "beta", "mode", "matrix", "axis", "pivot", "angle")

    def __init__(self, center, radius, beta, mode, matrix, axis, pivot, angle):
        self.center, self.radius, self.beta, self.mode = center, radius, beta, mode
        self.matrix, self.axis, self.pivot, self.angle = matrix, axis, pivot, angle

    def weights(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` weight of the full rotation at ``(N, 3)`` points: 1/0 rigid, else f."""
        d = np.linalg.norm(np.asarray(points, np.float64) - self.center, axis=-1)
        inside = d <= self.radius
        if self.mode == 0:
            return inside.astype(np.float64)
        return np.where(inside, 1.0 - (np.minimum(d, self.radius) / self.radius) ** self.beta, 0.0)

    def blended_matrices(self, points: np.ndarray) -> np.ndarray:
        """``(N, 4, 4)`` per-point matrices ``B(x)`` of this level at ``(N, 3)`` rest points."""
        f = self.weights(points)
        out = np.broadcast_to(np.eye(4), (f.shape[0], 4, 4)).copy()
        for k in np.flatnonzero(f > 0.0):
            if self.mode == 2:
                out[k] = transforms.rotation_about(self.pivot, self.axis, f[k] * self.angle)
            else:
                out[k] = f[k] * self.matrix + (1.0 - f[k]) * np.eye(4)
        return out


class InfluenceSphere(Deformer):
    """Rotate what lies inside a sphere, rigidly or with a smooth falloff (codes [9], [10]).

    Args:
        center: ``(3,)`` sphere centre c, metres (Param).
        radius: Sphere radius r, metres (Param, > 0).
        angle: Rotation angle θ, radians (Param).
        axis: ``(3,)`` rotation axis u (Param); +x by default.
        pivot: ``(3,)`` centre of rotation x0 (Param); the sphere centre when None.
        falloff: ``"rigid"`` (R inside, identity outside) or ``"smooth"``
            (``f = 1 − (d/r)^β``).
        beta: Falloff exponent β (Param, > 0); β = 2 by default. Larger β keeps more of the
            sphere near f = 1 and makes the transition zone thinner.
        blend: With ``falloff="smooth"``: ``"matrix"`` (the lab's ``f R + (1 − f) I``) or
            ``"rotation"`` (rotate by ``f θ``).
        name: Label, also the helper sphere's prim name.

    Raises:
        DeformerError: On a zero axis, a radius ≤ 0, β ≤ 0, an unknown falloff or blend, or
            non-finite values.
    """

    name = "sphere"

    def __init__(self, center: Param, radius: Param, angle: Param, axis: Param = (1.0, 0.0, 0.0),
                 pivot: Param | None = None, *, falloff: str = "rigid", beta: Param = 2.0,
                 blend: str = "matrix", name: str = "sphere"):
        if falloff not in FALLOFFS:
            raise DeformerError(f"{name}: falloff must be one of {FALLOFFS}, got {falloff!r}")
        if blend not in BLENDS:
            raise DeformerError(f"{name}: blend must be one of {BLENDS}, got {blend!r}")
        self.center, self.radius, self.angle, self.axis = center, radius, angle, axis
        self.pivot = pivot
        self.falloff, self.beta, self.blend, self.name = falloff, beta, blend, name
        self.mode = _MODE[(falloff, blend)]
        probes = [center, radius, angle, axis, beta] + ([] if pivot is None else [pivot])
        _check_now(self.level, *probes)

    def level(self, t: float) -> SphereLevel:
        """The sphere's evaluated values at normalized time ``t``."""
        center = _vec3(self.center, t, "center", self.name)
        radius = _positive(self.radius, t, "radius", self.name)
        beta = _positive(self.beta, t, "beta", self.name)
        angle = _scalar(self.angle, t, "angle", self.name)
        axis = _axis(self.axis, t, "axis", self.name)
        pivot = center if self.pivot is None else _vec3(self.pivot, t, "pivot", self.name)
        matrix = transforms.rotation_about(pivot, axis, angle)
        return SphereLevel(center, radius, beta, self.mode, matrix, axis, pivot, angle)

    def apply(self, points_in: wp.array, points_out: wp.array, time: FrameTime) -> None:
        lv = self.level(time.t)
        launch_elements(
            rigid_kernels.blend_sphere_points_kernel,
            points_in.shape[0],
            inputs=[points_in, _vec(lv.center), lv.radius, lv.beta, lv.mode, _mat44(lv.matrix),
                    _vec(lv.axis), _vec(lv.pivot), lv.angle],
            outputs=[points_out],
            device=self.device,
        )

    def helpers(self, time: FrameTime) -> list[SphereHelper]:
        lv = self.level(time.t)
        return [SphereHelper(self.name, lv.center.copy(), lv.radius)]


class InfluenceHierarchy(Deformer):
    """Nested influence spheres of any depth (code [11]): a child moves with its parent.

    Levels are :class:`InfluenceSphere` objects (their own parameters, falloff and blend, all
    given in the rest frame of the mesh), listed parent-before-child, linked by ``parents`` into
    a tree (a forest). ``B_k(x)`` is level k's blended 4×4 at the vertex's input position x
    (``M_k`` or I in rigid mode; ``f_k M_k + (1 − f_k) I`` or ``R(f_k θ_k)`` about the pivot with
    smooth falloff). Each level k's *subtree* acts on a point p as::

        T_k(p) = B_k(x) · T_{c_m}( … T_{c_1}(p) … )      children c_1 < … < c_m of k

    and the vertex goes to ``y = T_{r_m}( … T_{r_1}(x) … )`` over the roots ``r_1 < … < r_m``.
    So along every chain root → … → leaf, ``y = B_root(x) · … · B_leaf(x) · x``: the deepest
    level acts first in rest space, then each ancestor carries the result, so a child's sphere
    and pivot move with its ancestors — and *only* with its ancestors: a level never carries a
    level that is not its descendant. Every level tests membership and computes its falloff
    ``f_k`` from the *rest* position x. A point inside a child's sphere but outside its
    parent's gets only the child's ``B``; a point outside every sphere is unchanged exactly.
    With one level this equals :class:`InfluenceSphere` bit for bit.

    Where the spheres of two sibling subtrees overlap (a vertex inside both), the siblings'
    subtrees are applied in list order: the earlier sibling's whole subtree first, then the
    later sibling's subtree carries that result, then the common parent — as deformers in a
    stack. For ``parents=[-1, 0, 0]``, ``y = B_0 · B_2 · B_1 · x``. Roots likewise. Where
    siblings do not overlap, their order does not matter. The device applies the levels in
    :attr:`order` (this post-order walk of the tree), computed once.

    Args:
        spheres: Levels, parent-before-child.
        parents: ``parents[k]`` is the index of level k's parent (``< k``) or −1 for a root;
            a chain ``(−1, 0, 1, …)`` by default. Any tree (or forest) is accepted.
        name: Label.

    Raises:
        DeformerError: If there are no levels, a level is not an InfluenceSphere, or
            ``parents`` has the wrong length or a parent index not before its child.
    """

    name = "hierarchy"

    def __init__(self, spheres: Sequence[InfluenceSphere], parents: Sequence[int] | None = None,
                 *, name: str = "hierarchy"):
        self.spheres = list(spheres)
        self.name = name
        n = len(self.spheres)
        if n == 0:
            raise DeformerError(f"{name}: needs at least one influence sphere")
        for k, s in enumerate(self.spheres):
            if not isinstance(s, InfluenceSphere):
                raise DeformerError(f"{name}: level {k} is not an InfluenceSphere: {s!r}")
        parents = list(range(-1, n - 1)) if parents is None else [int(p) for p in parents]
        if len(parents) != n:
            raise DeformerError(f"{name}: {n} spheres but {len(parents)} parent indices")
        for k, p in enumerate(parents):
            if not -1 <= p < k:
                raise DeformerError(
                    f"{name}: level {k} has parent {p}; parents must be −1 or an earlier level"
                )
        self.parents = parents
        #: Level indices in the order the device applies them: a post-order walk of the tree
        #: (children in list order, each subtree complete, then its parent; roots in list order).
        self.order = _post_order(parents)

    def levels(self, t: float) -> list[SphereLevel]:
        """Every level's values at normalized time ``t``."""
        return [s.level(t) for s in self.spheres]

    def bind(self, mesh: Mesh, device: wp.context.Device | str | None = None) -> None:
        super().bind(mesh, device)
        n, dev = len(self.spheres), self.device
        self._order = wp.array(np.asarray(self.order, dtype=np.int32), dtype=int, device=dev)
        self._staged: dict[str, StagedArray] = {
            "centers": StagedArray(n, wp.vec3, dev),
            "radii": StagedArray(n, float, dev),
            "betas": StagedArray(n, float, dev),
            "modes": StagedArray(n, int, dev),
            "matrices": StagedArray(n, wp.mat44, dev),
            "axes": StagedArray(n, wp.vec3, dev),
            "pivots": StagedArray(n, wp.vec3, dev),
            "angles": StagedArray(n, float, dev),
        }

    def apply(self, points_in: wp.array, points_out: wp.array, time: FrameTime) -> None:
        lv = self.levels(time.t)
        s = self._staged
        arrays: list[Any] = [
            s["centers"].upload(np.array([x.center for x in lv])),
            s["radii"].upload(np.array([x.radius for x in lv])),
            s["betas"].upload(np.array([x.beta for x in lv])),
            s["modes"].upload(np.array([x.mode for x in lv])),
            s["matrices"].upload(np.array([x.matrix for x in lv])),
            s["axes"].upload(np.array([x.axis for x in lv])),
            s["pivots"].upload(np.array([x.pivot for x in lv])),
            s["angles"].upload(np.array([x.angle for x in lv])),
        ]
        launch_elements(
            rigid_kernels.blend_sphere_hierarchy_kernel,
            points_in.shape[0],
            inputs=[points_in, self._order, *arrays],
            outputs=[points_out],
            device=self.device,
        )

    def ancestors(self, k: int) -> list[int]:
        """Indices of level k's ancestors, parent first, root last."""
        chain, p = [], self.parents[k]
        while p >= 0:
            chain.append(p)
            p = self.parents[p]
        return chain

    def helpers(self, time: FrameTime) -> list[SphereHelper]:
        """Each sphere where its ancestors carry it: centre ``B_root(c)…B_parent(c) c``.

        Helpers are named after the spheres, with ``_<level>`` appended when names repeat.
        """
        lv = self.levels(time.t)
        names = [sphere.name for sphere in self.spheres]
        unique = len(set(names)) == len(names)
        out = []
        for k, sphere in enumerate(self.spheres):
            c = lv[k].center
            p = np.append(c, 1.0)
            for j in self.ancestors(k):  # parent first: the parent's B is applied first
                p = lv[j].blended_matrices(c[None])[0] @ p
            name = sphere.name if unique else f"{sphere.name}_{k}"
            out.append(SphereHelper(name, p[:3].copy(), lv[k].radius))
        return out


def _post_order(parents: Sequence[int]) -> list[int]:
    """Level indices in post-order: each subtree (children in list order) before its root."""
    children: list[list[int]] = [[] for _ in parents]
    roots = []
    for k, p in enumerate(parents):
        (roots if p < 0 else children[p]).append(k)
    order: list[int] = []

    def visit(k: int) -> None:  # depth ≤ level count, which is small
        for c in children[k]:
            visit(c)
        order.append(k)

    for r in roots:
        visit(r)
    return order
