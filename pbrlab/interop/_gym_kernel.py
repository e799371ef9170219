"""The episode tables and the compiled step of the Gymnasium envs (:mod:`pbrlab.interop.gym`, ``gym_vector``).

:func:`make_tables` samples the scenarios of a set of reactors on the grid and stage light of
:func:`pbrlab.simulate.case_of`; :class:`Reactors` holds N reactors' state and advances any subset of them
over one interval by pbrlab's one core (:mod:`pbrlab.core`), in compiled groups that share a scenario row
and a sample (:func:`plan_groups`, :func:`step_serial`, :func:`step_parallel`). Nothing here imports
gymnasium.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .. import jit as nb
from ..control import Bounds, LightBounds
from ..core import actuate, interval, interval_led, light_at, measure, no_figures
from ..loop import GROUP
from ..metrics import A_HARV, NACC, WASHOUT_X, acc_interval
from ..models import PlantParams
from ..models.backlight import back_light, oxygen_reading
from ..models.flow import scratch
from ..models.kernels import JIT, NPACK, pack
from ..sampling import sampling_grid
from ..scenarios import SCENARIOS, Scenario, get_scenario
from ..simulate import case_of

OBSERVATION = ("y", "q0", "y_ref", "time_of_day")
"""Names of the observation's entries (kg m^-3, µmol m^-2 s^-1, kg m^-3, h)."""
LED_OBSERVATION = "q_led"
"""Name of the observation's entry that an env with an LED adds after :data:`OBSERVATION`: the LED light applied
over the last interval [µmol m^-2 s^-1] (``q0`` is then the incident light, ambient + LED)."""

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Tables:
    """The sampled scenarios of a set of reactors, padded to the longest: row s is scenario ``names[s]``.

    Attributes
    ----------
    names : tuple of str
        Scenario labels.
    n : ndarray of int, shape (S,)
        Sample intervals of each scenario.
    q0, y_ref, y_ref_dot : ndarray, shape (S, n_max + 1)
        Light [µmol m^-2 s^-1], reference [kg m^-3] and its slope [kg m^-3 h^-1] at the samples.
    q_stage : ndarray, shape (S, n_max, L_max)
        Light at the RK4 half-substeps of each interval (the first ``n_stage[s]`` entries).
    n_stage : ndarray of int, shape (S,)
        2 n_sub + 1 of each scenario.
    h : ndarray, shape (S,)
        RK4 substep [h].
    X0 : ndarray, shape (S,)
        Scenario's initial biomass [kg m^-3].
    """

    names: tuple[str, ...]
    n: NDArray[np.int64]
    q0: Array
    y_ref: Array
    y_ref_dot: Array
    q_stage: Array
    n_stage: NDArray[np.int64]
    h: Array
    X0: Array


@functools.lru_cache(maxsize=64)
def _named_case(name: str, Ts: float, bounds: Bounds):
    sc = get_scenario(name, Ts=Ts, bounds=bounds)
    return sc, case_of(sc, sampling_grid(sc, Ts), bounds)


def scenario_case(scenario: str | Scenario, Ts: float, bounds: Bounds):
    """(Scenario, :class:`pbrlab.loop.Case`) of a name or a Scenario at Ts [h] with ``bounds``, as simulate has it."""
    if isinstance(scenario, str):
        if scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r}; choose from {', '.join(SCENARIOS)}")
        return _named_case(scenario, Ts, bounds)
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a name or a pbrlab Scenario, got {scenario!r}")
    case = case_of(scenario, sampling_grid(scenario, Ts), bounds)
    if not np.all(case.y_ref > 0):
        raise ValueError(f"the reference of scenario {scenario.name!r} must stay > 0 kg m^-3 (tracking reward)")
    return scenario, case


