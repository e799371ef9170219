"""A Gymnasium environment of the photobioreactor, and adapters between policies and controllers.

:class:`PBREnv` is one reactor under one of pbrlab's scenarios, sampled every Ts [h]:

* **action**: the dilution rate D [h^-1], a ``Box(D_min, D_max, (1,), float64)``, held over the
  sample interval (zero-order hold): a real number or numeric array of shape (1,) or () (anything
  else, bools and strings included, is a ValueError); a value outside the bounds is clipped to them
  (+inf reads D_max, -inf D_min); nan is a ValueError (a policy that emits nan has failed: no D is
  made up for it);
* **observation**: ``[y, q0, y_ref, time of day]``, a ``Box`` of float64 (the closed loop's own
  precision, so that an episode equals a :func:`pbrlab.simulate` run to the last bit): the measured
  biomass y = X (1 + noise eps) [kg m^-3], the incident light q0 [µmol m^-2 s^-1], the reference
  [kg m^-3] and t mod 24 h [h];
* **reward** (``reward=``): ``"tracking"``, -|X - y_ref| / y_ref at the new sample (true X, not the
  measurement), or ``"productivity"``, the biomass harvested over the interval, D Ts (X_k + X_k+1) / 2
  [kg m^-3] (the harvest of :mod:`pbrlab.metrics`); both minus a washout penalty;
* **termination**: washout, true X below :data:`pbrlab.metrics.WASHOUT_X` = 0.01 kg m^-3, with a
  reward of -``washout_penalty`` per step the episode had left (this one included), so that no
  policy gains by ending an episode early; **truncation** at the scenario's horizon.

``reset(seed=..., options=...)`` draws the episode from :class:`EnvRanges` through
``self.np_random`` only: the scenario, the noise level, the plant parameters (uniform within
their ranges), X0 if a range is given, and the seed of the noise stream. ``options`` fixes any
of them (``scenario``, ``noise``, ``plant``, ``X0`` in (0, X_MAX], ``noise_seed``); the draws are made all the
same, so fixing one leaves the others as they were. The noise of an episode is
``numpy.random.default_rng(noise_seed).standard_normal(n + 1)``, the stream of
``pbrlab.simulate(..., seed=noise_seed)``; with the same scenario, noise, plant and seed an
episode driven by :class:`ControllerPolicy` is the :func:`pbrlab.simulate` run of that controller,
and :meth:`PBREnv.run_settings` its record (:class:`~pbrlab.trajectory.RunSettings`), equal to
that run's ``Trajectory.settings``.

An interval is pbrlab's one step of N reactors, the core (:mod:`pbrlab.core`: the pump's clip, the plant
in SIMD lanes, the measurement), on the grid and stage light of :func:`pbrlab.simulate.case_of`; the compiled
kernel below drives it for any number of reactors, each on its own scenario and time, in groups that share a
scenario row and a sample (:class:`pbrlab.interop.gym_vector.PBRVectorEnv` steps N at once).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from .. import checks
from .. import jit as nb
from ..control import Bounds, Controller, Sample
from ..core import actuate, interval, measure, no_figures
from ..loop import GROUP, noise_stream
from ..metrics import A_HARV, NACC, WASHOUT_X, acc_interval
from ..models import Q0_MAX, X_MAX, PlantParams
from ..models.flow import scratch
from ..models.kernels import JIT, NPACK, pack
from ..registry import NOISE_MAX, SEED_MAX, check_noise, check_seed
from ..sampling import check_Ts, sampling_grid
from ..scenarios import SCENARIOS, Scenario, get_scenario
from ..simulate import case_of, run_settings
from ..trajectory import RunSettings
from . import register_envs

DAY = 24.0
"""Length of a day [h]: the observation's time of day is t mod DAY."""
OBSERVATION = ("y", "q0", "y_ref", "time_of_day")
"""Names of the observation's entries (kg m^-3, µmol m^-2 s^-1, kg m^-3, h)."""
REWARDS = ("tracking", "productivity")
OPTIONS = ("scenario", "noise", "plant", "X0", "noise_seed")
"""Keys ``reset(options=...)`` accepts."""
PLANT_FIELDS = tuple(f.name for f in dataclasses.fields(PlantParams))

