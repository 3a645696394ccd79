"""Input validation shared by the public functions: clear errors instead of wrong answers."""

from __future__ import annotations

import numpy as np


def as_vector(x: object, name: str, n: int | None = None) -> np.ndarray:
    """``x`` as a finite float64 1-D array, of length ``n`` when given; else ``ValueError``."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be a numeric vector: {e}") from e
    if a.ndim != 1:
        raise ValueError(f"{name} must be a 1-D vector, got shape {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name} must have length {n}, got {a.shape[0]}")
    bad = ~np.isfinite(a)
    if bad.any():
        raise ValueError(f"{name} has non-finite entries at indices {np.flatnonzero(bad).tolist()}")
    return a
