"""Direct multiple shooting in CasADi with IPOPT and exact derivatives.

The decision variables are the states xi_k = ln X_k at the samples (k = 0..n) and the pump
D_k (k = 0..n-1); each interval is the simulator's step (:func:`pbrlab.models.flow.advance`)
written symbolically with the same stages, substeps and light (:func:`interval_function`), and
the defects xi_k+1 - Phi(xi_k, D_k) are equality constraints. The rate is the CasADi expression
of :mod:`pbrlab.optimal.rate`. IPOPT runs with the exact Hessian of the Lagrangian, silent
(print_level 0, no banner, no timing); any outcome but a converged one is one RuntimeError line.
"""

from __future__ import annotations

import math
import time
from typing import Any, cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from .. import checks
from ..models import X_MAX
from ..models.flow import flow
from . import rate
from .problem import (
    MAX_ITER,
    X_LOW,
    Optimum,
    Problem,
    check_feasible,
    check_guess,
    check_policy,
    check_problem,
    check_X0,
    make_optimum,
)

XI_MIN = math.log(X_LOW)
"""Lower bound on ln X of the states [ln kg m^-3]: :data:`~pbrlab.optimal.problem.X_LOW` = 1e-8 kg m^-3."""
SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
MAX_NLP_SUBSTEPS = 1000
"""Most RK4 substeps per interval written symbolically (:func:`interval_function`, a count): each one is
some 400 nodes of the CasADi graph."""


def interval_function(P: np.ndarray | ca.SX, n_sub: int, h: float, theta: ca.SX | None = None) -> ca.Function:
    """Phi(xi, D, q) -> (xi at the interval's end, int X dt): one step of :func:`pbrlab.models.flow.advance`.

    The step is the simulator's, written symbolically; int X dt over the interval [kg m^-3 h] is
    the RK4 quadrature on the same stages (the stage values of X weighted 1, 2, 2, 1).

    Parameters
    ----------
    P : ndarray or casadi.SX
        Packed plant, dimensionless vector of parameters; or the packed layout as SX expressions of the
        symbols ``theta`` (a fit's parameters, :func:`pbrlab.optimal.rate.kind_of`).
    n_sub : int
        RK4 substeps per interval (a count, 1 to :data:`MAX_NLP_SUBSTEPS`).
    h : float
        Substep [h], finite and > 0.
    theta : casadi.SX, optional
        The symbols a symbolic P is made of (a column); required with a symbolic P, which it follows into
        the Function as its fourth input ``theta``.

    Returns
    -------
    casadi.Function
        Inputs xi = ln X [ln kg m^-3], D [h^-1] and the 2 n_sub + 1 stage lights q [µmol m^-2 s^-1]
        (and ``theta`` with a symbolic P).
    """
    n_sub = checks.integer("n_sub", n_sub, low=1, high=MAX_NLP_SUBSTEPS)
    h = checks.positive("h", h, "h")
    symbolic = isinstance(P, ca.SX)
    if symbolic != (theta is not None):
        raise ValueError("interval_function: a symbolic P needs theta, its symbols (and a numeric P none)")
    rate.kind_of(P)
    xi, D = ca.SX.sym("xi"), ca.SX.sym("D")
    q = ca.SX.sym("q", 2 * n_sub + 1)
    x = ca.exp(xi)
    out, area = xi, 0.0
    for j in range(n_sub):
        qa, qm, qb = q[2 * j], q[2 * j + 1], q[2 * j + 2]
        k1 = rate.mu(x, qa, P) - D
        x2 = x * ca.exp(0.5 * h * k1)
        k2 = rate.mu(x2, qm, P) - D
        x3 = x * ca.exp(0.5 * h * k2)
        k3 = rate.mu(x3, qm, P) - D
        x4 = x * ca.exp(h * k3)
        k4 = rate.mu(x4, qb, P) - D
        area = area + h / 6.0 * (x + 2.0 * x2 + 2.0 * x3 + x4)
        incr = h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        x = x * ca.exp(incr)
        out = out + incr
    if symbolic:
        return ca.Function("Phi", [xi, D, q, cast(ca.SX, theta)], [out, area], ["xi", "D", "q", "theta"],
                           ["xi_next", "area"])
    return ca.Function("Phi", [xi, D, q], [out, area], ["xi", "D", "q"], ["xi_next", "area"])


def forward(problem: Problem, D: ArrayLike, X0: float | None = None) -> np.ndarray:
    """X at the samples [kg m^-3] under the held D [h^-1], by the compiled flow (the simulator's step).

    Parameters
    ----------
    problem : Problem
        The problem (grid, light, plant).
    D : array_like, shape (n,)
        Dilution rates [h^-1].
    X0 : float, optional
        Initial biomass [kg m^-3] (default the problem's).
    """
    check_problem(problem)
    D = check_policy(problem, D)
    X = np.empty(problem.n + 1)
    X[0] = problem.X0 if X0 is None else check_X0(X0)
    for k in range(problem.n):
        X[k + 1] = flow(X[k], float(D[k]), problem.q_stage[k], problem.h, problem.P)
    return X