Array = NDArray[np.float64]


@dataclass(frozen=True)
class EnvRanges:
    """What ``reset`` draws an episode from (uniform over each range; a range (v, v) fixes v).

    Attributes
    ----------
    scenarios : tuple of str
        Names of :data:`pbrlab.scenarios.SCENARIOS`, drawn with equal probability.
    noise : (float, float)
        Range of the measurement noise, a fraction of X in [0, 1).
    plant : tuple of (str, float, float)
        (field of :class:`~pbrlab.models.PlantParams`, low, high), in the field's unit; fields not
        listed keep Table 1. Default K in [100, 140] µmol m^-2 s^-1 and Phi in [1.0e-7, 1.25e-7]
        mol µmol^-1 (about +-17 % and +-11 % around Table 1).
    X0 : (float, float) or None
        Range of the initial biomass [kg m^-3], within (0, X_MAX]; None keeps the scenario's X0.
    """

    scenarios: tuple[str, ...] = ("light-step", "light-step-model", "daylight")
    noise: tuple[float, float] = (0.0, 0.02)
    plant: tuple[tuple[str, float, float], ...] = (("K", 100.0, 140.0), ("Phi", 1.0e-7, 1.25e-7))
    X0: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        scen = tuple(self.scenarios)
        if not scen or any(not isinstance(s, str) or s not in SCENARIOS for s in scen):
            bad = next((s for s in scen if s not in SCENARIOS), scen)
            raise ValueError(f"EnvRanges.scenarios: {bad!r} is not a scenario; choose from {', '.join(SCENARIOS)}")
        object.__setattr__(self, "scenarios", scen)
        object.__setattr__(self, "noise", _range("noise", self.noise, 0.0, NOISE_MAX, upper_open=True))
        plant = tuple((str(f), *_range(f"plant {f}", (lo, hi))) for f, lo, hi in self.plant)
        for f, _, _ in plant:
            if f not in PLANT_FIELDS:
                raise ValueError(f"EnvRanges.plant: {f!r} is not a PlantParams field; "
                                 f"allowed: {', '.join(PLANT_FIELDS)}")
        for corner in (1, 2):  # the dataclass checks each corner of the box
            PlantParams(**{p[0]: p[corner] for p in plant})
        object.__setattr__(self, "plant", plant)
        if self.X0 is not None:
            object.__setattr__(self, "X0", _range("X0", self.X0, 0.0, X_MAX, lower_open=True))

    @classmethod
    def fixed(cls, scenario: str = "light-step", noise: float = 0.01, plant: Mapping[str, float] | None = None,
              X0: float | None = None) -> EnvRanges:
        """Ranges of one point: every episode has this scenario, noise [fraction of X], plant and X0 [kg m^-3]."""
        return cls((scenario,), (noise, noise), tuple((k, v, v) for k, v in (plant or {}).items()),
                   None if X0 is None else (X0, X0))


def _range(name: str, r: Any, lo: float = -math.inf, hi: float = math.inf, *, lower_open: bool = False,
           upper_open: bool = False) -> tuple[float, float]:
    """(a, b) as floats with lo <= a <= b <= hi (open ends as flagged); ValueError naming ``name`` otherwise."""
    try:
        a, b = (float(v) for v in r)
    except (TypeError, ValueError):
        raise ValueError(f"EnvRanges.{name} must be a pair (low, high) of numbers, got {r!r}") from None
    ok = math.isfinite(a) and math.isfinite(b) and a <= b
    ok &= (a > lo if lower_open else a >= lo) and (b < hi if upper_open else b <= hi)
    if not ok:
        raise ValueError(f"EnvRanges.{name} must satisfy {lo:g} {'<' if lower_open else '<='} low <= high "
                         f"{'<' if upper_open else '<='} {hi:g}, got {r!r}")
    return a, b


