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
* ``washout``: X fell below ``washout_threshold`` (default 0.01 kg m^-3).

A phase owns the sample intervals that start in [t_start, t_end); a reference step at
a sampling instant belongs to the phase it starts. The run's integrals, pump movement
and harvest are the sums of its phases'.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .simulate import Trajectory

BAND = 0.02
STEP = 0.10  # a phase "starts with a step" when |e(start)| exceeds this fraction of y_ref
LAST_HOURS = 5.0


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

    def to_dict(self) -> dict:
        """Plain dict with the phases as a list of dicts."""
        d = asdict(self)
        d["phases"] = [p.to_dict() for p in self.phases]
        return d


def _trapz(f: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t))) if t.size > 1 else 0.0


def phase_metrics(tr: Trajectory, start: float, end: float, washout_threshold: float = 0.01) -> PhaseMetrics:
    """Figures of the phase [start, end] of one run (reference continuous inside it).

    The phase owns the sample intervals [t_k, t_k+1) that start in [start, end): its
    integrals run from ``start`` to ``end`` with the phase's own reference (so the phases
    of a run add up to the run), its pump movement includes the jump of D at its start,
    and its event times (reach, settle, overshoot) use the samples start <= t_k < end,
    plus t = end for the last phase.
    """
    t, n = tr.t, tr.t.size - 1
    tol = 1e-9 * tr.Ts
    i0 = int(np.searchsorted(t, start - tol))
    i1 = min(int(np.searchsorted(t, end - tol)), n)  # the sample at `end` (or the horizon)
    ref = float(tr.y_ref[i0])
    tt, X = t[i0:i1 + 1], tr.X[i0:i1 + 1]
    # the phase's own reference up to and including its end point: at a step (i1 < n) the
    # end point keeps the value before the step (the reference is continuous inside a phase)
    r = np.append(tr.y_ref[i0:i1], tr.y_ref[i1] if i1 == n else tr.y_ref[i1 - 1])
    e = X - r
    events = slice(0, len(tt) if i1 == n else len(tt) - 1)
    inside = np.abs(e[events]) <= BAND * np.abs(r[events])
    reach = float(tt[np.argmax(inside)] - start) if inside.any() else math.nan
    outside = np.nonzero(~inside)[0]
    if not inside[-1]:
        settle = math.nan
    else:
        settle = 0.0 if outside.size == 0 else float(tt[outside[-1] + 1] - start)
    e0 = float(e[0])
    overshoot = (100.0 * max(0.0, float(np.max(-math.copysign(1.0, e0) * e[events]))) / abs(e0)
                 if abs(e0) > STEP * abs(ref) else math.nan)
    tail = (tt >= end - LAST_HOURS - tol) & (tt < end - tol)  # the last 5 h, [end - 5, end)
    offset = float(np.mean(e[tail]))
    offset_pct = 100.0 * float(np.mean(e[tail] / r[tail])) if np.all(r[tail] != 0) else math.nan
    D = tr.D[i0:i1]  # applied on the phase's intervals
    jumps = np.abs(np.diff(tr.D[max(i0 - 1, 0):i1]))
    D_min, D_max = tr.settings.get("D_min", 0.0), tr.settings.get("D_max", 0.5)
    harvested = float(np.sum(D * 0.5 * (X[1:] + X[:-1]) * np.diff(tt)))
    return PhaseMetrics(
        start=float(start), end=float(end), y_ref=ref, IAE=_trapz(np.abs(e), tt), ISE=_trapz(e * e, tt),
        offset=offset, offset_pct=offset_pct, reach_time=reach,
        settling_time=settle, overshoot_pct=overshoot, total_variation_D=float(np.sum(jumps)),
        time_at_bound=float(np.sum((np.abs(D - D_min) < 1e-12) | (np.abs(D - D_max) < 1e-12)) * tr.Ts),
        harvested=harvested, productivity=harvested / float(end - start),
        washout=bool(np.min(X) < washout_threshold))


def run_metrics(tr: Trajectory, phases: list[tuple[float, float]],
                washout_threshold: float = 0.01) -> RunMetrics:
    """Whole-run and per-phase figures of a trajectory; the run's integrals are sums over phases.

    Parameters
    ----------
    tr : Trajectory
    phases : list of (start, end)
        Constant-reference phases [h] covering the run, e.g. ``Scenario.phases()``.
    washout_threshold : float
        X below which the culture counts as washed out [kg m^-3].
    """
    ph = tuple(phase_metrics(tr, a, b, washout_threshold=washout_threshold) for a, b in phases)
    D_min = tr.settings.get("D_min", 0.0)
    active = np.nonzero(np.abs(tr.D - D_min) > 1e-12)[0]
    batch = float(tr.t[active[0]]) if active.size else float(tr.t[-1])
    harvested = sum(p.harvested for p in ph)
    return RunMetrics(
        label=tr.label, scenario=tr.scenario, IAE=sum(p.IAE for p in ph), ISE=sum(p.ISE for p in ph),
        total_variation_D=sum(p.total_variation_D for p in ph), time_at_bound=sum(p.time_at_bound for p in ph),
        harvested=harvested, productivity=harvested / float(tr.t[-1] - tr.t[0]), batch_time=batch,
        washout=bool(np.min(tr.X) < washout_threshold), phases=ph)
