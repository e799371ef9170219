"""The outcome of a fit (:class:`FitResult`) and how it is put together from the best optimum."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..modelfile import FORMAT
from .predict import Params, to_natural, transform
from .uncertainty import (
    BOUND,
    FAILED,
    OPEN,
    THRESHOLD,
    at_bound,
    autocorrelation,
    correlation,
    covariance,
    fisher_information,
    normalized_residuals,
    profile,
)

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class FitResult:
    """The maximum-likelihood fit and its uncertainty.

    Attributes
    ----------
    model : str
        ``"takache"`` or ``"simplified"``.
    names : tuple of str
        The fitted parameters.
    values : dict of str to float
        Their estimates, each in its field's unit.
    params : PlantParams or SimplifiedParams
        The fitted parameters (the base ones elsewhere).
    sigma : float
        Estimated noise level, a fraction of X (dimensionless).
    X0 : tuple of float
        Estimated initial biomass of each experiment [kg m^-3].
    objective : float
        Negative log-likelihood at the best fit (dimensionless).
    starts : list of (float, dict)
        (objective, values) of every start's optimum (objective inf where IPOPT did not converge).
    se : dict of str to float
        Standard errors from the Fisher information, natural units (delta method); inf where unidentified.
    corr : ndarray, shape (p, p)
        Correlation of the estimates (dimensionless; nan where a variance is not finite).
    intervals : dict of str to (float, float) or None
        95 % profile-likelihood intervals (natural units); None: a side did not close (``sides`` says how).
        Empty for a fit without profiles.
    identifiable : dict of str to bool or None
        Whether each parameter's profile closes on both sides: False where a side is open (stays below the
        threshold up to its bound), None where no side is open but one failed (the re-optimization did not
        converge: not known) or the estimate sits on that side's bound (``at_bound``: not known either).
        Without profiles: whether its Fisher standard error is finite.
    profiles : dict of str to (ndarray, ndarray)
        Grid of each parameter (natural units) and its profile negative log-likelihood; empty without profiles.
    threshold : float
        chi2(1, 0.95)/2: the rise above ``objective`` that bounds an interval (dimensionless).
    residuals : list of ndarray
        Normalized residuals (y/X - 1)/sigma of each experiment, shape (n + 1,), NaN where no sample.
    autocorrelation : list of ndarray
        Their autocorrelation at lags 0..20 (dimensionless).
    predicted : list of ndarray
        X of the fit at each sample of each experiment [kg m^-3].
    experiments : tuple of str
        The experiments' names.
    bounds : dict of str to (float, float)
        The bounds of each fitted parameter (natural units).
    sides : dict of str to (str, str)
        How the lower and upper side of each profile ended (:data:`pbrlab.fit.uncertainty.SIDES`: ``"closed"``,
        ``"open"``, ``"failed"``, ``"bound"``); empty for a fit without profiles.
    at_bound : dict of str to str
        The fitted parameters whose estimate sits on a bound (:func:`pbrlab.fit.uncertainty.at_bound`), each
        ``"lower"`` or ``"upper"``; with profiles or without. Every interval, standard error and X0 is then
        conditional on that bound (:attr:`note`).
    """

    model: str
    names: tuple[str, ...]
    values: dict[str, float]
    params: Params
    sigma: float
    X0: tuple[float, ...]
    objective: float
    starts: list[tuple[float, dict[str, float]]]
    se: dict[str, float]
    corr: Array
    intervals: dict[str, tuple[float, float] | None]
    identifiable: dict[str, bool | None]
    profiles: dict[str, tuple[Array, Array]]
    threshold: float
    residuals: list[Array]
    autocorrelation: list[Array]
    predicted: list[Array]
    experiments: tuple[str, ...]
    bounds: dict[str, tuple[float, float]]
    sides: dict[str, tuple[str, str]] = field(default_factory=dict)
    at_bound: dict[str, str] = field(default_factory=dict)

    @property
    def note(self) -> str:
        """One line where an estimate sits on a bound (the fit and every interval are conditional on it), else ""."""
        if not self.at_bound:
            return ""
        on = ", ".join(f"{n} at its {side} bound {self.bounds[n][side == 'upper']:.6g}"
                       for n, side in self.at_bound.items())
        its, it = ("its", "it") if len(self.at_bound) == 1 else ("their", "them")
        return f"intervals conditional on {on}; widen {its} bounds (--bounds) to free {it}"

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able summary (non-finite numbers as None, arrays as lists)."""
        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        def arr(a: Array) -> list:
            return [num(v) for v in np.asarray(a, dtype=float).ravel()]

        return {"model": self.model, "names": list(self.names), "values": self.values,
                "params": dataclasses.asdict(self.params), "sigma": self.sigma, "X0": list(self.X0),
                "objective": self.objective,
                "starts": [{"objective": num(o), "values": v} for o, v in self.starts],
                "se": {k: num(v) for k, v in self.se.items()},
                "corr": [arr(row) for row in self.corr],
                "intervals": {k: None if v is None else list(v) for k, v in self.intervals.items()},
                "identifiable": self.identifiable,
                "profiles": {k: {"grid": arr(g), "nll": arr(v)} for k, (g, v) in self.profiles.items()},
                "threshold": self.threshold,
                "residuals": [arr(r) for r in self.residuals],
                "autocorrelation": [arr(a) for a in self.autocorrelation],
                "predicted": [arr(x) for x in self.predicted],
                "experiments": list(self.experiments), "bounds": {k: list(v) for k, v in self.bounds.items()},
                "sides": {k: list(v) for k, v in self.sides.items()}, "at_bound": dict(self.at_bound),
                "note": self.note}

    def model_file(self) -> dict[str, Any]:
        """The mapping a model file (``pbrlab-model/1``) holds: every parameter, the intervals, the provenance."""
        return {"format": FORMAT, "model": self.model, "params": dataclasses.asdict(self.params),
                "intervals": {k: list(v) for k, v in self.intervals.items() if v is not None},
                "fit": {"data": list(self.experiments), "fitted": list(self.names), "objective": self.objective,
                        "sigma": self.sigma, "X0": list(self.X0),
                        "not_identifiable": [k for k, ok in self.identifiable.items() if ok is False],
                        "profile_failed": [k for k, v in self.sides.items() if FAILED in v],
                        "at_bound": dict(self.at_bound)}}


