"""How well the data pin the parameters down: Fisher information, profile likelihoods, residual diagnostics.

Noise model (the simulator's): y = X (1 + sigma eps), eps ~ N(0, 1), so ln p(y | X) = -ln(sigma X)
- (y/X - 1)^2 / (2 sigma^2) - ln(2 pi)/2. With u = ln X the score of one sample is -1 + eps/sigma + eps^2
and that of sigma (eps^2 - 1)/sigma, whose expectations give the Fisher information of
(theta, sigma) of N samples with sensitivities J_k = d ln X_k / d theta:

    I_theta = (1/sigma^2 + 2) sum J_k J_k^T,   I_theta,sigma = (2/sigma) sum J_k,   I_sigma = 2 N / sigma^2,

and, sigma being estimated with theta, the information on theta is the Schur complement
I_theta - I_theta,sigma I_theta,sigma^T / I_sigma (:func:`fisher_information`).

A profile likelihood (:func:`profile`) fixes one parameter on a grid and re-optimizes the others; its
95 % interval is where the profile stays below the best negative log-likelihood plus
chi2(1, 0.95)/2 (:data:`THRESHOLD`). Each side ends one of three ways (:data:`SIDES`): ``"closed"``, the
rise passed the threshold (the interval has that end); ``"open"``, the bound was reached below it (the profile
has no end there: the parameter is not identifiable from these data); ``"failed"``, the re-optimization failed
:data:`MAX_FAILED` + 1 times (or the grid ran out) before either, so the profile is unknown beyond its last point
and nothing is said of identifiability on that side; ``"bound"``, the estimate itself sits on that bound (within
:data:`AT_BOUND`, :func:`at_bound`), so the profile cannot step that way: the bound, not the data, ends it there,
which says neither that the parameter is identifiable nor that it is not (and every other parameter's profile is
conditional on that bound).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from .. import checks

Array = NDArray[np.float64]

THRESHOLD = float(chi2.ppf(0.95, 1) / 2.0)
"""Rise of the negative log-likelihood that bounds a 95 % profile interval: chi2(1, 0.95)/2 = 1.92 (dimensionless)."""
LAGS = 20
"""Largest lag of the residuals' autocorrelation (a count of samples)."""
MAX_POINTS = 40
"""Most grid points of one side of a profile (a count)."""
MAX_FAILED = 4
"""Most failed re-optimizations on one side of a profile before the side is reported failed (a count)."""
CLOSED, OPEN, FAILED, BOUND = "closed", "open", "failed", "bound"
SIDES = (CLOSED, OPEN, FAILED, BOUND)
"""How a side of a profile ends (the module docstring): the rise passed the threshold, the bound was reached below
it (not identifiable), the re-optimization failed (not computed), the estimate sits on the bound (not stepped)."""
AT_BOUND = 1e-6
"""Distance of an estimate from a bound, relative to the bounds' span in the fit coordinate, within which it is
on the bound (dimensionless): IPOPT ends an active bound within ~1e-8 of it (its bound_relax_factor)."""
SINGULAR = 1e-12
"""Eigenvalue of the scaled Fisher information (relative to its largest) below which a direction has no information."""


def fisher_information(J: ArrayLike, sigma: float) -> Array:
    """Fisher information on the parameters whose sensitivities of ln X are J, with sigma estimated beside them.

    Parameters
    ----------
    J : array_like, shape (N, q)
        d ln X_k / d theta_j at the N samples that exist (of every experiment, stacked), dimensionless per unit
        of theta_j (the fit coordinates).
    sigma : float
        Noise level, a fraction of X (dimensionless), > 0.

    Returns
    -------
    ndarray, shape (q, q)
        (1/sigma^2 + 2) J^T J - (2/N) s s^T with s = J^T 1 (the module docstring), per squared unit of theta.
    """
    J = checks.reals("J", J, max_size=10**9)
    if J.ndim != 2 or J.shape[0] < 1:
        raise ValueError(f"J must be a 2-d array (samples, parameters), got shape {J.shape}")
    sigma = checks.positive("sigma", sigma)
    s = J.sum(axis=0)
    return (1.0 / sigma**2 + 2.0) * (J.T @ J) - (2.0 / J.shape[0]) * np.outer(s, s)