def make_tables(scenarios: list[str | Scenario], Ts: float, bounds: Bounds) -> Tables:
    """The :class:`Tables` of these scenarios at Ts [h] with ``bounds``."""
    pairs = [scenario_case(s, Ts, bounds) for s in scenarios]
    S = len(pairs)
    n = np.array([c.t.size - 1 for _, c in pairs], np.int64)
    L = np.array([c.q_stage.shape[1] for _, c in pairs], np.int64)
    q0, yr, yd = (np.zeros((S, n.max() + 1)) for _ in range(3))
    qs = np.zeros((S, n.max(), L.max()))
    for s, (_, c) in enumerate(pairs):
        q0[s, :n[s] + 1], yr[s, :n[s] + 1], yd[s, :n[s] + 1] = c.q0, c.y_ref, c.y_ref_dot
        qs[s, :n[s], :L[s]] = c.q_stage
    return Tables(tuple(f"{sc.name}/v{sc.version}" for sc, _ in pairs), n, q0, yr, yd, qs, L,
                  np.array([c.h for _, c in pairs]), np.array([float(sc.X0) for sc, _ in pairs]))




LANES = ("u", "x", "x_start", "y", "eps", "noise", "D", "q_asked", "q_led")
"""Rows of the gym kernel's lanes (:mod:`pbrlab.core`): D asked [h^-1], X and X at the interval's start [kg m^-3],
the measurement [kg m^-3], the noise draw, the noise level (a fraction of X), the D applied [h^-1], the LED light
asked and applied [µmol m^-2 s^-1] (unread without an LED)."""
_U, _X, _XA, _Y, _E, _NZ, _DA, _QU, _QL = range(len(LANES))


@nb.njit(**JIT)
def plan_groups(idx, scen, k, width):
    """``idx`` ordered by (scenario row, sample) and cut into groups of at most GROUP: (order, start, length)."""
    m = idx.size
    keys = np.empty(m, np.int64)
    top = 0
    for j in range(m):
        keys[j] = scen[idx[j]] * width + k[idx[j]]
        top = max(top, keys[j])
    first = np.zeros(top + 2, np.int64)
    for j in range(m):
        first[keys[j] + 1] += 1
    n_groups = 0
    for b in range(top + 1):
        n_groups += (first[b + 1] + GROUP - 1) // GROUP
        first[b + 1] += first[b]
    order = np.empty(m, np.int64)
    pos = first[:-1].copy()
    for j in range(m):
        order[pos[keys[j]]] = idx[j]
        pos[keys[j]] += 1
    start, length = np.empty(n_groups, np.int64), np.empty(n_groups, np.int64)
    c = 0
    for b in range(top + 1):
        for a in range(first[b], first[b + 1], GROUP):
            start[c], length[c] = a, min(GROUP, first[b + 1] - a)
            c += 1
    return order, start, length


