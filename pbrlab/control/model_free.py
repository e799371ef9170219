"""Model-free control (Section III.D): ultra-local model, algebraic estimator of F, iP.

This module knows no growth model: it sees only y, u and time.

Ultra-local model and iP
------------------------
y' = F + a u, and the intelligent proportional controller (eq. 15)

    u = -(F_est - y_ref' + Kp e) / a,    e = y - y_ref,

which gives e' + Kp e = 0 wherever F_est = F.

The sign of a
-------------
The paper prints (a, Kp, tau) = (0.2, 5, 15 Ts). With u = D the true input gain is
dy'/dD = -X < 0, so a must be negative: with a = +0.2 the iP feeds the error back
with the wrong sign and drives the culture to washout (shown by ``pbrlab
reproduce``). The printed 0.2 is a magnitude; the default here is a = -0.2.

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

The estimator is fed the *applied* (saturated) D: the iP's own clipped output, or
``Sample.u_prev`` when the actuator reports what it did.

``estimator="closed-loop"`` is the paper's second form,
F_est(t) = (1/tau) int (y_ref' - a u - Kp e) dsigma, which replaces the measured
y' by the target error dynamics. Inside the loop it only reacts to *changes* of
e: any constant error is an equilibrium, so it is not offset-free (``pbrlab
reproduce`` shows it); it is offered for comparison.

Start-up and bad samples
------------------------
While fewer than two sample intervals of valid data are stored, the iP returns
``D_init`` (default D_min = 0, batch mode) at start-up, and holds its last D after
a restart. Until the window of tau is full it
uses the algebraic formula on the shorter window it has (tau_m = m Ts, m >= 2).
A non-finite y, or a gap between samples other than Ts, holds the previous D and
restarts the window.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from .base import Bounds, Sample, check_positive

MAX_WINDOW = 10_000
"""Most sample intervals in the estimation window (tau / Ts)."""
QUADRATURES = ("simpson", "trapezoid")
ESTIMATORS = ("algebraic", "closed-loop")


def estimator_weights(n: int, Ts: float, quadrature: str = "simpson") -> tuple[NDArray, NDArray]:
    """Weights c (n+1) and d (n) with F_est = -(6/tau^3) (c . y + a d . u), tau = n Ts.

    Parameters
    ----------
    n : int
        Number of sample intervals in the window (>= 1).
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
    tau = n * Ts
    s0 = Ts * np.arange(n)
    s1 = s0 + Ts
    sm = 0.5 * (s0 + s1)
    def w(s):
        return s * (tau - s)
    c = np.zeros(n + 1)
    if quadrature == "simpson":
        # int_interval (tau - 2s) l(s) ds with l linear: Simpson is exact (quadratic integrand)
        c[:-1] += Ts / 6 * ((tau - 2 * s0) + 2 * (tau - 2 * sm))
        c[1:] += Ts / 6 * (2 * (tau - 2 * sm) + (tau - 2 * s1))
        d = Ts / 6 * (w(s0) + 4 * w(sm) + w(s1))
    else:
        c[:-1] += Ts / 2 * (tau - 2 * s0)
        c[1:] += Ts / 2 * (tau - 2 * s1)
        d = Ts / 2 * (w(s0) + w(s1))
    return c, d


def estimate_F(y: NDArray, u: NDArray, a: float, Ts: float, quadrature: str = "simpson") -> float:
    """Algebraic estimate of F [kg m^-3 h^-1] from y_0..y_n and u_0..u_{n-1} (oldest first).

    Parameters
    ----------
    y : array_like, shape (n+1,)
        Measured outputs [kg m^-3], oldest first.
    u : array_like, shape (n,)
        Applied inputs [h^-1], u_j held over [t_j, t_j+1).
    a : float
        Input gain of the ultra-local model [kg m^-3 h^-1 per h^-1].
    Ts : float
        Sampling period [h].
    """
    y = np.asarray(y, dtype=float)
    u = np.asarray(u, dtype=float)
    n = u.size
    if n < 1 or y.size != n + 1:
        raise ValueError(f"need n >= 1 inputs and n + 1 outputs, got {u.size} and {y.size}")
    c, d = estimator_weights(n, Ts, quadrature)
    return float(-6.0 / (n * Ts) ** 3 * (c @ y + a * (d @ u)))