def covariance(F: ArrayLike) -> Array:
    """The inverse of a Fisher information, inf on the variance of a parameter in a direction it carries no
    information on (an eigenvalue below :data:`SINGULAR` of the largest, after scaling to a unit diagonal).

    Parameters
    ----------
    F : array_like, shape (q, q)
        Fisher information, symmetric, per squared unit of the parameters (dimensionless for a log one).

    Returns
    -------
    ndarray, shape (q, q)
        Covariance, in squared units of the parameters; rows and columns of the unidentified ones inf/nan.
    """
    F = checks.reals("F", F, max_size=10**6)
    if F.ndim != 2 or F.shape[0] != F.shape[1]:
        raise ValueError(f"F must be a square matrix, got shape {F.shape}")
    d = np.sqrt(np.clip(np.diag(F), 0.0, None))
    ok = d > 0.0
    scale = np.where(ok, d, 1.0)
    Fs = F / np.outer(scale, scale)
    w, V = np.linalg.eigh(0.5 * (Fs + Fs.T))
    good = w > SINGULAR * max(w.max(), 0.0)
    C = (V[:, good] / w[good]) @ V[:, good].T / np.outer(scale, scale)
    lost = ~ok | (np.abs(V[:, ~good]) > 1e-6).any(axis=1)
    C[lost, :] = np.nan
    C[:, lost] = np.nan
    C[lost, lost] = np.inf
    return C


def correlation(C: ArrayLike) -> Array:
    """Correlation matrix of a covariance (nan where a variance is not finite), dimensionless, shape (q, q).

    Parameters
    ----------
    C : array_like, shape (q, q)
        Covariance, in squared units of the parameters (dimensionless for a log one; inf/nan for an unidentified
        one).
    """
    C = np.asarray(C, dtype=float)
    s = np.sqrt(np.diag(C))
    with np.errstate(invalid="ignore", divide="ignore"):
        R = C / np.outer(s, s)
    R[~np.isfinite(R)] = np.nan
    np.fill_diagonal(R, np.where(np.isfinite(s), 1.0, np.nan))
    return R


@dataclass(frozen=True)
class Profile:
    """One parameter's profile likelihood.

    Attributes
    ----------
    grid : ndarray, shape (m,)
        The parameter's values, increasing, in fit coordinates (dimensionless or the field's unit).
    nll : ndarray, shape (m,)
        The profile negative log-likelihood at them (dimensionless).
    interval : tuple of float, or None
        The 95 % interval in fit coordinates; None unless both sides are ``"closed"``.
    best : tuple of (float, ndarray)
        The lowest (objective, variables) the profile met (lower than the fit's: a better optimum).
    sides : tuple of str
        How the (lower, upper) side ended, each one of :data:`SIDES`.
    """

    grid: Array
    nll: Array
    interval: tuple[float, float] | None
    best: tuple[float, Array]
    sides: tuple[str, str] = (CLOSED, CLOSED)


def at_bound(x: float, bounds: tuple[float, float]) -> int:
    """Which bound the estimate x sits on: -1 the lower, +1 the upper, 0 neither (within :data:`AT_BOUND` of the
    span hi - lo).

    Parameters
    ----------
    x : float
        The estimate, in its fit coordinate (dimensionless for a log parameter, else the field's unit).
    bounds : tuple of float
        (low, high) in the same coordinate, low < high.
    """
    lo, hi = (float(b) for b in bounds)
    tol = AT_BOUND * (hi - lo)
    return -1 if x - lo <= tol else 1 if hi - x <= tol else 0


Solve = Callable[[Array, int, float], tuple[float, Array]]
"""solve(x_start, i, value) -> (objective, x): the others re-optimized with variable i held at value."""


