"""Surface deformers: offset along normals, periodic waves, Laplacian smoothing.

* :class:`NormalOffset`: ``y = x + λ(t)·n`` (the lab's normal deformation);
* :class:`Wave`: periodic displacement of all or some vertices along a direction or the normal
  (the lab's "move several vertices with periodic functions"), optionally travelling;
* :class:`Smooth`: Laplacian smoothing (uniform, cotan, Taubin, implicit) as a stack stage.

All three bind once (upload, allocate) and apply per frame without allocating.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
import warp as wp

from ..errors import DeformerError, MeshWarning
from ..kernels import normals as kn
from ..launch import launch_elements
from ..mesh import Mesh
from ..normals import check_orientation, launch_vertex_normals, vertex_fans, weighting_code
from ..params import Param, evaluate
from ..smoothing import LaplacianSmoother, check_iterations, check_lambda, check_method
from ..timeline import FrameTime
from .base import Deformer

__all__ = ["DeformerError", "NormalOffset", "Smooth", "WAVEFORMS", "Wave"]

#: Wave shapes, each of period 2π in the phase and values in [−1, 1], in phase with ``sin``,
#: and their codes in :func:`~warpskin.kernels.normals.waveform_value` (the kernel constants).
WAVEFORMS = {
    "sin": kn.WAVE_SIN,
    "cos": kn.WAVE_COS,
    "square": kn.WAVE_SQUARE,
    "triangle": kn.WAVE_TRIANGLE,
    "sawtooth": kn.WAVE_SAWTOOTH,
}
_NORMAL_SOURCES = ("current", "rest")


def _check_normals_source(normals: str) -> str:
    if normals not in _NORMAL_SOURCES:
        raise DeformerError(f"normals must be 'current' or 'rest', got {normals!r}")
    return normals


def _warn_isolated(deformer: Deformer, mesh: Mesh) -> None:
    """Warn once, at bind time, that isolated vertices get the zero normal (so do not move)."""
    count = int(np.count_nonzero(mesh.topology.isolated_vertices))
    if count:
        warnings.warn(
            f"{deformer.name}: {count} isolated vertex(es) (in no face) get a zero normal "
            f"and are not moved along it",
            MeshWarning,
            stacklevel=3,
        )


def _scalar(name: str, value, t: float) -> float:
    value = evaluate(value, t)
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise DeformerError(
            f"{name} must evaluate to a number at t = {t}, got {value!r}"
        ) from None
    if not np.isfinite(value):
        raise DeformerError(f"{name} is not finite at t = {t}: {value}")
    return value


def _vector(name: str, value, t: float, *, normalize: bool) -> wp.vec3:
    array = np.asarray(evaluate(value, t), dtype=np.float64)
    if array.shape != (3,) or not np.isfinite(array).all():
        raise DeformerError(
            f"{name} must evaluate to 3 finite numbers at t = {t}, got {value!r}"
        )
    if normalize:
        length = float(np.linalg.norm(array))
        if length == 0.0:
            raise DeformerError(f"{name} is the zero vector at t = {t}")
        array = array / length
    return wp.vec3(*array.astype(np.float32))


class NormalOffset(Deformer):
    """Move every vertex along its unit normal: ``y = x + λ(t)·n``.

    Args:
        distance: λ in metres: a number, a function of normalized ``t`` or keyframes.
        normals: ``"current"`` (recomputed each frame from ``points_in``) or ``"rest"`` (from
            the bound mesh, computed once).
        weighting: Vertex-normal weighting, ``"uniform"``, ``"area"`` or ``"angle"``.

    Warns:
        MeshWarning: At bind time, with the number of isolated vertices (zero normal), if any.

    Raises:
        DeformerError: For an unknown normals source; MeshError for an unknown weighting.
    """

    name = "normal_offset"

    def __init__(
        self, distance: Param = 0.1, *, normals: str = "current", weighting: str = "area"
    ):
        self.distance = distance
        self.normals = _check_normals_source(normals)
        weighting_code(weighting)
        self.weighting = weighting

    def bind(self, mesh: Mesh, device: wp.context.Device | str | None = None) -> None:
        super().bind(mesh, device)
        dm = self.device_mesh
        self._normals = wp.empty(dm.vertex_count, dtype=wp.vec3, device=self.device)
        _warn_isolated(self, mesh)
        check_orientation(mesh, "offset directions", stacklevel=3)
        vertex_fans(dm)  # built (and allocated) here, not in a frame that may be captured
        if self.normals == "rest":
            launch_vertex_normals(dm, dm.points, self._normals, weighting=self.weighting)

    def apply(self, points_in: wp.array, points_out: wp.array, time: FrameTime) -> None:
        distance = _scalar("distance", self.distance, time.t)
        if self.normals == "current":
            launch_vertex_normals(self.device_mesh, points_in, self._normals,
                                  weighting=self.weighting)
        launch_elements(
            kn.offset_points_kernel,
            self.device_mesh.vertex_count,
            inputs=[points_in, self._normals, distance],
            outputs=[points_out],
            device=self.device,
        )


class Wave(Deformer):
    """Periodic displacement ``y = x + w·A(t)·f(2π·ν(t)·τ + φ(t) − k(t)·(x_rest · u))·d``.

    ``f`` is the waveform, ``τ`` the time (normalized ``t`` or seconds), ``u`` the unit
    direction of travel, ``d`` the unit displacement direction or the vertex normal, ``w`` the
    vertex's weight (1 for selected vertices, 0 for the others). The phase is
    ``θ = ωτ − k·(x·u)`` (the physics convention): a crest where ``θ`` is constant sits at
    ``x·u = (ωτ + φ − θ) / k``, which grows with τ for ``ν, k > 0``, so the wave travels
    towards ``+u``.

    Args:
        amplitude: ``A`` in metres.
        frequency: ``ν`` in cycles per unit of ``τ``.
        phase: ``φ`` in radians.
        wavenumber: ``k`` in radians per metre; 0 moves all vertices in phase, otherwise the
            wave travels along ``travel_direction`` (towards ``+u`` for ``k > 0``, ``−u`` for
            ``k < 0``) at ``2πν / k`` metres per unit of ``τ``.
        direction: Displacement direction (normalized), or ``"normal"``.
        travel_direction: ``u``, normalized; defaults to ``direction`` (or +Y with normals).
        waveform: ``"sin"``, ``"cos"``, ``"square"``, ``"triangle"`` or ``"sawtooth"``.
        vertices: Which vertices move: None (all), indices, a ``(V,)`` bool mask, or ``(V,)``
            float weights.
        time_unit: ``"t"`` (normalized, default) or ``"seconds"``.
        normals: With ``direction="normal"``: ``"current"`` or ``"rest"`` normals.
        weighting: Vertex-normal weighting.

    Warns:
        MeshWarning: At bind time with ``direction="normal"``, with the number of isolated
            vertices (zero normal), if any.

    Raises:
        DeformerError: For an unknown waveform, time unit or normals source, or a bad selection.
    """

    name = "wave"

    def __init__(
        self,
        amplitude: Param = 0.05,
        frequency: Param = 1.0,
        *,
        phase: Param = 0.0,
        wavenumber: Param = 0.0,
        direction: Param | str = (0.0, 1.0, 0.0),
        travel_direction: Param | None = None,
        waveform: str = "sin",
        vertices: Sequence[int] | np.ndarray | None = None,
        time_unit: str = "t",
        normals: str = "current",
        weighting: str = "area",
    ):
        if waveform not in WAVEFORMS:
            raise DeformerError(
                f"unknown waveform {waveform!r}; expected one of {', '.join(WAVEFORMS)}"
            )
        if time_unit not in ("t", "seconds"):
            raise DeformerError(f"time_unit must be 't' or 'seconds', got {time_unit!r}")
        if isinstance(direction, str) and direction != "normal":
            raise DeformerError(f"direction must be a vector or 'normal', got {direction!r}")
        weighting_code(weighting)
        self.amplitude = amplitude
        self.frequency = frequency
        self.phase = phase
        self.wavenumber = wavenumber
        self.direction = direction
        self.travel_direction = travel_direction
        self.waveform = waveform
        self.vertices = vertices
        self.time_unit = time_unit
        self.normals = _check_normals_source(normals)
        self.weighting = weighting

    @property
    def along_normal(self) -> bool:
        return isinstance(self.direction, str)

    def _weights(self, count: int) -> np.ndarray:
        sel = self.vertices
        if sel is None:
            return np.ones(count, dtype=np.float32)
        array = np.asarray(sel)
        if array.dtype == bool:
            if array.shape != (count,):
                raise DeformerError(f"vertex mask must have shape ({count},), got {array.shape}")
            return array.astype(np.float32)
        if np.issubdtype(array.dtype, np.integer):
            array = array.ravel()
            bad = array[(array < -count) | (array >= count)]
            if bad.size:
                raise DeformerError(
                    f"wave vertex {int(bad[0])} out of range for {count} vertices"
                )
            weights = np.zeros(count, dtype=np.float32)
            weights[array] = 1.0
            return weights
        if np.issubdtype(array.dtype, np.floating) and array.shape == (count,):
            if not np.isfinite(array).all():
                raise DeformerError("wave vertex weights must be finite")
            return array.astype(np.float32)
        raise DeformerError(
            f"vertices must be indices, a ({count},) bool mask or ({count},) float weights"
        )

    def bind(self, mesh: Mesh, device: wp.context.Device | str | None = None) -> None:
        super().bind(mesh, device)
        dm = self.device_mesh
        v = dm.vertex_count
        self._vertex_weights = wp.array(self._weights(v), dtype=wp.float32, device=self.device)
        self._normals = wp.zeros(v, dtype=wp.vec3, device=self.device)
        if self.along_normal:
            _warn_isolated(self, mesh)
            vertex_fans(dm)  # built here, not in a frame that may be captured
        if self.along_normal and self.normals == "rest":
            launch_vertex_normals(dm, dm.points, self._normals, weighting=self.weighting)

    def apply(self, points_in: wp.array, points_out: wp.array, time: FrameTime) -> None:
        t = time.t
        tau = t if self.time_unit == "t" else time.seconds
        amplitude = _scalar("amplitude", self.amplitude, t)
        frequency = _scalar("frequency", self.frequency, t)
        phase = _scalar("phase", self.phase, t)
        wavenumber = _scalar("wavenumber", self.wavenumber, t)
        if self.along_normal:
            direction = wp.vec3(0.0, 0.0, 0.0)
            if self.normals == "current":
                launch_vertex_normals(self.device_mesh, points_in, self._normals,
                                      weighting=self.weighting)
        else:
            direction = _vector("direction", self.direction, t, normalize=True)
        travel = self.travel_direction
        if travel is None:
            travel_vec = wp.vec3(0.0, 1.0, 0.0) if self.along_normal else direction
        else:
            travel_vec = _vector("travel_direction", travel, t, normalize=True)
        angle = 2.0 * np.pi * frequency * tau + phase
        launch_elements(
            kn.displace_wave_kernel,
            self.device_mesh.vertex_count,
            inputs=[points_in, self.device_mesh.points, self._normals, self._vertex_weights,
                    direction, int(self.along_normal), travel_vec, wavenumber, amplitude,
                    float(angle), WAVEFORMS[self.waveform]],
            outputs=[points_out],
            device=self.device,
        )


class Smooth(Deformer):
    """Laplacian smoothing as a deformer-stack stage.

    Args:
        lam: λ: a number, a function of normalized ``t`` or keyframes.
        method: ``"uniform"``, ``"cotan"``, ``"taubin"`` or ``"implicit"``.
        iterations: Steps per frame (Taubin: λ|μ pairs; implicit: solves).
        mu: Taubin's μ; None (default): :func:`~warpskin.smoothing.taubin_mu` of the frame's
            λ, re-evaluated every frame (pass band 0.1).
        weights: ``"uniform"`` or ``"cotan"`` edge weights for Taubin and implicit.

    A :class:`~warpskin.errors.StabilityWarning` is given the first frame λ leaves the
    method's stable range (once per deformer, not every frame).

    Raises:
        SmoothingError: For an unknown method or a negative iteration count.
    """

    name = "smooth"

    def __init__(
        self,
        lam: Param = 0.5,
        *,
        method: str = "uniform",
        iterations: int = 1,
        mu: float | None = None,
        weights: str | None = None,
    ):
        check_method(method)
        self.lam = lam
        self.method = method
        self.iterations = check_iterations(iterations)
        self.mu = None if mu is None else float(mu)
        self.weights = weights
        self._warned = False

    def bind(self, mesh: Mesh, device: wp.context.Device | str | None = None) -> None:
        super().bind(mesh, device)
        self.smoother = LaplacianSmoother(self.device_mesh, method=self.method,
                                          weights=self.weights)

    def apply(self, points_in: wp.array, points_out: wp.array, time: FrameTime) -> None:
        lam = _scalar("lam", self.lam, time.t)
        if not self._warned:
            self._warned = not check_lambda(self.method, lam, self.mu, stacklevel=3)
        self.smoother.smooth(points_in, points_out, lam=lam, iterations=self.iterations,
                             mu=self.mu, warn=False)
