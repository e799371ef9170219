"""A model-free productivity optimizer: extremum seeking on the iP's setpoint, one trial per period of the light.

Like the iP (:mod:`pbrlab.control.model_free`) this module knows no growth model: it sees y, the D
applied, the measured light q0 and the time of each sample, and it drives the culture towards the
largest net production (biomass harvested plus biomass gained).

The setpoint
------------
An iP (the one compiled step of :mod:`pbrlab.control.model_free`) holds y on the setpoint

    x_s(t) = theta (1 + q0(t) / q_scale),

a denser culture under more light: the shape in q0 is fixed by the tuning ``q_scale`` (the light at
which the setpoint is twice its value in the dark, 1000 µmol m^-2 s^-1 by default), the scale theta
[kg m^-3] is what the optimizer learns. theta starts from the reference of the first good sample:
theta_0 = y_ref / (1 + q0 / q_scale), so that x_s = y_ref there; later references are not read. Light
that is not measured (nan) counts as 0: the optimizer then seeks the best constant setpoint.

Why over days
-------------
The optimum of the growth rate in X is flat (10 % off X* costs some 0.6 % of the rate on the plant of
Table 1), so under 1 % measurement noise no gradient in X can be read from the iP's own estimate of
the rate within hours. The net production of a whole period of the light is read far better (the
harvest sum_k D y Ts averages the noise, the change of X is the difference of two means of y). So
each period is one trial of theta (iteration-domain extremum seeking):

* The periods start at b_k = t_0 + w + k P (P the tuning ``es_period``, 24 h by default; w = P / 8;
  t_0 the first good sample). The net production of period k is

      J_k = sum D_{j} (y_j + y_{j+1}) / 2 (t_{j+1} - t_j) + ybar(b_{k+1}) - ybar(b_k)  [kg m^-3],

  the trapezoid of the harvest over [b_k, b_k+1) (D the applied D, y the last good sample where one
  is missing) and ybar(b) the mean of the good samples of [b - w, b) (the first one: the first w hours
  of the run, all windows at the same phase of the light).
* At b_k+1, with phi = ln theta of the last two periods, the secant of the relative production
      g = (J_k - J_{k-1}) / ((|J_k| + |J_{k-1}|) / 2) / (phi_k - phi_{k-1})
  (d ln J / d ln theta) moves phi by ``es_gain`` g, whose size is held between ln(1 + ``es_min_step``)
  (the least step: the search never stops probing) and ln(1 + ``es_step``). The first move, when there
  is no secant yet (or after a period without a good measurement), repeats the last step (up by
  ``es_step`` at the first one: a higher setpoint dilutes less, the safe side).
* theta stays within a factor :data:`THETA_RANGE` of theta_0.

A gap in the samples that passes over the start of a period voids the measurement of the period under
way and of the next (the search then starts again with a probe); a sample whose time goes back, or
jumps by more than a period, adds no harvest; a non-finite y is left out of the
sums (and the iP holds its D, see there). The iP is given no derivative of the setpoint (y_ref' = 0:
the light is measured, not its rate), and a negative light counts as 0.

One compiled step
-----------------
:func:`es_law_step` (the law signature of :mod:`pbrlab.control.law`) does the bookkeeping and calls the
iP's :func:`~pbrlab.control.model_free.ip_step`; :class:`ExtremumSeekingController` and the compiled
engine both call it, so the two give the same bits.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import checks, config
from .. import jit as nb
from .base import JIT, Bounds, Sample
from .law import Law, Packed, Tuning, one_run
from .model_free import LAST, N_INT, buffer_size, ip_step, reset_state, window
from .model_free import LAW as IP_LAW
from .model_free import _pack_columns as _ip_pack_columns

NAME = "extremum-seeking"
THETA_RANGE = 10.0
"""theta stays within theta_0 / THETA_RANGE and theta_0 THETA_RANGE (a factor)."""
MAX_STEP = 1.0
"""Largest ``es_step``: the setpoint at most doubles or halves from one period to the next (a fraction)."""
MAX_PERIOD = 10_000.0
"""Longest ``es_period`` [h]."""
WINDOW = 8
"""The mean of y at a period's start is taken over its last es_period / WINDOW hours (a count)."""
MIN_SAMPLES = 8
"""es_period must hold at least this many sampling periods (a count): a window of at least one sample."""

