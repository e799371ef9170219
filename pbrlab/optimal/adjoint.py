"""The independent cross-check: single shooting, a discrete adjoint gradient and scipy's L-BFGS-B.

Nothing here shares code with :mod:`pbrlab.optimal.shooting` but the problem: the plant is the
compiled rate of :mod:`pbrlab.models.kernels` (not the CasADi expression), stepped by the
simulator's RK4 in ln X, and the gradient of the objective with respect to the n values of D is
the exact discrete adjoint of that scheme (the state is a scalar, so the sensitivities of one
interval are carried forward in two directions, xi and D, and chained backwards). The one
derivative the kernels do not give, d mu / d ln X, is a five-point central difference in ln X
(step 1e-3: truncation ~1e-13, rounding ~1e-14 relative).

``"net"`` is a bound-constrained problem and goes to L-BFGS-B as it is; ``"harvest"`` (X(T) >= X(0))
and ``"periodic"`` (X(T) = X(0), ln X(0) an extra variable) are solved by an augmented Lagrangian
whose inner problems are L-BFGS-B's.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import minimize

from .. import checks
from .. import jit as nb
from ..models.kernels import JIT, light_constants, mu_with
from .problem import MAX_ITER, X_LOW, Optimum, Problem, check_feasible, check_guess, check_problem, make_optimum

MAX_OUTER = 1000
"""Most augmented-Lagrangian rounds (a count)."""

CTOL = 1e-10
"""Residual of the constraint on ln X(T) [ln kg m^-3] at which the augmented Lagrangian stops."""
DELTA = 1e-3
"""Step of the central difference of mu in ln X [ln kg m^-3]."""


@nb.njit(**JIT)
def _g(x, q, lc, P):
    """mu(x, q) [h^-1] and d mu / d ln X [h^-1] (five-point difference)."""
    Ea, kap, al = lc[0], lc[1], lc[2]
    m = mu_with(x, q, Ea, kap, al, P)
    e1, e2 = math.exp(DELTA), math.exp(2.0 * DELTA)
    d = (8.0 * (mu_with(x * e1, q, Ea, kap, al, P) - mu_with(x / e1, q, Ea, kap, al, P))
         - (mu_with(x * e2, q, Ea, kap, al, P) - mu_with(x / e2, q, Ea, kap, al, P))) / (12.0 * DELTA)
    return m, d


@nb.njit(**JIT)
def _interval(x, D, qs, h, P, lc):
    """One interval of the simulator's RK4 in ln X and the RK4 quadrature Q = int X dt on its stages.

    Returns X at the end, d xi_end / d xi_start, d xi_end / d D, Q, dQ / d xi_start, dQ / d D.
    """
    a, b = 1.0, 0.0  # d xi / d xi_start, d xi / d D along the interval
    Q, Qa, Qb = 0.0, 0.0, 0.0
    w = h / 6.0
    for j in range((qs.size - 1) // 2):
        qa, qm, qb = qs[2 * j], qs[2 * j + 1], qs[2 * j + 2]
        lc[0, 0], lc[0, 1], lc[0, 2] = light_constants(qa, P)
        lc[1, 0], lc[1, 1], lc[1, 2] = light_constants(qm, P)
        lc[2, 0], lc[2, 1], lc[2, 2] = light_constants(qb, P)
        m1, g1 = _g(x, qa, lc[0], P)
        k1, a1, b1 = m1 - D, g1 * a, g1 * b - 1.0
        x2, a2s, b2s = x * math.exp(0.5 * h * k1), a + 0.5 * h * a1, b + 0.5 * h * b1
        m2, g2 = _g(x2, qm, lc[1], P)
        k2, a2, b2 = m2 - D, g2 * a2s, g2 * b2s - 1.0
        x3, a3s, b3s = x * math.exp(0.5 * h * k2), a + 0.5 * h * a2, b + 0.5 * h * b2
        m3, g3 = _g(x3, qm, lc[1], P)
        k3, a3, b3 = m3 - D, g3 * a3s, g3 * b3s - 1.0
        x4, a4s, b4s = x * math.exp(h * k3), a + h * a3, b + h * b3
        m4, g4 = _g(x4, qb, lc[2], P)
        k4, a4, b4 = m4 - D, g4 * a4s, g4 * b4s - 1.0
        Q += w * (x + 2.0 * x2 + 2.0 * x3 + x4)
        Qa += w * (x * a + 2.0 * x2 * a2s + 2.0 * x3 * a3s + x4 * a4s)
        Qb += w * (x * b + 2.0 * x2 * b2s + 2.0 * x3 * b3s + x4 * b4s)
        x = x * math.exp(w * (k1 + 2.0 * k2 + 2.0 * k3 + k4))
        a += w * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        b += w * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
    return x, a, b, Q, Qa, Qb


@nb.njit(**JIT)
def sweep(D, xi0, q_stage, h, P, net):
    """Objective, its gradient and the terminal state's sensitivities for the policy D [h^-1] from ln X(0) = xi0.

    Returns (J [kg m^-3], dJ/dD (n,), dJ/dxi0, xi_N, dxi_N/dD (n,), dxi_N/dxi0, X (n+1,), H [kg m^-3]);
    J is the harvest H = sum_k D_k int_k X dt, plus X(T) - X(0) when ``net``.
    """
    n = D.size
    X = np.empty(n + 1)
    A, B, Q, QA, QB = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    lc = np.empty((3, 3))
    X[0] = math.exp(xi0)
    for k in range(n):
        X[k + 1], A[k], B[k], Q[k], QA[k], QB[k] = _interval(X[k], D[k], q_stage[k], h, P, lc)
    H = 0.0
    for k in range(n):
        H += D[k] * Q[k]
    J = H + (X[n] - X[0] if net else 0.0)
    gD = np.empty(n)
    sD = np.empty(n)
    lam = X[n] if net else 0.0  # dJ/dxi_k+1, total
    mu = 1.0  # dxi_N/dxi_k+1
    for k in range(n - 1, -1, -1):
        gD[k] = Q[k] + D[k] * QB[k] + lam * B[k]
        sD[k] = mu * B[k]
        lam = D[k] * QA[k] + lam * A[k]
        mu = mu * A[k]
    if net:
        lam -= X[0]
    return J, gD, lam, math.log(X[n]), sD, mu, X, H


def periodic_start(D: np.ndarray, xi0: float, q_stage: np.ndarray, h: float, P: np.ndarray) -> float:
    """ln X(0) [ln kg m^-3] of the periodic orbit X(T) = X(0) > 0 under D [h^-1] (Newton); nan where none exists.

    Parameters
    ----------
    D : ndarray, shape (n,)
        Dilution rates [h^-1].
    xi0 : float
        First guess of ln X(0) [ln kg m^-3].
    q_stage : ndarray
        Stage lights [µmol m^-2 s^-1].
    h : float
        RK4 substep [h].
    P : ndarray
        Packed plant, dimensionless vector of parameters.
    """
    for _ in range(60):
        xiN, sx = sweep(D, xi0, q_stage, h, P, False)[3:6:2]
        if not (math.isfinite(xiN) and sx < 1.0):  # sx >= 1: no Newton step (and 1 - sx may be 0)
            return math.nan
        step = (xiN - xi0) / (1.0 - sx)
        if not math.isfinite(step):
            return math.nan
        xi0 += max(min(step, 2.0), -2.0)
        if abs(step) < 1e-13 * max(1.0, abs(xi0)):
            return xi0
        if xi0 < math.log(X_LOW):
            return math.nan
    return math.nan


def _minimize(fun, z, bounds, opts):
    res = minimize(fun, z, jac=True, method="L-BFGS-B", bounds=bounds, options=opts)
    if not res.success and "ABNORMAL" not in str(res.message).upper():
        raise RuntimeError(f"L-BFGS-B did not converge: {res.message}")
    return res


def solve(problem: Problem, D0: ArrayLike | None = None, *, gtol: float = 1e-11, max_iter: int = 20000,
          outer: int = 30) -> Optimum:
    """The optimum of ``problem`` by single shooting with the adjoint gradient and L-BFGS-B.

    ``"net"`` is bound-constrained as it stands. ``"periodic"`` is reduced to D alone: X(0) is the
    periodic orbit of D (:func:`periodic_start`), and the gradient follows by the implicit function
    theorem, d xi0 / dD = (d xi_N / dD) / (1 - d xi_N / d xi0). ``"harvest"`` (X(T) >= X(0)) is an
    augmented Lagrangian whose inner problems are L-BFGS-B's.

    Parameters
    ----------
    problem : Problem
        From :func:`pbrlab.optimal.make_problem`.
    D0 : array_like, optional
        First guess of D, shape (n,) [h^-1] (default D_min + 0.2 (D_max - D_min)); for ``"periodic"``
        halved towards D_min until a periodic orbit exists.
    gtol : float
        L-BFGS-B's ``gtol`` on the projected gradient [kg m^-3 h], finite and > 0; ``ftol`` is 1e-15
        (dimensionless).
    max_iter : int
        Most L-BFGS-B iterations per (inner) solve (a count, 1 to :data:`~pbrlab.optimal.problem.MAX_ITER`).
    outer : int
        Most augmented-Lagrangian rounds for ``"harvest"`` (a count, 1 to :data:`MAX_OUTER`).

    Returns
    -------
    Optimum
        ``status`` is L-BFGS-B's message (with the final constraint residual for ``"harvest"``).

    Raises
    ------
    TypeError
        On an argument of the wrong type (a problem that is not a Problem, a string or a bool for a number).
    ValueError
        On a bad guess or setting (gtol <= 0 or nan, max_iter or outer < 1), or when the constraint cannot
        hold (:func:`pbrlab.optimal.problem.check_feasible`, the same line as :func:`pbrlab.optimal.solve`):
        ``"harvest"`` where even D = D_min ends below X(0), ``"periodic"`` without a periodic orbit.
    RuntimeError
        When L-BFGS-B stops on an error, ends on a policy without a periodic orbit, or X(T) >= X(0) is
        not met to :data:`CTOL` after ``outer`` rounds.
    """
    check_problem(problem)
    gtol = checks.positive("gtol", gtol, "kg m^-3 h")
    max_iter = checks.integer("max_iter", max_iter, low=1, high=MAX_ITER)
    outer = checks.integer("outer", outer, low=1, high=MAX_OUTER)
    n, obj = problem.n, problem.objective
    D0 = check_guess(problem, D0)
    check_feasible(problem)
    qs, h, P = problem.q_stage, problem.h, problem.P
    xi0 = math.log(problem.X0)
    bounds = [(problem.D_min, problem.D_max)] * n
    opts = {"maxiter": int(max_iter), "maxfun": 4 * int(max_iter), "ftol": 1e-15, "gtol": gtol, "maxcor": 30}
    start = time.perf_counter()
    if obj == "net":
        res = _minimize(lambda z: tuple(-v for v in sweep(z, xi0, qs, h, P, True)[:2]), D0, bounds, opts)
        D, iters, status = res.x, res.nit, str(res.message)
    elif obj == "periodic":
        for _ in range(40):  # a first guess with a periodic orbit: move D0 towards D_min
            if math.isfinite(periodic_start(D0, xi0, qs, h, P)):
                break
            D0 = problem.D_min + 0.5 * (D0 - problem.D_min)
        guess = [xi0]

        def fun(z):
            x0 = periodic_start(z, guess[0], qs, h, P)
            if not math.isfinite(x0):  # washout: the only orbit is X = 0, no harvest
                return 0.0, np.zeros(n)
            J, gD, gx, _, sD, sx = sweep(z, x0, qs, h, P, False)[:6]
            if not sx < 1.0:  # no isolated orbit at x0 (the implicit function theorem fails): as washout
                return 0.0, np.zeros(n)
            guess[0] = x0
            return -J, -(gD + gx * sD / (1.0 - sx))

        res = _minimize(fun, D0, bounds, opts)
        iters = res.nit
        for _ in range(5):  # restart: the orbit's Newton tolerance ends a run on a relative reduction of F
            again = _minimize(fun, res.x, bounds, opts)
            iters += again.nit
            better = again.fun < res.fun - 1e-14 * abs(res.fun)
            res = again if again.fun <= res.fun else res
            if not better:
                break
        D, status = res.x, str(res.message)
        xi0 = periodic_start(D, guess[0], qs, h, P)
        if not math.isfinite(xi0):
            raise RuntimeError("no periodic orbit X(T) = X(0) > 0 under the policy L-BFGS-B ended on")
    else:
        D, iters, status = _harvest(problem, D0, bounds, opts, outer)
    out = sweep(D, xi0, qs, h, P, obj == "net")
    return make_optimum(problem, D, out[6], out[7], status=status, method="single shooting, adjoint, L-BFGS-B",
                        iterations=int(iters), solve_time=time.perf_counter() - start)


def _harvest(problem: Problem, z: np.ndarray, bounds, opts, outer: int):
    """Augmented Lagrangian of max H subject to c = ln X(T) - ln X(0) >= 0."""
    qs, h, P = problem.q_stage, problem.h, problem.P
    xi0 = math.log(problem.X0)
    lam, rho, c, iters = 0.0, 1.0, math.inf, 0
    for _ in range(int(outer)):
        c_prev = c

        def fun(z, lam=lam, rho=rho):
            J, gD, _, xiN, sD = sweep(z, xi0, qs, h, P, False)[:5]
            c = xiN - xi0
            if lam - rho * c > 0.0:  # active: the penalty of an equality
                pen, dp = -lam * c + 0.5 * rho * c * c, -lam + rho * c
            else:
                pen, dp = -0.5 * lam * lam / rho, 0.0
            return -J + pen, -gD + dp * sD

        res = _minimize(fun, z, bounds, opts)
        z, iters = res.x, iters + res.nit
        c = sweep(z, xi0, qs, h, P, False)[3] - xi0
        lam = max(0.0, lam - rho * c)
        if abs(c) <= CTOL or (c > 0.0 and lam == 0.0):
            break
        if abs(c) > 0.25 * abs(c_prev):
            rho = min(rho * 10.0, 1e6)
    if not (abs(c) <= CTOL or c >= 0.0):
        raise RuntimeError(f"L-BFGS-B did not meet X(T) >= X(0) of the harvest problem: ln X(T)/X(0) = {c:.3g}")
    return z, iters, f"{res.message} (constraint residual {c:.1e})"
