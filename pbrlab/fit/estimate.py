"""Maximum-likelihood calibration of a growth model's parameters on one or several experiments.

Noise model (the simulator's): y_k = X_k (1 + sigma eps_k), eps_k ~ N(0, 1), one sigma for all the
experiments; missing samples (NaN) drop out. The negative log-likelihood of the N samples that exist is

    sum_k [ln(sigma X_k) + (y_k/X_k - 1)^2 / (2 sigma^2)] + (N/2) ln(2 pi),

and sigma is profiled out analytically: sigma^2 = S/N with S = sum_k (y_k/X_k - 1)^2, which leaves

    NLL = (N/2) ln(S/N) + sum_k ln X_k + (N/2)(1 + ln 2 pi),

a function of the parameters (in fit coordinates, :func:`pbrlab.fit.predict.transform`) and of the initial
state ln X0 of each experiment, estimated with them. (Equivalently, the fit is the least squares of the
residuals G (y_k/X_k - 1), G the geometric mean of the X_k: NLL is (N/2) ln of their mean square plus a
constant.) IPOPT (casadi.nlpsol) minimizes it with its exact gradient and the Gauss-Newton Hessian, both from
the exact Jacobian of those residuals through the predictor (:func:`pbrlab.fit.predict.predictor`; the
exact Hessian of the whole trajectory costs ten times more per iteration for the same optimum), from several
starts within the bounds: the base values, then a Latin hypercube (seeded) of the bounds. The uncertainty
of the best fit is :mod:`pbrlab.fit.uncertainty`'s.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np
from scipy.stats import qmc

from .. import checks, config
from ..models import X_MAX, PlantParams
from ..optimal.shooting import SOLVED
from ..registry import check_seed
from .experiment import Experiment
from .gauss_newton import GaussNewton, decrement, profiled_nll
from .predict import (
    Params,
    check_base,
    check_model,
    check_names,
    predictor,
    sensitivities,
    to_fit,
    transform,
)
from .result import FitResult, assemble

config.register("fit", {"starts": 4, "seed": 0, "max_iter": 300, "tol": 1e-9, "sigma_min": 1e-6})
MAX_EXPERIMENTS = 1000
"""Most experiments of one fit (a count)."""
MAX_STARTS = 1000
"""Most starting points of one fit or one design (:func:`pbrlab.fit.design.design`) (a count)."""
PROFILE_ITER = 100
"""Most IPOPT iterations of one warm-started profile point (a count)."""
LNX_LOW = math.log(1e-6)
"""Lower bound of a fitted ln X0 [ln kg m^-3]."""
TINY_STEP = "Search_Direction_Becomes_Too_Small"
"""IPOPT's status where its step fell below the rounding of the variables before ``tol`` was met: at a well-fitted
point the gradient's rounding floor (the largest curvature, ~N/sigma^2 along ln X0, times machine epsilon times
|w|: 1e-8 for 500 samples at 1 %) lies above ``tol`` = 1e-9, so this is the usual end of a warm-started profile
point. Such a point is accepted where the Gauss-Newton decrement certifies it (:data:`STATIONARY`)."""
CERTIFIABLE = (TINY_STEP, "Maximum_Iterations_Exceeded")
"""IPOPT's statuses of a point accepted where the Gauss-Newton decrement certifies it (:data:`STATIONARY`): a tiny
step, or the iteration limit met while IPOPT creeps along the rounding floor of the gradient (noise-free data at
the noise floor ``fit.sigma_min``, whose curvature N/sigma^2 puts that floor far above ``tol``)."""
STATIONARY = 1e-8
"""Largest Gauss-Newton decrement (:func:`pbrlab.fit.gauss_newton.decrement`, NLL units) of a point accepted
as an optimum after a tiny step (:data:`TINY_STEP`): what a further step could gain, far below the 1.92 of an
interval."""


def default_bounds(model: str, name: str, value: float, base: Params) -> tuple[float, float]:
    """Default bounds of a parameter (natural units): a decade each way of ``value`` for a log parameter, value +-
    |value|/2 (or +-1 at 0) for another; within its field's rule, and q0_fit_max >= q0_fit_min of ``base``.

    Parameters
    ----------
    model : str
        ``"takache"`` or ``"simplified"``.
    name : str
        The parameter.
    value : float
        Its base value, in its field's unit (dimensionless where the field is).
    base : PlantParams or SimplifiedParams
        The base parameters (the other end of the optics' fit range).
    """
    if transform(model, name) == "log":
        lo, hi = value / 10.0, value * 10.0
    else:
        half = abs(value) / 2.0 if value != 0.0 else 1.0
        lo, hi = value - half, value + half
    rule = next(f for f in dataclasses.fields(base) if f.name == name).metadata["rule"]
    lo = lo if rule.get("low") is None else max(lo, rule["low"])
    hi = hi if rule.get("high") is None else min(hi, rule["high"])
    if isinstance(base, PlantParams) and name == "q0_fit_max":  # the optics' fit range stays a range
        lo = max(lo, base.q0_fit_min)
    if isinstance(base, PlantParams) and name == "q0_fit_min":
        hi = min(hi, base.q0_fit_max)
    return lo, hi


def _check_experiments(experiments: object) -> tuple[Experiment, ...]:
    if isinstance(experiments, Experiment):
        return (experiments,)
    if isinstance(experiments, str) or not isinstance(experiments, Sequence):
        raise TypeError(f"experiments must be an Experiment or a sequence of them, got {checks.show(experiments)}")
    if not 1 <= len(experiments) <= MAX_EXPERIMENTS:
        raise ValueError(f"experiments must hold 1 to {MAX_EXPERIMENTS} experiments, got {len(experiments)}")
    for e in experiments:
        checks.instance("experiments", e, Experiment, "an Experiment (pbrlab.fit.experiment)")
    return tuple(experiments)


def _check_bounds(model: str, names: tuple[str, ...], base: Params, start: np.ndarray,
                  bounds: object) -> dict[str, tuple[float, float]]:
    if bounds is not None and not isinstance(bounds, Mapping):
        raise TypeError(f"bounds must be a mapping name -> (low, high), got {checks.show(bounds)}")
    given = dict(bounds or {})
    for name in given:
        if name not in names:
            raise ValueError(f"bounds name {name!r}, which is not fitted; params are {', '.join(names)}")
    out = {}
    for name, v in zip(names, start, strict=True):
        if name in given:
            lo, hi = checks.reals(f"bounds[{name!r}]", given[name], shape=(2,))
            if transform(model, name) == "log" and lo <= 0.0:
                raise ValueError(f"bounds[{name!r}] must be > 0 ({name} is fitted in ln), got low = {lo:g}")
        else:
            lo, hi = default_bounds(model, name, v, base)
        if not lo < hi:
            raise ValueError(f"bounds[{name!r}] must have low < high, got ({lo:g}, {hi:g})")
        if not lo <= v <= hi:
            raise ValueError(f"bounds[{name!r}] = ({lo:g}, {hi:g}) exclude the start {name} = {v:g} (base)")
        out[name] = (float(lo), float(hi))
    return out


class Likelihood:
    """The negative log-likelihood of experiments (sigma profiled out), and IPOPT on it.

    Variables w: the p parameters (fit coordinates), then ln X0 of each of the m experiments [ln kg m^-3].
    ln X at the samples is the predictor's (:func:`pbrlab.fit.predict.predictor`, single shooting). With
    rho = G (y/X - 1) at the N samples that exist (G the geometric mean of their X), the NLL is
    (N/2) ln(rho^T rho / N) + (N/2)(1 + ln 2 pi) (the module docstring); IPOPT gets its exact gradient and the
    Gauss-Newton Hessian (N / rho^T rho) J^T J of it, J = d rho / d w exact (CasADi, forward mode).

    Parameters
    ----------
    experiments : sequence of Experiment
        The data.
    model : str
        ``"takache"`` or ``"simplified"``.
    names : tuple of str
        The fitted parameters.
    base : PlantParams or SimplifiedParams
        Every other parameter.
    max_iter : int
        Most IPOPT iterations of one solve (a count).
    tol : float
        IPOPT's tolerance (dimensionless).
    sigma_min : float, optional
        The noise floor, a relative standard deviation (dimensionless, default ``config`` ``fit.sigma_min``,
        1e-6): the profiled sigma is held at sigma_min where the residuals are smaller, i.e. Q = rho^T rho at
        floor = N (sigma_min G0)^2 at the least, G0 the geometric mean of the samples y
        (:func:`pbrlab.fit.gauss_newton.profiled_nll`). So the NLL is bounded below where the data fit exactly
        (noise-free data, whose sigma -> 0 drives ln Q to -inf and IPOPT to its iteration limit), and is
        unchanged wherever the noise is above the floor (any real data: 1 % is 1e-2).
    """

    def __init__(self, experiments: Sequence[Experiment], model: str, names: tuple[str, ...], base: Params,
                 max_iter: int, tol: float, sigma_min: float | None = None) -> None:
        self.experiments, self.model, self.names, self.base = tuple(experiments), model, names, base
        p, m = len(names), len(experiments)
        self.p, self.m = p, m
        cache: dict[tuple[float, int], ca.Function] = {}
        for e in experiments:  # one predictor per grid
            if (e.Ts, e.n) not in cache:
                cache[(e.Ts, e.n)] = predictor(model, names, base, e.Ts, e.n)
        self.predictors = [cache[(e.Ts, e.n)] for e in experiments]
        w = ca.MX.sym("w", p + m)
        rs: list[Any] = []
        lnXs: list[Any] = []
        lnX_all: list[Any] = []
        for j, (e, f) in enumerate(zip(experiments, self.predictors, strict=True)):
            lnX = f(w[:p], w[p + j], e.D, e.q0)
            lnX_all.append(lnX)
            good = np.flatnonzero(e.good)
            rs.append(e.y[good] * ca.exp(-lnX[good]) - 1.0)
            lnXs.append(lnX[good])
        r, lnXg = ca.vertcat(*rs), ca.vertcat(*lnXs)
        N = self.N = r.size1()
        G = ca.exp(ca.sum1(lnXg) / N)
        rho = G * r
        s_min = checks.real("sigma_min", config.get("fit.sigma_min", sigma_min), low=0.0, high=0.1)
        y = np.concatenate([e.y[e.good] for e in experiments])
        y = y[y > 0.0]
        G0 = math.exp(float(np.mean(np.log(y)))) if y.size else 1.0  # [kg m^-3]
        self.floor = N * (s_min * G0) ** 2
        Q = ca.sumsqr(rho)
        self.nll = ca.Function("nll", [w], [profiled_nll(Q, N, ca.log, self.floor, ca.fmax),
                                            ca.sqrt(ca.fmax(Q, self.floor) / N) / G], ["w"], ["nll", "sigma"])
        self.lnX = ca.Function("lnX", [w], lnX_all)
        self.rho = ca.Function("rho", [w], [rho, ca.jacobian(rho, w)], ["w"], ["rho", "J"])
        self.opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": tol,
                     "ipopt.acceptable_tol": 100.0 * tol, "ipopt.max_iter": int(max_iter),
                     "show_eval_warnings": False}  # a NaN at a trial point is IPOPT's to handle, not a line on stderr
        self._keep: list[GaussNewton] = []
        self.solver = self._solver(None)
        self._profile_solvers: dict[int, ca.Function] = {}

    def _solver(self, i: int | None) -> ca.Function:
        """IPOPT on the NLL over w, or (a profile's) over w but entry i, which is then the NLP's parameter p."""
        nw = self.p + self.m
        x = ca.MX.sym("x", nw if i is None else nw - 1)
        par = ca.MX.sym("p", 0 if i is None else 1)
        z = x if i is None else ca.vertcat(*(x[k] for k in range(i)), par, *(x[k] for k in range(i, nw - 1)))
        gn = GaussNewton(self.rho, self.N, nw, i, self.floor)
        self._keep.append(gn)  # the callbacks live as long as the solvers
        opts = dict(self.opts, grad_f=gn.grad_f, hess_lag=gn.hess_lag)
        if i is not None:  # warm-started from a neighbouring point of the profile
            opts.update({"ipopt.mu_init": 1e-6, "ipopt.warm_start_init_point": "yes",
                         "ipopt.max_iter": min(int(self.opts["ipopt.max_iter"]), PROFILE_ITER)})  # type: ignore[call-overload]
        return ca.nlpsol("fit" if i is None else f"profile{i}", "ipopt",
                         {"x": x, "p": par, "f": self.nll(z)[0]}, opts)  # type: ignore[dict-item, arg-type]

    def objective(self, w: np.ndarray) -> tuple[float, float]:
        """(NLL, sigma) with sigma profiled out at w = (parameters, ln X0 of each experiment) (dimensionless).

        Parameters
        ----------
        w : ndarray, shape (p + m,)
            Parameters (fit coordinates), then ln X0 [ln kg m^-3].
        """
        f, sigma = self.nll(w)
        return float(f), float(sigma)

    def states(self, w: np.ndarray) -> list[np.ndarray]:
        """ln X at every sample of each experiment by the predictor [ln kg m^-3], shape (n + 1,) each.

        Parameters
        ----------
        w : ndarray, shape (p + m,)
            Parameters (fit coordinates), then ln X0 [ln kg m^-3].
        """
        return [np.array(v).ravel() for v in self.lnX.call([w])]

    def solve(self, w0: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, i: int | None = None) -> tuple[float, np.ndarray]:
        """(NLL, w) of IPOPT from w0 within [lbx, ubx]; (inf, w) where it does not converge.

        Parameters
        ----------
        w0 : ndarray, shape (p + m,)
            Start: parameters (fit coordinates), then ln X0 [ln kg m^-3] of each experiment.
        lbx, ubx : ndarray, shape (p + m,)
            Bounds of w (as w: dimensionless or the field's unit, then ln kg m^-3).
        i : int, optional
            The entry of w held at w0[i] (a profile's; a count), the others optimized.
        """
        w0 = np.clip(w0, lbx, ubx)
        if i is None:
            solver, keep, par = self.solver, slice(None), []
        else:
            if i not in self._profile_solvers:
                self._profile_solvers[i] = self._solver(i)
            solver, keep, par = self._profile_solvers[i], np.arange(w0.size) != i, [w0[i]]
        try:
            sol = solver(x0=w0[keep], lbx=lbx[keep], ubx=ubx[keep], p=par)
        except RuntimeError:
            return math.inf, w0
        w = w0.copy()

        w[keep] = np.array(sol["x"]).ravel()
        f = float(sol["f"])
        status = str(solver.stats().get("return_status"))
        if not math.isfinite(f) or status not in SOLVED and not (status in CERTIFIABLE and self.stationary(w, keep)):
            return math.inf, w
        return f, w

    def stationary(self, w: np.ndarray, free: np.ndarray | slice) -> bool:
        """Whether w is an optimum over the ``free`` entries: their Gauss-Newton decrement is below
        :data:`STATIONARY` (dimensionless). It ignores the bounds, so an entry held on one by its gradient is
        not certified (the decrement counts the step past it): the test only errs towards a failure.

        Parameters
        ----------
        w : ndarray, shape (p + m,)
            Parameters (fit coordinates), then ln X0 [ln kg m^-3].
        free : ndarray of bool or slice
            The entries optimized (a profile holds one).
        """
        r, J = self.rho(w)
        return decrement(np.array(r).ravel(), np.array(J)[:, free], self.N, self.floor) < STATIONARY

    def jacobian(self, w: np.ndarray) -> np.ndarray:
        """d ln X / d(theta, ln X0 of each experiment) at the samples that exist, stacked, shape (N, p + m).

        Parameters
        ----------
        w : ndarray, shape (p + m,)
            Parameters (fit coordinates), then ln X0 [ln kg m^-3].
        """
        rows = []
        for j, (e, f) in enumerate(zip(self.experiments, self.predictors, strict=True)):
            _, J = sensitivities(f, w[: self.p], w[self.p + j], e.D, e.q0)
            full = np.zeros((e.n + 1, self.p + self.m))
            full[:, : self.p], full[:, self.p + j] = J[:, : self.p], J[:, self.p]
            rows.append(full[e.good])
        return np.vstack(rows)


def check_starts(value: Any, name: str = "starts") -> int:
    """The number of starts of a fit or a design: the one rule, an integer in [1, :data:`MAX_STARTS`].

    Parameters
    ----------
    value : int
        The count (dimensionless).
    name : str
        The argument's name in the message (``"starts"``, ``"--starts"``).

    Raises
    ------
    TypeError, ValueError
        Not an integer (a bool is not), or out of [1, MAX_STARTS].
    """
    return checks.integer(name, value, low=1, high=MAX_STARTS)


def fit(experiments: Experiment | Sequence[Experiment], model: str = "takache", params: Sequence[str] = ("K", "Phi"),
        *, base: Params | None = None, bounds: Mapping[str, tuple[float, float]] | None = None,
        starts: int | None = None, seed: int | None = None, profiles: bool = True,
        progress: Callable[[str], None] | None = None) -> FitResult:
    """Maximum-likelihood estimate of ``params`` (and of each experiment's X0 and the noise level) from the data.

    Parameters
    ----------
    experiments : Experiment or sequence of Experiment
        The data (1 to :data:`MAX_EXPERIMENTS`); their Ts may differ.
    model : str
        ``"takache"`` (Table 1) or ``"simplified"`` (Table 2).
    params : sequence of str
        The parameters to estimate (:data:`pbrlab.fit.predict.FITTABLE`), at least one, each once.
    base : PlantParams or SimplifiedParams, optional
        The start of the fitted parameters and the value of the others (default Table 1 / Table 2).
    bounds : mapping of str to (float, float), optional
        (low, high) of a fitted parameter in its field's unit; default :func:`default_bounds`. Bounds that
        exclude the base value are refused.
    starts : int, optional
        Starting points, a count (default ``config`` ``fit.starts``): the base values, then a Latin hypercube.
    seed : int, optional
        Seed of the Latin hypercube, dimensionless (default ``config`` ``fit.seed``).
    profiles : bool
        Compute the profile likelihood of each parameter (and its 95 % interval).
    progress : callable, optional
        Gets one short line per start and per profile point.

    Returns
    -------
    FitResult

    Raises
    ------
    TypeError, ValueError
        On a bad argument (naming it): an unknown or repeated parameter, bounds that exclude the start, data
        too short for the parameters asked (finite samples <= parameters + experiments + 1).
    RuntimeError
        When no start converges.
    """
    exps = _check_experiments(experiments)
    model = check_model(model)
    names = check_names(model, params)
    if not names:
        raise ValueError("params must name at least one parameter")
    base = check_base(model, base)
    values0 = [getattr(base, n) for n in names]
    theta0 = to_fit(model, names, values0)
    bnd = _check_bounds(model, names, base, np.array(values0), bounds)
    starts = check_starts(config.get("fit.starts", starts))
    seed = check_seed(config.get("fit.seed", seed))
    profiles = checks.flag("profiles", profiles)
    if progress is not None and not callable(progress):
        raise TypeError(f"progress must be a callable of one line (str), got {checks.show(progress)}")
    N = sum(int(e.good.sum()) for e in exps)
    if N <= len(names) + len(exps) + 1:
        raise ValueError(f"the data are too short: {N} finite samples for {len(names)} parameters, {len(exps)} "
                         f"initial states and the noise level (need more than {len(names) + len(exps) + 1})")
    like = Likelihood(exps, model, names, base, config.get("fit.max_iter"), config.get("fit.tol"))
    lo = np.concatenate([to_fit(model, names, [bnd[n][0] for n in names]), np.full(len(exps), LNX_LOW)])
    hi = np.concatenate([to_fit(model, names, [bnd[n][1] for n in names]), np.full(len(exps), math.log(X_MAX))])
    lnX0 = np.array([math.log(max(e.y[e.good][0], 1e-6)) for e in exps])
    cube = qmc.LatinHypercube(d=len(names), seed=np.random.default_rng(seed)).random(starts - 1)
    thetas = [theta0] + [lo[: len(names)] + u * (hi[: len(names)] - lo[: len(names)]) for u in cube]
    tried = []
    for k, th in enumerate(thetas):
        obj, w = like.solve(np.concatenate([th, lnX0]), lo, hi)
        tried.append((obj, w))
        if progress is not None:
            progress(f"start {k + 1}/{starts}: NLL {obj:.6g}")
    finite = [t for t in tried if math.isfinite(t[0])]
    if not finite:
        raise RuntimeError(f"no start of the fit converged (IPOPT, {starts} starts): "
                           f"{like.solver.stats().get('return_status')}")
    best, w = min(finite, key=lambda t: t[0])
    return assemble(like, w, best, tried, lo, hi, bnd, profiles, progress)


__all__ = ["FitResult", "Likelihood", "default_bounds", "fit"]