# float state of the optimizer (the iP's follows from N_FS): time of the first good sample, ln theta now,
# ln theta_0, ln theta of the last measured period, its production, the last production measured, the
# last step, the harvest and the sum of y of the period under way, the mean of y at its start, the last
# sample's time, y and light, the setpoint
T0, PHI, PHI0, PHI_PREV, J_PREV, J_LAST, STEP, HARVEST, YSUM, YBAR, T_LAST, Y_LAST, Q_LAST, SETPOINT = range(14)
N_FS = 14
# int state: periods begun (boundaries passed), good samples in the window under way
DAY, NSUM = range(2)
N_IS = 2
# float parameters
A, KP, Q_SCALE, PERIOD, GAIN, STEP_MAX, STEP_MIN = range(7)


@nb.njit(**JIT)
def es_law_reset(fs, ist, fp, ip, D_init):
    """Start-up state: nothing measured, the iP holding D_init [h^-1]."""
    for j in range(N_FS):
        fs[j] = math.nan
    ist[DAY] = 0
    ist[NSUM] = 0
    reset_state(ist[N_IS:], fs[N_FS:], D_init)


@nb.njit(**JIT)
def _close_period(fs, ist, fp, day):
    """The sample at which ``day`` periods have begun: measure the period that ended, move ln theta."""
    ybar = fs[YSUM] / ist[NSUM] if ist[NSUM] > 0 else fs[Y_LAST]
    J = math.nan
    if day == ist[DAY] + 1 and ist[DAY] >= 1:
        J = fs[HARVEST] + ybar - fs[YBAR]
    fs[J_LAST] = J
    if ist[DAY] >= 1 and math.isfinite(J):  # a period was measured: theta moves
        lo, hi = math.log1p(fp[STEP_MIN]), math.log1p(fp[STEP_MAX])
        step = fs[STEP] if math.isfinite(fs[STEP]) else hi  # no secant yet: the last step again
        if math.isfinite(fs[J_PREV]) and fs[PHI] != fs[PHI_PREV]:
            scale = max(0.5 * (abs(J) + abs(fs[J_PREV])), 1e-12)
            step = fp[GAIN] * (J - fs[J_PREV]) / scale / (fs[PHI] - fs[PHI_PREV])
        size = min(max(abs(step), lo), hi)
        step = size if step >= 0.0 else -size
        span = math.log(THETA_RANGE)
        phi = min(max(fs[PHI] + step, fs[PHI0] - span), fs[PHI0] + span)
        fs[PHI_PREV] = fs[PHI]
        fs[J_PREV] = J
        fs[STEP] = step if phi != fs[PHI] else -step  # held at the end of the range: the next probe turns back
        fs[PHI] = phi
    elif ist[DAY] >= 1:  # no measurement: theta holds, and the next one has no secant
        fs[J_PREV] = math.nan
    fs[YBAR] = ybar if day == ist[DAY] + 1 else math.nan
    fs[HARVEST] = 0.0
    fs[YSUM] = 0.0
    ist[NSUM] = 0
    ist[DAY] = day