def _step(se: float, lo: float, hi: float) -> float:
    """A profile's first step in the fit coordinate: a standard error, within a tenth of the bounds."""
    span = hi - lo
    return min(se, 0.1 * span) if math.isfinite(se) and se > 0.0 else 0.05 * span


def assemble(like: Any, w: Array, best: float, tried: list, lo: Array, hi: Array,
             bounds: dict[str, tuple[float, float]], profiles: bool,
             progress: Callable[[str], None] | None, _rounds: int = 2) -> FitResult:
    """The FitResult of the optimum w of ``like`` (an :class:`pbrlab.fit.estimate.Likelihood`).

    A profile that meets a lower objective than ``best`` restarts the fit from there (at most ``_rounds`` times).

    Parameters
    ----------
    like : Likelihood
        The problem.
    w : ndarray, shape (p + m,)
        The best variables (fit coordinates, ln X0 [ln kg m^-3]).
    best : float
        Their negative log-likelihood (dimensionless).
    tried : list of (float, ndarray)
        Every start's (objective, variables).
    lo, hi : ndarray, shape (p + m,)
        Bounds of the variables (fit coordinates, ln kg m^-3).
    bounds : dict of str to (float, float)
        Bounds of the parameters (natural units).
    profiles : bool
        Compute the profiles.
    progress : callable, optional
        One line per profile point.
    """
    model, names, p = like.model, like.names, like.p
    sigma = like.objective(w)[1]
    cov_all = covariance(fisher_information(like.jacobian(w), sigma))
    cov = cov_all[:p, :p]
    se_fit = np.sqrt(np.diag(cov))
    nat = to_natural(model, names, w[:p])
    se = {n: float(s * v if transform(model, n) == "log" else s) for n, s, v in zip(names, se_fit, nat, strict=True)}
    intervals: dict[str, tuple[float, float] | None] = {}
    prof: dict[str, tuple[Array, Array]] = {}
    sides: dict[str, tuple[str, str]] = {}
    if profiles:
        def solve(x0: Array, i: int, value: float) -> tuple[float, Array]:
            x = x0.copy()
            x[i] = value
            return like.solve(x, lo, hi, i)

        for i, n in enumerate(names):
            slope = cov_all[:, i] / cov_all[i, i] if math.isfinite(cov_all[i, i]) else None
            pr = profile(solve, w, i, (lo[i], hi[i]), best, _step(se_fit[i], lo[i], hi[i]), slope=slope,
                         progress=progress, label=n)
            if pr.best[0] < best - 1e-6 and _rounds > 0:
                if progress is not None:
                    progress(f"profile {n} found a better optimum ({pr.best[0]:.6g} < {best:.6g}): refitting")
                f2, w2 = like.solve(pr.best[1], lo, hi)
                if f2 < best:
                    return assemble(like, w2, f2, tried, lo, hi, bounds, profiles, progress, _rounds - 1)
            grid = np.array([to_natural(model, (n,), [g])[0] for g in pr.grid])
            prof[n] = (grid, pr.nll)
            sides[n] = pr.sides
            intervals[n] = None if pr.interval is None else (float(to_natural(model, (n,), [pr.interval[0]])[0]),
                                                             float(to_natural(model, (n,), [pr.interval[1]])[0]))
    predicted = [np.exp(v) for v in like.states(w)]
    residuals = [normalized_residuals(e.y, X, sigma) for e, X in zip(like.experiments, predicted, strict=True)]
    values = {n: float(v) for n, v in zip(names, nat, strict=True)}
    return FitResult(
        model=model, names=names, values=values, params=dataclasses.replace(like.base, **values), sigma=sigma,
        X0=tuple(float(math.exp(v)) for v in w[p:]), objective=float(best),
        starts=[(float(o), dict(zip(names, map(float, to_natural(model, names, x[:p]))))) for o, x in tried],
        se=se, corr=correlation(cov), intervals=intervals,
        identifiable={n: False if OPEN in sides[n] else None if {FAILED, BOUND} & set(sides[n]) else True
                      for n in names} if profiles else {n: bool(math.isfinite(se[n])) for n in names},
        profiles=prof, threshold=THRESHOLD, residuals=residuals,
        autocorrelation=[autocorrelation(r) for r in residuals], predicted=predicted,
        experiments=tuple(e.name for e in like.experiments), bounds=dict(bounds), sides=sides,
        at_bound={n: "lower" if on < 0 else "upper" for i, n in enumerate(names)
                  if (on := at_bound(float(w[i]), (lo[i], hi[i])))})
