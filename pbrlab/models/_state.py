"""Argument checks shared by the growth models (arrays of X and q0)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def as_state(X: ArrayLike, q0: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return X and q0 as float arrays, raising ValueError on negative or non-finite entries."""
    X = np.asarray(X, dtype=float)
    q0 = np.asarray(q0, dtype=float)
    for name, v, unit in (("X", X, "kg m^-3"), ("q0", q0, "µmol m^-2 s^-1")):
        if not (v.min(initial=0.0) >= 0.0 and np.isfinite(v).all()):
            bad = v[~(np.isfinite(v) & (v >= 0.0))].flat[0] if v.ndim else v
            raise ValueError(f"{name} must be finite and >= 0 {unit}, got {float(bad)!r}")
    return X, q0
