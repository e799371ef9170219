"""Input-output feedback linearization (Section III.C, eq. 11) on a growth model given to it.

The error dynamics e' + lambda e = 0 with e = y - y_ref and dy/dt = r_X(y) - D y give

    D = (r_X(y) + lambda (y - y_ref) - y_ref') / y = mu(y, q0) + (lambda e - y_ref') / y,

eq. (11) of the paper plus the known reference derivative (0 for its steps).
The measured light q0 is a known input of the model.
"""

from __future__ import annotations

import math

import numpy as np

from ..models import GrowthModel, SimplifiedModel
from .base import Bounds, Sample, check_positive


class LinearizingController:
    """Model-based controller D = (r_X(y) + lambda (y - y_ref) - y_ref') / y.

    Parameters
    ----------
    model : GrowthModel, optional
        The growth model the law is built on; default the simplified model of
        Table 2 (``SimplifiedModel()``, mu0 = 0.14 h^-1).
    lam : float
        Error decay rate lambda [h^-1], > 0 (paper: 1).
    bounds : Bounds
        Actuator bounds [h^-1].

    Notes
    -----
    Measurements the law cannot use are handled as follows:

    * y <= 0: D = D_min. The law's limit as y -> 0+ is -inf (for y_ref > 0), i.e.
      no dilution: the safe action for a culture that looks empty.
    * non-finite y or q0, or a sample outside the model's domain: the previous D is
      held (D_min before the first good sample); a negative measured q0 is read as
      darkness (0).
    """

    def __init__(self, model: GrowthModel | None = None, lam: float = 1.0,
                 bounds: Bounds | None = None) -> None:
        self.model = model if model is not None else SimplifiedModel()
        self.lam = check_positive("lambda", lam, "h^-1")
        self.bounds = bounds if bounds is not None else Bounds()
        self.reset()

    def reset(self) -> None:
        """Forget the held dilution rate."""
        self._last = self.bounds.D_min

    def step(self, sample: Sample) -> float:
        """D [h^-1] for one measurement sample."""
        y, q0 = sample.y, sample.q0
        if not (math.isfinite(y) and math.isfinite(q0)):
            return self._last
        if y <= 0.0:
            u = self.bounds.D_min
        else:
            try:
                with np.errstate(all="ignore"):  # absurd samples give a non-finite u, handled by clip
                    mu = float(self.model.specific_growth_rate(y, max(q0, 0.0)))
                    u = mu + (self.lam * (y - sample.y_ref) - sample.y_ref_dot) / y
            except ValueError:  # a sample outside the model's domain (e.g. y > 1e4 kg m^-3)
                return self._last
        self._last = self.bounds.clip(u, self._last)
        return self._last
