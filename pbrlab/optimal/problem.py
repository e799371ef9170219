"""The optimal-control problems of productivity on a scenario's light, and their result object.

A problem holds the pump piecewise constant, one D_k per sample interval [t_k, t_k+1), within
D_min <= D_k <= D_max, on the simulator's grid and light stages (:func:`pbrlab.sampling.sampling_grid`,
:func:`pbrlab.sampling.stage_light`), and the plant advances by the simulator's RK4 in ln X
(:mod:`pbrlab.models.flow`). The harvest H = int D X dt = sum_k D_k int_k X dt [kg m^-3] is the RK4
quadrature of X on the same stages (4th order, like the states). It is *not* the trapezoid on the
samples of :mod:`pbrlab.metrics` (``run_metrics(...).harvested``, reported beside it as
``harvested_trapezoid``): the trapezoid overestimates int X dt on the convex decay under a high D
by about Ts^2 (D - mu)^2 / 12, a bonus an optimiser exploits by pulsing the pump between 0 and D_max
where the true optimum holds a singular arc. Three objectives:

``"net"``
    maximise the net production H + X(T) - X(0) [kg m^-3] from the scenario's X(0);
``"harvest"``
    maximise H subject to X(T) >= X(0);
``"periodic"``
    the periodic regime over one period of the light (default 24 h): X(T) = X(0) with X(0) free,
    maximise H; its productivity per day is H 24 h / T.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import checks
from ..control import Bounds, Sample
from ..models import X_MAX, GrowthModel
from ..models.flow import advance, scratch
from ..models.kernels import NPACK
from ..reference import check_bounds, check_plant, check_stages
from ..sampling import MAX_SAMPLES, check_n_sub, check_Ts, sampling_grid, stage_light
from ..scenarios import Scenario

Array = NDArray[np.float64]
OBJECTIVES = ("net", "harvest", "periodic")
"""The objectives a :class:`Problem` may have (see the module docstring)."""
X_LOW = 1e-8
"""Smallest biomass of the optimizers' states [kg m^-3] (far below any washout); X0 must lie in [X_LOW, X_MAX]."""
MAX_ITER = 1_000_000
"""Most iterations a solver may be given (a count)."""
ORBIT_STARTS = 97
"""X(0) on a log grid over [X_LOW, X_MAX] (a count) at which :func:`check_feasible` looks for growth over a period."""


@dataclass(frozen=True)
class Problem:
    """One optimal-control problem on a sampling grid (build it with :func:`make_problem`).

    Attributes
    ----------
    objective : str
        One of :data:`OBJECTIVES`.
    t : ndarray, shape (n+1,)
        Sampling instants [h].
    q_stage : ndarray, shape (n, 2 n_sub + 1)
        Light at the RK4 half-substeps of each interval [µmol m^-2 s^-1].
    h : float
        RK4 substep [h].
    X0 : float
        Initial biomass [kg m^-3] (for ``"periodic"`` only a first guess).
    D_min, D_max : float
        Pump bounds [h^-1].
    P : ndarray
        Packed plant (:func:`pbrlab.models.kernels.pack`), dimensionless vector of parameters.
    scenario : str
        Name and version of the scenario whose light it is.
    """

    objective: str
    t: Array
    q_stage: Array
    h: float
    X0: float
    D_min: float
    D_max: float
    P: Array
    scenario: str = ""

    @property
    def n(self) -> int:
        """Number of sample intervals (a count)."""
        return int(self.t.size - 1)

    @property
    def Ts(self) -> float:
        """Sampling period [h]."""
        return float(self.t[1] - self.t[0])

    @property
    def horizon(self) -> float:
        """Length of the horizon [h]."""
        return float(self.t[-1] - self.t[0])


def check_problem(problem: object) -> Problem:
    """``problem`` itself; TypeError unless it is a :class:`Problem` (from :func:`make_problem`).

    Parameters
    ----------
    problem : Problem
        The problem.
    """
    return checks.instance("problem", problem, Problem, "a Problem of pbrlab.optimal.make_problem")


