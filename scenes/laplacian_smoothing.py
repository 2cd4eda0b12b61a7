"""Lab 1.3: Laplacian smoothing of the pig, λ growing with t, applied N times per frame."""

from __future__ import annotations

from _lab import PIG_UPRIGHT, beside, load_pig

from warpskin.deform.surface import Smooth
from warpskin.scene import Scene
from warpskin.timeline import Timeline

#: Taubin pass-band frequency k_pb = 1/λ + 1/μ: frequencies below it are kept, above it damped.
#: 0.1, nudged off the 0.001 grid on which ``warpskin.smoothing.check_lambda`` samples the gain:
#: the gain is exactly 1 at k_pb, and a grid point there reads 1 + 1e-16 and warns spuriously.
TAUBIN_PASS_BAND = 0.1005


def taubin_mu(lam: float, pass_band: float = TAUBIN_PASS_BAND) -> float:
    """Taubin's μ for ``lam`` with pass band ``pass_band``: ``μ = 1 / (k_pb − 1/λ)``.

    Then ``μ = −λ / (1 − k_pb λ)``, slightly larger in magnitude than λ, and the gain
    ``(1 − λk)(1 − μk)`` stays within [−1, 1] above the pass band for every λ in (0, 0.5]. A
    fixed μ = −0.53 with a small λ (0.001 at t = 0) would instead amplify the highest
    frequencies by about 2 per iteration.
    """
    return 1.0 / (pass_band - 1.0 / lam)


class _TaubinWithStableMu(Smooth):
    """Taubin smoothing whose μ follows λ(t) through :func:`taubin_mu` every frame.

    (Until ``Smooth`` chooses μ itself, e.g. ``mu=None``.)
    """

    def __init__(self, lam, *, iterations: int):
        super().__init__(lam, method="taubin", iterations=iterations, mu=taubin_mu(lam(0.0)))
        self._lam_of_t = lam

    def apply(self, points_in, points_out, time):
        self.mu = taubin_mu(self._lam_of_t(time.t))
        super().apply(points_in, points_out, time)


def build_scene(frames: int = 96, fps: float = 24.0, lam_max: float = 0.9, iterations: int = 10,
                method: str = "uniform", compare_taubin: bool = True) -> Scene:
    """y_i = (1 − λ)·x_i + λ·mean(1-ring), λ(t) = lam_max · t, ``iterations`` times per frame.

    Args:
        lam_max: λ at the last frame; the uniform step is stable for λ in [0, 1] (try 1.5:
            the highest frequencies grow, as the eigenvalues 1 − 2λ predict).
        method: ``"uniform"``, ``"cotan"``, ``"taubin"`` or ``"implicit"``.
        compare_taubin: Add a second pig smoothed by Taubin's λ|μ (no shrinkage) beside it,
            with the same λ(t) clipped to Taubin's range [0.001, 0.5] and μ following λ
            (:func:`taubin_mu`, pass band 0.1).
    """
    scene = Scene("laplacian_smoothing", timeline=Timeline(frames, fps),
                  description="Laplacian smoothing with λ(t) = λmax·t, N iterations per frame.")

    def lam(t: float) -> float:
        return lam_max * t

    smooth = Smooth(lam, method=method, iterations=iterations)
    if not compare_taubin:
        scene.add(load_pig(), deformers=[smooth], transform=PIG_UPRIGHT)
        return scene
    scene.add(load_pig(), deformers=[smooth], name=f"pig_{method}", transform=beside(-0.4))
    # Taubin's λ|μ pair needs 0 < λ < −μ and a gain ≤ 1 above the pass band: λ(t) clipped to
    # [0.001, 0.5], μ(t) = 1 / (0.1 − 1/λ(t)) (a fixed μ = −0.53 blows up for small λ)
    taubin = _TaubinWithStableMu(lambda t: min(max(lam(t), 1e-3), 0.5), iterations=iterations)
    scene.add(load_pig(), deformers=[taubin], name="pig_taubin", transform=beside(0.4))
    return scene