@nb.njit(**JIT)
def _group(a, gn, order, fA, fR, fn, ft, fr, frn, fph, ffi, fcl, fju, fta, D, eps, x, k, scen, noise, P, lc, lanes, Ps,
           lcs, work, acc, applied, n, q0, y_ref, q_stage, n_stage, h, Ts, D_min, D_max, productivity, penalty, obs,
           rew, term, trunc, lit, qu, ql, q_lo, q_hi, q_step, worth):
    """Reactors order[a:a+gn] (one scenario row and sample) over one interval by the core (:mod:`pbrlab.core`):
    their lanes gathered, stepped, scattered back; their observations and rewards (the env's own figures: the
    core is given the stand-ins of :func:`pbrlab.core.no_figures`, ``fA`` ..., for the figures it does not keep).
    ``lanes`` holds the core's lanes in the order of the groups, one row each (:data:`LANES`). Rows and columns
    are copied entry by entry: a slice (a view) takes and drops a reference to its array, atomic operations
    that the threads contend for. With ``lit`` each reactor has an LED: qu the light asked, ql the light applied
    (in: over the last interval; out: over this one), through :func:`pbrlab.core.light_at` (range q_lo..q_hi,
    rate limit q_step = rate Ts per sample, as :class:`pbrlab.core.Core` has it); the productivity reward is
    ``worth[i]`` times the harvest (1: the harvest)."""
    us, xs, xas, ys, ns, Ds = lanes[_U], lanes[_X], lanes[_XA], lanes[_Y], lanes[_NZ], lanes[_DA]
    qus, qls = lanes[_QU], lanes[_QL]
    for g in range(a, a + gn):
        i = order[g]
        us[g] = D[i]
        xs[g] = x[i]
        lanes[_E, g] = eps[i]
        ns[g] = noise[i]
        if lit:
            qus[g] = qu[i]
            qls[g] = ql[i]
        for c in range(P.shape[1]):
            Ps[g, c] = P[i, c]
        for c in range(lc.shape[0]):
            lcs[c, g] = lc[c, i]
    s, kk = scen[order[a]], k[order[a]]
    b = a + gn
    actuate(kk, us[a:b], Ds[a:b], xs[a:b], gn, D_min, D_max, False, fA, fR, fn, ft, fr, fph, ffi, fcl, fju, fta)
    if lit:
        for g in range(a, b):
            light_at(g, qus[g], qls, q_lo, q_hi, q_step)
        interval_led(kk, Ds[a:b], qls[a:b], xs[a:b], xas[a:b], ys[a:b], lanes.T, a, _E, ns[a:b],
                     q_stage[s, kk, :n_stage[s]], h[s], Ps[a:b], lcs[:, a:b], work[:, a:b], gn, D_min, D_max, False,
                     fA, fn, ft, fr, frn, fph)
    else:
        interval(kk, Ds[a:b], xs[a:b], xas[a:b], ys[a:b], lanes.T, a, _E, ns[a:b], q_stage[s, kk, :n_stage[s]], h[s],
                 Ps[a:b], lcs[:, a:b], work[:, a:b], gn, D_min, D_max, False, fA, fn, ft, fr, frn, fph)
    k1 = kk + 1
    r1 = y_ref[s, k1]
    for g in range(a, b):
        i = order[g]
        x0, x1, d = xas[g], xs[g], Ds[g]
        for c in range(lc.shape[0]):
            lc[c, i] = lcs[c, g]
        x[i], k[i], applied[i] = x1, k1, d
        if productivity:
            for c in range(acc.shape[1]):
                acc[i, c] = 0.0
            acc_interval(acc, i, Ts, x0, y_ref[s, kk], x1, r1, d, D_min, D_max)
            r = worth[i] * acc[i, A_HARV]  # 1.0 * harvest is the harvest, to the bit
        else:
            r = -abs(x1 - r1) / r1
        washed = x1 < WASHOUT_X
        if washed:
            r -= penalty * (n[s] - kk)
        rew[i], term[i], trunc[i] = r, washed, k1 >= n[s] and not washed
        obs[i, 0] = ys[g]
        obs[i, 1] = q0[s, k1] + qls[g] if lit else q0[s, k1]
        obs[i, 2] = r1
        obs[i, 3] = (k1 * Ts) % 24.0
        if lit:
            ql[i] = qls[g]
            obs[i, 4] = qls[g]


@nb.njit(**JIT)
def true_readings(oxygen, x, q, P, out):
    """out[i] = the true reading of reactor i's sensor: its oxygen rate <J_O2> X [mol m^-3 s^-1] (``oxygen``) or
    its back light G(L) [µmol m^-2 s^-1], at X = x[i] [kg m^-3] under the incident q[i] [µmol m^-2 s^-1], of its
    packed plant P[i] (the compiled formulas of :mod:`pbrlab.models.backlight` that
    :func:`pbrlab.sensors.true_value` serves)."""
    for i in range(x.size):
        out[i] = oxygen_reading(x[i], q[i], P[i]) if oxygen else back_light(x[i], q[i], P[i])


@nb.njit(**JIT)
def step_serial(order, start, length, *args):
    """:func:`_group` for every group of :func:`plan_groups`, one after the other."""
    fA, fR, fn, ft, fr, frn, fph, ffi, fcl, fju, fta = no_figures()
    for c in range(start.size):
        _group(start[c], length[c], order, fA, fR, fn, ft, fr, frn, fph, ffi, fcl, fju, fta, *args)


@nb.njit(parallel=True, **JIT)
def step_parallel(order, start, length, *args):
    """:func:`_group` for every group of :func:`plan_groups`, spread over numba's threads."""
    fA, fR, fn, ft, fr, frn, fph, ffi, fcl, fju, fta = no_figures()
    for c in nb.prange(start.size):
        _group(start[c], length[c], order, fA, fR, fn, ft, fr, frn, fph, ffi, fcl, fju, fta, *args)


