"""Performance figures of a closed-loop run, per run and per constant-reference phase.

All figures are computed on the *true* biomass X (the simulator knows it), not on the
noisy measurement, with the error e = X - y_ref:

* ``IAE`` = int |e| dt [kg m^-3 h], ``ISE`` = int e^2 dt [kg^2 m^-6 h] (trapezoid on the samples);
* ``offset`` = mean e over the last 5 h of the phase [kg m^-3]; ``offset_pct`` = the mean of
  100 e/y_ref there (100 offset/y_ref for a constant reference);
* ``reach_time``: first time after the phase start with |e| <= 2 % of y_ref [h];
  ``settling_time``: time after which |e| stays within 2 % of y_ref to the phase end [h]
  (nan if it never does);
* ``overshoot_pct``: largest excursion past the reference, in % of the initial error
  |e(start)|; defined only for a phase that starts with a step, |e(start)| > 10 % of y_ref
  (nan otherwise: relative to a small initial error it would measure noise);
* ``total_variation_D`` = sum |D_k+1 - D_k| [h^-1], actuator wear;
* ``time_at_bound`` [h]: time with D on D_min or D_max;
* ``harvested`` = int D X dt [kg m^-3] (biomass taken out per m^3 of reactor),
  ``productivity`` = harvested / phase length [kg m^-3 h^-1];
* ``batch_time`` [h, whole run only]: length of the initial stretch with D = D_min;
* ``washout``: X fell below ``washout_threshold`` (default 0.01 kg m^-3);
* ``q_led_mean`` [µmol m^-2 s^-1, whole run only]: the mean LED light of a run with an LED (light as a second
  actuator), ``led_energy`` [kWh m^-2]: the electricity its LEDs drew over the run
  (:meth:`pbrlab.light_value.Prices.power` of the light, at the ``config`` ``light.efficiency``); both nan
  without an LED (:func:`led_figures`).

A phase owns the sample intervals that start in [t_start, t_end); a reference step at
a sampling instant belongs to the phase it starts. The run's integrals, pump movement
and harvest are the sums of its phases'.

One accumulator
---------------
The figures are formed by one compiled accumulator (:func:`acc_sample`,
:func:`acc_interval`, :func:`phase_figures`) driven sample by sample along a
:class:`Plan` of the phases: the batch engine drives it on the fly inside its time loop,
:func:`run_metrics` drives it over a stored trajectory (:func:`accumulate`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from . import config
from . import jit as nb
from .led_figures import led_figures, led_integral
from .trajectory import Trajectory

BAND = 0.02
"""Reach / settling band, a fraction of y_ref."""
STEP = 0.10
"""A phase "starts with a step" when |e(start)| exceeds this fraction of y_ref (overshoot defined)."""
LAST_HOURS = 5.0
"""Length of the window of the offset at the end of a phase [h]."""
WASHOUT_X = 0.01
"""X below which a culture counts as washed out [kg m^-3]."""
AT_BOUND_TOL = 1e-12
"""|D - bound| below which D counts as on a bound [h^-1]."""

_JIT = dict(cache=True, nogil=True, error_model="numpy")
# The per-sample accumulators are inlined (numba's IR inliner) into whatever drives them: a call of its own
# costs the increfs and decrefs of its array arguments at every sample, more than the figures' arithmetic.

# accumulator slots of one phase
(A_IAE, A_ISE, A_HARV, A_TV, A_BOUND, A_OFF, A_OFFP, A_NTAIL, A_RZERO, A_REACH, A_LASTOUT, A_E0, A_R0, A_OVER,
 A_XMIN) = range(15)
NACC = 15
# figures of one phase, in the order of PhaseMetrics after (start, end, y_ref)
(F_IAE, F_ISE, F_OFFSET, F_OFFSET_PCT, F_REACH, F_SETTLE, F_OVERSHOOT, F_TV, F_BOUND, F_HARV, F_PROD, F_WASHOUT,
 F_XMIN) = range(13)
NFIG = 13
# run-level slots
R_XMIN, R_BATCH, R_ACTIVE, R_XFINAL = range(4)
NRUN = 4


@nb.njit(inline="always", **_JIT)
def acc_start(A, j, x, r):
    """Open a phase (row j of the accumulators A) at its first sample: X [kg m^-3], reference r [kg m^-3]."""
    for s in range(NACC):
        A[j, s] = 0.0
    A[j, A_REACH] = math.nan
    A[j, A_LASTOUT] = -1.0
    A[j, A_E0] = x - r
    A[j, A_R0] = r
    A[j, A_OVER] = -math.inf
    A[j, A_XMIN] = math.inf


@nb.njit(inline="always", **_JIT)
def acc_sample(A, j, k, t_k, x, r, D, D_prev, jump, tail):
    """An event sample k at t_k [h] of the phase in row j of A; ``jump``: count |D - D_prev|; ``tail``: in the
    offset window. X, r [kg m^-3], D [h^-1]."""
    A[j, A_XMIN] = min(A[j, A_XMIN], x)
    e = x - r
    if jump:
        A[j, A_TV] += abs(D - D_prev)
    if tail:
        A[j, A_OFF] += e
        A[j, A_OFFP] += e / r
        A[j, A_NTAIL] += 1.0
        if r == 0.0:
            A[j, A_RZERO] = 1.0
    if abs(e) <= BAND * abs(r):
        if math.isnan(A[j, A_REACH]):
            A[j, A_REACH] = t_k
    else:
        A[j, A_LASTOUT] = k
    A[j, A_OVER] = max(A[j, A_OVER], -math.copysign(1.0, A[j, A_E0]) * e)


@nb.njit(inline="always", **_JIT)
def acc_interval(A, j, dt, x0, r0, x1, r1, D, D_min, D_max):
    """One sample interval of the phase in row j of A: X and reference at both ends [kg m^-3], D held [h^-1],
    length dt [h]."""
    ea, eb = x0 - r0, x1 - r1
    A[j, A_IAE] += 0.5 * (abs(ea) + abs(eb)) * dt
    A[j, A_ISE] += 0.5 * (ea * ea + eb * eb) * dt
    A[j, A_HARV] += D * 0.5 * (x0 + x1) * dt
    if abs(D - D_min) < AT_BOUND_TOL or abs(D - D_max) < AT_BOUND_TOL:
        A[j, A_BOUND] += 1.0


@nb.njit(inline="always", **_JIT)
def acc_run(R, g, k, t_k, x, D, D_min):
    """Run-level figures (row g of R) at sample k: least X, the end of the initial stretch at D_min (batch time),
    last X."""
    if k == 0:
        R[g, R_XMIN] = x
        R[g, R_ACTIVE] = 0.0
        R[g, R_BATCH] = math.nan
    R[g, R_XMIN] = min(R[g, R_XMIN], x)
    R[g, R_XFINAL] = x
    if R[g, R_ACTIVE] == 0.0 and abs(D - D_min) > AT_BOUND_TOL:
        R[g, R_ACTIVE] = 1.0
        R[g, R_BATCH] = t_k


@nb.njit(**_JIT)
def phase_figures(A, j, t, last_event, start, end, Ts, washout_x, out, o, p):
    """The figures of the closed phase in row j of A into out[o, p] (NFIG), F_* order."""
    n = A[j, A_NTAIL]
    out[o, p, F_IAE], out[o, p, F_ISE] = A[j, A_IAE], A[j, A_ISE]
    out[o, p, F_OFFSET] = A[j, A_OFF] / n if n > 0 else math.nan
    out[o, p, F_OFFSET_PCT] = 100.0 * A[j, A_OFFP] / n if (n > 0 and A[j, A_RZERO] == 0.0) else math.nan
    out[o, p, F_REACH] = A[j, A_REACH] - start
    lo = int(A[j, A_LASTOUT])
    out[o, p, F_SETTLE] = math.nan if lo == last_event else (0.0 if lo < 0 else t[lo + 1] - start)
    e0 = A[j, A_E0]
    out[o, p, F_OVERSHOOT] = (100.0 * max(0.0, A[j, A_OVER]) / abs(e0) if abs(e0) > STEP * abs(A[j, A_R0])
                              else math.nan)
    out[o, p, F_TV], out[o, p, F_BOUND], out[o, p, F_HARV] = A[j, A_TV], A[j, A_BOUND] * Ts, A[j, A_HARV]
    out[o, p, F_PROD] = A[j, A_HARV] / (end - start)
    out[o, p, F_WASHOUT] = 1.0 if A[j, A_XMIN] < washout_x else 0.0
    out[o, p, F_XMIN] = A[j, A_XMIN]


@dataclass(frozen=True)
class Plan:
    """Where each sample of a run stands in its phases: what the accumulator needs, built once per grid.

    Attributes
    ----------
    t : ndarray, shape (n+1,)
        Sampling instants [h].
    r : ndarray, shape (n+1,)
        Reference at each sample as its phase sees it [kg m^-3].
    r_next : ndarray, shape (n,)
        Reference the end of interval k is measured against (its phase's own) [kg m^-3].
    phase : ndarray of int, shape (n+1,)
        Phase of each event sample (-1: none).
    first : ndarray of bool, shape (n+1,)
        First sample of its phase.
    closes : ndarray of int, shape (n+1,)
        Phase whose end point this sample is, besides its own (-1: none).
    jump, tail : ndarray of bool, shape (n+1,)
        Count the pump's jump into this sample; sample in its phase's offset window.
    bounds : ndarray, shape (P, 4)
        Per phase: start [h], end [h], index of its last event sample, index of its end sample.
    """

    t: NDArray[np.float64]
    r: NDArray[np.float64]
    r_next: NDArray[np.float64]
    phase: NDArray[np.int64]
    first: NDArray[np.bool_]
    closes: NDArray[np.int64]
    jump: NDArray[np.bool_]
    tail: NDArray[np.bool_]
    bounds: NDArray[np.float64]

    @property
    def n_phases(self) -> int:
        """Number of phases P."""
        return int(self.bounds.shape[0])


def make_plan(t: NDArray, y_ref: NDArray, phases: Sequence[tuple[float, float]]) -> Plan:
    """The :class:`Plan` of phases ``[(start, end)]`` [h] on samples t [h] with reference y_ref [kg m^-3].

    Phases must be ordered and must not overlap (they may leave gaps); the reference is taken as
    continuous inside a phase, so a phase whose end is a step keeps the value before it.
    """
    t = np.asarray(t, dtype=float)
    y_ref = np.asarray(y_ref, dtype=float)
    n = t.size - 1
    tol = 1e-9 * (t[1] - t[0]) if n else 0.0
    r, r_next = y_ref.copy(), np.empty(max(n, 0))
    r_next[:] = y_ref[1:]
    phase = np.full(n + 1, -1, np.int64)
    closes = np.full(n + 1, -1, np.int64)
    first = np.zeros(n + 1, np.bool_)
    jump = np.zeros(n + 1, np.bool_)
    tail = np.zeros(n + 1, np.bool_)
    bounds = np.empty((len(phases), 4))
    prev_end = 0
    for p, (start, end) in enumerate(phases):
        if not end > start:
            raise ValueError(f"phase {p}: need end > start [h], got ({start!r}, {end!r})")
        i0 = int(np.searchsorted(t, start - tol))
        i1 = min(int(np.searchsorted(t, end - tol)), n)
        if i0 < prev_end or i0 >= i1:
            raise ValueError(f"phase {p} ({start:g}, {end:g}) h overlaps another or holds no sample interval")
        prev_end = i1
        last = i1 == n
        r_end = y_ref[i1] if last else y_ref[i1 - 1]
        r_next[i1 - 1] = r_end
        stop = i1 + 1 if last else i1
        phase[i0:stop] = p
        first[i0] = True
        if not last:
            closes[i1] = p
        k = np.arange(i0, stop)
        jump[i0:stop] = (k >= 1) & (k < i1)
        tail[i0:i1] = t[i0:i1] >= end - LAST_HOURS - tol
        bounds[p] = (start, end, stop - 1, i1)
    return Plan(t, r, r_next, phase, first, closes, jump, tail, bounds)


@nb.njit(inline="always", **_JIT)
def sample_at(k, t, r, phase, first, closes, jump, tail):
    """What the plan says of sample k, the same for every run: (t_k [h], r_k [kg m^-3], its phase, first of it,
    the phase it closes, jump counted, in the offset window). A driver of many runs reads it once per sample."""
    return t[k], r[k], phase[k], first[k], closes[k], jump[k], tail[k]


@nb.njit(inline="always", **_JIT)
def lane_sample(A, R, n_phases, g, k, x, D, D_prev, at, D_min):
    """Feed sample k of run g (X [kg m^-3], D [h^-1] chosen there, D_prev before it) to its accumulators: rows
    g n_phases .. g n_phases + n_phases - 1 of A (one per phase) and row g of R; ``at`` is :func:`sample_at` k."""
    t_k, r_k, p, fst, c, jmp, tl = at
    acc_run(R, g, k, t_k, x, D, D_min)
    j0 = g * n_phases
    if c >= 0:
        A[j0 + c, A_XMIN] = min(A[j0 + c, A_XMIN], x)
    if p >= 0:
        if fst:
            acc_start(A, j0 + p, x, r_k)
        acc_sample(A, j0 + p, k, t_k, x, r_k, D, D_prev, jmp, tl)


@nb.njit(inline="always", **_JIT)
def plan_sample(A, R, n_phases, g, k, x, D, D_prev, t, r, phase, first, closes, jump, tail, D_min):
    """Feed sample k of run g (X [kg m^-3], D [h^-1] chosen there, D_prev before it) to its accumulators
    (:func:`lane_sample` on :func:`sample_at` k)."""
    lane_sample(A, R, n_phases, g, k, x, D, D_prev, sample_at(k, t, r, phase, first, closes, jump, tail), D_min)


@nb.njit(inline="always", **_JIT)
def interval_at(k, t, r, r_next, phase):
    """What the plan says of interval k, the same for every run: (its phase, length [h], reference at its start and
    at its end [kg m^-3])."""
    return phase[k], t[k + 1] - t[k], r[k], r_next[k]


@nb.njit(inline="always", **_JIT)
def lane_interval(A, n_phases, g, x0, x1, D, at, D_min, D_max):
    """Feed an interval of run g (X at both ends [kg m^-3], D held [h^-1]; ``at`` is its :func:`interval_at`) to the
    accumulator of its phase (row g n_phases + phase of A)."""
    p, dt, r0, r1 = at
    if p >= 0:
        acc_interval(A, g * n_phases + p, dt, x0, r0, x1, r1, D, D_min, D_max)


@nb.njit(inline="always", **_JIT)
def plan_interval(A, n_phases, g, k, x0, x1, D, t, r, r_next, phase, D_min, D_max):
    """Feed interval k of run g (X at both ends [kg m^-3], D held [h^-1]) to the accumulator of its phase
    (:func:`lane_interval` on :func:`interval_at` k)."""
    lane_interval(A, n_phases, g, x0, x1, D, interval_at(k, t, r, r_next, phase), D_min, D_max)


@nb.njit(**_JIT)
def plan_figures(A, g, t, bounds, Ts, washout_x, out, o):
    """Close every phase of run g (rows g P .. of A): its figures into out[o, p] (NFIG)."""
    P = bounds.shape[0]
    for p in range(P):
        phase_figures(A, g * P + p, t, int(bounds[p, 2]), bounds[p, 0], bounds[p, 1], Ts, washout_x, out, o, p)


@nb.njit(**_JIT)
def accumulate(X, D, t, r, r_next, phase, first, closes, jump, tail, bounds, D_min, D_max, washout_x, out, run):
    """Drive the accumulator over a stored run: X, D (n+1) -> out (1, P, NFIG), run (1, NRUN)."""
    n = t.size - 1
    P = bounds.shape[0]
    A = np.zeros((P, NACC))
    for k in range(n + 1):
        plan_sample(A, run, P, 0, k, X[k], D[k], D[k - 1] if k > 0 else D[0], t, r, phase, first, closes, jump, tail,
                    D_min)
        if k < n:
            plan_interval(A, P, 0, k, X[k], X[k + 1], D[k], t, r, r_next, phase, D_min, D_max)
    plan_figures(A, 0, t, bounds, t[1] - t[0], washout_x, out, 0)


@dataclass(frozen=True)
class PhaseMetrics:
    """Figures of one constant-reference phase; see the module docstring for units."""

    start: float
    end: float
    y_ref: float
    IAE: float
    ISE: float
    offset: float
    offset_pct: float
    reach_time: float
    settling_time: float
    overshoot_pct: float
    total_variation_D: float
    time_at_bound: float
    harvested: float
    productivity: float
    washout: bool

    def to_dict(self) -> dict:
        """Plain dict (JSON-ready; nan stays float nan)."""
        return asdict(self)


@dataclass(frozen=True)
class RunMetrics:
    """Whole-run figures and the per-phase breakdown."""

    label: str
    scenario: str
    IAE: float
    ISE: float
    total_variation_D: float
    time_at_bound: float
    harvested: float
    productivity: float
    batch_time: float
    washout: bool
    phases: tuple[PhaseMetrics, ...]
    q_led_mean: float = math.nan
    led_energy: float = math.nan

    def to_dict(self) -> dict:
        """Plain dict with the phases as a list of dicts."""
        d = asdict(self)
        d["phases"] = [p.to_dict() for p in self.phases]
        return d


RUN_FIGURES = {
    "IAE": "kg m^-3 h", "ISE": "kg^2 m^-6 h", "offset": "kg m^-3", "offset_pct": "%",
    "reach_time": "h", "settling_time": "h", "total_variation_D": "h^-1", "time_at_bound": "h",
    "harvested": "kg m^-3", "productivity": "kg m^-3 h^-1", "batch_time": "h", "washout": "",
    "X_min": "kg m^-3", "X_final": "kg m^-3", "q_led_mean": "µmol m^-2 s^-1", "led_energy": "kWh m^-2",
}
"""Per-run figures of the batch engine and their units. IAE, ISE, pump movement, time at a bound,
harvest, productivity, batch time, washout and the LED's figures are whole-run figures as in :func:`run_metrics`;
``offset``, ``offset_pct``, ``reach_time`` and ``settling_time`` belong to the last phase."""


def whole_run(out: NDArray, run: NDArray, t: NDArray, washout_x: float = WASHOUT_X,
              led: NDArray | None = None) -> dict[str, NDArray]:
    """The :data:`RUN_FIGURES` of N runs from their phase figures ``out`` (N, P, NFIG) and ``run`` (N, NRUN).

    Whole-run integrals, pump movement and harvest are sums over the phases; t [h] gives the horizon; ``led`` (N,)
    is the integral of each run's LED light [µmol m^-2 s^-1 h] (nan, or None for all: no LED).
    """
    s = out.sum(axis=1)
    harvested = s[:, F_HARV]
    last = out[:, -1]
    batch = np.where(np.isnan(run[:, R_BATCH]), t[-1], run[:, R_BATCH])
    return {"IAE": s[:, F_IAE], "ISE": s[:, F_ISE], "offset": last[:, F_OFFSET], "offset_pct": last[:, F_OFFSET_PCT],
            "reach_time": last[:, F_REACH], "settling_time": last[:, F_SETTLE], "total_variation_D": s[:, F_TV],
            "time_at_bound": s[:, F_BOUND], "harvested": harvested, "productivity": harvested / (t[-1] - t[0]),
            "batch_time": batch, "washout": run[:, R_XMIN] < washout_x, "X_min": run[:, R_XMIN],
            "X_final": run[:, R_XFINAL], **dict(zip(("q_led_mean", "led_energy"), led_figures(
                np.full(run.shape[0], math.nan) if led is None else led, float(t[-1] - t[0]))))}


def _bound(settings, name: str) -> float:
    """The pump bound ``name`` [h^-1] a run recorded; the default of ``pbrlab.config`` where it recorded none
    (None, or nan: a live run's historian from before the bounds were recorded)."""
    v = settings.get(name) if hasattr(settings, "get") else None
    x = float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan
    return x if math.isfinite(x) else float(config.get(f"loop.{name}"))


def _figures(tr: Trajectory, phases: Sequence[tuple[float, float]],
             washout_threshold: float) -> tuple[NDArray, NDArray, Plan]:
    plan = make_plan(tr.t, tr.y_ref, phases)
    out = np.empty((1, plan.n_phases, NFIG))
    run = np.empty((1, NRUN))
    D_min, D_max = _bound(tr.settings, "D_min"), _bound(tr.settings, "D_max")
    accumulate(np.ascontiguousarray(tr.X, dtype=float), np.ascontiguousarray(tr.D, dtype=float), plan.t, plan.r,
               plan.r_next, plan.phase, plan.first, plan.closes, plan.jump, plan.tail, plan.bounds, D_min, D_max,
               float(washout_threshold), out, run)
    return out[0], run[0], plan


def _phase(row: NDArray, start: float, end: float, y_ref: float) -> PhaseMetrics:
    return PhaseMetrics(
        start=float(start), end=float(end), y_ref=float(y_ref), IAE=float(row[F_IAE]), ISE=float(row[F_ISE]),
        offset=float(row[F_OFFSET]), offset_pct=float(row[F_OFFSET_PCT]), reach_time=float(row[F_REACH]),
        settling_time=float(row[F_SETTLE]), overshoot_pct=float(row[F_OVERSHOOT]),
        total_variation_D=float(row[F_TV]), time_at_bound=float(row[F_BOUND]), harvested=float(row[F_HARV]),
        productivity=float(row[F_PROD]), washout=bool(row[F_WASHOUT]))


def run_metrics(tr: Trajectory, phases: Sequence[tuple[float, float]],
                washout_threshold: float = WASHOUT_X) -> RunMetrics:
    """Whole-run and per-phase figures of a trajectory; the run's integrals are sums over phases.

    Parameters
    ----------
    tr : Trajectory
        The run.
    phases : sequence of (start, end)
        Constant-reference phases [h], ordered and not overlapping, e.g. ``Scenario.phases()``.
    washout_threshold : float
        X below which the culture counts as washed out [kg m^-3].

    Returns
    -------
    RunMetrics
    """
    out, run, plan = _figures(tr, phases, washout_threshold)
    ph = tuple(_phase(out[p], a, b, plan.r[int(np.searchsorted(plan.t, a - 1e-9 * tr.Ts))])
               for p, (a, b) in enumerate(phases))
    led = np.array([math.nan if tr.q_led is None else led_integral(tr.q_led, tr.Ts)])
    w = whole_run(out[None], run[None], plan.t, washout_threshold, led)
    return RunMetrics(
        label=tr.label, scenario=tr.scenario, IAE=float(w["IAE"][0]), ISE=float(w["ISE"][0]),
        total_variation_D=float(w["total_variation_D"][0]), time_at_bound=float(w["time_at_bound"][0]),
        harvested=float(w["harvested"][0]), productivity=float(w["productivity"][0]),
        batch_time=float(w["batch_time"][0]), washout=bool(w["washout"][0]), phases=ph,
        q_led_mean=float(w["q_led_mean"][0]), led_energy=float(w["led_energy"][0]))