def observation_space(bounds: Bounds) -> spaces.Box:
    """The Box of one observation ``[y, q0, y_ref, time of day]`` (float64).

    y lies within +-2 X_MAX (X_MAX = 1e4 kg m^-3, far beyond any culture; it may read < 0 under
    noise), q0 within [0, Q0_MAX], y_ref within [0, X_MAX], the time of day within [0, 24] h.
    """
    return spaces.Box(low=np.array([-2.0 * X_MAX, 0.0, 0.0, 0.0]), high=np.array([2.0 * X_MAX, Q0_MAX, X_MAX, DAY]),
                      dtype=np.float64)


def action_space(bounds: Bounds) -> spaces.Box:
    """The Box of one action, D in ``[D_min, D_max]`` [h^-1] (float64)."""
    return spaces.Box(low=bounds.D_min, high=bounds.D_max, shape=(1,), dtype=np.float64)


# -- the episode tables and the compiled step --------------------------------------------------------------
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




LANES = ("u", "x", "x_start", "y", "eps", "noise", "D")
"""Rows of the gym kernel's lanes (:mod:`pbrlab.core`): D asked [h^-1], X and X at the interval's start [kg m^-3],
the measurement [kg m^-3], the noise draw, the noise level (a fraction of X), the D applied [h^-1]."""
_U, _X, _XA, _Y, _E, _NZ, _DA = range(len(LANES))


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
           rew, term, trunc):
    """Reactors order[a:a+gn] (one scenario row and sample) over one interval by the core (:mod:`pbrlab.core`):
    their lanes gathered, stepped, scattered back; their observations and rewards (the env's own figures: the
    core is given the stand-ins of :func:`pbrlab.core.no_figures`, ``fA`` ..., for the figures it does not keep).
    ``lanes`` holds the core's lanes in the order of the groups, one row each (:data:`LANES`). Rows and columns
    are copied entry by entry: a slice (a view) takes and drops a reference to its array, atomic operations
    that the threads contend for."""
    us, xs, xas, ys, ns, Ds = lanes[_U], lanes[_X], lanes[_XA], lanes[_Y], lanes[_NZ], lanes[_DA]
    for g in range(a, a + gn):
        i = order[g]
        us[g] = D[i]
        xs[g] = x[i]
        lanes[_E, g] = eps[i]
        ns[g] = noise[i]
        for c in range(P.shape[1]):
            Ps[g, c] = P[i, c]
        for c in range(lc.shape[0]):
            lcs[c, g] = lc[c, i]
    s, kk = scen[order[a]], k[order[a]]
    b = a + gn
    actuate(kk, us[a:b], Ds[a:b], xs[a:b], gn, D_min, D_max, False, fA, fR, fn, ft, fr, fph, ffi, fcl, fju, fta)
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
            r = acc[i, A_HARV]
        else:
            r = -abs(x1 - r1) / r1
        washed = x1 < WASHOUT_X
        if washed:
            r -= penalty * (n[s] - kk)
        rew[i], term[i], trunc[i] = r, washed, k1 >= n[s] and not washed
        obs[i, 0] = ys[g]
        obs[i, 1] = q0[s, k1]
        obs[i, 2] = r1
        obs[i, 3] = (k1 * Ts) % 24.0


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
    """The state of N reactors (true X, sample index, scenario row, noise, packed plant) and their last outputs."""

    def __init__(self, N: int) -> None:
        self.N = N
        self.x, self.noise, self.applied = np.zeros(N), np.zeros(N), np.zeros(N)
        self.k, self.scen = np.zeros(N, np.int64), np.zeros(N, np.int64)
        self.P = np.tile(pack(PlantParams()), (N, 1))
        (self.lc, self.work), self.acc = scratch(N), np.zeros((N, NACC))
        # the core's lanes (LANES), the packed plant and the plant step's constants, in the kernel's order
        self.lanes, self.Ps, self.lcs = np.zeros((len(LANES), N)), np.zeros((N, NPACK)), scratch(N)[0]
        self.obs = np.zeros((N, len(OBSERVATION)))
        self.rew = np.zeros(N)
        self.term, self.trunc = np.zeros(N, bool), np.zeros(N, bool)

    def start(self, idx: NDArray[np.int64], scen: NDArray[np.int64], X0: Array, noise: Array, P: Array,
              eps0: Array, tables: Tables) -> None:
        """Put reactors ``idx`` at the first sample of their scenario rows, measured with noise eps0."""
        self.scen[idx], self.k[idx], self.x[idx], self.noise[idx], self.P[idx] = scen, 0, X0, noise, P
        self.lc[:, idx] = math.nan
        self.obs[idx, 0] = measure(np.asarray(X0, dtype=float), np.asarray(noise, dtype=float), eps0)
        self.obs[idx, 1], self.obs[idx, 2], self.obs[idx, 3] = tables.q0[scen, 0], tables.y_ref[scen, 0], 0.0
        self.rew[idx], self.term[idx], self.trunc[idx] = 0.0, False, False

    def step(self, idx: NDArray[np.int64], D: Array, eps: Array, tables: Tables, Ts: float, bounds: Bounds,
             productivity: bool, penalty: float, parallel: bool, plan: tuple | None = None) -> None:
        """Advance reactors ``idx`` over one interval each (D, eps of shape (N,)); fills obs, rew, term, trunc.

        ``plan`` is :func:`plan_groups`'s answer when the caller knows it (one reactor: always one group of one).
        """
        kernel = step_parallel if parallel else step_serial
        order, start, length = plan if plan is not None else plan_groups(idx, self.scen, self.k, tables.q0.shape[1])
        kernel(order, start, length, D, eps, self.x, self.k, self.scen, self.noise, self.P, self.lc, self.lanes,
               self.Ps, self.lcs, self.work, self.acc, self.applied,
               tables.n, tables.q0, tables.y_ref, tables.q_stage, tables.n_stage, tables.h, Ts,
               bounds.D_min, bounds.D_max, productivity, penalty, self.obs, self.rew, self.term, self.trunc)


