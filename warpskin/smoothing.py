"""Laplacian smoothing of a mesh's points with Warp kernels.

One explicit step, for vertex ``i`` with 1-ring ``N(i)`` and edge weights ``w_ij``::

    y_i = (1 − λ)·x_i + λ·Σ_j w_ij x_j / Σ_j w_ij

a convex combination of ``x_i`` and the weighted barycentre of its neighbours when
``λ ∈ [0, 1]``. (The lab's handout writes the step as ``x_i + λ'/|N(i)| Σ_j (x_i − x_j)``; its
``λ'`` is this ``λ`` negated, so its smoothing range is ``λ' ∈ [−1, 0]``.)

The methods:

* ``"uniform"``: ``w_ij = 1`` (the umbrella operator);
* ``"cotan"``: ``w_ij = (cot α_ij + cot β_ij) / 2`` from the current points, negative weights
  clamped to 0 (then normalized by their sum, so the step is still a convex combination);
* ``"taubin"``: a ``λ`` step then a ``μ`` step (``μ < −λ < 0``), which cancels the shrinkage;
  by default ``μ = taubin_mu(λ)`` (pass band ``k_pb = 1/λ + 1/μ = 0.1``);
* ``"implicit"``: backward Euler ``(I − λL)·y = x`` with ``L = D⁻¹W − I``, solved in the
  symmetric form ``(D + λ(D − W))·y = D·x`` with Warp's sparse matrices (a ``warp.sparse``
  BSR matrix, products by ``bsr_mv``) and a Jacobi-preconditioned conjugate gradient whose dot
  products are float64 partial sums over fixed blocks added in a fixed order (deterministic,
  no atomics; Warp 1.19's ``warp.optim.linear.cg`` reduces with 512-wide tiles that cost
  ~16 ms per dot product on the CPU); stable for every ``λ ≥ 0``.

For the explicit operators a mode of "frequency" ``k ∈ [0, 2]`` (an eigenvector of ``I − D⁻¹W``
with eigenvalue ``k``) is multiplied per step by ``1 − λk``: ``|1 − λk| ≤ 1`` for all ``k``
exactly when ``λ ∈ [0, 1]``; beyond it the highest frequencies (``k`` near 2, factor
``1 − 2λ``) grow. A Taubin iteration multiplies it by ``(1 − λk)(1 − μk)``, a parabola in
``k`` whose largest magnitude on ``[0, 2]`` is at ``k = 0``, ``k = 2`` or its vertex; the pair
is accepted while that maximum is at most :data:`TAUBIN_GAIN_TOLERANCE` (a little above 1: the
pass band of every Taubin pair bumps slightly above 1, e.g. 1.0008 for λ = 0.5, μ = −0.53).
:func:`check_lambda` warns with :class:`~warpskin.errors.StabilityWarning`.

**Open boundaries shrink.** A boundary vertex averages its neighbours like any other, so an
open boundary curve is smoothed (and pulled inwards) too: a flat disc's rim contracts. With
``pin_boundary=True`` (uniform method) every boundary vertex keeps its position (its row of the
operator is the identity). On a closed mesh the uniform step equals trimesh's
``filter_laplacian(lamb=λ, volume_constraint=False)``; on an open mesh trimesh's operator
differs at the boundary (pig, 3 steps of λ = 0.5: up to 0.022 at boundary vertices, 0.006
inside), so that equality holds for closed meshes only.

:class:`LaplacianSmoother` is the per-frame API (buffers allocated once); :func:`smooth_points`
and :func:`smooth_mesh` are one-shot conveniences. Smoothing warns (``MeshWarning``) when most
of a mesh's vertices are coincident (an unwelded mesh: every face collapses to a point).
"""

from __future__ import annotations

import numbers
import warnings

import numpy as np
import warp as wp

from .errors import StabilityWarning, WarpskinError
from .kernels import smoothing as ks
from .launch import SPLIT_THRESHOLD, launch_elements
from .mesh import DeviceMesh, Mesh, warn_unwelded
from .params import Param, evaluate

__all__ = [
    "METHODS",
    "TAUBIN_GAIN_TOLERANCE",
    "TAUBIN_PASS_BAND",
    "LaplacianSmoother",
    "SmoothingError",
    "check_lambda",
    "check_method",
    "explicit_factor",
    "check_iterations",
    "smooth_mesh",
    "smooth_points",
    "taubin_factor",
    "taubin_max_gain",
    "taubin_mu",
]