def check_X0(X0: object, name: str = "X0") -> float:
    """``X0`` [kg m^-3] as a float; TypeError unless a real number, ValueError outside [X_LOW, X_MAX].

    Parameters
    ----------
    X0 : float
        Initial biomass [kg m^-3].
    name : str
        The argument's name in the message.
    """
    return checks.real(name, X0, "kg m^-3", low=X_LOW, high=X_MAX)


def make_problem(scenario: Scenario, objective: str = "net", *, Ts: float | None = None,
                 bounds: Bounds | None = None, plant: GrowthModel | None = None, n_sub: int | None = None,
                 period: float = 24.0) -> Problem:
    """The problem of ``objective`` on the light of ``scenario``; TypeError or ValueError on a bad setting.

    Parameters
    ----------
    scenario : Scenario
        Its light, X0, horizon and steps (its reference is ignored), e.g. ``get_scenario("daylight")``.
    objective : str
        ``"net"``, ``"harvest"`` or ``"periodic"`` (module docstring).
    Ts : float, optional
        Sampling period [h]: one value of D per interval (default ``config`` ``loop.Ts``).
    bounds : Bounds, optional
        Pump bounds [h^-1] (default ``config`` ``loop.D_min`` <= D <= ``loop.D_max``, 0 and 0.5).
    plant : TakacheModel or SimplifiedModel, optional
        The model optimised on (default Table 1).
    n_sub : int, optional
        RK4 substeps per interval (a count, 1 to :data:`pbrlab.sampling.MAX_N_SUB`), default as
        :func:`pbrlab.simulate.simulate`.
    period : float
        Horizon of the ``"periodic"`` problem [h] (the light's period, 24 h for ``daylight``), finite and > 0.

    Returns
    -------
    Problem

    Raises
    ------
    TypeError
        On an argument of the wrong type: a scenario that is not a Scenario, bounds that are not a Bounds
        (a tuple), a plant that is not a built-in model, a string or a bool for a number.
    ValueError
        On a bad objective, Ts, n_sub or period, a light that is not finite or lies outside [0, Q0_MAX]
        µmol m^-2 s^-1 at some RK4 stage, or the scenario's X0 outside [:data:`X_LOW`, X_MAX] kg m^-3.
    """
    checks.choice("objective", objective, OBJECTIVES)
    checks.instance("scenario", scenario, Scenario, "a pbrlab Scenario (e.g. get_scenario('daylight'))")
    plant, P = check_plant(plant)
    bounds = check_bounds(bounds)
    Ts = check_Ts(Ts)
    if n_sub is not None:
        n_sub = check_n_sub(n_sub)
    T = checks.real("period", period, "h", low=0.0, low_open=True, high=MAX_SAMPLES * Ts)
    try:
        X0 = check_X0(scenario.X0)
    except (TypeError, ValueError):
        raise ValueError(f"X0 = {checks.show(scenario.X0)} kg m^-3 of scenario {scenario.name}/v{scenario.version} "
                         f"is not allowed; allowed: {X_LOW:g} to {X_MAX:g} kg m^-3 (the optimizers' states)") from None
    case = dataclasses.replace(scenario, duration=T) if objective == "periodic" else scenario
    grid = sampling_grid(case, Ts, n_sub)
    t = grid.t
    q_stage = check_stages(stage_light(case.light, t[:-1], grid.Ts, grid.n_sub),
                           f"{scenario.name}/v{scenario.version}")
    return Problem(objective=objective, t=t, q_stage=q_stage, h=grid.h, X0=X0, D_min=bounds.D_min,
                   D_max=bounds.D_max, P=P.copy(), scenario=f"{scenario.name}/v{scenario.version}")


def end_under_D_min(problem: Problem, X0: ArrayLike) -> Array:
    """X(T) [kg m^-3] from each X(0) of ``X0`` [kg m^-3] under D = D_min throughout (the simulator's step)."""
    x = np.array(X0, dtype=float).ravel()
    m = x.size
    P = np.tile(problem.P, (m, 1)).reshape(m, NPACK)
    (lc, work), D = scratch(m), np.full(m, problem.D_min)
    for k in range(problem.n):
        advance(x, D, problem.q_stage[k], problem.h, P, lc, work, m)
    return x


