"""The float32 range check of imported numbers (USD's ``float3``/``quatf``, the device's ``vec3``).

Importers read numbers as float64; what they produce ends up as float32 (UsdSkel translations,
points, Warp arrays). A value finite in float64 but beyond float32's range (|x| > 3.4e38)
would become ``inf`` silently, so each importer refuses it with the file and the place named.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FLOAT32_MAX", "first_beyond_float32"]

#: Largest finite float32 (``np.finfo(np.float32).max``, about 3.4028235e38).
FLOAT32_MAX = float(np.finfo(np.float32).max)


def first_beyond_float32(values: np.ndarray) -> tuple[int, ...] | None:
    """Index of the first value that is not finite or beyond float32's range, or None."""
    values = np.asarray(values, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        bad = ~(np.abs(values) <= FLOAT32_MAX)  # NaN compares False: caught as well
    if not bad.any():
        return None
    return tuple(int(i) for i in np.argwhere(bad)[0])
