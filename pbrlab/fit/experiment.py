"""One experiment on a reactor, as a fit reads it: samples on a uniform grid, the inputs held over each interval.

An experiment is what a historian (``RUN.sqlite`` of ``pbrlab control``) or a CSV of ``t, y, D, q0`` records,
laid on the grid t_k = t_0 + k Ts (k = 0..n): the measured biomass y_k at each sample (NaN where the sample is
missing, a tick was missed or its quality was Bad), and the pump D_k and the light q0_k held over
[t_k, t_k+1) (zero-order hold, as the runtime applies them). The true biomass X, when known (simulated data),
travels with it for checks; a fit never reads it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .. import checks
from ..models import Q0_MAX, X_MAX

Array = NDArray[np.float64]

MAX_SAMPLES = 10**6
"""Most samples of one experiment (a count): a year at Ts = 30 s."""


@dataclass(frozen=True, eq=False)
class Experiment:
    """One experiment: the samples and the inputs on a uniform grid.

    Attributes
    ----------
    t0 : float
        Time of the first sample [h].
    Ts : float
        Sampling period [h], > 0.
    y : ndarray, shape (n + 1,)
        Measured biomass at t_k = t0 + k Ts [kg m^-3]; NaN where no good sample exists. At least two finite.
    D : ndarray, shape (n,)
        Dilution rate held over [t_k, t_k+1) [h^-1], finite and >= 0.
    q0 : ndarray, shape (n,)
        Incident light held over [t_k, t_k+1) [µmol m^-2 s^-1], finite, in [0, Q0_MAX].
    name : str
        Where it came from (a file name), for messages and the model file's provenance.
    X : ndarray of shape (n + 1,), or None
        The true biomass [kg m^-3] where it is known (simulated data); never read by a fit.
    """

    t0: float
    Ts: float
    y: Array
    D: Array
    q0: Array
    name: str = "experiment"
    X: Array | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "t0", checks.real("Experiment.t0", self.t0, "h"))
        set_(self, "Ts", checks.positive("Experiment.Ts", self.Ts, "h"))
        if not isinstance(self.name, str) or not self.name:
            raise TypeError(f"Experiment.name must be a non-empty string, got {checks.show(self.name)}")
        y = checks.numeric("Experiment.y", self.y, max_size=MAX_SAMPLES + 1).astype(float)
        if y.ndim != 1 or y.size < 2:
            raise ValueError(f"Experiment.y must be a 1-d array of at least 2 samples, got shape {y.shape}")
        checks.reals("Experiment.y", np.where(np.isnan(y), 0.0, y), "kg m^-3 (or NaN where no sample)",
                     low=0.0, high=X_MAX)
        n = y.size - 1
        D = checks.reals("Experiment.D", self.D, "h^-1", low=0.0, shape=(n,))
        q0 = checks.reals("Experiment.q0", self.q0, "µmol m^-2 s^-1", low=0.0, high=Q0_MAX, shape=(n,))
        if np.count_nonzero(np.isfinite(y)) < 2:
            raise ValueError(f"Experiment.y of {self.name} has fewer than 2 finite samples")
        set_(self, "y", y)
        set_(self, "D", D)
        set_(self, "q0", q0)
        if self.X is not None:
            set_(self, "X", checks.reals("Experiment.X", self.X, "kg m^-3", low=0.0, high=X_MAX, shape=(n + 1,)))

    @property
    def n(self) -> int:
        """Number of intervals (a count): the samples are n + 1."""
        return self.D.size

    @property
    def t(self) -> Array:
        """Sample times t0 + k Ts [h], shape (n + 1,)."""
        return np.asarray(self.t0 + self.Ts * np.arange(self.n + 1), dtype=np.float64)

    @property
    def good(self) -> NDArray[np.bool_]:
        """Where a sample exists (y finite), shape (n + 1,)."""
        return np.isfinite(self.y)


__all__ = ["MAX_SAMPLES", "Experiment"]