def _crossing(v0: float, r0: float, v1: float, r1: float, level: float) -> float:
    """Where the signed root sqrt(2 rise) (linear in v for a quadratic profile) reaches sqrt(2 level)."""
    a, b, c = math.sqrt(2.0 * max(r0, 0.0)), math.sqrt(2.0 * max(r1, 0.0)), math.sqrt(2.0 * level)
    return v1 if b == a else v0 + (v1 - v0) * (c - a) / (b - a)


def _side(solve: Solve, x: Array, i: int, sign: float, bound: float, best: float, step: float,
          threshold: float, points: list, progress: Callable[[str], None] | None, label: str,
          slope: Array) -> tuple[str, float | None]:
    """Step from x[i] towards ``bound`` until the rise passes ``threshold``: (:data:`CLOSED`, the crossing), or
    (:data:`OPEN`, None) at the bound, or (:data:`FAILED`, None) where the re-optimizations fail.

    Each point starts where the others went with x[i] so far (``slope`` = dx/dx_i: the covariance's regression
    at first, then the secant of the last two points), along the ridge of a correlated pair.
    """
    v, prev, failed = float(x[i]), best, 0
    for _ in range(MAX_POINTS):
        target = bound if sign * (bound - (v + sign * step)) <= 0.0 else v + sign * step
        obj, xs = solve(x + (target - v) * slope, i, target)
        if not math.isfinite(obj):  # not solved there: a shorter step, a few times, else the side failed
            failed, step = failed + 1, step * 0.5
            if failed > MAX_FAILED:
                return FAILED, None
            continue
        points.append((target, obj, xs))
        if progress is not None:
            progress(f"profile {label}: {target:.6g} -> {obj - best:+.3f}")
        if obj - best >= threshold:
            lo_v, lo_r, hi_v, hi_r = v, prev - best, target, obj - best
            for _ in range(4):  # bisect a bracket that overshoots the level far, for the interpolation
                if hi_r <= 1.5 * threshold:
                    break
                mid = 0.5 * (lo_v + hi_v)
                om, xm = solve(x + (mid - v) * slope, i, mid)
                if not math.isfinite(om):
                    break
                points.append((mid, om, xm))
                if progress is not None:
                    progress(f"profile {label}: {mid:.6g} -> {om - best:+.3f}")
                if om - best >= threshold:
                    hi_v, hi_r = mid, om - best
                else:
                    lo_v, lo_r, x = mid, om - best, xm
            return CLOSED, _crossing(lo_v, lo_r, hi_v, hi_r, threshold)
        if target == bound:
            return OPEN, None
        rise = obj - prev
        step = step * 2.0 if rise < threshold / 8.0 else step * 0.5 if rise > threshold / 2.0 else step
        slope = (xs - x) / (target - v)
        v, prev, x = target, obj, xs
    return FAILED, None  # the grid ran out before the threshold or the bound