class ModelFreeController:
    """Intelligent proportional (iP) controller on y' = F + a u, u = D.

    Parameters
    ----------
    a : float
        Input gain of the ultra-local model, != 0 (default -0.2: the paper's 0.2 with
        the sign of dy'/dD = -X; see the module docstring).
    Kp : float
        Proportional gain [h^-1], > 0 (paper: 5).
    tau : float
        Estimation window [h], >= 2 Ts (paper: 15 Ts = 1.5 h); rounded to a whole
        number of samples.
    Ts : float
        Sampling period [h], > 0 (paper: 0.1 h = 6 min).
    quadrature : {"simpson", "trapezoid"}
        Quadrature of the window integral (algebraic estimator).
    estimator : {"algebraic", "closed-loop"}
        Form of the estimator of F.
    bounds : Bounds
        Actuator bounds [h^-1].
    D_init : float, optional
        Output while the window holds fewer than 2 intervals [h^-1]; default D_min.

    Attributes
    ----------
    F_est : float
        The last estimate of F [kg m^-3 h^-1] (nan before the first one).
    """

    diagnostics = ("F_est",)

    def __init__(self, a: float = -0.2, Kp: float = 5.0, tau: float = 1.5, Ts: float = 0.1,
                 quadrature: str = "simpson", estimator: str = "algebraic",
                 bounds: Bounds | None = None, D_init: float | None = None) -> None:
        try:
            self.a = float(a)
        except (TypeError, ValueError):
            self.a = math.nan
        if not (math.isfinite(self.a) and self.a != 0):
            raise ValueError(f"a must be finite and nonzero, got {a!r}")
        self.Kp = check_positive("Kp", Kp, "h^-1")
        self.Ts = check_positive("Ts", Ts, "h")
        tau = check_positive("tau", tau, "h")
        n = tau / self.Ts
        if n > MAX_WINDOW:
            raise ValueError(f"tau / Ts = {n:.3g} samples; the window may hold at most {MAX_WINDOW}")
        n = round(n)
        if n < 2 or abs(n * self.Ts - tau) > 1e-6 * tau:
            raise ValueError(f"tau must be a whole number >= 2 of sampling periods Ts = {self.Ts:g} h, "
                             f"got tau = {tau!r} h")
        self.n = n
        self.tau = n * self.Ts
        if quadrature not in QUADRATURES:
            raise ValueError(f"quadrature must be one of {QUADRATURES}, got {quadrature!r}")
        if estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {estimator!r}")
        self.quadrature, self.estimator = quadrature, estimator
        self.bounds = bounds if bounds is not None else Bounds()
        self.D_init = self.bounds.clip(self.bounds.D_min if D_init is None else float(D_init),
                                       self.bounds.D_min)
        self._w_full = estimator_weights(n, self.Ts, quadrature)  # shorter windows only at start-up
        self.reset()

    def reset(self) -> None:
        """Empty the window and return to start-up."""
        self._y: deque[float] = deque(maxlen=self.n + 1)
        self._u: deque[float] = deque(maxlen=self.n)
        self._g: deque[float] = deque(maxlen=self.n + 1)  # closed-loop form: y_ref' - Kp e
        self._t: float | None = None
        self._last = self.D_init
        self.F_est = math.nan

    def _restart(self) -> None:
        self._y.clear()
        self._u.clear()
        self._g.clear()

    def step(self, sample: Sample) -> float:
        """D [h^-1] for one measurement sample."""
        y, t = sample.y, sample.t
        if self._t is not None and abs(t - self._t - self.Ts) > 1e-6 * self.Ts:
            self._restart()  # a gap or a repeat: the window must be uniform
        elif self._y:  # the input held since the last stored sample
            applied = self._last if sample.u_prev is None else sample.u_prev
            self._u.append(applied if math.isfinite(applied) else self._last)
        self._t = t
        if not math.isfinite(y):
            self._restart()
            return self._last
        e = y - sample.y_ref
        self._y.append(y)
        self._g.append(sample.y_ref_dot - self.Kp * e)
        m = len(self._u)  # == len(self._y) - 1 intervals of valid data
        if m < 2:
            self.F_est = math.nan
            return self._last  # D_init at start-up; the held D after a restart
        u = np.fromiter(self._u, float, m)
        with np.errstate(over="ignore", invalid="ignore"):  # absurd y: F non-finite, D held below
            if self.estimator == "algebraic":
                c, d = self._w_full if m == self.n else estimator_weights(m, self.Ts, self.quadrature)
                F = -6.0 / (m * self.Ts) ** 3 * (c @ np.fromiter(self._y, float, m + 1) + self.a * (d @ u))
            else:
                g = np.fromiter(self._g, float, m + 1)
                F = (0.5 * (g[0] + g[-1]) + g[1:-1].sum() - self.a * u.sum()) / m
        self.F_est = float(F)
        raw = -(self.F_est - sample.y_ref_dot + self.Kp * e) / self.a
        self._last = self.bounds.clip(raw, self._last)
        return self._last