#: The smoothing methods.
METHODS = ("uniform", "cotan", "taubin", "implicit")
#: Default Taubin pass-band frequency ``k_pb = 1/λ + 1/μ`` of :func:`taubin_mu`.
TAUBIN_PASS_BAND = 0.1
#: Largest per-iteration Taubin gain ``|(1 − λk)(1 − μk)|`` over ``k ∈ [0, 2]`` that
#: :func:`check_lambda` accepts: 1 plus room for the pass-band bump (at most ~1.0008 for the
#: usual pairs) and for rounding; a gain of 1.01 doubles a mode only after ~70 iterations.
TAUBIN_GAIN_TOLERANCE = 1.01
#: Most vertices one CPU thread of the uniform step handles (measured best at 2.6M vertices).
_UNIFORM_RUN_MAX = 16
#: Largest frequency ``k`` of ``I − D⁻¹W`` (non-negative weights: its eigenvalues lie in [0, 2]).
_K_MAX = 2.0


def check_iterations(iterations) -> int:
    """``iterations`` as an int >= 0; raises :class:`SmoothingError` for anything else.

    Whole numbers only: ``2.5``, ``"3"``, ``None`` and ``True`` are refused (``3.0`` is 3).
    """
    if (isinstance(iterations, (bool, np.bool_)) or not isinstance(iterations, numbers.Real)
            or not np.isfinite(iterations) or not float(iterations).is_integer()):
        raise SmoothingError(f"iterations must be a whole number >= 0, got {iterations!r}")
    if iterations < 0:
        raise SmoothingError(f"iterations must be >= 0, got {iterations}")
    return int(iterations)


class SmoothingError(WarpskinError, ValueError):
    """A smoothing method or parameter is invalid."""


def check_method(method: str) -> str:
    """Return ``method`` if it is one of :data:`METHODS`.

    Raises:
        SmoothingError: Naming the unknown method and the known ones.
    """
    if method not in METHODS:
        raise SmoothingError(
            f"unknown smoothing method {method!r}; expected one of {', '.join(METHODS)}"
        )
    return method


def taubin_mu(lam: float, pass_band: float = TAUBIN_PASS_BAND) -> float:
    """Taubin's μ for ``lam`` and pass band ``k_pb``: ``μ = 1 / (k_pb − 1/λ) = −λ / (1 − k_pb λ)``.

    ``|μ|`` is then slightly larger than λ (no shrinkage of the frequencies below ``k_pb``) and
    the pair's gain stays within :data:`TAUBIN_GAIN_TOLERANCE` for every λ in (0, 0.6]. λ = 0
    gives μ = 0 (both steps the identity).

    Args:
        lam: The λ step, ``0 <= λ < 1/k_pb``.
        pass_band: ``k_pb`` in (0, 2).

    Raises:
        SmoothingError: For λ or ``k_pb`` out of those ranges.
    """
    lam, pass_band = float(lam), float(pass_band)
    if not 0.0 < pass_band < _K_MAX:
        raise SmoothingError(f"Taubin pass band must be in (0, 2), got {pass_band}")
    if not (np.isfinite(lam) and 0.0 <= lam < 1.0 / pass_band):
        raise SmoothingError(
            f"taubin_mu needs 0 <= λ < 1/k_pb = {1.0 / pass_band:g}, got λ = {lam}"
        )
    return -lam / (1.0 - pass_band * lam)


def taubin_max_gain(lam: float, mu: float) -> tuple[float, float]:
    """Largest ``|(1 − λk)(1 − μk)|`` over ``k ∈ [0, 2]`` and the ``k`` where it is reached.

    The gain is a parabola in ``k``: its extremes on the interval are at the ends or at the
    vertex ``k = (λ + μ) / (2λμ)``, evaluated exactly (no sampling grid).
    """
    candidates = [0.0, _K_MAX]
    if lam * mu != 0.0:
        vertex = (lam + mu) / (2.0 * lam * mu)
        if 0.0 < vertex < _K_MAX:
            candidates.append(vertex)
    k = np.asarray(candidates)
    gains = np.abs(taubin_factor(lam, mu, k))
    best = int(np.argmax(gains))
    return float(gains[best]), float(k[best])


