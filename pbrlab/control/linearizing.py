"""Input-output feedback linearization (Section III.C, eq. 11) on a growth model given to it.

The error dynamics e' + lambda e = 0 with e = y - y_ref and dy/dt = r_X(y) - D y give

    D = (r_X(y) + lambda (y - y_ref) - y_ref') / y = mu(y, q0) + (lambda e - y_ref') / y,

eq. (11) of the paper plus the known reference derivative (0 for its steps).
The measured light q0 is a known input of the model.

The law is compiled once (:func:`linearizing_law`); the class and the batch engine both call
it. For the built-in models (:class:`~pbrlab.models.SimplifiedModel`,
:class:`~pbrlab.models.TakacheModel`) mu is the compiled kernel too; any other
:class:`~pbrlab.models.GrowthModel` is evaluated in Python and its mu handed to the law.
"""

from __future__ import annotations

import math

import numpy as np

from .. import jit as nb
from ..models import GrowthModel, SimplifiedModel, TakacheModel
from ..models.kernels import mu_checked
from .base import JIT, Bounds, Sample, check_positive, clip


@nb.njit(**JIT)
def linearizing_law(mu, y, q0, y_ref, y_ref_dot, lam, last, D_min, D_max):
    """D [h^-1] of eq. (11) from mu(y, q0) [h^-1], with the rules for unusable samples.

    Non-finite y or q0: ``last`` (held). y <= 0: D_min (the law's limit as y -> 0+ is -inf for
    y_ref > 0). Non-finite mu (a sample outside the model's domain): ``last``. Otherwise the
    law, clipped to [D_min, D_max] (a non-finite value holds ``last``).
    """
    if not (math.isfinite(y) and math.isfinite(q0)):
        return last
    if y <= 0.0:
        return D_min
    if not math.isfinite(mu):
        return last
    return clip(mu + (lam * (y - y_ref) - y_ref_dot) / y, last, D_min, D_max)


@nb.njit(**JIT)
def linearizing_step(y, q0, y_ref, y_ref_dot, lam, M, last, D_min, D_max):
    """:func:`linearizing_law` on the packed model M (:func:`pbrlab.models.kernels.pack`); q0 < 0 reads as 0."""
    q = max(q0, 0.0)
    m = mu_checked(y, q, M) if (y > 0.0 and math.isfinite(q)) else math.nan
    return linearizing_law(m, y, q, y_ref, y_ref_dot, lam, last, D_min, D_max)


class LinearizingController:
    """Model-based controller D = (r_X(y) + lambda (y - y_ref) - y_ref') / y.

    Parameters
    ----------
    model : GrowthModel, optional
        The growth model the law is built on; default the simplified model of
        Table 2 (``SimplifiedModel()``, mu0 = 0.14 h^-1).
    lam : float
        Error decay rate lambda [h^-1], > 0 (paper: 1).
    bounds : Bounds, optional
        Actuator bounds [h^-1] (default 0 <= D <= 0.5).

    Notes
    -----
    Measurements the law cannot use are handled as follows (:func:`linearizing_law`):

    * y <= 0: D = D_min. The law's limit as y -> 0+ is -inf (for y_ref > 0), i.e.
      no dilution: the safe action for a culture that looks empty.
    * non-finite y or q0, or a sample outside the model's domain: the previous D is
      held (D_min before the first good sample); a negative measured q0 is read as
      darkness (0).

    Examples
    --------
    >>> from pbrlab.control import Sample
    >>> c = LinearizingController()
    >>> round(c.step(Sample(t=0.0, y=0.2, y_ref=0.17, q0=600.0)), 4)  # h^-1
    0.2075
    """

    def __init__(self, model: GrowthModel | None = None, lam: float = 1.0,
                 bounds: Bounds | None = None) -> None:
        self.model = model if model is not None else SimplifiedModel()
        self.lam = check_positive("lambda", lam, "h^-1")
        self.bounds = bounds if bounds is not None else Bounds()
        # the built-in models run compiled; a user's model (or a subclass) is called in Python
        self.packed = self.model.packed if type(self.model) in (SimplifiedModel, TakacheModel) else None
        self.reset()

    def reset(self) -> None:
        """Forget the held dilution rate."""
        self._last = self.bounds.D_min

    def step(self, sample: Sample) -> float:
        """D [h^-1] for one measurement sample.

        Parameters
        ----------
        sample : Sample
            The measurement (t [h], y [kg m^-3], y_ref [kg m^-3], ...).
        """
        y, q0 = float(sample.y), float(sample.q0)
        b = self.bounds
        if self.packed is not None:
            self._last = linearizing_step(y, q0, float(sample.y_ref), float(sample.y_ref_dot), self.lam,
                                          self.packed, self._last, b.D_min, b.D_max)
            return self._last
        mu = math.nan
        if y > 0.0 and math.isfinite(y) and math.isfinite(q0):
            try:
                with np.errstate(all="ignore"):
                    mu = float(self.model.specific_growth_rate(y, max(q0, 0.0)))
            except ValueError:  # outside the model's domain
                mu = math.nan
        self._last = linearizing_law(mu, y, max(q0, 0.0) if math.isfinite(q0) else q0, float(sample.y_ref),
                                     float(sample.y_ref_dot), self.lam, self._last, b.D_min, b.D_max)
        return self._last
