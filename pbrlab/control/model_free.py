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

Algebraic estimator
-------------------
F is estimated over the window [t - tau, t] by the algebraic estimator of
:mod:`pbrlab.control.estimator` (its formula, its quadratures and their bias are described there);
its names are importable from here too.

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

One compiled step
-----------------
The estimator and the law are one compiled function, :func:`ip_step`, on an explicit state
(:func:`new_state`): the class below and the batch engine both call it. The weights are
those of :func:`estimator_weights` (one compiled filler, :func:`fill_weights`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .. import checks, config
from .. import jit as nb
from .base import JIT, Bounds, Sample, clip
from .estimator import QUADRATURES as QUADRATURES
from .estimator import algebraic_estimate as algebraic_estimate
from .estimator import estimate_F as estimate_F
from .estimator import estimator_weights as estimator_weights
from .estimator import fill_weights, window_estimate
from .law import Law, Packed, Tuning, one_run

MAX_WINDOW = 10_000
"""Most sample intervals in the estimation window (tau / Ts)."""
ESTIMATORS = ("algebraic", "closed-loop")

# integer state: stored samples, stored inputs, ring heads, window length of the cached weights
NY, NU, WY, WU, WM = range(5)
N_INT = 5
# float state: held D, last estimate of F, time of the last sample; then the rings and weights
LAST, F_EST, T_LAST = range(3)


@nb.njit(**JIT)
def buffer_size(n):
    """Length of the float state of an iP whose window holds up to n intervals."""
    return 3 + 8 * n + 5  # y and g rings 2 (n + 1) each, u ring 2 n, weights (n + 1) + n


def new_state(n: int, D_init: float) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """A fresh (start-up) state for windows of up to n intervals, holding D_init [h^-1]."""
    ist = np.zeros(N_INT, np.int64)
    buf = np.zeros(buffer_size(n))
    reset_state(ist, buf, D_init)
    return ist, buf


@nb.njit(**JIT)
def reset_state(ist, buf, D_init):
    """Return a state to start-up: empty window, D_init [h^-1] held."""
    ist[:] = 0
    buf[LAST] = D_init
    buf[F_EST] = math.nan
    buf[T_LAST] = math.nan


@nb.njit(inline="always", **JIT)
def ip_step(ist, buf, cap, y, t, u_prev, y_ref, y_ref_dot, a, Kp, Ts, nw, trapezoid, closed_loop, D_min, D_max):
    """One sample of the iP: update the window, estimate F, return D [h^-1] (the state is updated in place).

    Parameters
    ----------
    ist, buf : ndarray
        The state (:func:`new_state` with capacity ``cap`` >= nw intervals).
    y : float
        Measured output [kg m^-3] (non-finite: hold D, restart the window).
    t : float
        Sample time [h]; a gap other than Ts to the previous sample restarts the window.
    u_prev : float
        D applied over the previous interval [h^-1]; nan: the D this controller returned.
    y_ref, y_ref_dot : float
        Reference [kg m^-3] and its derivative [kg m^-3 h^-1].
    a, Kp, Ts : float
        Input gain [kg m^-3], gain [h^-1], sampling period [h].
    nw : int
        Window length in intervals (tau / Ts).
    trapezoid, closed_loop : bool
        Quadrature (else Simpson) and estimator form (else algebraic).
    D_min, D_max : float
        Bounds [h^-1].
    """
    oy, ou = 3, 3 + 2 * (cap + 1)
    og, oc = ou + 2 * cap, ou + 2 * cap + 2 * (cap + 1)
    od = oc + cap + 1
    last = buf[LAST]
    tl = buf[T_LAST]
    if not math.isnan(tl) and abs(t - tl - Ts) > 1e-6 * Ts:  # a gap or a repeat: the window must be uniform
        ist[NY] = 0
        ist[NU] = 0
    elif ist[NY] > 0:  # the input held since the last stored sample
        applied = last if math.isnan(u_prev) else u_prev
        if not math.isfinite(applied):
            applied = last
        buf[ou + ist[WU]] = applied
        buf[ou + ist[WU] + nw] = applied
        w = ist[WU] + 1  # ring heads wrap by a compare, not an integer division (as % would)
        ist[WU] = 0 if w >= nw else w
        ist[NU] = min(ist[NU] + 1, nw)
    buf[T_LAST] = t
    if not math.isfinite(y):
        ist[NY] = 0
        ist[NU] = 0
        return last
    e = y - y_ref
    # rings doubled: value j sits at j and j + size, so the oldest-first window is one slice
    buf[oy + ist[WY]] = y
    buf[oy + ist[WY] + nw + 1] = y
    g = y_ref_dot - Kp * e
    buf[og + ist[WY]] = g
    buf[og + ist[WY] + nw + 1] = g
    w = ist[WY] + 1
    ist[WY] = 0 if w > nw else w
    ist[NY] = min(ist[NY] + 1, nw + 1)
    m = ist[NU]
    if m < 2:
        buf[F_EST] = math.nan
        return last  # D_init at start-up; the held D after a restart
    sy = ist[WY] - ist[NY]  # (head - count) mod (nw + 1), and mod nw: both differences lie above -size
    sy = oy + (sy + nw + 1 if sy < 0 else sy)
    su = ist[WU] - m
    su = ou + (su + nw if su < 0 else su)
    if closed_loop:
        sg = sy - oy + og
        inner = 0.0
        for j in range(1, m):
            inner += buf[sg + j]
        usum = 0.0
        for j in range(m):
            usum += buf[su + j]
        F = (0.5 * (buf[sg] + buf[sg + m]) + inner - a * usum) / m
    else:
        if ist[WM] != m:
            fill_weights(m, Ts, trapezoid, buf[oc:oc + m + 1], buf[od:od + m])
            ist[WM] = m
        F = window_estimate(buf, sy, buf, su, m, a, Ts, buf, oc, buf, od)
    buf[F_EST] = F
    last = clip(-(F - y_ref_dot + Kp * e) / a, last, D_min, D_max)
    buf[LAST] = last
    return last


def window(tau: object, Ts: float) -> int:
    """The window tau / Ts as a whole number of intervals in [2, MAX_WINDOW]; TypeError / ValueError otherwise.

    Parameters
    ----------
    tau : float
        Estimation window [h].
    Ts : float
        Sampling period [h].
    """
    tau = checks.positive("tau", tau, "h")
    n = tau / Ts
    if n > MAX_WINDOW:
        raise ValueError(f"tau / Ts = {n:.3g} samples; the window may hold at most {MAX_WINDOW}")
    n = round(n)
    if n < 2 or abs(n * Ts - tau) > 1e-6 * tau:
        raise ValueError(f"tau must be a whole number >= 2 of sampling periods Ts = {Ts:g} h, got tau = {tau!r} h")
    return n


class ModelFreeController:
    """Intelligent proportional (iP) controller on y' = F + a u, u = D.

    Parameters
    ----------
    a : float
        Input gain of the ultra-local model [kg m^-3] (kg m^-3 h^-1 per h^-1 of D), != 0
        (default ``config`` ``model-free.a``, -0.2: the paper's 0.2 with the sign of dy'/dD = -X; see the
        module docstring).
    Kp : float, optional
        Proportional gain [h^-1], > 0 (default ``model-free.Kp``, the paper's 5).
    tau : float, optional
        Estimation window [h], >= 2 Ts (default ``model-free.tau``, the paper's 15 Ts = 1.5 h); a whole number
        of samples.
    Ts : float, optional
        Sampling period [h], > 0 (default ``loop.Ts``, the paper's 0.1 h = 6 min).
    quadrature : {"simpson", "trapezoid"}
        Quadrature of the window integral (algebraic estimator).
    estimator : {"algebraic", "closed-loop"}
        Form of the estimator of F.
    bounds : Bounds, optional
        Actuator bounds [h^-1] (default 0 <= D <= 0.5).
    D_init : float, optional
        Output while the window holds fewer than 2 intervals [h^-1]; default D_min.

    Attributes
    ----------
    F_est : float
        The last estimate of F [kg m^-3 h^-1] (nan before the first one).

    Examples
    --------
    >>> from pbrlab.control import Sample
    >>> c = ModelFreeController()
    >>> [c.step(Sample(t=0.1 * k, y=0.2, y_ref=0.17)) for k in range(2)]  # start-up: D_init [h^-1]
    [0.0, 0.0]
    """

    diagnostics = ("F_est",)

    def __init__(self, a: float | None = None, Kp: float | None = None, tau: float | None = None,
                 Ts: float | None = None, quadrature: str = "simpson", estimator: str = "algebraic",
                 bounds: Bounds | None = None, D_init: float | None = None) -> None:
        self.a = checks.nonzero("a", config.get("model-free.a", a), "kg m^-3")
        self.Kp = checks.positive("Kp", config.get("model-free.Kp", Kp), "h^-1")
        self.Ts = checks.positive("Ts", config.get("loop.Ts", Ts), "h")
        self.n = window(config.get("model-free.tau", tau), self.Ts)
        self.tau = self.n * self.Ts
        self.quadrature = checks.choice("quadrature", quadrature, QUADRATURES)
        self.estimator = checks.choice("estimator", estimator, ESTIMATORS)
        if bounds is not None and not isinstance(bounds, Bounds):
            raise TypeError(f"bounds must be a pbrlab.control.Bounds, got {checks.show(bounds)}")
        self.bounds = bounds if bounds is not None else Bounds()
        self.D_init = self.bounds.clip(self.bounds.D_min if D_init is None else checks.real("D_init", D_init, "h^-1"),
                                       self.bounds.D_min)
        self._ist, self._buf = new_state(self.n, self.D_init)

    @property
    def F_est(self) -> float:
        """The last estimate of F [kg m^-3 h^-1] (nan before the first one)."""
        return float(self._buf[F_EST])

    def reset(self) -> None:
        """Empty the window and return to start-up."""
        reset_state(self._ist, self._buf, self.D_init)

    def step(self, sample: Sample) -> float:
        """D [h^-1] for one measurement sample.

        Parameters
        ----------
        sample : Sample
            The measurement (t [h], y [kg m^-3], y_ref [kg m^-3], ...).
        """
        u_prev = math.nan if sample.u_prev is None else float(sample.u_prev)
        b = self.bounds
        return ip_step(self._ist, self._buf, self.n, float(sample.y), float(sample.t), u_prev, float(sample.y_ref),
                       float(sample.y_ref_dot), self.a, self.Kp, self.Ts, self.n, self.quadrature == "trapezoid",
                       self.estimator == "closed-loop", b.D_min, b.D_max)


# -- the law ---------------------------------------------------------------------------------------------
@nb.njit(**JIT)
def ip_law_step(fs, ist, fp, ip, y, t, u_prev, q0, y_ref, y_ref_dot, Ts, D_min, D_max):
    """:func:`ip_step` in the law signature (:mod:`pbrlab.control.law`): fs the float state of a window of
    ip[0] intervals, ist the int state; fp = [a, Kp], ip = [window, trapezoid, closed-loop]."""
    return ip_step(ist, fs, ip[0], y, t, u_prev, y_ref, y_ref_dot, fp[0], fp[1], Ts, ip[0], ip[1] != 0, ip[2] != 0,
                   D_min, D_max)


@nb.njit(**JIT)
def ip_law_reset(fs, ist, fp, ip, D_init):
    """Start-up state (:func:`reset_state`) holding D_init [h^-1]."""
    reset_state(ist, fs, D_init)


def _pack_controller(c: object) -> Packed | None:
    if type(c) is not ModelFreeController:
        return None
    return one_run([c.a, c.Kp], [c.n, c.quadrature == "trapezoid", c.estimator == "closed-loop"],
                   buffer_size(c.n), N_INT, c.D_init)


def _pack_columns(columns, Ts, n, D_init) -> Packed:
    tau = np.asarray(columns["tau"], float)
    steps = tau / Ts
    nwin = np.rint(np.minimum(steps, MAX_WINDOW + 1)).astype(np.int64)
    ok = (nwin >= 2) & (nwin <= MAX_WINDOW) & (np.abs(nwin * Ts - tau) <= 1e-6 * np.abs(tau))
    if not ok.all():
        raise ValueError(f"run column 'tau': {checks.show(tau[~ok][0])} is not allowed; tau must be a whole number "
                         f"from 2 to {MAX_WINDOW} of Ts = {Ts:g} h")
    nwin = np.minimum(nwin, max(n, 2))  # a window longer than the run never evicts a sample: n behaves as more
    N = tau.size
    ip = np.stack([nwin, np.asarray(columns["quadrature"]) == "trapezoid",
                   np.asarray(columns["estimator"]) == "closed-loop"], axis=1).astype(np.int64).reshape(N, 3)
    fp = np.stack([np.asarray(columns["a"], float), np.asarray(columns["Kp"], float)], axis=1).reshape(N, 2)
    return Packed(fp, ip, 3 + 8 * nwin + 5, np.full(N, N_INT, np.int64), D_init)


def ip_controller_tf(a: float, Kp: float, n: int, Ts: float, quadrature: str = "simpson"):
    """(num, den) of the iP's C(z) with a full window of n intervals (dD = C dy), descending powers of z.

    Parameters
    ----------
    a : float
        Input gain [kg m^-3], != 0.
    Kp : float
        Gain [h^-1], > 0.
    n : int
        Window (intervals), >= 1.
    Ts : float
        Sampling period [h], > 0.
    quadrature : {"simpson", "trapezoid"}
        Quadrature of the window integral.
    """
    a, Kp = checks.nonzero("a", a, "kg m^-3"), checks.positive("Kp", Kp, "h^-1")
    n, Ts = checks.integer("n", n, low=1, high=MAX_WINDOW), checks.positive("Ts", Ts, "h")
    c, d = estimator_weights(n, Ts, checks.choice("quadrature", quadrature, QUADRATURES))
    g = 6.0 / (n * Ts) ** 3
    num = g * c[::-1]
    num[0] -= Kp
    den = np.concatenate([[a], -a * g * d[::-1]])
    return num, den


def ip_linearization(q0: float, y_ref: float, Ts: float, plant_mu, a: float | None = None, Kp: float | None = None,
                     tau: float | None = None, quadrature: str = "simpson"):
    """(X = y_ref, num, den, tunings) of the iP with its full window at X = y_ref.

    Parameters
    ----------
    q0 : float
        Light [µmol m^-2 s^-1] (unused: the iP knows no model).
    y_ref : float
        Reference [kg m^-3].
    Ts : float
        Sampling period [h].
    plant_mu : callable
        mu(X) of the plant [h^-1] (unused).
    a, Kp, tau : float, optional
        Tunings [kg m^-3], [h^-1], [h].
    quadrature : {"simpson", "trapezoid"}
        Quadrature of the window integral.
    """
    a = checks.nonzero("a", config.get("model-free.a", a), "kg m^-3")
    Kp = checks.positive("Kp", config.get("model-free.Kp", Kp), "h^-1")
    n = window(config.get("model-free.tau", tau), Ts)
    num, den = ip_controller_tf(a, Kp, n, Ts, quadrature)
    return y_ref, num, den, {"a": a, "Kp": Kp, "tau": n * Ts}


LAW = Law(
    name="model-free", description="intelligent proportional controller with the algebraic estimator of F (eq. 15)",
    params=(Tuning("a", -0.2, "kg m^-3", "nonzero", "--a",
                   "input gain a of the iP's ultra-local model dy/dt = F + a D"),
            Tuning("Kp", 5.0, "h^-1", "positive", "--Kp", "proportional gain of the iP"),
            Tuning("tau", 1.5, "h", "positive", "--tau", "estimation window of the iP (a whole number >= 2 of Ts)")),
    cls=ModelFreeController, step=ip_law_step, reset=ip_law_reset, n_fp=2, n_ip=3,
    pack_controller=_pack_controller, pack_columns=_pack_columns,
    options={"quadrature": QUADRATURES, "estimator": ESTIMATORS}, diagnostic=("F_est", F_EST),
    settings=lambda c: {"a": c.a, "Kp": c.Kp, "tau": c.tau, "quadrature": c.quadrature, "estimator": c.estimator},
    linearization=ip_linearization)
"""The iP as a controller kind."""