def check_reward(reward: Any, washout_penalty: Any) -> tuple[bool, float]:
    """(productivity?, penalty) from the env arguments; ValueError naming a bad one."""
    checks.choice("reward", reward, REWARDS)
    return reward == "productivity", checks.nonnegative("washout_penalty", washout_penalty, "(reward units per step)")


def env_settings(owner: str, reward: Any, washout_penalty: Any, ranges: Any, Ts: Any, bounds: Any,
                 render_mode: Any) -> tuple[bool, float, EnvRanges, float, Bounds]:
    """The settings both envs take, checked: (productivity?, penalty, ranges, Ts [h], bounds).

    ValueError naming the first bad one (``owner`` names the env in the render_mode message).
    """
    if render_mode is not None:
        raise ValueError(f"{owner} renders nothing: render_mode must be None, got {render_mode!r}")
    productivity, penalty = check_reward(reward, washout_penalty)
    ranges = ranges if ranges is not None else EnvRanges()
    if not isinstance(ranges, EnvRanges):
        raise ValueError(f"ranges must be an EnvRanges, got {ranges!r}")
    return productivity, penalty, ranges, check_Ts(Ts), check_bounds(bounds)


def draw_episodes(rng: np.random.Generator, m: int, ranges: EnvRanges) -> dict[str, Any]:
    """m episodes drawn from ``ranges`` with ``rng``: scenario row, noise, plant fields, X0 (nan: default), seed."""
    out: dict[str, Any] = {"scenario": rng.integers(0, len(ranges.scenarios), m),
                           "noise": rng.uniform(*ranges.noise, m),
                           "plant": {f: rng.uniform(lo, hi, m) for f, lo, hi in ranges.plant}}
    out["X0"] = rng.uniform(*ranges.X0, m) if ranges.X0 is not None else np.full(m, np.nan)
    out["noise_seed"] = rng.integers(0, SEED_MAX, m, endpoint=True)
    return out


def check_bounds(bounds: Any) -> Bounds:
    """``bounds`` (None: the paper's 0 <= D <= 0.5 h^-1); ValueError unless it is a :class:`~pbrlab.control.Bounds`."""
    if bounds is None:
        return Bounds()
    if not isinstance(bounds, Bounds):
        raise ValueError(f"bounds must be a pbrlab.control.Bounds, got {bounds!r}")
    return bounds


