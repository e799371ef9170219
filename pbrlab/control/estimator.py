"""The algebraic estimator of the model-free controller (Section III.D.3): F of y' = F + a u from a window.

Like :mod:`pbrlab.control.model_free`, whose iP (:func:`~pbrlab.control.model_free.ip_step`) computes
with it, this module knows no growth model: it sees only y, u and Ts.

Algebraic estimator (III.D.3)
-----------------------------
Over the window [t - tau, t], with sigma the time since the window start
(sigma = 0 is the *oldest* sample, sigma = tau the newest),

    F_est(t) = -(6/tau^3) int_0^tau [(tau - 2 sigma) y(sigma) + a sigma (tau - sigma) u(sigma)] dsigma.

Reversing the orientation flips the sign of the estimate. On samples
y_0..y_n (y_n the newest) and the inputs u_0..u_{n-1}, u_j held (ZOH) on
[sigma_j, sigma_j+1) -- the input paired with interval j is the one applied over
it, the D computed at sample j -- the integral is a weighted sum
F_est = -(6/tau^3) (c . y + a d . u):

* ``quadrature="simpson"`` (default): Simpson's rule on each sample interval with
  y linear and u held across the interval. The integrand is then a quadratic on
  each interval, so the rule is exact: F_est = F for any signal that satisfies
  y' = F + a u with F constant and u piecewise constant (what a ZOH produces).
* ``quadrature="trapezoid"``: the trapezoid rule on each interval. For constant u
  its bias is exactly (2 F + 3 a u)/n^2 on n intervals (the integrand's second
  derivative is -(4 F + 6 a u)); at a steady state (F = -a u) that is -F/n^2,
  0.44 % of F at the paper's n = 15.

One set of weights
------------------
:func:`estimator_weights` (one compiled filler, :func:`fill_weights`) and the dot products of
:func:`ordered_dot`, in a fixed order: the compiled iP, :func:`algebraic_estimate` and
:func:`estimate_F` give the same bits.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import jit as nb
from .base import JIT

QUADRATURES = ("simpson", "trapezoid")
"""Quadratures of the window integral (first: the default)."""


@nb.njit(**JIT)
def fill_weights(n, Ts, trapezoid, c, d):
    """c[0..n] and d[0..n-1] of :func:`estimator_weights` for n intervals of Ts [h], in place."""
    tau = n * Ts
    for j in range(n + 1):
        c[j] = 0.0
    for j in range(n):
        s0 = Ts * j
        s1 = s0 + Ts
        sm = 0.5 * (s0 + s1)
        if trapezoid:
            c[j] += Ts / 2 * (tau - 2 * s0)
            c[j + 1] += Ts / 2 * (tau - 2 * s1)
            d[j] = Ts / 2 * (s0 * (tau - s0) + s1 * (tau - s1))
        else:  # int (tau - 2s) l(s) ds with l linear: Simpson is exact (quadratic integrand)
            c[j] += Ts / 6 * ((tau - 2 * s0) + 2 * (tau - 2 * sm))
            c[j + 1] += Ts / 6 * (2 * (tau - 2 * sm) + (tau - 2 * s1))
            d[j] = Ts / 6 * (s0 * (tau - s0) + 4 * (sm * (tau - sm)) + s1 * (tau - s1))


@nb.njit(inline="always", **JIT)
def ordered_dot(w, sw, v, sv, m):
    """sum_j w[sw + j] v[sv + j], j < m, in one fixed order: four partial sums over j mod 4, then (s0 + s1) + (s2 +
    s3), then the tail. No reassociation is left to the compiler (no ``fastmath``), so the sum has the same bits
    wherever it is compiled or inlined, and its four chains still run side by side."""
    s0 = s1 = s2 = s3 = 0.0
    q = m - (m & 3)  # m >= 0
    # the indices unsigned (all >= 0): no wrap-around of negative indices per load, the four chains side by side
    a, b = np.uint64(sw), np.uint64(sv)
    for j in range(0, q, 4):
        i, k = a + np.uint64(j), b + np.uint64(j)
        s0 += w[i] * v[k]
        s1 += w[i + np.uint64(1)] * v[k + np.uint64(1)]
        s2 += w[i + np.uint64(2)] * v[k + np.uint64(2)]
        s3 += w[i + np.uint64(3)] * v[k + np.uint64(3)]
    acc = (s0 + s1) + (s2 + s3)
    for j in range(q, m):
        acc += w[a + np.uint64(j)] * v[b + np.uint64(j)]
    return acc


@nb.njit(inline="always", **JIT)
def window_estimate(y, sy, u, su, m, a, Ts, c, sc, d, sd):
    """F_est = -(6/tau^3) (c . y + a d . u) [kg m^-3 h^-1] on m intervals: y from y[sy], u from u[su] (oldest
    first), the weights c from c[sc] and d from d[sd]."""
    tau = m * Ts
    return -6.0 / (tau * tau * tau) * (ordered_dot(c, sc, y, sy, m + 1) + a * ordered_dot(d, sd, u, su, m))


@nb.njit(**JIT)
def algebraic_estimate(y, sy, u, su, m, a, Ts, c, d):
    """F_est = -(6/tau^3) (c . y + a d . u) [kg m^-3 h^-1] on m intervals, y from y[sy], u from u[su] (oldest first)."""
    return window_estimate(y, sy, u, su, m, a, Ts, c, 0, d, 0)


def estimator_weights(n: int, Ts: float, quadrature: str = "simpson") -> tuple[NDArray, NDArray]:
    """Weights c (n+1) and d (n) with F_est = -(6/tau^3) (c . y + a d . u), tau = n Ts.

    Parameters
    ----------
    n : int
        Number of sample intervals in the window (a count, >= 1).
    Ts : float
        Sampling period [h].
    quadrature : {"simpson", "trapezoid"}
        See the module docstring.

    Returns
    -------
    c : ndarray, shape (n+1,)
        Weights of y_0 (oldest) .. y_n (newest) [h^2].
    d : ndarray, shape (n,)
        Weights of u_0 .. u_{n-1}, u_j held on interval j [h^3].
    """
    if quadrature not in QUADRATURES:
        raise ValueError(f"quadrature must be one of {QUADRATURES}, got {quadrature!r}")
    c, d = np.empty(n + 1), np.empty(n)
    fill_weights(int(n), float(Ts), quadrature == "trapezoid", c, d)
    return c, d


def estimate_F(y: ArrayLike, u: ArrayLike, a: float, Ts: float, quadrature: str = "simpson") -> float:
    """Algebraic estimate of F [kg m^-3 h^-1] from y_0..y_n and u_0..u_{n-1} (oldest first).

    Parameters
    ----------
    y : array_like, shape (n+1,)
        Measured outputs [kg m^-3], oldest first.
    u : array_like, shape (n,)
        Applied inputs [h^-1], u_j held over [t_j, t_j+1).
    a : float
        Input gain of the ultra-local model [kg m^-3] (kg m^-3 h^-1 per h^-1 of D).
    Ts : float
        Sampling period [h].
    quadrature : {"simpson", "trapezoid"}
        Quadrature of the window integral.

    Returns
    -------
    float
        The estimate of F [kg m^-3 h^-1].
    """
    y = np.ascontiguousarray(y, dtype=float)
    u = np.ascontiguousarray(u, dtype=float)
    n = u.size
    if n < 1 or y.size != n + 1:
        raise ValueError(f"need n >= 1 inputs and n + 1 outputs, got {u.size} and {y.size}")
    c, d = estimator_weights(n, Ts, quadrature)
    return float(algebraic_estimate(y, 0, u, 0, n, float(a), float(Ts), c, d))