def profile(solve: Solve, x_best: ArrayLike, i: int, bounds: tuple[float, float], best: float, step: float,
            *, slope: ArrayLike | None = None, threshold: float = THRESHOLD,
            progress: Callable[[str], None] | None = None, label: str = "") -> Profile:
    """The profile likelihood of variable i: stepped out each way (warm-started) until it rises past ``threshold``;
    not towards a bound the estimate sits on (:func:`at_bound`; that side is ``"bound"``).

    The step starts at ``step`` and doubles where the profile is flat (a rise under threshold/8 per step),
    halves where it is steep (over threshold/2); a bracket that overshoots is bisected, and the end is
    interpolated on the signed root sqrt(2 rise), linear in the parameter for a quadratic profile.

    Parameters
    ----------
    solve : callable
        ``solve(x_start, i, value) -> (objective, x)``: the negative log-likelihood re-optimized over the other
        variables with variable i held at ``value`` (inf where it fails).
    x_best : array_like, shape (v,)
        The fit's variables (fit coordinates: dimensionless for a log parameter, else the field's unit).
    i : int
        The profiled variable (a count: its index).
    bounds : tuple of float
        (low, high) of variable i, in its fit coordinate.
    best : float
        The fit's negative log-likelihood (dimensionless).
    step : float
        First step, in the fit coordinate (dimensionless for a log parameter; a standard error's order), > 0.
    slope : array_like, shape (v,), optional
        How the others move with variable i along the ridge at the optimum (dimensionless: fit coordinates per
        unit of it; column i of the covariance over its diagonal entry); the first start of each side. Default:
        they stay.
    threshold : float
        Rise that ends an interval (dimensionless; default :data:`THRESHOLD`).
    progress : callable, optional
        Gets one short line per grid point.
    label : str
        The parameter's name, for ``progress``.

    Returns
    -------
    Profile
    """
    x_best = np.asarray(x_best, dtype=float)
    step = checks.positive("step", step)
    lo, hi = bounds
    points: list = [(float(x_best[i]), best, x_best)]
    slope = np.zeros_like(x_best) if slope is None else np.where(np.isfinite(slope), slope, 0.0)
    slope[i] = 1.0
    on = at_bound(float(x_best[i]), (lo, hi))  # a side the estimate sits on is not stepped: it is the bound's
    ends = [(BOUND, None) if on == s else
            _side(solve, x_best, i, s, b, best, step, threshold, points, progress, label, slope)
            for s, b in ((-1, lo), (1, hi))]
    points.sort(key=lambda p: p[0])
    grid = np.array([p[0] for p in points])
    nll = np.array([p[1] for p in points])
    k = int(np.argmin(nll))
    (s_lo, e_lo), (s_hi, e_hi) = ends
    interval = (float(e_lo), float(e_hi)) if s_lo == CLOSED and s_hi == CLOSED else None  # type: ignore[arg-type]
    return Profile(grid, nll, interval, (float(nll[k]), points[k][2]), (s_lo, s_hi))


def normalized_residuals(y: ArrayLike, X: ArrayLike, sigma: float) -> Array:
    """(y/X - 1)/sigma: standard normal where the model and its noise level are right; NaN where y is missing.

    Parameters
    ----------
    y : array_like, shape (n + 1,)
        Measured biomass [kg m^-3], NaN where no sample.
    X : array_like, shape (n + 1,)
        Predicted biomass [kg m^-3], > 0.
    sigma : float
        Noise level, a fraction of X (dimensionless), > 0.
    """
    y, X = np.asarray(y, dtype=float), np.asarray(X, dtype=float)
    return (y / X - 1.0) / checks.positive("sigma", sigma)


def autocorrelation(r: ArrayLike, lags: int = LAGS) -> Array:
    """Sample autocorrelation of residuals at lags 0..lags over the pairs that both exist (NaN: a missing sample).

    Parameters
    ----------
    r : array_like, shape (m,)
        Residuals (dimensionless), NaN where missing.
    lags : int
        Largest lag (a count); lags beyond the record are NaN.

    Returns
    -------
    ndarray, shape (lags + 1,)
        rho(0) = 1, rho(l) = mean of (r_k - rbar)(r_k+l - rbar) over the pairs / mean of (r_k - rbar)^2.
    """
    r = np.asarray(r, dtype=float)
    lags = checks.integer("lags", lags, low=0, high=10**6)
    z = r - np.nanmean(r)
    c0 = np.nanmean(z * z)
    out = np.full(lags + 1, np.nan)
    for lag in range(min(lags, r.size - 1) + 1):
        prod = z[: r.size - lag] * z[lag:]
        if np.isfinite(prod).any() and c0 > 0.0:
            out[lag] = np.nanmean(prod) / c0
    return out


__all__ = ["AT_BOUND", "BOUND", "CLOSED", "FAILED", "LAGS", "OPEN", "SIDES", "THRESHOLD", "Profile", "at_bound",
           "autocorrelation", "correlation", "covariance", "fisher_information",
           "normalized_residuals", "profile"]
