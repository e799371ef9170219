"""Steady states and the productivity-optimal setpoint map X*(q0), D*(q0) (Section III.B, Fig. 1).

At constant light a steady state of dX/dt = r_X(X, q0) - D X with X > 0 has
D = mu(X, q0) = r_X/X, and its productivity is P = D X = r_X(X, q0). The map
maximizes P over the steady states whose dilution rate respects
D_min <= D <= D_max:

1. the peak of mu(X) is located (X = 0 for the plant, whose mu only falls; X > 0 for
   the simplified model at strong light, where its Haldane term inhibits thin cultures);
   r_X = mu X grows while mu does, so the optimum lies on the falling side;
2. the compensation concentration X_c, where mu(X_c) = D_min, bounds the steady
   states from above; it is bracketed and found with ``scipy.optimize.elementwise``
   (``bracket_root`` / ``find_root``);
3. where the peak of mu exceeds D_max, the washout-side bound X_lo solves mu(X_lo) = D_max;
4. r_X, unimodal on [X_lo, X_c], is maximized there with Chandrupatla's
   bracketing minimizer (``scipy.optimize.elementwise.find_minimum``).

All steps work elementwise over an array of q0; no grid is used. The search stays in the
models' domain, 0 <= X <= :data:`~pbrlab.models.X_MAX`: the growth rates are read there with X
clipped into it (the same values inside, constant beyond), so a search that runs past X_MAX
sees a flat rate and ends at the edge. Where mu(X_MAX) is still above D_min (extreme light,
q0 near :data:`~pbrlab.models.Q0_MAX`, with a fast model), X_c is capped at X_MAX.

Where mu(X, q0) <= D_min for every X, no culture can be kept (the light does not
beat respiration at D_min; darkness, for instance): the map returns X = D = P = 0 there.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import checks, config
from .models import Q0_MAX, X_MAX, GrowthModel

Array = NDArray[np.float64]


def _ew() -> ModuleType:  # scipy.optimize.elementwise, imported on first use (scipy.optimize costs 0.5-1 s to import)
    from scipy.optimize import elementwise

    return elementwise


@dataclass(frozen=True)
class Setpoint:
    """The productivity-optimal steady state at each q0.

    Attributes
    ----------
    q0 : ndarray
        Incident light [µmol m^-2 s^-1].
    X : ndarray
        Optimal biomass concentration X* [kg m^-3].
    D : ndarray
        Dilution rate D* = mu(X*) that holds X* [h^-1].
    P : ndarray
        Productivity P* = D* X* = r_X(X*) [kg m^-3 h^-1].
    X_max : ndarray
        Largest steady state (D = D_min), the compensation concentration [kg m^-3]; capped at
        :data:`~pbrlab.models.X_MAX` (where mu(X_MAX) > D_min), 0 where no culture can be kept.
    """

    q0: Array
    X: Array
    D: Array
    P: Array
    X_max: Array


def _root(f, xl, xr, args):
    res = _ew().find_root(f, (xl, xr), args=args, tolerances={"xrtol": 4 * np.finfo(float).eps})
    return np.where(res.success, res.x, np.nan)


def _in_domain(X: Array) -> Array:
    """X clipped into [0, X_MAX]: values inside are unchanged, a bracket end past X_MAX reads X_MAX."""
    return np.clip(np.nan_to_num(X, nan=np.nan, posinf=X_MAX, neginf=0.0), 0.0, X_MAX)


def _peak_of_mu(neg_mu, q: Array) -> Array:
    """Where mu(X) peaks in [0, X_MAX]: 0 for a monotone mu (the plant), > 0 under photoinhibition.

    The simplified model's Haldane term makes mu rise with X while the mean light is
    above sqrt(K_I K_II), then fall; the plant's mu only falls. Where the bracket cannot
    close (mu flat to the last bit, as in the dark, or still rising at X_MAX), the better
    end of the domain is the peak.
    """
    ew = _ew()
    zero = np.zeros_like(q)
    bm = ew.bracket_minimum(neg_mu, zero + 1e-3, xl0=zero, xmin=0.0, args=(q,))
    res = ew.find_minimum(neg_mu, bm.bracket, args=(q,), tolerances={"xrtol": 1e-12, "xatol": 1e-15})
    edge = np.where(neg_mu(zero + X_MAX, q) < neg_mu(zero, q), X_MAX, 0.0)
    X = np.where(bm.success, np.where(res.success, res.x, np.nan), np.where(bm.status == -1, 0.0, edge))
    return np.minimum(X, X_MAX)


def check_model(model: object, name: str = "model") -> GrowthModel:
    """``model`` itself; TypeError unless it has the growth rates of a :class:`~pbrlab.models.GrowthModel`.

    Parameters
    ----------
    model : GrowthModel
        E.g. :class:`~pbrlab.TakacheModel`.
    name : str
        The argument's name in the message.
    """
    if not all(callable(getattr(model, f, None)) for f in ("specific_growth_rate", "growth_rate")):
        raise TypeError(f"{name} must be a growth model (specific_growth_rate and growth_rate of X, q0), e.g. "
                        f"TakacheModel(), got {checks.show(model)}")
    return model  # type: ignore[return-value]


def check_D_bounds(D_min: object, D_max: object) -> tuple[float, float]:
    """(D_min, D_max) [h^-1] as floats (None: ``config`` ``loop.D_min`` / ``loop.D_max``); 0 <= D_min < D_max.

    Parameters
    ----------
    D_min, D_max : float, optional
        Bounds on the dilution rate [h^-1].
    """
    lo = checks.nonnegative("D_min", config.get("loop.D_min", D_min), "h^-1")
    hi = checks.nonnegative("D_max", config.get("loop.D_max", D_max), "h^-1")
    if not lo < hi:
        raise ValueError(f"need 0 <= D_min < D_max (h^-1), got D_min={D_min!r}, D_max={D_max!r}")
    return lo, hi


def optimal_setpoint(model: GrowthModel, q0: ArrayLike, *, D_min: float | None = None,
                     D_max: float | None = None) -> Setpoint:
    """Steady state of maximal productivity P = D X at constant light.

    Parameters
    ----------
    model : GrowthModel
        E.g. :class:`~pbrlab.TakacheModel` or :class:`~pbrlab.SimplifiedModel`.
    q0 : array_like
        Incident light [µmol m^-2 s^-1], 0 <= q0 <= :data:`~pbrlab.models.Q0_MAX`; any shape.
    D_min, D_max : float, optional
        Bounds on the dilution rate [h^-1], 0 <= D_min < D_max (default ``config`` ``loop.D_min`` and
        ``loop.D_max``: the paper's 0 and 0.5).

    Returns
    -------
    Setpoint
        Arrays of the shape of ``q0``; X = D = P = 0 where no culture can be kept.

    Raises
    ------
    ValueError
        On q0 that is not finite or lies outside [0, Q0_MAX], or on bad bounds.
    TypeError
        On a model without growth rates, q0 that is not numbers (strings, bools), bounds that are not.
    """
    check_model(model)
    q0 = checks.numeric("q0", q0)
    ok = np.isfinite(q0) & (q0 >= 0.0) & (q0 <= Q0_MAX)
    if not np.all(ok):
        bad = float(q0[~ok].flat[0] if q0.ndim else q0)
        raise ValueError(f"q0 must be finite and in [0, {Q0_MAX:g}] µmol m^-2 s^-1, got {bad!r}")
    D_min, D_max = check_D_bounds(D_min, D_max)
    shape = q0.shape
    q = q0.ravel()

    def excess(X, q, level):  # mu(X) - level
        return model.specific_growth_rate(_in_domain(X), q) - level

    def neg_mu(X, q):
        return -model.specific_growth_rate(_in_domain(X), q)

    def neg_rate(X, q):
        return -model.growth_rate(_in_domain(X), q)

    X_peak = _peak_of_mu(neg_mu, q)
    mu_peak = np.where(np.isnan(X_peak), np.nan, -neg_mu(np.nan_to_num(X_peak), q))
    alive = mu_peak > D_min
    X_opt = np.where(np.isnan(mu_peak), np.nan, 0.0)
    X_c = X_opt.copy()
    if np.any(alive):
        ew = _ew()
        qa, Xp, mp = q[alive], X_peak[alive], mu_peak[alive]
        # compensation: the largest steady state, mu(X_c) = D_min on the falling side of mu; X_MAX
        # where mu stays above D_min up to the edge of the domain (the bracket cannot close there)
        br = ew.bracket_root(excess, Xp, Xp + 1.0, xmin=Xp, args=(qa, D_min))
        Xc = np.where(br.success, _root(excess, br.bracket[0], br.bracket[1], (qa, D_min)), np.nan)
        Xc = np.where(np.isnan(Xc) & (excess(Xp * 0.0 + X_MAX, qa, D_min) > 0.0), X_MAX, Xc)
        # washout-side bound: D = mu(X) <= D_max, again on the falling side (r_X = mu X grows
        # on the rising side, so the optimum is never there)
        X_lo = Xp.copy()
        hot = mp > D_max
        if np.any(hot):
            X_lo[hot] = _root(excess, Xp[hot], Xc[hot], (qa[hot], D_max))
        # bracket the maximum of r_X inside [X_lo, X_c]; at X_lo the gradient decides
        span = Xc - X_lo
        bm = ew.bracket_minimum(neg_rate, X_lo + 0.382 * span, xl0=X_lo + 0.1 * span, xmin=X_lo, xmax=Xc,
                                args=(qa,))
        res = ew.find_minimum(neg_rate, bm.bracket, args=(qa,),
                              tolerances={"xrtol": 1e-12, "xatol": 1e-15})
        # bracket_minimum status -1: the bracket ran into a limit, which (r_X unimodal) is the
        # better end: X_lo (the optimum sits on the D_max bound) unless r_X still grows at X_c
        # (X_c capped at X_MAX). Other failures: nan.
        end = np.where(neg_rate(Xc, qa) < neg_rate(X_lo, qa), Xc, X_lo)
        Xa = np.where(bm.success, np.where(res.success, res.x, np.nan), np.where(bm.status == -1, end, np.nan))
        Xa = np.where(span > 0.0, Xa, X_lo)  # X_c = X_lo: mu rises up to X_MAX, the domain's edge
        X_opt[alive] = np.where(np.isfinite(Xc), Xa, np.nan)
        X_c[alive] = Xc
    D = np.where(X_opt > 0.0, model.specific_growth_rate(np.nan_to_num(X_opt), q), 0.0)
    D = np.where(np.isfinite(X_opt), D, np.nan)
    return Setpoint(q0=q0, X=X_opt.reshape(shape), D=D.reshape(shape),
                    P=(D * X_opt).reshape(shape), X_max=X_c.reshape(shape))