def explicit_factor(lam: float, k: np.ndarray | float) -> np.ndarray | float:
    """Per-step gain ``1 − λk`` of an explicit step on a mode of frequency ``k ∈ [0, 2]``."""
    return 1.0 - lam * np.asarray(k)


def taubin_factor(lam: float, mu: float, k: np.ndarray | float) -> np.ndarray | float:
    """Gain ``(1 − λk)(1 − μk)`` of one Taubin iteration on a mode of frequency ``k``."""
    k = np.asarray(k)
    return (1.0 - lam * k) * (1.0 - mu * k)


def check_lambda(method: str, lam: float, mu: float | None = None, *, stacklevel: int = 2) -> bool:
    """Check ``λ`` (and ``μ``) against the stable range of ``method``.

    Args:
        method: One of :data:`METHODS`.
        lam: The step's λ.
        mu: Taubin's μ (only for ``"taubin"``); :func:`taubin_mu` of λ when None.
        stacklevel: Passed to :func:`warnings.warn`.

    Returns:
        True when the parameters are in the stable range: λ ∈ [0, 1] for the explicit
        methods; for Taubin ``0 < λ < −μ`` and a gain ``|(1 − λk)(1 − μk)|`` of at most
        :data:`TAUBIN_GAIN_TOLERANCE` for every ``k ∈ [0, 2]``.

    Warns:
        StabilityWarning: Naming the range and why, when an explicit method leaves it (for
            Taubin: the largest gain, the frequency where it peaks and a suggested μ).

    Raises:
        SmoothingError: For an unknown method, a non-finite λ or μ, or λ < 0 with
            ``"implicit"`` (the system is then no longer positive definite).
    """
    check_method(method)
    lam = float(lam)
    if not np.isfinite(lam):
        raise SmoothingError(f"smoothing λ must be finite, got {lam}")
    if method == "implicit":
        if lam < 0:
            raise SmoothingError(
                f"implicit smoothing needs λ >= 0 (I − λL is positive definite only then), "
                f"got {lam}"
            )
        return True
    if method in ("uniform", "cotan"):
        if 0.0 <= lam <= 1.0:
            return True
        warnings.warn(
            f"λ = {lam:g} is outside [0, 1], the stable range of explicit {method} Laplacian "
            f"smoothing: each step multiplies a mode of frequency k ∈ [0, 2] by 1 − λk, whose "
            f"magnitude exceeds 1 for the highest frequencies (1 − 2λ = {1 - 2 * lam:g}), so "
            f"those modes grow instead of decaying",
            StabilityWarning,
            stacklevel=stacklevel,
        )
        return False
    problems = []
    if mu is None:
        if 0.0 < lam < 1.0 / TAUBIN_PASS_BAND:
            mu = taubin_mu(lam)
        else:
            problems.append(f"μ = taubin_mu(λ) needs 0 < λ < {1.0 / TAUBIN_PASS_BAND:g}")
    else:
        mu = float(mu)
        if not np.isfinite(mu):
            raise SmoothingError(f"Taubin μ must be finite, got {mu}")
    if mu is not None:
        if not (lam > 0 and mu < -lam):
            problems.append("Taubin smoothing needs λ > 0 and μ < −λ (else it shrinks or sharpens)")
        gain, peak = taubin_max_gain(lam, mu)
        if gain > TAUBIN_GAIN_TOLERANCE:
            advice = "use λ <= 0.5"
            if 0.0 < lam < 1.0 / TAUBIN_PASS_BAND:
                suggested = taubin_mu(lam)
                if taubin_max_gain(lam, suggested)[0] <= TAUBIN_GAIN_TOLERANCE:
                    advice = (f"try μ = {suggested:.4g} (taubin_mu(λ), pass band "
                              f"{TAUBIN_PASS_BAND:g})")
            problems.append(
                f"the gain |(1 − λk)(1 − μk)| per iteration reaches {gain:.4g} at k = {peak:.3g} "
                f"(more than {TAUBIN_GAIN_TOLERANCE:g}), so that frequency grows; {advice}"
            )
    if not problems:
        return True
    shown = "None" if mu is None else f"{mu:g}"
    warnings.warn(
        f"Taubin λ = {lam:g}, μ = {shown} are outside the stable range: " + "; ".join(problems),
        StabilityWarning,
        stacklevel=stacklevel,
    )
    return False


