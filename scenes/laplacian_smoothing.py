"""Lab 1.3: Laplacian smoothing of the pig, λ growing with t, applied N times per frame."""

from __future__ import annotations

from _lab import PIG_UPRIGHT, beside, load_pig

from warpskin.deform.surface import Smooth
from warpskin.scene import Scene
from warpskin.timeline import Timeline


def build_scene(frames: int = 96, fps: float = 24.0, lam_max: float = 0.9, iterations: int = 10,
                method: str = "uniform", compare_taubin: bool = True) -> Scene:
    """y_i = (1 − λ)·x_i + λ·mean(1-ring), λ(t) = lam_max · t, ``iterations`` times per frame.

    Args:
        lam_max: λ at the last frame; the uniform step is stable for λ in [0, 1] (try 1.5:
            the highest frequencies grow, as the eigenvalues 1 − 2λ predict).
        method: ``"uniform"``, ``"cotan"``, ``"taubin"`` or ``"implicit"``.
        compare_taubin: Add a second pig smoothed by Taubin's λ|μ (no shrinkage) beside it,
            with the same λ(t) clipped to Taubin's range [0.001, 0.5] and μ following λ
            (``mu=None``: :func:`warpskin.smoothing.taubin_mu` of each frame's λ, pass band
            0.1).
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
    # Taubin's λ|μ pair needs 0 < λ < −μ and a gain of at most ~1 at every frequency: λ(t)
    # clipped to [0.001, 0.5], μ(t) = 1 / (0.1 − 1/λ(t)) each frame (mu=None; a fixed
    # μ = −0.53 would amplify the highest frequencies ~2× per iteration for small λ)
    taubin = Smooth(lambda t: min(max(lam(t), 1e-3), 0.5), method="taubin",
                    iterations=iterations, mu=None)
    scene.add(load_pig(), deformers=[taubin], name="pig_taubin", transform=beside(0.4))
    return scene