@nb.njit(**JIT)
def es_law_step(fs, ist, fp, ip, y, t, u_prev, q0, y_ref, y_ref_dot, Ts, D_min, D_max):
    """One sample (the law signature of :mod:`pbrlab.control.law`): bookkeeping, then the iP on x_s.

    Parameters
    ----------
    fs : ndarray of float, shape (N_FS + the iP's float state,)
        The optimizer's float state (theta's log, sums of the period [kg m^-3], times [h]) then the iP's; updated.
    ist : ndarray of int, shape (N_IS + the iP's int state,)
        The optimizer's int state (period index, sample counts) then the iP's; updated.
    fp : ndarray of float, shape (7,)
        ``[a, Kp, q_scale, es_period, es_gain, es_step, es_min_step]``: the iP's a [kg m^-3] and Kp [h^-1],
        q_scale [µmol m^-2 s^-1], es_period [h], es_gain [dimensionless], es_step and es_min_step [fractions of
        the setpoint].
    ip : ndarray of int
        The iP's integer parameters: intervals of its window (tau / Ts, a count), quadrature (1: trapezoid), closed loop
        (0 or 1).
    y : float
        Measured biomass [kg m^-3] (nan: missing).
    t : float
        Sample time [h].
    u_prev : float
        D applied over the last interval [h^-1] (nan at the start).
    q0 : float
        Measured incident light [µmol m^-2 s^-1] (nan: not measured, counts as 0).
    y_ref : float
        Reference [kg m^-3]: read once, at the first good sample, for theta_0.
    y_ref_dot : float
        Its rate [kg m^-3 h^-1]: not read (the iP gets 0).
    Ts : float
        Sampling period [h].
    D_min, D_max : float
        Bounds of D [h^-1].

    Returns
    -------
    float
        The dilution rate D to apply [h^-1].
    """
    ipf = fs[N_FS:]
    ipi = ist[N_IS:]
    if math.isfinite(q0):
        fs[Q_LAST] = max(q0, 0.0)
    good = math.isfinite(y) and math.isfinite(t)
    if math.isnan(fs[T0]):
        if not (good and math.isfinite(y_ref) and y_ref > 0.0):
            return ipf[LAST]  # nothing to start from: the iP's start-up D
        q = fs[Q_LAST] if math.isfinite(fs[Q_LAST]) else 0.0
        fs[T0] = t
        fs[PHI] = math.log(y_ref / (1.0 + q / fp[Q_SCALE]))
        fs[PHI0] = fs[PHI]
        fs[HARVEST] = 0.0
        fs[YSUM] = 0.0
        fs[T_LAST] = t
        fs[Y_LAST] = y
    elif math.isfinite(t):
        P = fp[PERIOD]
        dt = t - fs[T_LAST]
        if 0.0 < dt <= P:  # a step back or a jump of more than a period harvests nothing (the clock resyncs)
            u = u_prev if math.isfinite(u_prev) else ipf[LAST]
            y_now = y if good else fs[Y_LAST]
            fs[HARVEST] += u * 0.5 * (fs[Y_LAST] + y_now) * dt
        fs[T_LAST] = t
        periods = (t - fs[T0] - P / WINDOW) / P + 1e-9
        if periods < 1e15:  # a clock gone wild is no period's end (and the int stays defined)
            day = int(math.floor(periods)) + 1
            if day > ist[DAY]:
                _close_period(fs, ist, fp, day)
        if good:
            fs[Y_LAST] = y
    if good and t - fs[T0] >= ist[DAY] * fp[PERIOD] - 1e-9 * fp[PERIOD]:
        fs[YSUM] += y
        ist[NSUM] += 1
    q = fs[Q_LAST] if math.isfinite(fs[Q_LAST]) else 0.0
    xs = math.exp(fs[PHI]) * (1.0 + q / fp[Q_SCALE])
    fs[SETPOINT] = xs
    nw = ip[0]
    return ip_step(ipi, ipf, nw, y, t, u_prev, xs, 0.0, fp[A], fp[KP], Ts, nw, ip[1] != 0, ip[2] != 0, D_min, D_max)


def _check_es(es_period: Any, es_step: Any, es_min_step: Any, Ts: float) -> tuple:
    """es_period [h], es_step and es_min_step (fractions) checked beyond their rules, scalars or arrays of runs
    (ValueError naming the first that breaks its range)."""
    rule = checks.reals if any(np.ndim(v) for v in (es_period, es_step, es_min_step)) else checks.real
    P = rule("es_period", es_period, "h", low=MIN_SAMPLES * Ts, high=MAX_PERIOD)
    step = rule("es_step", es_step, "fraction of the setpoint", low=0.0, low_open=True, high=MAX_STEP)
    least = rule("es_min_step", es_min_step, "fraction of the setpoint", low=0.0, low_open=True)
    over = np.asarray(least > step)
    if over.any():
        lo, hi = (float(np.broadcast_to(v, over.shape)[over].flat[0]) for v in (least, step))
        raise ValueError(f"es_min_step must be at most es_step, got {checks.show(lo)} > {checks.show(hi)}")
    return P, step, least


