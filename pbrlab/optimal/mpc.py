"""An economic MPC of net production: the dynamic optimum re-solved over a receding horizon.

At a sample t (every ``every`` samples) :class:`EconomicMPC` maximises, over the next N = horizon / Ts
intervals, the net production int D X dt + X(t + horizon) - X(t) of the problem ``"net"`` of
:mod:`pbrlab.optimal.problem`, on the same RK4-in-ln-X intervals and RK4 quadrature of int X dt
(:func:`pbrlab.optimal.shooting.interval_function`), by direct multiple shooting with IPOPT and exact
derivatives, from its estimate of the state; it applies the first move and keeps the plan's later
moves for the samples between two solves. The estimate (X, growth bias b) comes from
:class:`pbrlab.optimal.estimator.BiasEKF` on noisy y; the model predicts with mu_model + b.

The NLP is built once (in the constructor) with parameters: ln X(t), b, the light at the RK4 stages
of the horizon (from the forecast q0(t)), and per-interval weights that let a known end of the run
shorten the horizon (``end``: intervals past it are fixed at D_min and weigh nothing, and X is
valued at the end). Each solve is warm-started from the previous plan shifted by the samples
elapsed (primal and dual values, IPOPT's warm-start point); the first from the forward simulation
of a constant D.

Nothing is raised into the loop. A warm solve that fails other than by a time-out is retried once
cold (from the forward simulation; this removes IPOPT's ``Maximum_Iterations_Exceeded`` of warm
starts far from the new optimum), so one step may take up to twice the time limit (IPOPT's
``max_cpu_time`` and ``max_wall_time``, by default half a sampling period: a step stays within Ts). A
solve that still fails, stops at ``max_iter``, times out or raises; a forecast that raises or is not
finite (status ``"bad forecast"``: IPOPT is not called; an estimate that is not finite likewise,
``"bad estimate"``); an estimator update that raises (status ``"estimator exception: ..."``: the
estimate is kept, its clock moves to the sample) -- each makes the
controller hold a safe D: the last good plan's move for this sample, else ``safe_D`` (default D_min).
A sample's t, y or u_prev that is not a number counts as nan.

Counters: ``solves`` (steps that called IPOPT), ``retries`` (warm failures retried cold), ``failures``
(steps whose solve, forecast or estimator failed), ``timeouts``, ``statuses`` (IPOPT's status of every
call, and the statuses above) and ``solve_times`` (per solving step, a retry included [s]). Per
sample, ``X_est``, ``bias_est``, ``solve_time``, ``solve_failed`` and ``D_raw`` (the move before the
clip to the bounds [h^-1]: IPOPT's own value, which may pass a bound by its bound relaxation) are
recorded by :func:`pbrlab.simulate` as the trajectory's extras (:attr:`EconomicMPC.diagnostics`).

The controller pickles without its solvers (they are rebuilt on load, about 0.05 s), so a checkpoint
is a few kB; :func:`copy.deepcopy` shares them.
"""

from __future__ import annotations

import copy
import inspect
import math
import time
from collections import Counter
from collections.abc import Callable

import casadi as ca
import numpy as np

from .. import checks
from ..control import Bounds, Sample
from ..models import X_MAX, GrowthModel
from ..models.flow import flow
from ..reference import check_bounds, check_plant
from ..sampling import check_Ts, default_n_sub, stage_light
from .estimator import SETTINGS, BiasEKF, as_float, check_noise_fraction
from .problem import MAX_ITER, X_LOW
from .shooting import MAX_NLP_SUBSTEPS, SOLVED, XI_MIN, interval_function

TIMEOUTS = ("Maximum_CpuTime_Exceeded", "Maximum_WallTime_Exceeded")
"""IPOPT statuses counted as time-outs."""
MAX_INTERVALS = 10_000
"""Most intervals N = horizon / Ts of the NLP (a count)."""
MAX_STAGES = 100_000
"""Most RK4 substeps of the NLP's horizon, N n_sub (a count): its stage lights are parameters of every solve."""
BAD_FORECAST = "bad forecast"
"""Status of a step whose light forecast over the horizon is not finite (IPOPT not called)."""
_SOLVERS = ("_cold", "_warm")



