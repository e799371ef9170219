"""The dynamic optimum beside the policies it bounds: the figures of the report's section on it.

For a scenario (``daylight`` by default: 50 h, Ts = 0.1 h) :func:`compare` solves the three problems
of :mod:`pbrlab.optimal.problem` by multiple shooting (IPOPT), cross-checks each with the adjoint and
L-BFGS-B from several first guesses, replays the optimal D through :func:`pbrlab.simulate` (noise
0), and evaluates on the same quadrature the net production of

* the bound int P*(q0(t)) dt, P* the productivity of the optimal setpoint at each instant within
  the pump bounds (:func:`setpoint_bound`). A culture's net production is int r_X(X, q0) dt <=
  int max_X r_X(X, q0) dt over all X > 0; P*(q0) equals max_X r_X(X, q0) wherever the unconstrained
  optimum's D = mu(X) lies in [D_min, D_max] (at the default 0 and 0.5 h^-1 always for the models
  of Tables 1 and 2: their mu stays below 0.12 h^-1) and is below it where a bound caps it. So it
  bounds every policy's net production where the bounds do not cap P*; where they do, a policy
  may exceed it (it can pass through the X of max r_X that no allowed steady state holds);
* the greedy follower of X*(q0(t)) (:func:`pbrlab.reference.attainable_reference`, the reference
  of ``daylight-followed``);
* holding X = 0.175 kg m^-3 (the paper's setpoint) as closely as the bounds allow, and the best
  such constant X.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from .. import checks
from ..control import Bounds
from ..models import X_MAX, GrowthModel, TakacheModel
from ..models.flow import flow
from ..reference import attainable_reference, check_bounds, check_plant
from ..sampling import check_Ts
from ..scenarios import SCENARIOS, Scenario, get_scenario
from ..setpoint import check_D_bounds, optimal_setpoint
from ..simulate import simulate
from . import adjoint, shooting
from .problem import X_LOW, Optimum, Playback, Problem, check_policy, check_problem, check_X0, make_problem

MAX_NODES = 64
"""Most Gauss-Legendre nodes per interval of :func:`setpoint_bound` (a count)."""
MAX_GUESSES = 100
"""Most first guesses of :func:`compare` (a count)."""

AT_BOUND = 1e-6
"""|D - bound| [h^-1] below which an interval of an optimum counts as on a bound."""


def evaluate(problem: Problem, D: np.ndarray, X0: float | None = None) -> tuple[np.ndarray, float]:
    """X at the samples [kg m^-3] and the harvest [kg m^-3] (RK4 quadrature) of the policy D [h^-1].

    Parameters
    ----------
    problem : Problem
        Grid, light and plant.
    D : ndarray, shape (n,)
        Dilution rates [h^-1], each finite and within the problem's [D_min, D_max].
    X0 : float, optional
        Initial biomass [kg m^-3] (default the problem's), in [X_LOW, X_MAX].

    Raises
    ------
    TypeError
        On a problem that is not a Problem, or D or X0 that are not numbers.
    ValueError
        On D of the wrong length or outside the bounds (nan included), or X0 outside [X_LOW, X_MAX].
    """
    check_problem(problem)
    D = check_policy(problem, D)
    xi0 = math.log(problem.X0 if X0 is None else check_X0(X0))
    out = adjoint.sweep(D, xi0, problem.q_stage, problem.h, problem.P, False)
    return out[6], float(out[7])


def hold(problem: Problem, X_target: float) -> np.ndarray:
    """The D [h^-1] that brings X(t_k+1) as close to X_target [kg m^-3] as the bounds allow, interval by interval.

    Parameters
    ----------
    problem : Problem
        Grid, light and plant.
    X_target : float
        Concentration to hold [kg m^-3], in [X_LOW, X_MAX].
    """
    check_problem(problem)
    X_target = checks.real("X_target", X_target, "kg m^-3", low=X_LOW, high=X_MAX)
    D = np.empty(problem.n)
    x = problem.X0
    for k in range(problem.n):
        q = problem.q_stage[k]

        def miss(d, q=q, x=x):
            return flow(x, d, q, problem.h, problem.P) - X_target

        if miss(problem.D_min) <= 0.0:
            D[k] = problem.D_min
        elif miss(problem.D_max) >= 0.0:
            D[k] = problem.D_max
        else:
            D[k] = brentq(miss, problem.D_min, problem.D_max, xtol=1e-14, rtol=1e-13)
        x = flow(x, D[k], q, problem.h, problem.P)
    return D


def setpoint_bound(scenario, plant: GrowthModel, bounds: Bounds, t: np.ndarray, nodes: int = 8) -> float:
    """int P*(q0(t)) dt over [t_0, t_n] [kg m^-3], Gauss-Legendre with ``nodes`` nodes (a count) per interval.

    P* is the setpoint map's within ``bounds`` (D_min <= D* <= D_max); it equals max_X r_X, and the
    integral bounds any culture's net production, only where the bounds do not cap it (module docstring).

    Parameters
    ----------
    scenario : Scenario
        Its light.
    plant : TakacheModel or SimplifiedModel
        The model of P*.
    bounds : Bounds
        Pump bounds [h^-1] of the setpoint map.
    t : ndarray
        Sampling instants [h], increasing: the light's kinks and steps fall on them.
    nodes : int
        Gauss-Legendre nodes per interval (a count, 1 to :data:`MAX_NODES`).
    """
    checks.instance("scenario", scenario, Scenario, "a pbrlab Scenario")
    _, _ = check_plant(plant)
    bounds = check_bounds(bounds)
    t = checks.reals("t", t, "h")
    if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
        raise ValueError(f"t must be increasing sampling instants [h], at least two, got shape {t.shape}")
    x, w = np.polynomial.legendre.leggauss(checks.integer("nodes", nodes, low=1, high=MAX_NODES))
    a, b = t[:-1, None], t[1:, None]
    tq = 0.5 * (a + b) + 0.5 * (b - a) * x
    P = optimal_setpoint(plant, np.asarray(scenario.light(tq), dtype=float), D_min=bounds.D_min,
                         D_max=bounds.D_max).P
    return float(np.sum(0.5 * (b - a) * P * w))


def structure(opt: Optimum, X_star: np.ndarray, D_min: float, D_max: float) -> dict[str, object]:
    """Where an optimum sits at D_min, at D_max or inside (the singular arc), and how close the arc keeps to X*.

    Parameters
    ----------
    opt : Optimum
        The optimum.
    X_star : ndarray, shape (n+1,)
        X*(q0(t_k)) [kg m^-3].
    D_min, D_max : float
        Pump bounds [h^-1].

    Returns
    -------
    dict
        ``hours`` at each of "D_min", "D_max", "arc" [h]; ``arcs``: the stretches (start [h], end [h],
        kind); ``arc_gap``: median and max of |X - X*| / X* on the arc's samples (dimensionless).
    """
    checks.instance("opt", opt, Optimum, "an Optimum of pbrlab.optimal.solve")
    X_star = checks.reals("X_star", X_star, "kg m^-3", low=0.0, low_open=True, shape=opt.X.shape)
    D_min, D_max = check_D_bounds(D_min, D_max)
    kind = np.where(opt.D <= D_min + AT_BOUND, "D_min", np.where(opt.D >= D_max - AT_BOUND, "D_max", "arc"))
    Ts = np.diff(opt.t)
    hours = {k: float(np.sum(Ts[kind == k])) for k in ("D_min", "D_max", "arc")}
    arcs, start = [], 0
    for k in range(1, kind.size + 1):
        if k == kind.size or kind[k] != kind[start]:
            arcs.append((float(opt.t[start]), float(opt.t[k]), str(kind[start])))
            start = k
    on = np.nonzero(kind == "arc")[0]
    gap = np.abs(opt.X[on] - X_star[on]) / X_star[on] if on.size else np.array([np.nan])
    return {"hours": hours, "arcs": arcs, "arc_gap": (float(np.median(gap)), float(np.max(gap)))}


@dataclass(frozen=True)
class Comparison:
    """The dynamic optimum of a scenario beside the bound and the simpler policies.

    Attributes
    ----------
    scenario : str
        Name and version.
    optima : dict of str to Optimum
        IPOPT's optimum of "net", "harvest" and "periodic".
    checks : dict of str to list of Optimum
        The adjoint + L-BFGS-B optima of each problem, one per first guess.
    agreement : dict of str to float
        max over the guesses of |value_adjoint - value_ipopt| / value_ipopt, per problem (dimensionless).
    replay_error : dict of str to float
        max |X_simulate - X_optimum| / X_optimum over the samples, per problem (dimensionless).
    net : dict of str to float
        Net production over the horizon [kg m^-3] of "bound", "optimum", "greedy", "hold 0.175" and
        "best constant". "bound" is int P*(q0(t)) dt with P* the optimal steady state within the pump
        bounds (:func:`setpoint_bound`): an upper bound on every policy's net production where those
        bounds do not cap P* (at the default 0 <= D <= 0.5 h^-1 they never do for the models of Tables 1 and
        2), not where they do.
    best_constant_X : float
        The constant X [kg m^-3] whose holding produces most.
    structure : dict
        :func:`structure` of the net optimum.
    times : dict of str to float
        Wall-clock seconds of each solve [s].
    """

    scenario: str
    optima: dict[str, Optimum]
    checks: dict[str, list[Optimum]]
    agreement: dict[str, float]
    replay_error: dict[str, float]
    net: dict[str, float]
    best_constant_X: float
    structure: dict[str, object]
    times: dict[str, float] = field(default_factory=dict)

    @property
    def share_of_bound(self) -> dict[str, float]:
        """Net production of each policy as a fraction of the bound (dimensionless)."""
        return {k: v / self.net["bound"] for k, v in self.net.items()}


def compare(name: str = "daylight", *, Ts: float | None = None, bounds: Bounds | None = None,
            plant: GrowthModel | None = None, guesses: tuple[float, ...] = (0.1, 0.0, 0.25),
            greedy_guess: bool = True) -> Comparison:
    """Solve, cross-check, replay and compare (module docstring) on the scenario ``name``.

    Parameters
    ----------
    name : str
        A scenario of :func:`pbrlab.get_scenario`.
    Ts : float, optional
        Sampling period [h] (default ``config`` ``loop.Ts``).
    bounds : Bounds, optional
        Pump bounds [h^-1] (default ``config`` ``loop.D_min`` <= D <= ``loop.D_max``, 0 and 0.5).
    plant : TakacheModel or SimplifiedModel, optional
        Default Table 1.
    guesses : tuple of float
        Constant first guesses of D for the adjoint method [h^-1], each finite and >= 0 (at most
        :data:`MAX_GUESSES`).
    greedy_guess : bool
        Also start the adjoint method from the greedy follower's D.

    Returns
    -------
    Comparison
    """
    checks.choice("name", name, SCENARIOS)
    Ts = check_Ts(Ts)
    plant, _ = check_plant(plant)
    bounds = check_bounds(bounds)
    guesses = tuple(float(g) for g in checks.reals("guesses", guesses, "h^-1", low=0.0, max_size=MAX_GUESSES).ravel())
    greedy_guess = checks.flag("greedy_guess", greedy_guess)
    sc = get_scenario(name, Ts=Ts, bounds=bounds, plant=cast(TakacheModel, plant))
    ref = attainable_reference(sc, plant=plant, Ts=Ts, bounds=bounds)
    optima: dict[str, Any] = {}
    cross: dict[str, Any] = {}
    agreement: dict[str, Any] = {}
    replay: dict[str, Any] = {}
    times: dict[str, Any] = {}
    for obj in ("net", "harvest", "periodic"):
        pr = make_problem(sc, obj, Ts=Ts, bounds=bounds, plant=plant)
        opt = shooting.solve(pr)
        optima[obj], times[f"ipopt {obj}"] = opt, opt.solve_time
        starts = [np.full(pr.n, float(g)) for g in guesses] + ([ref.D[: pr.n]] if greedy_guess else [])
        cross[obj] = []
        for i, D0 in enumerate(starts):
            chk = adjoint.solve(pr, D0)
            cross[obj].append(chk)
            times[f"adjoint {obj} #{i}"] = chk.solve_time
        agreement[obj] = max(abs(c.value - opt.value) / abs(opt.value) for c in cross[obj])
        case = sc if obj != "periodic" else dataclasses.replace(sc, duration=pr.horizon, X0=float(opt.X[0]))
        tr = simulate(case, Playback(opt.D), plant=plant, noise=0.0, Ts=Ts, bounds=bounds)
        replay[obj] = float(np.max(np.abs(tr.X - opt.X) / opt.X))
    pr = make_problem(sc, "net", Ts=Ts, bounds=bounds, plant=plant)

    def net_of(D):
        X, H = evaluate(pr, D)
        return float(H + X[-1] - X[0])

    start = time.perf_counter()
    best = minimize_scalar(lambda x: -net_of(hold(pr, x)), bounds=(0.05, 0.8), method="bounded",
                           options={"xatol": 1e-7})
    times["best constant"] = time.perf_counter() - start
    X_star = optimal_setpoint(plant, np.asarray(sc.light(pr.t), dtype=float), D_min=bounds.D_min,
                              D_max=bounds.D_max).X
    net = {"bound": setpoint_bound(sc, plant, bounds, pr.t), "optimum": optima["net"].value,
           "greedy": net_of(ref.D), "hold 0.175": net_of(hold(pr, 0.175)), "best constant": -float(best.fun)}
    return Comparison(scenario=f"{sc.name}/v{sc.version}", optima=optima, checks=cross, agreement=agreement,
                      replay_error=replay, net=net, best_constant_X=float(best.x),
                      structure=structure(optima["net"], X_star, bounds.D_min, bounds.D_max), times=times)