class ExtremumSeekingController:
    """Extremum seeking of net production on the setpoint of an iP (module docstring).

    Parameters
    ----------
    q_scale : float, optional
        Light at which the setpoint is twice its value in the dark [µmol m^-2 s^-1], > 0 (default ``config``
        ``extremum-seeking.q_scale``, 1000).
    es_period : float, optional
        Period of the light, one trial of theta each [h], at least 8 Ts (default 24).
    es_gain : float, optional
        Step of ln theta per unit of d ln J / d ln theta [dimensionless], > 0 (default 0.5).
    es_step : float, optional
        Largest change of theta from one period to the next [fraction of the setpoint], in (0, 1] (default 0.25).
    es_min_step : float, optional
        Least change [fraction of the setpoint], in (0, es_step] (default 0.05).
    a, Kp, tau : float, optional
        The iP's tunings [kg m^-3], [h^-1], [h] (defaults ``extremum-seeking.a``, ``.Kp``, ``.tau``: the values
        of the iP's, -0.2, 5 and 1.5).
    Ts : float, optional
        Sampling period [h] (default ``loop.Ts``).
    bounds : Bounds, optional
        Actuator bounds [h^-1] (default 0 <= D <= 0.5).
    D_init : float, optional
        D before the iP has a window [h^-1]; default D_min.

    Attributes
    ----------
    setpoint : float
        The setpoint x_s of the last sample [kg m^-3] (nan before the first good one).
    theta : float
        The scale theta applied now [kg m^-3].
    production : float
        Net production of the last period measured [kg m^-3] (nan before one).

    Examples
    --------
    >>> from pbrlab.control import Sample
    >>> c = ExtremumSeekingController()
    >>> [c.step(Sample(t=0.1 * k, y=0.2, y_ref=0.22, q0=100.0)) for k in range(2)], round(c.setpoint, 4)
    ([0.0, 0.0], 0.22)
    """

    diagnostics = ("setpoint",)

    def __init__(self, q_scale: float | None = None, es_period: float | None = None, es_gain: float | None = None,
                 es_step: float | None = None, es_min_step: float | None = None, a: float | None = None,
                 Kp: float | None = None, tau: float | None = None, Ts: float | None = None,
                 bounds: Bounds | None = None, D_init: float | None = None) -> None:
        def get(name, value):
            return config.get(f"{NAME}.{name}", value)

        self.Ts = checks.positive("Ts", config.get("loop.Ts", Ts), "h")
        self.q_scale = checks.positive("q_scale", get("q_scale", q_scale), "µmol m^-2 s^-1")
        self.es_gain = checks.positive("es_gain", get("es_gain", es_gain), "dimensionless")
        self.es_period, self.es_step, self.es_min_step = (float(v) for v in _check_es(
            get("es_period", es_period), get("es_step", es_step), get("es_min_step", es_min_step), self.Ts))
        self.a = checks.nonzero("a", get("a", a), "kg m^-3")
        self.Kp = checks.positive("Kp", get("Kp", Kp), "h^-1")
        self.n = window(get("tau", tau), self.Ts)
        self.tau = self.n * self.Ts
        if bounds is not None and not isinstance(bounds, Bounds):
            raise TypeError(f"bounds must be a pbrlab.control.Bounds, got {checks.show(bounds)}")
        self.bounds = bounds if bounds is not None else Bounds()
        self.D_init = self.bounds.clip(self.bounds.D_min if D_init is None else checks.real("D_init", D_init, "h^-1"),
                                       self.bounds.D_min)
        self._fp = np.array([self.a, self.Kp, self.q_scale, self.es_period, self.es_gain, self.es_step,
                             self.es_min_step])
        self._ip = np.array([self.n, 0, 0], np.int64)
        self._fs = np.zeros(N_FS + buffer_size(self.n))
        self._is = np.zeros(N_IS + N_INT, np.int64)
        self.reset()

    @property
    def setpoint(self) -> float:
        """The setpoint x_s of the last sample [kg m^-3] (nan before the first good one)."""
        return float(self._fs[SETPOINT])

    @property
    def theta(self) -> float:
        """The scale theta applied now [kg m^-3] (nan before the first good sample)."""
        return float(math.exp(self._fs[PHI]))

    @property
    def production(self) -> float:
        """Net production of the last period measured [kg m^-3] (nan before one)."""
        return float(self._fs[J_LAST])

    def reset(self) -> None:
        """Forget everything (as at t = 0)."""
        es_law_reset(self._fs, self._is, self._fp, self._ip, self.D_init)

    def step(self, sample: Sample) -> float:
        """D [h^-1] for one measurement sample.

        Parameters
        ----------
        sample : Sample
            The measurement (t [h], y [kg m^-3], y_ref [kg m^-3] (read at the first good sample only),
            q0 [µmol m^-2 s^-1], u_prev [h^-1]).
        """
        u_prev = math.nan if sample.u_prev is None else float(sample.u_prev)
        b = self.bounds
        return es_law_step(self._fs, self._is, self._fp, self._ip, float(sample.y), float(sample.t), u_prev,
                           float(sample.q0), float(sample.y_ref), float(sample.y_ref_dot), self.Ts, b.D_min, b.D_max)