def _probe(light: Callable) -> None:
    """ValueError (one line) unless light(t) of a vector t of 3 times [h] gives 3 numbers."""
    try:
        q = np.asarray(light(np.zeros(3)), dtype=float)
    except Exception as exc:  # noqa: BLE001 - any failure of the user's function is one line
        raise ValueError(f"light(t) must return q0 [µmol m^-2 s^-1] for an array t [h]: light(np.zeros(3)) "
                         f"raised {type(exc).__name__}: {exc}".replace("\n", " ")) from None
    if q.shape != (3,):
        raise ValueError(f"light(t) must return q0 [µmol m^-2 s^-1] of the shape of t (vectorized): "
                         f"light(np.zeros(3)) has shape {q.shape}")


class EconomicMPC:
    """Economic MPC of net production with an EKF of ln X and growth bias (module docstring).

    Parameters
    ----------
    light : callable or Scenario
        The light forecast q0(t) [µmol m^-2 s^-1] of t [h], vectorized, or a scenario (its ``light``).
    model : TakacheModel or SimplifiedModel, optional
        The model it predicts with (default Table 1, the plant).
    Ts : float, optional
        Sampling period [h] (default ``config`` ``loop.Ts``).
    horizon : float
        Prediction horizon [h], a whole number of Ts (12 to 24 h for the day/night light).
    every : int
        Re-solve every this many samples (a count); between solves it plays the plan. A plan covers N
        samples, so ``every`` > N re-solves when the plan runs out, every N samples.
    bounds : Bounds, optional
        Pump bounds [h^-1] (default 0 <= D <= 0.5).
    n_sub : int, optional
        RK4 substeps per interval of the prediction (a count, at most
        :data:`~pbrlab.optimal.shooting.MAX_NLP_SUBSTEPS`, and N n_sub at most :data:`MAX_STAGES`);
        default as the simulator's (:func:`pbrlab.sampling.sampling_grid`).
    end : float, optional
        Known end of the run [h]: the horizon shrinks to it (default: always receding).
    noise : float, optional
        Measurement noise the estimator assumes (a fraction of X, >= 0; default ``config`` ``loop.noise``).
    safe_D : float, optional
        D held [h^-1] on a failed solve when no plan is left (default D_min).
    max_iter : int
        Most IPOPT iterations per solve (a count).
    tol : float
        IPOPT's tolerance (dimensionless).
    time_limit : float, optional
        IPOPT's ``max_cpu_time`` and ``max_wall_time`` [s] per call (default 0.5 Ts in seconds: a step
        with its cold retry stays within one sampling period).
    estimator : dict, optional
        Keyword arguments of :class:`~pbrlab.optimal.estimator.BiasEKF` (:data:`~pbrlab.optimal.estimator.SETTINGS`;
        its ``noise`` and ``h_max`` come from here and may not be given).
    led : LightBounds, optional
        The LED as a second input: the MPC is then a :class:`~pbrlab.optimal.light_mpc.LightMPC`, ``light`` the
        *ambient* light, and its steps return :class:`~pbrlab.control.Move` (D, q_led). None: D alone.
    prices : Prices, optional
        With ``led``: the prices of its net value (default ``Prices()``).

    Raises
    ------
    TypeError
        One line naming an argument of the wrong type (a light that is not a function, a string or a bool
        for a number, bounds that are not a Bounds, ...).
    ValueError
        One line naming a bad argument (a light that is not a vectorized function of t, a horizon that is
        not a whole number of Ts or has more than :data:`MAX_INTERVALS` intervals, n_sub too large, ...).
    """

    diagnostics: tuple[str, ...] = ("X_est", "bias_est", "solve_time", "solve_failed", "D_raw")
    """Attributes :func:`pbrlab.simulate` records at every sample."""
    estimator_settings: tuple[str, ...] = SETTINGS
    """The keyword settings ``estimator`` may give (those of its estimator, less noise and h_max)."""
    ipopt_options: dict = {}
    """IPOPT options added to the solvers' (none here; a subclass may set some)."""
    _two_input: type | None = None  # the subclass declared two_input=True (__init_subclass__)

    def __new__(cls, *args: object, led: object = None, **kwargs: object) -> EconomicMPC:
        """The two-input MPC (:class:`~pbrlab.optimal.light_mpc.LightMPC`) where ``led`` is given, else this class."""
        two = EconomicMPC._two_input
        if led is not None and cls is EconomicMPC and two is not None:
            cls = two
        return super().__new__(cls)

    def __init_subclass__(cls, two_input: bool = False, **kwargs: object) -> None:
        """A subclass declared ``two_input=True`` (LightMPC: its module is imported with pbrlab.optimal) is what
        ``EconomicMPC(..., led=...)`` makes; a lazy import here instead would be an import cycle (.importlinter)."""
        super().__init_subclass__(**kwargs)
        if two_input:
            EconomicMPC._two_input = cls
        cls.__signature__ = init_signature(cls)  # type: ignore[attr-defined]  # its own __init__'s, not __new__'s

    def __init__(self, light: Callable | object, model: GrowthModel | None = None, *, Ts: float | None = None,
                 horizon: float = 24.0, every: int = 1, bounds: Bounds | None = None, n_sub: int | None = None,
                 end: float | None = None, noise: float | None = None, safe_D: float | None = None,
                 max_iter: int = 200, tol: float = 1e-8, time_limit: float | None = None,
                 estimator: dict | None = None, led: object = None, prices: object = None) -> None:
        if led is not None or prices is not None:
            raise ValueError(f"led and prices make the two-input MPC (EconomicMPC(..., led=LightBounds(...)), "
                             f"pbrlab.optimal.light_mpc.LightMPC); {type(self).__name__} takes neither")
        forecast = getattr(light, "light", light)
        if not callable(forecast):
            raise TypeError(f"light must be a function q0(t) [µmol m^-2 s^-1] or a scenario, got {checks.show(light)}")
        self.model, self.P_model = check_plant(model, "model")
        self.Ts = check_Ts(Ts)
        self.horizon = checks.positive("horizon", horizon, "h")
        N = round(self.horizon / self.Ts)
        if N < 1 or abs(N * self.Ts - self.horizon) > 1e-9 * self.horizon:
            raise ValueError(f"horizon must be a whole number of Ts = {self.Ts:g} h, got {horizon!r}")
        if N > MAX_INTERVALS:
            raise ValueError(f"horizon / Ts must be at most {MAX_INTERVALS} intervals, got {horizon!r} h / "
                             f"{self.Ts:g} h = {N}")
        self.N = N
        self.every = checks.integer("every", every, low=1)
        self.bounds = check_bounds(bounds)
        if n_sub is None:
            n_sub = min(default_n_sub(forecast, self.Ts), MAX_NLP_SUBSTEPS)
        self.n_sub = checks.integer("n_sub", n_sub, low=1, high=MAX_NLP_SUBSTEPS)
        if N * self.n_sub > MAX_STAGES:
            raise ValueError(f"n_sub must keep the horizon within {MAX_STAGES} RK4 substeps, got n_sub = "
                             f"{self.n_sub} on N = {N} intervals = {N * self.n_sub}")
        self.end = None if end is None else checks.positive("end", end, "h")
        self.safe_D = self.bounds.D_min if safe_D is None else checks.real("safe_D", safe_D, "h^-1")
        if not self.bounds.D_min <= self.safe_D <= self.bounds.D_max:
            raise ValueError(f"safe_D must lie within [{self.bounds.D_min:g}, {self.bounds.D_max:g}] h^-1, "
                             f"got {safe_D!r}")
        self.max_iter = checks.integer("max_iter", max_iter, low=1, high=MAX_ITER)
        self.tol = checks.positive("tol", tol)
        self.time_limit = (1800.0 * self.Ts if time_limit is None
                           else checks.positive("time_limit", time_limit, "s"))
        self.noise = check_noise_fraction(noise)
        if estimator is not None:
            checks.instance("estimator", estimator, dict,
                            f"a dict of settings of the estimator ({', '.join(self.estimator_settings)})")
        _probe(forecast)
        self.light = forecast
        est = dict(estimator or {})
        for key in est:
            if key in ("noise", "h_max"):
                raise ValueError(f"estimator must not set {key} (the MPC sets it: noise={noise!r}, h_max = Ts / n_sub)")
            if key not in self.estimator_settings:
                raise ValueError(f"estimator has no setting {key!r}; allowed: {', '.join(self.estimator_settings)}")
        self.estimator = self._estimator(est)
        self._build()
        self.reset()

    def _estimator(self, settings: dict) -> BiasEKF:
        """The state estimator, from the checked keyword settings (a subclass may give its own)."""
        return BiasEKF(self.model, self.light, h_max=self.Ts / self.n_sub, noise=self.noise, **settings)

    # -- the NLP, built once ------------------------------------------------------------------------------
    def _intervals(self, xi: ca.MX, D: ca.MX, Q: ca.MX) -> tuple[ca.MX, ca.MX, ca.MX]:
        """(ln X at the ends, int X dt, extra NLP parameters) of the N intervals from the rows xi, D (1 x N), Q.

        The model's packed parameters are numbers here; a subclass may make some of them NLP parameters
        (the third output, a column appended to the NLP's parameters; empty here).
        """
        ends, area = interval_function(self.P_model, self.n_sub, self.Ts / self.n_sub).map(self.N)(xi, D, Q)
        return ends, area, ca.MX.sym("theta", 0)

    def _extra_values(self) -> np.ndarray:
        """The values of the extra NLP parameters of :meth:`_intervals` at this solve (none here)."""
        return np.zeros(0)

    def _build(self) -> None:
        N, ns = self.N, self.n_sub
        self._nq = 2 * ns + 1
        xi0, b = ca.MX.sym("xi0"), ca.MX.sym("b")
        Q = ca.MX.sym("q", self._nq, N)
        w, e = ca.MX.sym("w", N), ca.MX.sym("e", N)
        xi, D = ca.MX.sym("xi", N), ca.MX.sym("D", N)
        ends, area, theta = self._intervals(ca.vertcat(xi0, xi[: N - 1]).T, (D - b).T, Q)
        J = ca.dot(w * D, area.T) + ca.dot(e, ca.exp(xi))
        nlp = {"x": ca.vertcat(xi, D), "f": -J, "g": xi - ends.T, "p": ca.vertcat(xi0, b, ca.vec(Q), w, e, theta)}
        self._lbg: float | np.ndarray = 0.0
        self._ubg: float | np.ndarray = 0.0
        self._solvers(nlp)

    def _solvers(self, nlp: dict) -> None:
        """The cold and the warm-started IPOPT solvers of the NLP ``nlp``."""
        base = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": self.tol,
                "ipopt.acceptable_tol": 100.0 * self.tol, "ipopt.max_iter": self.max_iter,
                "ipopt.max_cpu_time": self.time_limit, "ipopt.max_wall_time": self.time_limit,
                "ipopt.hessian_approximation": "exact", "error_on_fail": False} | self.ipopt_options
        warm = base | {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
                       "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_mult_bound_push": 1e-9}
        self._cold = ca.nlpsol("mpc_cold", "ipopt", nlp, base)
        self._warm = ca.nlpsol("mpc_warm", "ipopt", nlp, warm)

    def __deepcopy__(self, memo: dict) -> EconomicMPC:
        """A copy with its own state that shares the (stateless) solvers."""
        new = object.__new__(type(self))
        memo[id(self)] = new
        for key, value in vars(self).items():
            shared = key in (*_SOLVERS, "model", "light")
            setattr(new, key, value if shared else copy.deepcopy(value, memo))
        return new

    def __getstate__(self) -> dict:
        """The state without the IPOPT solvers (a few kB instead of MB)."""
        return {k: v for k, v in vars(self).items() if k not in _SOLVERS}

    def __setstate__(self, state: dict) -> None:
        """Restore the state and rebuild the solvers (the same NLP: the same moves)."""
        self.__dict__.update(state)
        self._build()

    # -- state ------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the estimate, the plan and the counters (as at t = 0)."""
        self.estimator.reset()
        self._plan: tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._last_D: float = self.safe_D
        self._since = 0
        self.solves = 0
        self.retries = 0
        self.failures = 0
        self.timeouts = 0
        self.statuses: Counter = Counter()
        self.solve_times: list[float] = []
        self.X_est = math.nan
        self.bias_est = math.nan
        self.solve_time = math.nan
        self.solve_failed = 0.0
        self.D_raw = math.nan

    @property
    def last_status(self) -> str | None:
        """IPOPT's status of the latest solve (None before the first)."""
        return getattr(self, "_last_status", None)

    def _planned(self, t: float, first: int = 0) -> float | None:
        """The last good plan's move (the input's block from ``first``) for [t, t + Ts); None if not covered."""
        if self._plan is None:
            return None
        j = round((t - self._plan[0]) / self.Ts)
        if 0 <= j < self.N and abs(t - self._plan[0] - j * self.Ts) <= 1e-6 * self.Ts:
            return float(self._plan[1][first + j])
        return None

    def _weights(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Harvest and terminal weights and the D bounds of each interval of the horizon from t [h]."""
        N = self.N
        m = N if self.end is None else min(N, round((self.end - t) / self.Ts))
        m = N if m < 1 else m
        w = np.zeros(N)
        w[:m] = 1.0
        e = np.zeros(N)
        e[m - 1] = 1.0
        lo = np.full(N, self.bounds.D_min)
        hi = np.where(w > 0, self.bounds.D_max, self.bounds.D_min)
        return w, e, lo, hi

    def _guess(self, t: float, xi0: float, b: float, q: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               warm: bool = True):
        """Primal start and duals (or None): the previous plan shifted (if ``warm``), else a forward simulation."""
        if warm and self._plan is not None:
            t0, D, xi, lx, lg = self._plan
            s = round((t - t0) / self.Ts)
            if 0 < s < self.N and abs(t - t0 - s * self.Ts) <= 1e-6 * self.Ts:
                def shift(a: np.ndarray) -> np.ndarray:
                    return np.concatenate([a[s:], np.repeat(a[-1:], s)])
                D0 = np.clip(shift(D), lo, hi)
                lxD = shift(lx[self.N:])
                return np.concatenate([shift(xi), D0]), (np.concatenate([shift(lx[: self.N]), lxD]), shift(lg))
        D0 = np.clip(np.full(self.N, self.bounds.D_min + 0.2 * (self.bounds.D_max - self.bounds.D_min)), lo, hi)
        xs, x = np.empty(self.N), math.exp(xi0)
        for k in range(self.N):
            x = min(max(flow(x, float(D0[k]) - b, q[k], self.Ts / self.n_sub, self.P_model), X_LOW), X_MAX)
            xs[k] = math.log(x)
        return np.concatenate([xs, D0]), None

    def _ipopt(self, solver, x0: np.ndarray, duals, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray):
        """One IPOPT call: (status, solution or None); an exception is a status."""
        try:
            kw = {} if duals is None else {"lam_x0": duals[0], "lam_g0": duals[1]}
            sol = solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=self._lbg, ubg=self._ubg, **kw)
            status = str(solver.stats().get("return_status", "unknown"))
        except Exception as exc:  # noqa: BLE001 - the loop never sees a solver's exception
            status, sol = f"exception: {type(exc).__name__}", None
        self.statuses[status] += 1
        return status, sol

    def _fail(self, status: str) -> None:
        self.statuses[status] += 1
        self._last_status = status
        self._count_failure(status)

    def _count_failure(self, status: str) -> None:
        self.failures += 1
        self.timeouts += status in TIMEOUTS
        self.solve_failed = 1.0

    def _solve(self, t: float, xi0: float, b: float) -> float | None:
        """Solve the horizon from t [h]; the first move before the clip [h^-1], or None on a failure (counted)."""
        try:
            q = stage_light(self.light, t + self.Ts * np.arange(self.N), self.Ts, self.n_sub)
            if q.shape != (self.N, self._nq):
                raise ValueError(f"the forecast has shape {q.shape}, not {(self.N, self._nq)}")
        except Exception as exc:  # noqa: BLE001 - a forecast that raises is a failed step, not the loop's
            self._fail(f"forecast exception: {type(exc).__name__}")
            return None
        if not np.all(np.isfinite(q)):
            self._fail(BAD_FORECAST)
            return None
        if not (math.isfinite(xi0) and math.isfinite(b)):
            self._fail("bad estimate")
            return None
        w, e, lo, hi = self._weights(t)
        p = np.concatenate([[xi0, b], q.ravel(), w, e, self._extra_values()])
        lbx = np.concatenate([np.full(self.N, XI_MIN), lo])
        ubx = np.concatenate([np.full(self.N, math.log(X_MAX)), hi])
        start = time.perf_counter()
        x0, duals = self._guess(t, xi0, b, q, lo, hi)
        status, sol = self._ipopt(self._cold if duals is None else self._warm, x0, duals, p, lbx, ubx)
        if duals is not None and status not in SOLVED and status not in TIMEOUTS:
            self.retries += 1
            x0, _ = self._guess(t, xi0, b, q, lo, hi, warm=False)
            status, sol = self._ipopt(self._cold, x0, None, p, lbx, ubx)
        self.solve_time = time.perf_counter() - start
        self.solve_times.append(self.solve_time)
        self.solves += 1
        self._last_status = status
        if status in SOLVED:
            wv = np.array(sol["x"]).ravel()
            if np.all(np.isfinite(wv)):
                self._plan = (t, wv[self.N:], wv[: self.N], np.array(sol["lam_x"]).ravel(),
                              np.array(sol["lam_g"]).ravel())
                return float(wv[self.N])
        self._count_failure(status)
        return None

    def step(self, sample: Sample) -> float:
        """Estimate, re-solve if due, and return the D [h^-1] for [t, t + Ts) (never raises).

        Parameters
        ----------
        sample : Sample
            The measurement: t [h], y [kg m^-3]; ``u_prev`` [h^-1] if the pump reports it. A value
            that is not a number counts as nan.
        """
        self.solve_time, self.solve_failed = math.nan, 0.0
        applied = self.bounds.clip(as_float(sample.u_prev), self._last_D)  # the pump's D, else the last one asked
        t = as_float(sample.t)
        if not math.isfinite(t):
            D = self._last_D
        else:
            planned = self._planned(t)
            D = None
            est = self.estimator
            saved = est.snapshot()
            try:
                self.X_est, self.bias_est = est.update(t, as_float(sample.y), applied)
                ok = True
            except Exception as exc:  # noqa: BLE001 - the estimate is kept, the failure counted
                est.restore(saved, t)  # the failed interval is not predicted again
                self._fail(f"estimator exception: {type(exc).__name__}")
                ok = False
            due = self._plan is None or self._since % self.every == 0 or planned is None
            if ok and due and est.started:
                try:
                    D = self._solve(t, math.log(self.X_est), self.bias_est)
                except Exception as exc:  # noqa: BLE001 - a last guard: whatever failed, the loop goes on
                    self._fail(f"exception: {type(exc).__name__}")
                    D = None
            if due and (est.started or not ok):
                self._since = 0  # a failed step, like a failed solve, plays the plan until the next solve
            if D is None:
                D = planned if planned is not None else self.safe_D
            self._since += 1
        self.D_raw = float(D)
        self._last_D = self.bounds.clip(D, self.safe_D)
        return self._last_D


def init_signature(cls: type) -> inspect.Signature:
    """The signature of ``cls(...)``: that of its ``__init__`` less self (``__new__`` only dispatches)."""
    sig = inspect.signature(cls.__init__)  # type: ignore[misc]
    return sig.replace(parameters=list(sig.parameters.values())[1:])


EconomicMPC.__signature__ = init_signature(EconomicMPC)  # type: ignore[attr-defined]

__all__ = ["BAD_FORECAST", "MAX_INTERVALS", "TIMEOUTS", "EconomicMPC"]
