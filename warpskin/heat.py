"""Bone-heat skinning weights: diffused over the surface from the bones each vertex sees.

Baran & Popović, "Automatic Rigging and Animation of 3D Characters", SIGGRAPH 2007.

Equations. For every joint ``j`` (its bones: the segments of :func:`~warpskin.weights.
bone_segments`) solve on the mesh

    ``(−L + H) w_j = H p_j``

* ``L = M⁻¹ C``: the cotangent Laplacian, ``C`` the cotangent stiffness matrix
  (``C_ik = −(cot α_ik + cot β_ik) / 2`` on edges, rows summing to 0; positive semi-definite
  for every triangle mesh, non-manifold edges included: it sums per-face terms) and ``M`` the
  diagonal of mixed Voronoi areas (:mod:`warpskin.curvature`);
* ``H_ii = c / d_i²`` with ``d_i`` the distance from vertex ``i`` to its nearest *visible* bone
  (``c = heat_c``, 1 in the paper), 0 when no bone is visible;
* ``p_j(i) = 1`` when ``j`` owns that nearest visible bone, shared ``1/t`` between ``t`` tied
  joints (distances within a relative 1e-4), else 0.

Multiplied through by ``M`` the system is symmetric: ``(C + M H) w_j = M H p_j``, positive
definite on every connected piece with at least one vertex that sees a bone. It is factored
once (``H`` does not depend on ``j``) and solved for all joints whose ``p_j`` is not zero.
Since ``C 1 = 0`` the weights of a vertex sum to 1 wherever every vertex sees a bone.

Visibility. A vertex sees a bone when the segment to its closest point on it crosses no
triangle (:mod:`warpskin.kernels.visibility`, one ``wp.Mesh`` ray per candidate bone).

Then per vertex: clip to ``[0, 1]``, keep the ``K`` largest, drop weights below ``prune``,
renormalize: the ``(V, K)`` :class:`~warpskin.weights.SkinWeights` layout (decreasing; unused
slots repeat the first joint with weight 0).

Robustness (each case warned about with :class:`~warpskin.weights.WeightsWarning`):

* Coincident vertices (UV or normal seams, meshes exported as separate pieces) are welded for
  the solve (positions equal to ``weld_tolerance``) and the weights mapped back, so a seam
  does not cut the surface.
* A piece in which no vertex sees a bone, and vertices in no face, get distance weights
  (:func:`~warpskin.skin_weights.compute_distance_weights`).
* Open boundaries need nothing (the natural boundary condition), several pieces are solved
  together (block diagonal), non-manifold edges are assembled like any other.
* A vertex whose weights all fall below ``prune`` keeps its nearest visible joint. No NaN.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import warp as wp

from .errors import SkeletonError
from .kernels import curvature as curvature_kernels
from .kernels import smoothing as smoothing_kernels
from .kernels import visibility as visibility_kernels
from .launch import launch_elements
from .mesh import Mesh, get_device
from .skeleton import Skeleton
from .skin_weights import (
    SkinWeights,
    WeightsWarning,
    bone_segments,
    check_influences,
    compute_distance_weights,
)

__all__ = [
    "HEAT_SOLVERS",
    "HeatReport",
    "compute_heat_weights",
    "compute_shared_heat_weights",
    "find_visible_bones",
    "heat_system",
    "weld_points",
]

#: Sparse solvers :func:`compute_heat_weights` can use (see docs/WEIGHTS.md for the comparison).
HEAT_SOLVERS = ("splu", "cholespy")
#: Relative tolerance within which two joints are equally near (they share the heat source).
TIE_TOLERANCE = 1.0e-4
#: Joints solved together (columns of one right-hand-side block), at most, and the most
#: values one block may hold (bounds the memory on large meshes: ~160 MB per dense block).
_BLOCK = 32
_BLOCK_VALUES = 20_000_000


@dataclass
class HeatReport:
    """What one :func:`compute_heat_weights` call did, and how long each part took.

    Attributes:
        vertices: Vertices of the mesh.
        welded_vertices: Vertices after welding coincident ones.
        unseen_vertices: Welded vertices that see no bone (``H = 0`` there).
        fallback_vertices: Original vertices given distance weights (pieces with no visible
            bone, vertices in no face).
        solved_joints: Joints with a non-zero heat source (one solve each).
        solver: The sparse solver used.
        seconds: Wall-clock seconds per stage: ``weld``, ``visibility``, ``laplacian``,
            ``factor``, ``solve`` (including the top-K), ``fallback`` (distance weights),
            ``total``.
        cpu_seconds: The same stages in CPU seconds of the whole process (every thread, the
            launch pool's included): what the work costs whatever else the machine runs.
    """

    vertices: int = 0
    welded_vertices: int = 0
    unseen_vertices: int = 0
    fallback_vertices: int = 0
    solved_joints: int = 0
    solver: str = ""
    seconds: dict = field(default_factory=dict)
    cpu_seconds: dict = field(default_factory=dict)


class _StageClock:
    """Wall and process CPU seconds of consecutive stages into two dicts."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self.cpu_seconds: dict[str, float] = {}
        self._start = self._last = (time.perf_counter(), time.process_time())

    def stage(self, name: str) -> None:
        """Close the stage running since the last call under ``name``."""
        now = (time.perf_counter(), time.process_time())
        self.seconds[name] = now[0] - self._last[0]
        self.cpu_seconds[name] = now[1] - self._last[1]
        self._last = now

    def total(self) -> None:
        now = (time.perf_counter(), time.process_time())
        self.seconds["total"] = now[0] - self._start[0]
        self.cpu_seconds["total"] = now[1] - self._start[1]


def weld_points(points: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices whose positions agree to ``tolerance`` (quantized to a grid).

    Args:
        points: ``(V, 3)`` positions (metres).
        tolerance: Grid cell (metres); 0 merges only exactly equal positions.

    Returns:
        ``(representative (W,) int64, inverse (V,) int64)``: welded vertex ``k`` is original
        vertex ``representative[k]`` (the lowest index of its group) and original vertex ``i``
        becomes welded vertex ``inverse[i]``.
    """
    keys = points if tolerance <= 0 else np.round(points / tolerance)
    count = keys.shape[0]
    # rows sorted by (x, y, z), stably: equal rows are adjacent, lowest index first (a lexsort
    # of the columns is ~2.5x faster than np.unique(axis=0) on 100k rows)
    order = np.lexsort(keys.T[::-1])
    ranked = keys[order]
    starts = np.ones(count, dtype=bool)
    starts[1:] = (ranked[1:] != ranked[:-1]).any(axis=1)
    group = np.cumsum(starts) - 1
    first = order[starts]  # the lowest original index of each group
    by_first = np.argsort(first, kind="stable")  # keep the original vertex order
    rank = np.empty_like(by_first)
    rank[by_first] = np.arange(by_first.size)
    inverse = np.empty(count, dtype=np.int64)
    inverse[order] = rank[group]
    return first[by_first].astype(np.int64), inverse


def find_visible_bones(
    mesh: Mesh,
    offsets: np.ndarray,
    starts: np.ndarray,
    ends: np.ndarray,
    *,
    points: np.ndarray | None = None,
    ray_offset: float | None = None,
    device: wp.context.Device | str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Each vertex's nearest visible joint (and ties) through ``wp.Mesh`` ray casts.

    Args:
        mesh: The surface rays are tested against (its faces).
        offsets: ``(J + 1,)`` CSR offsets of each joint's segments.
        starts: ``(S, 3)`` segment starts (metres).
        ends: ``(S, 3)`` segment ends (metres).
        points: ``(V, 3)`` positions replacing the mesh's (same faces).
        ray_offset: How far each end of a visibility ray is pulled in (metres); 1e-4 × the
            mesh diagonal by default.
        device: Warp device.

    Returns:
        ``(distance (V,) float64, joints (V, MAX_TIES) int32)``: distance to the nearest
        visible bone (``inf`` when none) and the joints at that distance, -1 padded.
    """
    device = get_device(device)
    pts = mesh.points if points is None else points
    diagonal = max(float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))), 1e-12)
    if ray_offset is None:
        ray_offset = 1e-4 * diagonal
    points_wp = wp.array(pts.astype(np.float32), dtype=wp.vec3, device=device)
    surface = wp.Mesh(
        points=points_wp,
        indices=wp.array(mesh.faces.ravel(), dtype=wp.int32, device=device),
    )
    count = pts.shape[0]
    distance = wp.empty(count, dtype=wp.float32, device=device)
    joints = wp.empty((count, visibility_kernels.MAX_TIES), dtype=wp.int32, device=device)
    launch_elements(
        visibility_kernels.find_visible_bones_kernel,
        count,
        inputs=[
            surface.id,
            points_wp,
            wp.array(np.repeat(np.arange(offsets.size - 1), np.diff(offsets)).astype(np.int32),
                     dtype=wp.int32, device=device),
            wp.array(starts.astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(ends.astype(np.float32), dtype=wp.vec3, device=device),
            float(ray_offset),
            TIE_TOLERANCE,
            float(1e-6 * diagonal),
        ],
        outputs=[distance, joints],
        device=device,
    )
    d = distance.numpy().astype(np.float64)
    d[d >= 1e29] = np.inf
    return d, joints.numpy()


def heat_system(
    mesh: Mesh,
    distance: np.ndarray,
    *,
    heat_c: float = 1.0,
    device: wp.context.Device | str | None = None,
) -> tuple[sp.csr_matrix, np.ndarray]:
    """The symmetric bone-heat matrix ``C + M H`` and the diagonal ``M H``.

    Args:
        mesh: The (welded) mesh.
        distance: ``(V,)`` distance to the nearest visible bone (``inf`` where none).
        heat_c: The constant ``c`` of ``H_ii = c / d_i²``.
        device: Warp device for the cotangent and area kernels.

    Returns:
        ``(A (V, V) CSR float64, mh (V,) float64)``: ``A = C + diag(mh)``, ``mh = M_ii H_ii``.
    """
    device = get_device(device)
    dm = mesh.to_device(device)
    count = mesh.vertex_count
    ring = wp.empty(dm.ring_vertices.shape[0], dtype=wp.float32, device=device)
    launch_elements(
        smoothing_kernels.compute_cotan_weights_kernel,
        count,
        inputs=[dm.points, dm.faces, dm.star_offsets, dm.star_faces, dm.ring_offsets,
                dm.ring_vertices, 0],
        outputs=[ring],
        device=device,
    )
    weights = ring.numpy().astype(np.float64)
    # the mixed Voronoi areas of the curvature kernel (its other outputs are not needed; the
    # kernel is launched directly: compute_curvature would warn about orientation, which
    # does not matter here)
    curvature_out = [wp.empty(count, dtype=wp.float32, device=device) for _ in range(4)]
    launch_elements(
        curvature_kernels.compute_vertex_curvature_kernel,
        count,
        inputs=[dm.points, dm.faces, dm.star_offsets, dm.star_faces,
                wp.zeros(count, dtype=wp.int32, device=device)],
        outputs=curvature_out,
        device=device,
    )
    area = curvature_out[2].numpy().astype(np.float64)
    with np.errstate(divide="ignore"):
        h = np.where(np.isfinite(distance), heat_c / np.maximum(distance, 1e-300) ** 2, 0.0)
    # a vertex on a bone (d = 0) gets a huge but finite H: w = p there to rounding
    h = np.minimum(h, 1e12 * heat_c / max(mesh.diagonal, 1e-12) ** 2)
    mh = area * h
    topo = mesh.topology
    rows = np.repeat(np.arange(count), np.diff(topo.ring_offsets))
    off = sp.csr_matrix((-weights, topo.ring_vertices, topo.ring_offsets), shape=(count, count))
    diagonal = np.bincount(rows, weights=weights, minlength=count) + mh
    return (off + sp.diags(diagonal, format="csr")).tocsr(), mh


class _Factor:
    """One factorization of a symmetric positive definite matrix; ``solve(B)`` for (n, k)."""

    def __init__(self, matrix: sp.csr_matrix, solver: str):
        self.solver = solver
        n = matrix.shape[0]
        if solver == "cholespy":
            try:
                import cholespy
            except ImportError:
                raise SkeletonError(
                    "solver 'cholespy' needs the cholespy package (pip install cholespy)"
                ) from None
            lower = sp.tril(matrix, format="csr")  # CHOLMOD reads the lower triangle
            lower.sort_indices()
            self._chol = cholespy.CholeskySolverD(
                n, lower.indptr.astype(np.int32), lower.indices.astype(np.int32),
                lower.data.astype(np.float64), cholespy.MatrixType.CSR,
            )
        elif solver == "splu":
            from scipy.sparse.linalg import splu

            self._lu = splu(
                matrix.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )
        else:
            raise SkeletonError(f"unknown heat solver {solver!r}; expected one of "
                                f"{list(HEAT_SOLVERS)}")

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        if self.solver == "cholespy":
            b = np.ascontiguousarray(rhs, dtype=np.float64)
            x = np.zeros_like(b)
            self._chol.solve(b, x)
            return x
        return self._lu.solve(np.asfortranarray(rhs, dtype=np.float64))


def _factor(matrix: sp.csr_matrix, solver: str, where: str) -> _Factor:
    """Factor with ``solver``, falling back to SuperLU if CHOLMOD refuses the matrix.

    A matrix neither can factor (singular) is a :class:`SkeletonError`.
    """
    try:
        return _Factor(matrix, solver)
    except SkeletonError:
        raise
    except Exception as exc:  # noqa: BLE001 - the solvers raise RuntimeError / ValueError
        if solver != "splu":
            try:
                return _Factor(matrix, "splu")
            except Exception:  # noqa: BLE001
                pass
        raise SkeletonError(f"{where}bone heat: the system could not be factored ({exc}); "
                            "check for degenerate faces") from None


def _default_solver() -> str:
    try:
        import cholespy  # noqa: F401
    except ImportError:
        return "splu"
    return "cholespy"


def _top_k(
    best_w: np.ndarray, best_j: np.ndarray, block: np.ndarray, joints: np.ndarray, k: int
) -> tuple[np.ndarray, np.ndarray]:
    """Merge a block of weights (n, b) for ``joints`` (b,) into the running top-K."""
    w = np.concatenate([best_w, block], axis=1)
    j = np.concatenate([best_j, np.broadcast_to(joints, block.shape)], axis=1)
    if w.shape[1] > k:
        part = np.argpartition(-w, k - 1, axis=1)[:, :k]
        w = np.take_along_axis(w, part, axis=1)
        j = np.take_along_axis(j, part, axis=1)
    return w, j


def compute_heat_weights(
    mesh: Mesh,
    skeleton: Skeleton,
    *,
    influences: int = 4,
    heat_c: float = 1.0,
    prune: float = 1e-3,
    leaf_length: float | Sequence[float] | Mapping[str, float] = 0.0,
    deforming: Sequence[str] | None = None,
    points: np.ndarray | None = None,
    weld_tolerance: float | None = None,
    ray_offset: float | None = None,
    solver: str | None = None,
    fallback: dict | None = None,
    device: wp.context.Device | str | None = None,
    warn: bool = True,
    report: HeatReport | None = None,
) -> SkinWeights:
    """Bone-heat weights (see the module docstring for the equations).

    Args:
        mesh: The mesh in bind pose.
        skeleton: Its skeleton (bind pose = rest pose).
        influences: ``K`` influences kept per vertex, 1 to 8.
        heat_c: The constant ``c`` of ``H_ii = c / d_i²`` (> 0; 1 in the paper; larger keeps
            weights closer to the nearest bone).
        prune: Weights below this (after the top-K) are dropped before renormalizing.
        leaf_length: Bone length of leaf joints (:func:`~warpskin.weights.bone_segments`).
        deforming: Joints allowed to influence vertices (all by default).
        points: ``(V, 3)`` positions to use instead of the mesh's (already validated).
        weld_tolerance: Positions closer than this are one vertex for the solve (metres);
            1e-6 × the mesh diagonal by default, 0 for exact equality only.
        ray_offset: Visibility ray end offset (metres; 1e-4 × the diagonal by default).
        solver: ``"cholespy"`` (CHOLMOD, when installed; the default then) or ``"splu"``
            (SciPy's SuperLU).
        fallback: Options of the distance weights used where heat cannot reach
            (``falloff``, ``power``, ``radius``).
        device: Warp device for the kernels (the factorization runs on the host).
        warn: Warn (:class:`WeightsWarning`) about welded seams, pieces, boundaries,
            non-manifold edges, unreachable vertices and joints that influence nothing.
        report: A :class:`HeatReport` to fill with counts and timings.

    Returns:
        :class:`SkinWeights` with ``(V, K)`` arrays.

    Raises:
        SkeletonError: On a bad option (K out of range, ``heat_c`` ≤ 0, unknown solver ...).
    """
    clock = _StageClock()
    k = check_influences(influences)
    if not (np.isfinite(heat_c) and heat_c > 0):
        raise SkeletonError(f"heat_c must be a finite number > 0, got {heat_c}")
    if not (np.isfinite(prune) and 0 <= prune < 1):
        raise SkeletonError(f"prune must be in [0, 1), got {prune}")
    solver = solver or _default_solver()
    if solver not in HEAT_SOLVERS:
        raise SkeletonError(f"unknown heat solver {solver!r}; expected one of {list(HEAT_SOLVERS)}")
    device = get_device(device)
    pts = mesh.points if points is None else np.asarray(points, dtype=np.float64)
    count = pts.shape[0]
    where = f"{mesh.source}: " if mesh.source else ""
    offsets, starts, ends = bone_segments(skeleton, leaf_length=leaf_length, deforming=deforming)
    diagonal = max(float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))), 1e-12)

    # 1. weld coincident vertices; drop faces that collapse
    tol = 1e-6 * diagonal if weld_tolerance is None else float(weld_tolerance)
    representative, inverse = weld_points(pts, tol)
    faces = inverse[mesh.faces]
    keep = ((faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])
            & (faces[:, 2] != faces[:, 0]))
    welded = Mesh(pts[representative], faces[keep].astype(np.int32), source=mesh.source)
    n = welded.vertex_count
    topo = welded.topology
    clock.stage("weld")

    # 2. nearest visible bone
    distance, nearest = find_visible_bones(welded, offsets, starts, ends,
                                           ray_offset=ray_offset, device=device)
    clock.stage("visibility")

    # 3. the symmetric system on the pieces that see a bone
    matrix, mh = heat_system(welded, distance, heat_c=heat_c, device=device)
    labels = topo.component_labels
    pieces = int(labels.max()) + 1 if n else 0
    lit = np.zeros(pieces, dtype=bool)
    lit[labels[mh > 0]] = True
    # a vertex only in degenerate faces has an empty row: it cannot be solved for
    solvable = lit[labels] & ~topo.isolated_vertices & (matrix.diagonal() > 0)
    index = np.flatnonzero(solvable)
    system = matrix[index][:, index].tocsr()
    ties = (nearest[index] >= 0).sum(axis=1)
    clock.stage("laplacian")

    # 4. one factorization, a solve per block of joints with a heat source, running top-K
    best_w = np.zeros((index.size, 0))
    best_j = np.zeros((index.size, 0), dtype=np.int64)
    sources = np.unique(nearest[index][nearest[index] >= 0])
    if index.size:
        factor = _factor(system, solver, where)
        clock.stage("factor")
        share = np.where(ties > 0, mh[index] / np.maximum(ties, 1), 0.0)
        column_of = np.full(skeleton.joint_count, -1, dtype=np.int64)
        width = max(4, min(_BLOCK, _BLOCK_VALUES // max(index.size, 1)))
        for first in range(0, sources.size, width):
            block = sources[first:first + width]
            column_of[:] = -1
            column_of[block] = np.arange(block.size)
            rhs = np.zeros((index.size, block.size))
            for slot in range(visibility_kernels.MAX_TIES):
                joint = nearest[index, slot]
                col = np.where(joint >= 0, column_of[np.maximum(joint, 0)], -1)
                rows = np.flatnonzero(col >= 0)
                rhs[rows, col[rows]] += share[rows]
            solution = factor.solve(rhs)
            best_w, best_j = _top_k(best_w, best_j, solution, block, k)
    else:
        clock.stage("factor")

    # 5. clip, prune, renormalize, sort; rows with nothing left keep their nearest joint
    w = np.zeros((n, k))
    j = np.zeros((n, k), dtype=np.int64)
    cols = best_w.shape[1]
    w[index, :cols] = np.clip(best_w, 0.0, 1.0)
    j[index, :cols] = best_j
    w[w < prune] = 0.0
    total = w.sum(axis=1)
    empty = solvable & ~(total > 0)
    if empty.any():
        rows = np.flatnonzero(empty & (nearest[:, 0] >= 0))
        w[rows] = 0.0
        w[rows, 0] = 1.0
        j[rows, 0] = nearest[rows, 0]
        total = w.sum(axis=1)
    ok = total > 0
    w[ok] /= total[ok, None]
    order = np.argsort(-w, axis=1, kind="stable")
    w = np.take_along_axis(w, order, axis=1)
    j = np.take_along_axis(j, order, axis=1)
    j = np.where(w > 0, j, j[:, :1])
    clock.stage("solve")

    # 6. back to the original vertices; distance weights where heat could not reach
    out_w = w[inverse].astype(np.float32)
    out_j = j[inverse].astype(np.int32)
    fallback_rows = np.flatnonzero(~ok[inverse])
    if fallback_rows.size:  # only those vertices (a point cloud: one degenerate face)
        # The cloud also holds the mesh's two bounding-box corners: its diagonal, which sets
        # the falloff's epsilon, is then the mesh's own, and each row gets the very bits that
        # compute_distance_weights gives the whole mesh (the corners' rows are dropped).
        corners = mesh.bounds
        cloud = Mesh(np.vstack([mesh.points[fallback_rows], corners]),
                     np.zeros((1, 3), dtype=np.int32), source=mesh.source)
        distance_weights = compute_distance_weights(
            cloud, skeleton, influences=k, leaf_length=leaf_length, deforming=deforming,
            points=np.vstack([pts[fallback_rows], corners]), device=device, warn=False,
            **(fallback or {}),
        )
        out_w[fallback_rows] = distance_weights.joint_weights[:-2]
        out_j[fallback_rows] = distance_weights.joint_indices[:-2]
    weights = SkinWeights(out_j, out_w)
    clock.stage("fallback")
    clock.total()

    if report is not None:
        report.vertices = count
        report.welded_vertices = n
        report.unseen_vertices = int(np.count_nonzero(~np.isfinite(distance)))
        report.fallback_vertices = int(fallback_rows.size)
        report.solved_joints = int(sources.size)
        report.solver = solver
        report.seconds = clock.seconds
        report.cpu_seconds = clock.cpu_seconds
    if warn:
        _warn_about(where, skeleton, weights, offsets, welded, count, distance, lit,
                    fallback_rows.size)
    return weights


def _warn_about(where: str, skeleton: Skeleton, weights: SkinWeights, offsets: np.ndarray,
                welded: Mesh, count: int, distance: np.ndarray, lit: np.ndarray,
                fallback: int) -> None:
    topo = welded.topology
    notes = []
    if welded.vertex_count < count:
        notes.append(f"welded {count - welded.vertex_count} coincident vertices for the solve")
    pieces = lit.size - int(np.count_nonzero(topo.isolated_vertices))
    if pieces > 1:
        notes.append(f"{pieces} separate pieces (heat stays within each)")
    if topo.boundary_edges.shape[0]:
        notes.append(f"{topo.boundary_edges.shape[0]} open boundary edges")
    if topo.nonmanifold_edges.shape[0]:
        notes.append(f"{topo.nonmanifold_edges.shape[0]} non-manifold edges")
    fans = int(np.count_nonzero(topo.nonmanifold_vertices))
    if fans:
        notes.append(f"{fans} vertices where pieces touch at a point")
    unseen = int(np.count_nonzero(~np.isfinite(distance) & ~topo.isolated_vertices))
    if unseen:
        notes.append(f"{unseen} vertices see no bone (heat reaches them from their neighbours)")
    if fallback:
        dark = int(np.count_nonzero(~lit)) - int(np.count_nonzero(topo.isolated_vertices))
        notes.append(f"{fallback} vertices use distance weights "
                     f"({max(dark, 0)} pieces see no bone, or vertices in no face)")
    if notes:
        warnings.warn(f"{where}bone heat: " + "; ".join(notes), WeightsWarning, stacklevel=3)
    used = np.zeros(skeleton.joint_count, dtype=bool)
    used[weights.joint_indices[weights.joint_weights > 0]] = True
    owns = np.diff(offsets) > 0
    idle = [skeleton.names[j] for j in np.flatnonzero(owns & ~used)]
    if idle:
        warnings.warn(f"{where}{len(idle)} joint(s) influence no vertex: {idle}",
                      WeightsWarning, stacklevel=3)


def compute_shared_heat_weights(
    meshes: Sequence[Mesh], skeleton: Skeleton, **options
) -> list[SkinWeights]:
    """Bone heat over several meshes bound to one skeleton, solved as one surface.

    A character exported as separate meshes (body, head, legs) has coincident vertices where
    the meshes meet; stacking them lets :func:`compute_heat_weights` weld those seams, so heat
    flows across them and every ray sees the whole character.

    Args:
        meshes: The meshes in bind pose, in skeleton space.
        skeleton: Their skeleton.
        **options: Keyword options of :func:`compute_heat_weights` (``points`` excluded).

    Returns:
        One :class:`SkinWeights` per mesh, in order.
    """
    if "points" in options:
        raise SkeletonError("compute_shared_heat_weights takes each mesh's own points")
    sizes = [m.vertex_count for m in meshes]
    starts = np.concatenate([[0], np.cumsum(sizes)])
    faces = np.vstack([m.faces + s for m, s in zip(meshes, starts[:-1], strict=True)])
    sources = sorted({m.source for m in meshes if m.source})
    stacked = Mesh(np.vstack([m.points for m in meshes]), faces.astype(np.int32),
                   source=sources[0] if len(sources) == 1 else None)
    weights = compute_heat_weights(stacked, skeleton, **options)
    return [SkinWeights(weights.joint_indices[a:b], weights.joint_weights[a:b])
            for a, b in zip(starts[:-1], starts[1:], strict=True)]