def check_X0(X0: Any) -> float:
    """The initial biomass as a float; ValueError unless it is a real number with 0 < X0 <= X_MAX [kg m^-3]."""
    if isinstance(X0, bool | np.bool_) or not isinstance(X0, numbers.Real) or not 0.0 < float(X0) <= X_MAX:
        raise ValueError(f"option X0 must be a number in (0, {X_MAX:g}] kg m^-3, got {X0!r}")
    return float(X0)


def check_action(action: Any, shapes: tuple[tuple[int, ...], ...], what: str) -> Array:
    """``action`` as a float64 array; ValueError unless it is a real (not bool) numeric array of one of ``shapes``
    with no nan (an infinity is kept as the largest float of its sign: the step clips it to the bound)."""
    try:
        a = np.asarray(action)
    except (TypeError, ValueError):
        a = np.asarray(None)
    if a.dtype.kind not in "iuf" or a.shape not in shapes:
        raise ValueError(f"{what} must be a real numeric array of shape {' or '.join(map(str, shapes))} [h^-1], "
                         f"got {action!r}")
    a = a.astype(float)
    if np.isnan(a).any():
        raise ValueError(f"{what} must not be nan [h^-1] (+-inf read as the bounds), got {action!r}")
    return np.where(np.isinf(a), np.copysign(np.finfo(float).max, a), a)  # the kernel clips it to the bound


def check_options(options: Mapping[str, Any] | None, allowed: tuple[str, ...] = OPTIONS) -> dict[str, Any]:
    """The reset options, checked: scenario (name or Scenario), noise, plant (mapping, PlantParams), X0, noise_seed."""
    opts = dict(options or {})
    unknown = sorted(set(opts) - set(allowed))
    if unknown:
        raise ValueError(f"unknown reset option {unknown[0]!r}; allowed: {', '.join(allowed)}")
    if "noise" in opts:
        opts["noise"] = check_noise(opts["noise"])
    if "plant" in opts:
        p = opts["plant"]
        if isinstance(p, PlantParams):
            p = dataclasses.asdict(p)
        if not isinstance(p, Mapping):
            raise ValueError(f"option plant must map PlantParams fields to values, got {p!r}")
        bad = [f for f in p if f not in PLANT_FIELDS]
        if bad:
            raise ValueError(f"option plant: {bad[0]!r} is not a PlantParams field; allowed: {', '.join(PLANT_FIELDS)}")
        PlantParams(**p)
        opts["plant"] = dict(p)
    if "X0" in opts:
        opts["X0"] = check_X0(opts["X0"])
    if "noise_seed" in opts:
        opts["noise_seed"] = check_seed(opts["noise_seed"])
    return opts


def packed_plant(fields: Mapping[str, float]) -> Array:
    """The packed plant (:func:`pbrlab.models.kernels.pack`) of Table 1 with ``fields`` changed."""
    return pack(PlantParams(**fields))