def check_guess(problem: Problem, D0: ArrayLike | None) -> np.ndarray:
    """The first guess of a solver: ``D0`` checked and clipped to the bounds, or 20 % into them when None.

    Parameters
    ----------
    problem : Problem
        The problem.
    D0 : array_like, optional
        Dilution rate of each interval [h^-1], shape (n,).

    Returns
    -------
    ndarray
        Shape (n,) [h^-1].
    """
    check_problem(problem)
    if D0 is None:
        return np.full(problem.n, problem.D_min + 0.2 * (problem.D_max - problem.D_min))
    D0 = checks.reals("D0", D0, "h^-1", max_size=MAX_SAMPLES).ravel()
    if D0.size != problem.n:
        raise ValueError(f"D0 must hold {problem.n} finite dilution rates [h^-1], got {D0.size}")
    return np.clip(D0, problem.D_min, problem.D_max)


def check_policy(problem: Problem, D: ArrayLike, name: str = "D") -> np.ndarray:
    """A policy of ``problem``: shape (n,), every D_k [h^-1] finite and within [D_min, D_max].

    Parameters
    ----------
    problem : Problem
        The problem.
    D : array_like
        Dilution rate of each interval [h^-1], shape (n,).
    name : str
        The argument's name in the message.
    """
    D = checks.reals(name, D, "h^-1", low=problem.D_min, high=problem.D_max, max_size=MAX_SAMPLES)
    if D.shape != (problem.n,):
        raise ValueError(f"{name} must hold one dilution rate [h^-1] per interval, shape ({problem.n},), "
                         f"got shape {D.shape}")
    return D


def check_feasible(problem: Problem) -> None:
    """ValueError (one line) where the constraint of ``problem`` cannot hold under any D within its bounds.

    D = D_min grows every culture most (d ln X/dt = mu - D), so X(T) >= X(0) can hold under some
    policy only if it holds under D_min. ``"harvest"``: from the problem's X(0). ``"periodic"``: a
    periodic orbit X(T) = X(0) > 0 needs X(T) >= X(0) under D_min from some X(0); it is looked for on
    :data:`ORBIT_STARTS` values over [:data:`X_LOW`, X_MAX] kg m^-3 (the optimizers' states), which
    finds none in the dark, say, or where D_min exceeds every growth rate. ``"net"`` has no constraint.
    Both solvers call it before solving.

    Parameters
    ----------
    problem : Problem
        The problem.
    """
    if problem.objective == "harvest":
        top = float(end_under_D_min(problem, [problem.X0])[0])
        if not top >= problem.X0:
            raise ValueError(f"infeasible: X(T) >= X(0) = {problem.X0:g} kg m^-3 cannot hold, even D = D_min ends at "
                             f"X(T) = {top:.6g} kg m^-3")
    elif problem.objective == "periodic":
        starts = np.geomspace(X_LOW, X_MAX, ORBIT_STARTS)
        growth = np.log(end_under_D_min(problem, starts) / starts)
        if not np.nanmax(growth, initial=-math.inf) >= 0.0:
            raise ValueError(f"no periodic orbit X(T) = X(0) > 0 on {problem.scenario or 'this light'}: even "
                             f"D = D_min = {problem.D_min:g} h^-1 shrinks every X(0) in [{X_LOW:g}, {X_MAX:g}] "
                             f"kg m^-3 over the {problem.horizon:g} h period (at best X(T)/X(0) = "
                             f"{math.exp(np.nanmax(growth, initial=-math.inf)):.6g})")