def xi_bounds(problem: Problem, objective: str) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the shooting states xi_k = ln X_k, k = 0..n: [XI_MIN, ln X_MAX], xi_0 fixed at ln X0 unless the
    objective is ``"periodic"`` (X0 free).

    Parameters
    ----------
    problem : Problem
        The problem (its n and X0 [kg m^-3]).
    objective : str
        Its objective (``"net"``, ``"harvest"`` or ``"periodic"``).
    """
    lo, hi = np.full(problem.n + 1, XI_MIN), np.full(problem.n + 1, math.log(X_MAX))
    if objective != "periodic":
        lo[0] = hi[0] = math.log(problem.X0)
    return lo, hi


def run_ipopt(solver: ca.Function, w0: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, lbg: list, ubg: list,
              what: str) -> tuple[np.ndarray, str, int, float]:
    """Solve an IPOPT NLP from w0: (w, status, iterations, seconds); RuntimeError naming ``what`` unless solved.

    Parameters
    ----------
    solver : casadi.Function
        The IPOPT solver (``casadi.nlpsol``).
    w0, lbx, ubx : ndarray
        Start and bounds of the decisions.
    lbg, ubg : list of float
        Bounds of the constraints.
    what : str
        The problem, as an error names it.
    """
    start = time.perf_counter()
    sol = solver(x0=w0, lbx=lbx, ubx=ubx, lbg=np.array(lbg), ubg=np.array(ubg))
    elapsed = time.perf_counter() - start
    stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    if status not in SOLVED:
        raise RuntimeError(f"IPOPT did not solve {what}: {status} after {stats.get('iter_count', '?')} iterations")
    return np.array(sol["x"]).ravel(), status, int(stats.get("iter_count", -1)), elapsed


def solve(problem: Problem, D0: ArrayLike | None = None, *, tol: float = 1e-10, constr_tol: float = 1e-13,
          max_iter: int = 3000) -> Optimum:
    """The optimum of ``problem`` by direct multiple shooting (CasADi, IPOPT, exact Hessian).

    Parameters
    ----------
    problem : Problem
        From :func:`pbrlab.optimal.make_problem`.
    D0 : array_like, optional
        First guess of D, shape (n,) [h^-1] (default D_min + 0.2 (D_max - D_min)); the states start
        on its forward simulation.
    tol : float
        IPOPT's optimality tolerance ``tol`` (dimensionless, finite and > 0); ``acceptable_tol`` is 10 tol.
    constr_tol : float
        IPOPT's ``constr_viol_tol`` and ``acceptable_constr_viol_tol`` on the defects of ln X
        [ln kg m^-3], finite and > 0: n of them add up to the replay's error in X, relative.
    max_iter : int
        Most IPOPT iterations (a count, 1 to :data:`~pbrlab.optimal.problem.MAX_ITER`).

    Returns
    -------
    Optimum

    Raises
    ------
    TypeError
        On an argument of the wrong type (a problem that is not a Problem, a string or a bool for a number).
    ValueError
        On a bad guess or setting (a tolerance <= 0 or nan, max_iter < 1), or when the constraint cannot
        hold (:func:`pbrlab.optimal.problem.check_feasible`: ``"harvest"`` where even D = D_min ends below
        X(0), ``"periodic"`` without a periodic orbit).
    RuntimeError
        When IPOPT does not converge (one line with its status).
    """
    check_problem(problem)
    tol = checks.positive("tol", tol)
    constr_tol = checks.positive("constr_tol", constr_tol, "ln kg m^-3")
    max_iter = checks.integer("max_iter", max_iter, low=1, high=MAX_ITER)
    n, obj = problem.n, problem.objective
    D0 = check_guess(problem, D0)
    check_feasible(problem)
    n_sub = (problem.q_stage.shape[1] - 1) // 2
    Phi = interval_function(problem.P, n_sub, problem.h).map(n)
    xi = ca.MX.sym("xi", n + 1)
    D = ca.MX.sym("D", n)
    ends, area = Phi(xi[:n].T, D.T, ca.DM(problem.q_stage.T))
    X = ca.exp(xi)
    H = ca.dot(D, area.T)
    J = H + X[n] - X[0] if obj == "net" else H
    g = [xi[1:] - ends.T]
    lbg, ubg = [0.0] * n, [0.0] * n
    if obj == "harvest":
        g.append(xi[n] - math.log(problem.X0))
        lbg.append(0.0)
        ubg.append(math.inf)
    elif obj == "periodic":
        g.append(xi[n] - xi[0])
        lbg.append(0.0)
        ubg.append(0.0)
    opts: dict[str, Any] = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": tol,
            "ipopt.acceptable_tol": 10.0 * tol,
            "ipopt.constr_viol_tol": constr_tol, "ipopt.acceptable_constr_viol_tol": constr_tol,
            "ipopt.max_iter": int(max_iter), "ipopt.hessian_approximation": "exact"}
    nlp: dict[str, Any] = {"x": ca.vertcat(xi, D), "f": -J, "g": ca.vertcat(*g)}
    solver = ca.nlpsol("optimum", "ipopt", nlp, opts)
    lo_xi, hi_xi = xi_bounds(problem, obj)
    Xg = np.maximum(forward(problem, D0), 1e-6)
    w0 = np.concatenate([np.clip(np.log(Xg), lo_xi, hi_xi), D0])
    lbx = np.concatenate([lo_xi, np.full(n, problem.D_min)])
    ubx = np.concatenate([hi_xi, np.full(n, problem.D_max)])
    w, status, iterations, elapsed = run_ipopt(solver, w0, lbx, ubx, lbg, ubg,
                                               f"the {obj} problem on {problem.scenario or 'this light'}")
    Xo, Do = np.exp(w[: n + 1]), np.clip(w[n + 1:], problem.D_min, problem.D_max)
    Hq = float(np.dot(Do, np.array(Phi(np.log(Xo[:n])[None, :], Do[None, :], problem.q_stage.T)[1]).ravel()))
    return make_optimum(problem, Do, Xo, Hq, status=status, method="multiple shooting, IPOPT",
                        iterations=iterations, solve_time=elapsed)