def _pack_controller(c: object) -> Packed | None:
    if type(c) is not ExtremumSeekingController:
        return None
    return one_run(c._fp, c._ip, N_FS + buffer_size(c.n), N_IS + N_INT, c.D_init)


def _pack_columns(columns, Ts, n, D_init) -> Packed:
    N = D_init.size
    inner = _ip_pack_columns({"a": columns["a"], "Kp": columns["Kp"], "tau": columns["tau"],
                              "quadrature": np.full(N, "simpson"), "estimator": np.full(N, "algebraic")},
                             Ts, n, D_init)
    try:
        _check_es(columns["es_period"], columns["es_step"], columns["es_min_step"], Ts)
    except ValueError as exc:
        raise ValueError(f"run column {exc}".replace("every entry of ", "")) from None
    own = np.stack([np.asarray(columns[k], float) for k in ("q_scale", "es_period", "es_gain", "es_step",
                                                            "es_min_step")], axis=1).reshape(N, 5)
    return Packed(np.concatenate([inner.fp, own], axis=1), inner.ip, N_FS + inner.n_fs,
                  np.full(N, N_IS + N_INT, np.int64), D_init)


LAW = Law(
    name=NAME, description="extremum seeking of net production on the setpoint of an iP, one trial per day",
    params=(Tuning("q_scale", 1000.0, "µmol m^-2 s^-1", "positive", "--q-scale",
                   "light at which the optimizer's setpoint is twice its value in the dark"),
            Tuning("es_period", 24.0, "h", "positive", "--es-period",
                   "period of the light: one trial of the setpoint's scale each"),
            Tuning("es_gain", 0.5, "dimensionless", "positive", "--es-gain",
                   "step of the log of the setpoint's scale per unit of d ln(production) / d ln(scale)"),
            Tuning("es_step", 0.25, "fraction of the setpoint", "positive", "--es-step",
                   "largest change of the setpoint's scale from one period to the next (at most 1)"),
            Tuning("es_min_step", 0.05, "fraction of the setpoint", "positive", "--es-min-step",
                   "least change of the setpoint's scale from one period to the next (at most es_step)"),
            *IP_LAW.params),
    cls=ExtremumSeekingController, step=es_law_step, reset=es_law_reset, n_fp=7, n_ip=3,
    pack_controller=_pack_controller, pack_columns=_pack_columns, diagnostic=("setpoint", SETPOINT),
    settings=lambda c: {"q_scale": c.q_scale, "es_period": c.es_period, "es_gain": c.es_gain, "es_step": c.es_step,
                        "es_min_step": c.es_min_step, "a": c.a, "Kp": c.Kp, "tau": c.tau})
"""Extremum seeking on the iP's setpoint as a controller kind."""

__all__ = ["LAW", "MAX_PERIOD", "MAX_STEP", "NAME", "THETA_RANGE", "ExtremumSeekingController"]