@dataclass(frozen=True)
class Optimum:
    """The solution of a :class:`Problem`.

    Attributes
    ----------
    objective : str
        The problem's objective.
    t : ndarray, shape (n+1,)
        Sampling instants [h].
    D : ndarray, shape (n,)
        Optimal dilution rate held over [t_k, t_k+1) [h^-1].
    X : ndarray, shape (n+1,)
        Biomass at the samples [kg m^-3] (the optimiser's states).
    value : float
        The objective [kg m^-3]: net production, harvest, or the harvest of one period.
    harvested : float
        H = int D X dt by the RK4 quadrature [kg m^-3].
    harvested_trapezoid : float
        The same by the trapezoid on the samples, as ``run_metrics`` [kg m^-3].
    status : str
        The solver's return status (e.g. ``"Solve_Succeeded"``).
    method : str
        What solved it.
    iterations : int
        Solver iterations (a count).
    solve_time : float
        Wall-clock time of the solve [s].
    """

    objective: str
    t: Array
    D: Array
    X: Array
    value: float
    harvested: float
    harvested_trapezoid: float
    status: str
    method: str
    iterations: int
    solve_time: float

    @property
    def net(self) -> float:
        """Net production H + X(T) - X(0) [kg m^-3]."""
        return float(self.harvested + self.X[-1] - self.X[0])

    @property
    def per_day(self) -> float:
        """Net production per day of horizon [kg m^-3 d^-1] (the periodic productivity for ``"periodic"``)."""
        return float(self.net * 24.0 / (self.t[-1] - self.t[0]))


def harvest_of(t: Array, D: Array, X: Array) -> float:
    """H = sum_k D_k (X_k + X_k+1) / 2 (t_k+1 - t_k) [kg m^-3], the trapezoid of :mod:`pbrlab.metrics`.

    Parameters
    ----------
    t : ndarray, shape (n+1,)
        Sampling instants [h].
    D : ndarray, shape (n,)
        Dilution rates held [h^-1].
    X : ndarray, shape (n+1,)
        Biomass at the samples [kg m^-3].
    """
    t, D, X = (np.asarray(a, dtype=float) for a in (t, D, X))
    return float(np.sum(D[: t.size - 1] * 0.5 * (X[1:] + X[:-1]) * np.diff(t)))


def make_optimum(problem: Problem, D: Array, X: Array, harvested: float, **info) -> Optimum:
    """The :class:`Optimum` of ``problem`` for the policy D [h^-1], states X [kg m^-3] and harvest [kg m^-3].

    Parameters
    ----------
    problem : Problem
        The problem.
    D : ndarray, shape (n,)
        Dilution rates [h^-1].
    X : ndarray, shape (n+1,)
        Biomass at the samples [kg m^-3].
    harvested : float
        int D X dt by the RK4 quadrature [kg m^-3].
    **info
        ``status``, ``method``, ``iterations`` and ``solve_time`` of :class:`Optimum`.
    """
    D, X = np.asarray(D, dtype=float).copy(), np.asarray(X, dtype=float).copy()
    value = harvested + float(X[-1] - X[0]) if problem.objective == "net" else float(harvested)
    return Optimum(objective=problem.objective, t=problem.t.copy(), D=D, X=X, value=float(value),
                   harvested=float(harvested), harvested_trapezoid=harvest_of(problem.t, D, X), **info)


class Playback:
    """A controller that plays back a sequence of D, one per sample (for replay through ``simulate``).

    Parameters
    ----------
    D : array_like
        Dilution rates [h^-1], D[k] returned at the k-th call of :meth:`step` after :meth:`reset`;
        the last value is held after the end.
    """

    def __init__(self, D: ArrayLike) -> None:
        self.D = checks.reals("D", D, "h^-1", low=0.0, max_size=MAX_SAMPLES).ravel()
        if self.D.size == 0:
            raise ValueError("Playback needs a non-empty sequence of finite D [h^-1], got none")
        self._k = 0

    def reset(self) -> None:
        """Start again from D[0]."""
        self._k = 0

    def step(self, sample: Sample) -> float:
        """The next D [h^-1] of the sequence (the sample is ignored).

        Parameters
        ----------
        sample : Sample
            The measurement (unused).
        """
        d = float(self.D[min(self._k, self.D.size - 1)])
        self._k += 1
        return d