class Reactors:
    """The state of N reactors (true X, sample index, scenario row, noise, packed plant, LED) and their last outputs.

    Parameters
    ----------
    N : int
        Reactors (a count).
    lit : bool
        Each reactor has an LED: the observation gains :data:`LED_OBSERVATION`, :attr:`q_led` is the LED light
        applied [µmol m^-2 s^-1] and :attr:`q_asked` the light asked for at the next step.
    """

    def __init__(self, N: int, lit: bool = False) -> None:
        self.N, self.lit = N, bool(lit)
        self.q_led, self.q_asked = np.zeros(N), np.full(N, math.nan)
        self.worth = np.ones(N)
        """Weight of the harvest in the productivity reward of each reactor (1: the harvest in kg m^-3)."""
        self.x, self.noise, self.applied = np.zeros(N), np.zeros(N), np.zeros(N)
        self.k, self.scen = np.zeros(N, np.int64), np.zeros(N, np.int64)
        self.P = np.tile(pack(PlantParams()), (N, 1))
        (self.lc, self.work), self.acc = scratch(N), np.zeros((N, NACC))
        # the core's lanes (LANES), the packed plant and the plant step's constants, in the kernel's order
        self.lanes, self.Ps, self.lcs = np.zeros((len(LANES), N)), np.zeros((N, NPACK)), scratch(N)[0]
        self.obs = np.zeros((N, len(OBSERVATION) + self.lit))
        self.rew = np.zeros(N)
        self.term, self.trunc = np.zeros(N, bool), np.zeros(N, bool)

    def start(self, idx: NDArray[np.int64], scen: NDArray[np.int64], X0: Array, noise: Array, P: Array,
              eps0: Array, tables: Tables, q_init: float = 0.0) -> None:
        """Put reactors ``idx`` at the first sample of their scenario rows, measured with noise eps0 (with an LED,
        its light ``q_init`` [µmol m^-2 s^-1] before the first sample)."""
        self.scen[idx], self.k[idx], self.x[idx], self.noise[idx], self.P[idx] = scen, 0, X0, noise, P
        self.lc[:, idx] = math.nan
        self.obs[idx, 0] = measure(np.asarray(X0, dtype=float), np.asarray(noise, dtype=float), eps0)
        self.obs[idx, 1], self.obs[idx, 2], self.obs[idx, 3] = tables.q0[scen, 0], tables.y_ref[scen, 0], 0.0
        if self.lit:
            self.q_led[idx] = q_init
            self.obs[idx, 1] = tables.q0[scen, 0] + self.q_led[idx]
            self.obs[idx, 4] = q_init
        self.rew[idx], self.term[idx], self.trunc[idx] = 0.0, False, False

    def step(self, idx: NDArray[np.int64], D: Array, eps: Array, tables: Tables, Ts: float, bounds: Bounds,
             productivity: bool, penalty: float, parallel: bool, plan: tuple | None = None,
             led: LightBounds | None = None) -> None:
        """Advance reactors ``idx`` over one interval each (D, eps of shape (N,)); fills obs, rew, term, trunc.

        ``plan`` is :func:`plan_groups`'s answer when the caller knows it (one reactor: always one group of one).
        With an LED (``lit``), ``led`` is its bounds and :attr:`q_asked` the light asked for [µmol m^-2 s^-1].
        """
        if self.lit != (led is not None):
            raise ValueError("led: the bounds of the reactors' LED, given exactly when they have one")
        q_lo, q_hi, q_step = (led.q_min, led.q_max, led.rate * Ts) if led is not None else (0.0, 0.0, 0.0)
        kernel = step_parallel if parallel else step_serial
        order, start, length = plan if plan is not None else plan_groups(idx, self.scen, self.k, tables.q0.shape[1])
        kernel(order, start, length, D, eps, self.x, self.k, self.scen, self.noise, self.P, self.lc, self.lanes,
               self.Ps, self.lcs, self.work, self.acc, self.applied,
               tables.n, tables.q0, tables.y_ref, tables.q_stage, tables.n_stage, tables.h, Ts,
               bounds.D_min, bounds.D_max, productivity, penalty, self.obs, self.rew, self.term, self.trunc,
               self.lit, self.q_asked, self.q_led, q_lo, q_hi, q_step, self.worth)


__all__ = ["LANES", "LED_OBSERVATION", "OBSERVATION", "Reactors", "Tables", "make_tables", "plan_groups",
           "scenario_case", "step_parallel", "step_serial", "true_readings"]