class LaplacianSmoother:
    """Smoothing bound to one mesh on one device; :meth:`smooth` allocates nothing.

    Args:
        mesh: The mesh (uploaded and cached) or its device copy.
        method: ``"uniform"``, ``"cotan"``, ``"taubin"`` or ``"implicit"``.
        weights: Edge weights of ``"taubin"`` and ``"implicit"``: ``"uniform"`` (default) or
            ``"cotan"``. Fixed by ``method`` for the other two.
        clamp_negative: Clamp negative cotangent weights to 0 (default; needed for a convex
            combination and a positive-definite implicit system).
        tolerance: Relative residual at which conjugate gradient stops (implicit).
        max_cg_iterations: Cap on conjugate-gradient iterations per solve (implicit).
        pin_boundary: Keep every boundary vertex (on an edge of one face) where it is; uniform
            method and a host :class:`Mesh` only. Without it an open boundary shrinks.
        device: Warp device for a host :class:`Mesh`.

    Raises:
        SmoothingError: For an unknown method or weights, or ``pin_boundary`` with another
            method or a :class:`DeviceMesh`.

    Warns:
        MeshWarning: When most vertices of a host :class:`Mesh` are coincident (unwelded).
    """

    def __init__(
        self,
        mesh: Mesh | DeviceMesh,
        *,
        method: str = "uniform",
        weights: str | None = None,
        clamp_negative: bool = True,
        tolerance: float = 1e-6,
        max_cg_iterations: int = 500,
        pin_boundary: bool = False,
        device: wp.context.Device | str | None = None,
    ):
        check_method(method)
        self.pin_boundary = bool(pin_boundary)
        if self.pin_boundary and method != "uniform":
            raise SmoothingError(f"pin_boundary is offered for the uniform method, not {method!r}")
        if self.pin_boundary and not isinstance(mesh, Mesh):
            raise SmoothingError("pin_boundary needs a host Mesh (its boundary), not a DeviceMesh")
        if isinstance(mesh, Mesh):
            warn_unwelded(mesh, "smoothing", stacklevel=3)
        if method in ("uniform", "cotan"):
            if weights not in (None, method):
                raise SmoothingError(f"method {method!r} fixes weights={method!r}, got {weights!r}")
            weights = method
        weights = weights or "uniform"
        if weights not in ("uniform", "cotan"):
            raise SmoothingError(
                f"unknown smoothing weights {weights!r}; expected uniform or cotan"
            )
        self.device_mesh = mesh.to_device(device) if isinstance(mesh, Mesh) else mesh
        self.device = self.device_mesh.device
        self.method = method
        self.weights = weights
        self.clamp_negative = bool(clamp_negative)
        dm = self.device_mesh
        v = dm.vertex_count
        # uniform explicit steps do not read weights; cotan and implicit need them
        needs_weights = weights == "cotan" or method == "implicit"
        self._ring_weights = wp.ones(dm.ring_vertices.shape[0] if needs_weights else 0,
                                     dtype=wp.float32, device=self.device)
        if self.pin_boundary:  # weight rows of boundary vertices 0: the general kernel keeps them
            topo = mesh.topology
            pinned = np.repeat(topo.boundary_vertices, np.diff(topo.ring_offsets))
            self._ring_weights = wp.array((~pinned).astype(np.float32), dtype=wp.float32,
                                          device=self.device)
        self._buffers = [wp.empty(v, dtype=wp.vec3, device=self.device) for _ in range(2)]
        # vertices per thread of the uniform step: runs on the CPU (fewer offset reads and
        # per-thread overhead), yet enough threads for launch_elements to split the launch
        self._uniform_run = (
            max(1, min(_UNIFORM_RUN_MAX, v // SPLIT_THRESHOLD)) if self.device.is_cpu else 1
        )
        #: (iterations, residual norm, absolute tolerance) of the last conjugate-gradient solve.
        self.last_solve: tuple[int, float, float] | None = None
        if method == "implicit":
            self._bind_implicit(tolerance, max_cg_iterations)

    # -- implicit system -----------------------------------------------------------------
    def _bind_implicit(self, tolerance: float, max_cg_iterations: int) -> None:
        import warp.sparse as sparse

        dm = self.device_mesh
        v = dm.vertex_count
        ring_offsets = dm.ring_offsets.numpy()
        ring_vertices = dm.ring_vertices.numpy()
        rows = np.concatenate([np.repeat(np.arange(v), np.diff(ring_offsets)), np.arange(v)])
        cols = np.concatenate([ring_vertices, np.arange(v)])
        order = np.lexsort((cols, rows))
        rows, cols = rows[order].astype(np.int32), cols[order].astype(np.int32)
        values = wp.zeros(rows.shape[0], dtype=wp.mat33, device=self.device)
        matrix = sparse.bsr_from_triplets(
            v, v,
            wp.array(rows, dtype=wp.int32, device=self.device),
            wp.array(cols, dtype=wp.int32, device=self.device),
            values,
            prune_numerical_zeros=False,
        )
        expected_offsets = np.zeros(v + 1, dtype=np.int64)
        np.cumsum(np.bincount(rows, minlength=v), out=expected_offsets[1:])
        if not (np.array_equal(matrix.offsets.numpy()[: v + 1], expected_offsets)
                and np.array_equal(matrix.columns.numpy()[: rows.shape[0]], cols)):
            raise SmoothingError("internal: sparse matrix layout differs from the 1-ring CSR")
        self._matrix = matrix
        self._inverse_diagonal = wp.ones(v, dtype=wp.vec3, device=self.device)
        self._rhs = wp.zeros(v, dtype=wp.vec3, device=self.device)
        self._tolerance = float(tolerance)
        self._max_cg_iterations = int(max_cg_iterations)
        # conjugate-gradient work vectors (residual r, preconditioned z, direction p, A·p) and
        # the per-block partial sums of its dot products
        self._cg = [wp.zeros(v, dtype=wp.vec3, device=self.device) for _ in range(4)]
        blocks = -(-v // ks.REDUCTION_BLOCK)
        self._dot_partials = wp.zeros(blocks, dtype=wp.float64, device=self.device)
        self._step_partials = wp.zeros(blocks, dtype=wp.vec2d, device=self.device)

    def _dot(self, a: wp.array, b: wp.array) -> float:
        """``Σ a_i · b_i``: float64 partial sums per fixed block, added in block order."""
        v = a.shape[0]
        launch_elements(ks.dot_blocks_kernel, self._dot_partials.shape[0], inputs=[a, b, v],
                        outputs=[self._dot_partials], device=self.device)
        return float(np.sum(self._dot_partials.numpy()))

    def _cg_update(self, alpha: float, x: wp.array) -> tuple[float, float]:
        r, z, p, ap = self._cg
        launch_elements(
            ks.update_cg_solution_kernel,
            self._step_partials.shape[0],
            inputs=[float(alpha), p, ap, self._inverse_diagonal, x.shape[0]],
            outputs=[x, r, z, self._step_partials],
            device=self.device,
        )
        rz, rr = np.sum(self._step_partials.numpy(), axis=0)
        return float(rz), float(rr)

    def _set_direction(self, beta: float) -> None:
        _, z, p, _ = self._cg
        launch_elements(ks.update_cg_direction_kernel, p.shape[0], inputs=[float(beta), z],
                        outputs=[p], device=self.device)

    def _solve(self, b: wp.array, x: wp.array) -> tuple[int, float, float]:
        """Jacobi-preconditioned conjugate gradient on ``A x = b``, starting from ``x``.

        ``A`` is the bound ``warp.sparse`` BSR matrix (products by :func:`warp.sparse.bsr_mv`);
        the dot products are float64 sums over fixed blocks, added in a fixed order, so the
        solve is deterministic and independent of the CPU thread split. Stops when
        ``‖r‖ ≤ tolerance·‖b‖`` or after ``max_cg_iterations`` iterations.

        Returns:
            ``(iterations, ‖r‖, tolerance·‖b‖)`` with ``r`` the recursively updated residual.
        """
        import warp.sparse as sparse

        r, _, p, ap = self._cg
        atol = self._tolerance * float(np.sqrt(self._dot(b, b)))
        wp.copy(r, b)
        sparse.bsr_mv(self._matrix, x, r, alpha=-1.0, beta=1.0)  # r = b − A x
        p.zero_()
        ap.zero_()
        rz, rr = self._cg_update(0.0, x)  # z = M⁻¹ r (x and r unchanged: α = 0, p = A p = 0)
        self._set_direction(0.0)  # p = z
        iterations = 0
        while np.sqrt(rr) > atol and iterations < self._max_cg_iterations:
            sparse.bsr_mv(self._matrix, p, ap, alpha=1.0, beta=0.0)
            curvature = self._dot(p, ap)
            if not curvature > 0.0:  # p = 0 (exact solution) or a breakdown
                break
            rz_next, rr = self._cg_update(rz / curvature, x)
            self._set_direction(rz_next / rz if rz != 0.0 else 0.0)
            rz = rz_next
            iterations += 1
        return iterations, float(np.sqrt(rr)), atol

    # -- steps -------------------------------------------------------------------------------
    def _update_weights(self, points: wp.array) -> None:
        if self.weights != "cotan":
            return
        dm = self.device_mesh
        launch_elements(
            ks.compute_cotan_weights_kernel,
            dm.vertex_count,
            inputs=[points, dm.faces, dm.star_offsets, dm.star_faces, dm.ring_offsets,
                    dm.ring_vertices, int(self.clamp_negative)],
            outputs=[self._ring_weights],
            device=self.device,
        )

    def _explicit_step(self, source: wp.array, target: wp.array, lam: float) -> None:
        dm = self.device_mesh
        if self.weights == "uniform" and not self.pin_boundary:  # weights 1: not read
            run = self._uniform_run
            launch_elements(
                ks.smooth_points_uniform_kernel,
                -(-dm.vertex_count // run),
                inputs=[source, dm.ring_offsets, dm.ring_vertices, float(lam), run,
                        dm.vertex_count],
                outputs=[target],
                device=self.device,
            )
            return
        self._update_weights(source)
        launch_elements(
            ks.smooth_points_kernel,
            dm.vertex_count,
            inputs=[source, dm.ring_offsets, dm.ring_vertices, self._ring_weights, float(lam)],
            outputs=[target],
            device=self.device,
        )

    def _implicit_step(self, source: wp.array, target: wp.array, lam: float) -> None:
        self._update_weights(source)
        dm = self.device_mesh
        m = self._matrix
        launch_elements(
            ks.fill_implicit_system_kernel,
            dm.vertex_count,
            inputs=[source, dm.ring_offsets, self._ring_weights, float(lam), m.offsets, m.columns],
            outputs=[m.values, self._inverse_diagonal, self._rhs],
            device=self.device,
        )
        wp.copy(target, source)  # initial guess: the current points
        iterations, residual, atol = self._solve(self._rhs, target)
        self.last_solve = (int(iterations), float(residual), float(atol))
        if residual > atol:
            warnings.warn(
                f"implicit smoothing (λ = {lam:g}): conjugate gradient stopped after "
                f"{iterations} iteration(s) with residual {residual:.3g} > tolerance {atol:.3g} "
                f"(relative {self._tolerance:g}); the points are only approximately smoothed. "
                f"Raise max_cg_iterations (now {self._max_cg_iterations}) or the tolerance",
                StabilityWarning,
                stacklevel=3,
            )

    def smooth(
        self,
        points_in: wp.array,
        points_out: wp.array,
        *,
        lam: float,
        iterations: int = 1,
        mu: float | None = None,
        warn: bool = True,
    ) -> wp.array:
        """Smooth ``points_in`` ``iterations`` times into ``points_out``.

        Args:
            points_in: ``(V,)`` ``wp.vec3`` positions (not modified).
            points_out: ``(V,)`` ``wp.vec3`` output, distinct from ``points_in``.
            lam: The step's λ (see the module docstring for each method's range).
            iterations: Number of steps (Taubin: λ|μ pairs; implicit: solves), ``>= 0``.
            mu: Taubin's μ; :func:`taubin_mu` of ``lam`` when None.
            warn: Check λ (and μ) with :func:`check_lambda`.

        Returns:
            ``points_out``.

        Warns:
            StabilityWarning: From :func:`check_lambda` (with ``warn``), and when an implicit
                solve stops at ``max_cg_iterations`` above the tolerance.

        Raises:
            SmoothingError: For a negative iteration count or an invalid λ.
        """
        iterations = check_iterations(iterations)
        if warn:
            check_lambda(self.method, lam, mu, stacklevel=3)
        elif self.method == "implicit" and lam < 0:
            check_lambda(self.method, lam)
        if iterations == 0:
            wp.copy(points_out, points_in)
            return points_out
        if self.method == "taubin":
            mu = taubin_mu(lam) if mu is None else float(mu)
            steps = [lam, mu] * iterations
        else:
            steps = [lam] * iterations
        step = self._implicit_step if self.method == "implicit" else self._explicit_step
        source = points_in
        for n, value in enumerate(steps):
            target = points_out if n == len(steps) - 1 else self._buffers[n % 2]
            step(source, target, value)
            source = target
        return points_out


def smooth_points(
    mesh: Mesh,
    points: np.ndarray | None = None,
    *,
    method: str = "uniform",
    lam: Param = 0.5,
    iterations: int = 1,
    mu: float | None = None,
    weights: str | None = None,
    t: float = 0.0,
    pin_boundary: bool = False,
    device: wp.context.Device | str | None = None,
) -> np.ndarray:
    """Smoothed copy of a mesh's points (one-shot convenience of :class:`LaplacianSmoother`).

    Args:
        mesh: The mesh.
        points: ``(V, 3)`` starting positions; the mesh's points by default.
        method: One of :data:`METHODS`.
        lam: λ: a number, a function of ``t`` or :class:`~warpskin.params.Keyframes`.
        iterations: Number of steps.
        mu: Taubin's μ; :func:`taubin_mu` of the evaluated λ when None.
        weights: Weights of taubin / implicit (``"uniform"`` or ``"cotan"``).
        t: Normalized time at which ``lam`` is evaluated.
        pin_boundary: Keep boundary vertices fixed (uniform method; see
            :class:`LaplacianSmoother`).
        device: Warp device.

    Returns:
        ``(V, 3)`` float32 smoothed positions.

    Raises:
        SmoothingError: For an unknown method or weights, a bad λ or iteration count, or
            points of the wrong shape.
    """
    iterations = check_iterations(iterations)
    smoother = LaplacianSmoother(mesh, method=method, weights=weights, device=device,
                                 pin_boundary=pin_boundary)
    source = mesh.points if points is None else np.asarray(points)
    if source.shape != (mesh.vertex_count, 3):
        raise SmoothingError(f"points must have shape ({mesh.vertex_count}, 3), got {source.shape}")
    points_in = wp.array(source.astype(np.float32), dtype=wp.vec3, device=smoother.device)
    points_out = wp.empty_like(points_in)
    smoother.smooth(points_in, points_out, lam=float(evaluate(lam, t)), iterations=iterations,
                    mu=mu)
    return points_out.numpy()


def smooth_mesh(mesh: Mesh, **kwargs) -> Mesh:
    """A new mesh with the points of :func:`smooth_points` (same faces and vertex order).

    The work is done relative to the mesh's :attr:`~warpskin.mesh.Mesh.centre` (subtracted in
    float64 before the float32 upload, added back in float64), so a mesh far from the origin
    keeps float32 precision relative to its size: zero iterations return the points to within
    float32 of the mesh's size.

    Raises:
        SmoothingError: As :func:`smooth_points`, and when the result is not finite (the
            smoothing diverged: an explicit λ outside its stable range); the message names the
            first non-finite vertex and the settings.
    """
    local, centre = mesh.centred()
    if kwargs.get("points") is not None:
        kwargs["points"] = np.asarray(kwargs["points"], dtype=np.float64) - centre
    points = smooth_points(local, **kwargs).astype(np.float64)
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        lam = evaluate(kwargs.get("lam", 0.5), kwargs.get("t", 0.0))
        raise SmoothingError(
            f"smoothing diverged: the result has non-finite coordinates (vertex "
            f"{int(np.argmin(finite))}) after {kwargs.get('iterations', 1)} iteration(s) of "
            f"{kwargs.get('method', 'uniform')} smoothing with λ {lam}; use a stable λ "
            "(0..1 for uniform/cotan) or the implicit method"
        )
    return mesh.with_points(points + centre)