class PBREnv(gymnasium.Env):
    """One photobioreactor as a Gymnasium environment; see the module docstring.

    Parameters
    ----------
    reward : {"tracking", "productivity"}
        -|X - y_ref| / y_ref per sample [-], or the biomass harvested per interval [kg m^-3].
    ranges : EnvRanges, optional
        What ``reset`` draws from (default ``EnvRanges()``).
    Ts : float
        Sampling period [h] (one step), > 0; every scenario's horizon and steps must be multiples.
    bounds : Bounds, optional
        Pump bounds [h^-1] (default 0 <= D <= 0.5): the action space.
    washout_penalty : float
        Reward lost per remaining step on washout (reward units), >= 0.
    render_mode : None
        No rendering.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, reward: str = "tracking", ranges: EnvRanges | None = None, Ts: float = 0.1,
                 bounds: Bounds | None = None, washout_penalty: float = 1.0, render_mode: str | None = None) -> None:
        self._productivity, self.washout_penalty, self.ranges, self.Ts, self.bounds = env_settings(
            "PBREnv", reward, washout_penalty, ranges, Ts, bounds, render_mode)
        self.reward_kind = reward
        self.render_mode = None
        self.action_space = action_space(self.bounds)
        self.observation_space = observation_space(self.bounds)
        self._r = Reactors(1)
        self._idx = np.zeros(1, np.int64)
        self._plan = (self._idx, self._idx, np.ones(1, np.int64))  # plan_groups of one reactor: one group of one
        self._tables: Tables | None = None
        self._eps = np.zeros(1)
        self.episode: dict[str, Any] = {}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Array, dict]:
        """Start an episode: draw it (see the module docstring); return the first observation and the info."""
        super().reset(seed=seed)
        opts = check_options(options)
        d = draw_episodes(self.np_random, 1, self.ranges)
        scenario = opts.get("scenario", self.ranges.scenarios[int(d["scenario"][0])])
        noise = opts.get("noise", float(d["noise"][0]))
        plant = opts.get("plant", {f: float(v[0]) for f, v in d["plant"].items()})
        seed_n = opts.get("noise_seed", int(d["noise_seed"][0]))
        self._tables = make_tables([scenario], self.Ts, self.bounds)
        X0 = float(opts.get("X0", d["X0"][0] if math.isfinite(d["X0"][0]) else self._tables.X0[0]))
        n = int(self._tables.n[0])
        self._eps = noise_stream(seed_n, noise, n)
        self._r.start(self._idx, np.zeros(1, np.int64), np.array([X0]), np.array([noise]),
                      packed_plant(plant)[None, :], self._eps[:1], self._tables)
        self.episode = {"scenario": self._tables.names[0], "noise": noise, "noise_seed": seed_n, "plant": plant,
                        "X0": X0, "Ts": self.Ts, "n": n}
        return self._r.obs[0].copy(), self._info(None) | {"episode": dict(self.episode)}

    def run_settings(self, controller: Controller | None = None) -> RunSettings:
        """What produces the current episode, as :class:`~pbrlab.trajectory.RunSettings`: with the controller
        driving it (through :class:`ControllerPolicy`) the record :func:`pbrlab.simulate` gives that run.

        Parameters
        ----------
        controller : Controller, optional
            The controller behind the policy; None records the controller as ``"policy"``.
        """
        if self._tables is None:
            raise RuntimeError("call reset() before run_settings()")
        ep = self.episode
        kw = dict(noise=ep["noise"], seed=ep["noise_seed"], Ts=self.Ts, n_sub=int(self._tables.n_stage[0] - 1) // 2,
                  bounds=self.bounds, X0=ep["X0"], plant=dataclasses.asdict(PlantParams(**ep["plant"])))
        if controller is not None:
            return run_settings(controller, **kw)
        b = kw.pop("bounds")
        return RunSettings(controller="policy", D_min=b.D_min, D_max=b.D_max, **kw)

    def _info(self, applied: float | None) -> dict[str, Any]:
        k = int(self._r.k[0])
        info = {"t": k * self.Ts, "k": k, "X": float(self._r.x[0]), "y_ref_dot": float(self._tables.y_ref_dot[0, k])}
        if applied is not None:
            info["D_applied"] = applied
        return info

    def step(self, action: Any) -> tuple[Array, float, bool, bool, dict]:
        """Hold D = action over one interval; (observation, reward, terminated, truncated, info)."""
        if self._tables is None:
            raise RuntimeError("call reset() before step()")
        r = self._r
        if r.term[0] or r.trunc[0]:
            raise RuntimeError("the episode has ended: call reset()")
        D = check_action(action, ((1,), ()), "the action, one dilution rate D,").reshape(1)
        k = int(r.k[0])
        r.step(self._idx, D, self._eps[k + 1:k + 2], self._tables, self.Ts, self.bounds, self._productivity,
               self.washout_penalty, False, self._plan)
        return (r.obs[0].copy(), float(r.rew[0]), bool(r.term[0]), bool(r.trunc[0]),
                self._info(float(r.applied[0])))


# -- adapters ----------------------------------------------------------------------------------------------
class ControllerPolicy:
    """A pbrlab controller as a policy: ``policy(obs, info=None) -> array([D])``.

    The controller sees ``Sample(t, y, y_ref, y_ref_dot, q0, u_prev)``: y, q0, y_ref from the
    observation; t, y_ref_dot and the D applied from the env's ``info`` when it is passed (as
    :class:`PBREnv` returns it), otherwise t = (calls since reset) Ts, y_ref_dot = 0 and
    u_prev = None. A call with ``info["k"] == 0`` (the info of ``reset``) resets the controller.

    Parameters
    ----------
    controller : Controller
        Any object with ``reset()`` and ``step(sample) -> D`` [h^-1].
    Ts : float, optional
        Sampling period [h] of the clock kept without info (default the controller's ``Ts``, else 0.1).
    """

    def __init__(self, controller: Controller, Ts: float | None = None) -> None:
        if not (callable(getattr(controller, "reset", None)) and callable(getattr(controller, "step", None))):
            raise ValueError(f"a controller needs reset() and step(sample); {type(controller).__name__} lacks them")
        self.controller = controller
        self.Ts = check_Ts(Ts if Ts is not None else getattr(controller, "Ts", 0.1))
        self._k = 0

    def reset(self) -> None:
        """Reset the controller and the clock."""
        self.controller.reset()
        self._k = 0

    def __call__(self, obs: Any, info: Mapping[str, Any] | None = None) -> Array:
        o = np.asarray(obs, dtype=float).reshape(-1)
        if info is not None and info.get("k") == 0:
            self.reset()
        info = info or {}
        t = float(info.get("t", self._k * self.Ts))
        D = self.controller.step(Sample(t, float(o[0]), float(o[2]), float(info.get("y_ref_dot", 0.0)), float(o[1]),
                                        info.get("D_applied")))
        self._k += 1
        return np.array([float(D)])


class PolicyController:
    """A policy (a function of the observation) as a pbrlab controller, with ``reset()`` and ``step(sample)``.

    ``step`` builds the observation ``[y, q0, y_ref, t mod 24 h]`` of :class:`PBREnv` from the sample,
    calls ``policy(obs)`` and returns its first entry clipped to ``bounds``; a non-finite output
    holds the last D (D_min at start). ``reset()`` calls ``policy.reset()`` when the policy has one.
    So a policy trained in the environment can be simulated, swept and run live like any controller.

    Parameters
    ----------
    policy : callable
        obs (ndarray of 4 float64) -> D [h^-1] (a number or an array whose first entry is D).
    bounds : Bounds, optional
        Bounds of the returned D [h^-1] (default 0 <= D <= 0.5).
    """

    def __init__(self, policy: Callable[[Array], Any], bounds: Bounds | None = None) -> None:
        if not callable(policy):
            raise ValueError(f"policy must be callable (obs -> D), got {policy!r}")
        self.policy = policy
        self.bounds = bounds if bounds is not None else Bounds()
        self._last = self.bounds.D_min

    def reset(self) -> None:
        """Reset the policy (if it can be) and the held D."""
        if callable(getattr(self.policy, "reset", None)):
            self.policy.reset()
        self._last = self.bounds.D_min

    def step(self, sample: Sample) -> float:
        """D [h^-1] for one measurement sample.

        Parameters
        ----------
        sample : Sample
            The measurement (t [h], y [kg m^-3], y_ref [kg m^-3], q0 [µmol m^-2 s^-1], ...).
        """
        t = float(sample.t)
        obs = np.array([float(sample.y), float(sample.q0), float(sample.y_ref), t % DAY if math.isfinite(t) else t])
        a = np.asarray(self.policy(obs), dtype=float).reshape(-1)
        u = float(a[0]) if a.size else math.nan
        self._last = self.bounds.clip(u, self._last)
        return self._last


__all__ = ["DAY", "OBSERVATION", "OPTIONS", "REWARDS", "ControllerPolicy", "EnvRanges", "PBREnv", "PolicyController",
           "Tables", "action_space", "check_X0", "check_action", "check_bounds", "draw_episodes", "make_tables",
           "observation_space", "scenario_case"]

register_envs()  # so that gymnasium.make("pbrlab.interop.gym:pbrlab/PBR-v0") works without `import pbrlab`
