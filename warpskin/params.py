"""Parameters that vary over time: a constant, a Python function of t, or keyframes.

Deformers accept any of the three wherever a value may be animated (an angle, an axis, a
centre, λ ...) and evaluate it on the host once per frame with :func:`evaluate`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import ParamError

__all__ = ["Keyframes", "Param", "evaluate"]


@dataclass(frozen=True, eq=False)
class Keyframes:
    """Piecewise-linear keyframes, held constant before the first and after the last key.

    Args:
        times: ``(K,)`` strictly increasing key times (normalized t in ``[0, 1]`` unless the
            user of the keyframes says otherwise).
        values: ``(K,)`` scalars or ``(K, D)`` vectors.

    Raises:
        ParamError: If times are not strictly increasing, or counts differ.
    """

    times: Sequence[float]
    values: Sequence[Any]

    def __post_init__(self) -> None:
        times = np.asarray(self.times, dtype=np.float64)
        values = np.asarray(self.values, dtype=np.float64)
        if times.ndim != 1 or times.size == 0:
            raise ParamError("keyframes need at least one key time")
        if values.shape[0] != times.shape[0]:
            raise ParamError(f"{times.shape[0]} key times but {values.shape[0]} key values")
        if np.any(np.diff(times) <= 0):
            raise ParamError(f"key times must be strictly increasing, got {times.tolist()}")
        if not (np.isfinite(times).all() and np.isfinite(values).all()):
            raise ParamError("key times and values must be finite")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "values", values)

    def __call__(self, t: float) -> np.ndarray | float:
        times, values = self.times, self.values
        if values.ndim == 1:
            return float(np.interp(t, times, values))
        return np.array([np.interp(t, times, values[:, d]) for d in range(values.shape[1])])


Param = float | Sequence[float] | np.ndarray | Keyframes | Callable[[float], Any]


def evaluate(param: Param, t: float) -> Any:
    """Value of ``param`` at time ``t``: called if callable, else returned as is."""
    return param(t) if callable(param) else param
