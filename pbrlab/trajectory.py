"""One closed-loop run as a result object: arrays with units, plus what produced it.

Everything after a simulation reads a :class:`Trajectory` (the metrics, the files, the
report); a live run's historian exports the same columns.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

UNITS = {"t": "h", "q0": "umol m^-2 s^-1", "X": "kg m^-3", "y": "kg m^-3", "y_ref": "kg m^-3",
         "D": "h^-1", "F_est": "kg m^-3 h^-1"}
"""Unit of each trajectory column."""


@dataclass(frozen=True)
class Trajectory:
    """One closed-loop run. Arrays have one entry per sampling instant t_k = k Ts, k = 0..n.

    Attributes
    ----------
    t : ndarray
        Time [h].
    q0 : ndarray
        Incident light at t_k [µmol m^-2 s^-1].
    X : ndarray
        True biomass concentration [kg m^-3].
    y : ndarray
        Measured biomass concentration [kg m^-3].
    y_ref : ndarray
        Reference [kg m^-3].
    D : ndarray
        Dilution rate applied over [t_k, t_k+1) [h^-1] (the last entry is what the
        controller chose at the horizon).
    extras : dict of ndarray
        Controller diagnostics, e.g. ``F_est`` [kg m^-3 h^-1] for the model-free iP.
    scenario : str
        Name and version, e.g. ``"light-step/v1"``.
    label : str
        What produced the run, e.g. ``"model-based mu0=0.07"``.
    settings : dict
        Simulation and controller settings (noise, seed, Ts, tunings).
    """

    t: Array
    q0: Array
    X: Array
    y: Array
    y_ref: Array
    D: Array
    extras: Mapping[str, Array] = field(default_factory=dict)
    scenario: str = ""
    label: str = ""
    settings: Mapping[str, object] = field(default_factory=dict)

    @property
    def F_est(self) -> Array | None:
        """Estimate of F [kg m^-3 h^-1] of the model-free controller, else None."""
        return self.extras.get("F_est")

    @property
    def Ts(self) -> float:
        """Sampling period [h]."""
        return float(self.t[1] - self.t[0])

    @property
    def units(self) -> dict[str, str]:
        """Unit of each column of :meth:`columns`."""
        return {k: UNITS.get(k, "") for k in self.columns()}

    def columns(self) -> dict[str, Array]:
        """The arrays by column name, in file order: t, q0, X, y, y_ref, D, then extras."""
        return {"t": self.t, "q0": self.q0, "X": self.X, "y": self.y, "y_ref": self.y_ref,
                "D": self.D, **self.extras}
