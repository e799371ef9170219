"""The growth models' domain: the largest X and q0 accepted, and the one check of (X, q0) arrays."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..checks import Q0_MAX

X_MAX = 1e4
"""Largest biomass accepted [kg m^-3]: ten times the density of water, far beyond any culture."""


def as_state(X: ArrayLike, q0: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return X and q0 as float arrays; ValueError unless 0 <= X <= X_MAX and 0 <= q0 <= Q0_MAX."""
    X = np.asarray(X, dtype=float)
    q0 = np.asarray(q0, dtype=float)
    for name, v, hi, unit in (("X", X, X_MAX, "kg m^-3"), ("q0", q0, Q0_MAX, "µmol m^-2 s^-1")):
        if not (v.min(initial=0.0) >= 0.0 and v.max(initial=0.0) <= hi):  # nan fails both
            ok = (v >= 0.0) & (v <= hi)
            bad = v[~ok].flat[0] if v.ndim else v
            raise ValueError(f"{name} must lie in [0, {hi:g}] {unit}, got {float(bad)!r}")
    return X, q0
