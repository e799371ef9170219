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

from .. import checks, config
from .. import jit as nb
from ..models import GrowthModel, SimplifiedModel, TakacheModel
from ..models.kernels import NPACK, mu, mu_checked
from .base import JIT, Bounds, Sample, clip
from .law import Law, Packed, Tuning, derivative, one_run


@nb.njit(inline="always", **JIT)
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


@nb.njit(inline="always", **JIT)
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
    lam : float, optional
        Error decay rate lambda [h^-1], > 0 (default ``config`` ``model-based.lam``, the paper's 1).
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

    def __init__(self, model: GrowthModel | None = None, lam: float | None = None,
                 bounds: Bounds | None = None) -> None:
        self.model = model if model is not None else SimplifiedModel()
        if not callable(getattr(self.model, "specific_growth_rate", None)):
            raise TypeError(f"model must be a pbrlab GrowthModel (with specific_growth_rate), got {checks.show(model)}")
        self.lam = checks.positive("lambda", config.get("model-based.lam", lam), "h^-1")
        if bounds is not None and not isinstance(bounds, Bounds):
            raise TypeError(f"bounds must be a pbrlab.control.Bounds, got {checks.show(bounds)}")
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


# -- the law ---------------------------------------------------------------------------------------------
LAM = NPACK
"""Index of lambda in the law's float parameters (after the packed model)."""


@nb.njit(**JIT)
def linearizing_law_step(fs, ist, fp, ip, y, t, u_prev, q0, y_ref, y_ref_dot, Ts, D_min, D_max):
    """:func:`linearizing_step` in the law signature (:mod:`pbrlab.control.law`): fs = [last D],
    fp = [packed model (NPACK), lambda]."""
    u = linearizing_step(y, q0, y_ref, y_ref_dot, fp[LAM], fp, fs[0], D_min, D_max)
    fs[0] = u
    return u


@nb.njit(**JIT)
def linearizing_law_reset(fs, ist, fp, ip, D_init):
    """Start-up state: D_init [h^-1] held (the controller's D_min)."""
    fs[0] = D_init


def _pack_controller(c: object) -> Packed | None:
    if type(c) is not LinearizingController or c.packed is None:
        return None
    return one_run(np.append(c.packed, c.lam), np.zeros(0, np.int64), 1, 0, c.bounds.D_min)


def _pack_columns(columns, Ts, n, D_init) -> Packed:
    N = D_init.size
    fp = np.concatenate([np.asarray(columns["model"], float).reshape(N, NPACK),
                         np.asarray(columns["lam"], float).reshape(N, 1)], axis=1)
    return Packed(fp, np.zeros((N, 0), np.int64), np.ones(N, np.int64), np.zeros(N, np.int64), D_init)


def _make(Ts, bounds, model, tunings) -> LinearizingController:
    return LinearizingController(model, bounds=bounds, **tunings)


def linearizing_linearization(q0: float, y_ref: float, Ts: float, plant_mu, lam: float | None = None,
                              model: GrowthModel | None = None):
    """(X, num, den, record) of eq. (11) at a constant reference: the static gain C = dD/dy at the equilibrium.

    The equilibrium is the one the law's model mismatch leaves, mu_plant(X) = mu_model(X) + lam (X - y_ref) / X.

    Parameters
    ----------
    q0 : float
        Light [µmol m^-2 s^-1].
    y_ref : float
        Reference [kg m^-3].
    Ts : float
        Sampling period [h] (the gain is static).
    plant_mu : callable
        mu(X) of the plant at q0 [h^-1].
    lam : float, optional
        lambda [h^-1] (default ``config`` ``model-based.lam``).
    model : SimplifiedModel or TakacheModel, optional
        The law's model (Table 2 by default).
    """
    lam = checks.positive("lambda", config.get("model-based.lam", lam), "h^-1")
    model = model if model is not None else SimplifiedModel()
    if type(model) not in (SimplifiedModel, TakacheModel):
        raise ValueError(f"model must be a TakacheModel or a SimplifiedModel, got {type(model).__name__}")
    Pm = model.packed

    def law(y):  # eq. (11) at a constant reference, unclipped: the law the loop runs, linearized
        return linearizing_law(mu(y, q0, Pm), y, q0, y_ref, 0.0, lam, math.nan, -math.inf, math.inf)

    from scipy.optimize import brentq  # only for a linearization (kept off the CLI's start-up)

    X = brentq(lambda x: plant_mu(x) - law(x), 1e-3 * y_ref, 1e2 * y_ref, xtol=1e-15, rtol=1e-15)
    record = {"lam": lam, "model": type(model).__name__,
              **({"model.mu0": model.params.mu0} if isinstance(model, SimplifiedModel) else {})}
    return X, [derivative(law, X)], [1.0], record


def _settings(c: LinearizingController) -> dict[str, object]:
    out: dict[str, object] = {"lam": c.lam, "model": type(c.model).__name__}
    params = getattr(c.model, "params", None)
    if params is not None:
        out.update({f"model.{k}": v for k, v in vars(params).items()})
    return out


LAW = Law(
    name="model-based", description="input-output feedback linearization on the simplified model (eq. 11)",
    params=(Tuning("lam", 1.0, "h^-1", "positive", "--lambda", "error decay rate of the model-based law"),),
    cls=LinearizingController, step=linearizing_law_step, reset=linearizing_law_reset, n_fp=NPACK + 1, n_ip=0,
    pack_controller=_pack_controller, pack_columns=_pack_columns, uses_model=True, settings=_settings,
    linearization=linearizing_linearization, make_controller=_make)
"""The model-based law as a controller kind."""
