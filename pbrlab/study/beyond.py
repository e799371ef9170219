"""Two studies past the paper, computed with the batch engine and the sweep runner (no plotting here).

* The robustness map: mu0 of the model-based law from 0.05 to 0.25 h^-1 (21 values),
  noise from 0 to 5 % (11 values), 100 seeds each, for the paper's three controllers at their
  default tunings (:data:`CONTROLLERS`), on the light step (69,300 runs). The same
  spec ships as ``examples/robustness.toml``; :func:`robustness_study` runs it with
  :func:`pbrlab.sweep.runner.run_sweep` into a folder it is given, so every run's row is kept.
* Following X*(q0(t)) on the day/night cycle: the productivity of a reference that
  follows the optimal setpoint as closely as the culture can
  (:mod:`pbrlab.reference`), against the paper's constant 0.175 kg m^-3.

:func:`run_beyond` computes both; :mod:`pbrlab.report.beyond` renders the result.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import pyarrow as pa

from .. import checks, config
from ..batch import simulate_batch
from ..reference import AttainableReference, attainable_reference
from ..registry import KINDS
from ..scenarios import DaylightProfile, get_scenario
from ..sweep.runner import run_sweep
from ..sweep.spec import SweepSpec, parse_spec
from ..sweep.summary import robustness_region

MAX_SEEDS = 10_000
"""Most noise seeds per controller and scenario of :func:`followed_setpoint_study` (a count)."""

CONTROLLERS: tuple[str, ...] = ("model-based", "model-free", "pi")
"""The designs compared: the paper's three kinds (names of :data:`pbrlab.registry.KINDS`), each at its default
tunings. A kind registered later (the extremum-seeking optimizer, a user's) has studies of its own: the map and
its example spec stay the paper's."""
OFFSET_TOL_PCT = 1.0
"""|offset| below which a run keeps the culture on target [%]."""
BIAS_NOISE_LEVELS = (0.0, 0.01, 0.03, 0.05)
"""Noise levels (fractions of X) of the offset-bias table."""


def robustness_spec(mu0_points: int = 21, noise_points: int = 11, seeds: int = 100) -> SweepSpec:
    """The robustness map's sweep (defaults: that of ``examples/robustness.toml``)."""
    return parse_spec({
        "sweep": {"name": "robustness", "scenario": "light-step", "Ts": 0.1, "seeds": seeds, "chunk": 4096},
        "grid": {"model.mu0": {"linspace": [0.05, 0.25, mu0_points]},
                 "noise": {"linspace": [0.0, 0.05, noise_points]}},
        "controller": [{"kind": k, **KINDS[k].defaults()} for k in CONTROLLERS],
    }, source="robustness")


@dataclass(frozen=True)
class RobustnessStudy:
    """The robustness sweep, its store and what the report reads off it.

    Attributes
    ----------
    spec : SweepSpec
        The sweep that was run.
    out : Path
        Its folder: manifest, Parquet chunks, ``summary.md`` / ``summary.json``.
    table : pyarrow.Table
        Every run's row (parameters and metrics).
    region : dict
        :func:`pbrlab.sweep.summary.robustness_region` over (``model.mu0`` [h^-1], ``noise``).
    noise_rows : list of dict
        Per noise level (``noise``, fraction of X): for each controller, ``success_pct`` (runs that
        succeed over all mu0 and seeds [%]) and ``pump_movement`` (mean total variation of D [h^-1]).
    bias_rows : list of dict
        Per controller (``controller``) and level of :data:`BIAS_NOISE_LEVELS` (``levels``, in
        order): ``offset_mean`` and ``offset_sd`` [%] over mu0 and seeds, ``time_at_bound`` [h]
        (mean time D sits on a bound).
    per_kind : dict of str to dict
        Per controller: ``area_fraction`` (share of the (mu0, noise) cells where every seed
        succeeds), ``mu0_band`` and ``mu0_band_1pct`` ((lowest, highest) mu0 [h^-1] where every
        seed succeeds without noise and at 1 % noise; None if nowhere), ``max_noise`` (largest
        noise level at which every run at every mu0 succeeds; nan if none) and ``pump_movement``
        (mean total variation of D over mu0 and seeds [h^-1], one per noise level).
    one_pct : int
        Index of the 1 % noise level in ``region["y_values"]``.
    seconds : float
        Wall-clock time [s].
    """

    spec: SweepSpec
    out: Path
    table: pa.Table
    region: dict
    noise_rows: list[dict]
    bias_rows: list[dict]
    per_kind: dict[str, dict]
    one_pct: int
    seconds: float


def robustness_study(out: str | Path, spec: SweepSpec | None = None) -> RobustnessStudy:
    """Run the robustness sweep into a folder and summarize it.

    Parameters
    ----------
    out : str or Path
        The sweep's folder, absent or empty: it receives the store (manifest, Parquet chunks) and
        ``summary.md`` / ``summary.json`` (:func:`pbrlab.sweep.runner.run_sweep`); nothing is drawn.
    spec : SweepSpec, optional
        The sweep; :func:`robustness_spec` (69,300 runs) by default.
    """
    t0 = time.perf_counter()
    spec = spec if spec is not None else robustness_spec()
    res = run_sweep(spec, out, progress=False)
    region = robustness_region(res.table, "model.mu0", "noise", offset_tol_pct=OFFSET_TOL_PCT)
    one_pct = int(np.argmin(np.abs(region["y_values"] - 0.01)))
    per_kind = {kind: {"area_fraction": region["labels"][kind]["area_fraction"],
                       "mu0_band": _mu0_band(region, kind, 0), "mu0_band_1pct": _mu0_band(region, kind, one_pct),
                       "max_noise": _max_noise(region, kind),
                       "pump_movement": [float(np.mean(v)) for v in region["labels"][kind]["pump_movement"]]}
                for kind in CONTROLLERS}
    return RobustnessStudy(spec=spec, out=Path(out), table=res.table, region=region,
                           noise_rows=_noise_rows(region), bias_rows=_bias_rows(res.table), per_kind=per_kind,
                           one_pct=one_pct, seconds=time.perf_counter() - t0)


def _mu0_band(region: dict, kind: str, noise_index: int) -> tuple[float, float] | None:
    """(lowest, highest) mu0 [h^-1] at which every seed succeeds at one noise level; None if none."""
    ok = region["labels"][kind]["all_success"][noise_index]
    x = region["x_values"][ok]
    return None if x.size == 0 else (float(x.min()), float(x.max()))


def _max_noise(region: dict, kind: str) -> float:
    """Largest noise level at which every run at every mu0 succeeds (nan if none)."""
    ok = region["labels"][kind]["all_success"].all(axis=1)
    levels = region["y_values"][ok]
    return float(levels.max()) if levels.size else float("nan")


def _noise_rows(region: dict) -> list[dict]:
    rows = []
    for j, s in enumerate(region["y_values"]):
        row: dict = {"noise": float(s), "success_pct": {}, "pump_movement": {}}
        for kind in CONTROLLERS:
            d = region["labels"][kind]
            n = d["n"][j]
            row["success_pct"][kind] = float(100 * np.sum(d["success"][j] * n) / np.sum(n))
            row["pump_movement"][kind] = float(np.sum(d["pump_movement"][j] * n) / np.sum(n))
        rows.append(row)
    return rows


def _bias_rows(table: pa.Table) -> list[dict]:
    label = np.asarray(table.column("label").to_pylist())
    noise = table.column("noise").to_numpy()
    offset = table.column("offset_pct").to_numpy()
    at_bound = table.column("time_at_bound").to_numpy()
    rows = []
    for kind in CONTROLLERS:
        levels = []
        for s in BIAS_NOISE_LEVELS:
            m = (label == kind) & np.isclose(noise, s)
            levels.append({"noise": s, "offset_mean": float(np.mean(offset[m])), "offset_sd": float(np.std(offset[m])),
                           "time_at_bound": float(np.mean(at_bound[m]))})
        rows.append({"controller": kind, "levels": levels})
    return rows


@dataclass(frozen=True)
class FollowedStudy:
    """Productivity on the day/night cycle, constant reference vs the followed X*(q0(t)).

    Attributes
    ----------
    reference : AttainableReference
        The followed reference and the perfect-knowledge pump sequence that makes it.
    rows : list of dict
        One per (scenario, controller): means and standard deviations over the seeds of
        the harvested biomass and the net production [kg m^-3 over the horizon], the
        productivity [kg m^-3 h^-1], IAE [kg m^-3 h] and pump movement [h^-1].
    trajectories : dict
        (scenario, controller) -> (t, X, D) of seed 0, for the figure.
    noise : float
        Measurement noise (fraction of X).
    seeds : int
    reference_row : dict
        The perfect-knowledge pump sequence itself: ``harvested`` and ``net`` [kg m^-3 over the
        horizon], ``total_variation_D`` [h^-1], ``pump_off_per_day`` (hours of each day, sunrise
        to sunset, with D = 0 [h]), ``X_peak``, ``target_max`` and ``target_min`` (largest X of the
        reference, largest and smallest X*(q0(t)) [kg m^-3]).
    """

    reference: AttainableReference
    rows: list[dict]
    trajectories: dict
    noise: float
    seeds: int
    reference_row: dict

    def gain_pct(self, kind: str, what: str = "harvested") -> float:
        """Relative gain [%] of following X*(q0(t)) over the constant reference, for one controller."""
        by = {(r["scenario"], r["controller"]): r for r in self.rows}
        a, b = by["daylight", kind][what], by["daylight-followed", kind][what]
        return 100.0 * (b - a) / a


def followed_setpoint_study(seeds: int = 20, noise: float | None = None) -> FollowedStudy:
    """Run the three controllers on ``daylight`` and ``daylight-followed``, ``seeds`` noise streams each.

    Parameters
    ----------
    seeds : int
        Noise seeds per controller and scenario (count, 1 to :data:`MAX_SEEDS`).
    noise : float, optional
        Measurement noise (standard deviation as a fraction of X; default ``config`` ``loop.noise``).
    """
    seeds = checks.integer("seeds", seeds, low=1, high=MAX_SEEDS)
    noise = checks.nonnegative("noise", config.get("loop.noise", noise), "(a fraction of X)")
    daylight = get_scenario("daylight")
    ref = attainable_reference(daylight)
    kinds = np.repeat(CONTROLLERS, seeds)
    runs = {"controller": kinds, "seed": np.tile(np.arange(seeds), len(CONTROLLERS)),
            "noise": np.full(kinds.size, noise)}
    rows, trajectories = [], {}
    for name in ("daylight", "daylight-followed"):
        res = simulate_batch(runs, name, record=True)
        m = res.metrics
        X = cast(np.ndarray, res.X)  # recorded (record=True)
        net = m["harvested"] + X[:, -1] - X[:, 0]
        for kind in CONTROLLERS:
            sel = kinds == kind
            row: dict[str, Any] = {"scenario": name, "controller": kind, "runs": int(sel.sum())}
            for key, v in (("harvested", m["harvested"]), ("net", net), ("productivity", m["productivity"]),
                           ("IAE", m["IAE"]), ("total_variation_D", m["total_variation_D"])):
                row[key], row[f"{key}_sd"] = float(np.mean(v[sel])), float(np.std(v[sel]))
            row["washout"] = int(np.sum(m["washout"][sel]))
            rows.append(row)
            i = int(np.argmax(sel))
            trajectories[name, kind] = (res.t, X[i], cast(np.ndarray, res.D)[i])
    return FollowedStudy(reference=ref, rows=rows, trajectories=trajectories, noise=noise, seeds=seeds,
                         reference_row=_reference_row(ref, cast(DaylightProfile, daylight.light)))


def _reference_row(ref: AttainableReference, light: DaylightProfile) -> dict:
    hour = np.mod(ref.t[:-1], light.period)
    day = (hour >= light.sunrise) & (hour < light.sunset)
    dt = np.diff(ref.t)
    length = light.sunset - light.sunrise
    return {"harvested": float(ref.harvested), "net": float(ref.harvested + ref.X[-1] - ref.X[0]),
            "total_variation_D": float(np.sum(np.abs(np.diff(ref.D)))),
            "pump_off_per_day": float(length * np.sum(dt[day & (ref.D <= 1e-12)]) / np.sum(dt[day])),
            "X_peak": float(ref.X.max()), "target_max": float(ref.target.max()),
            "target_min": float(ref.target.min())}


@dataclass(frozen=True)
class BeyondStudy:
    """Both studies past the paper.

    Attributes
    ----------
    robustness : RobustnessStudy
    followed : FollowedStudy
    seconds : float
        Wall-clock time of both [s].
    """

    robustness: RobustnessStudy
    followed: FollowedStudy
    seconds: float

    @property
    def runs(self) -> int:
        """Closed loops of the robustness map."""
        return self.robustness.spec.n_runs


def run_beyond(sweep_dir: str | Path, say: Callable[[str], None] | None = None) -> BeyondStudy:
    """Compute both studies past the paper.

    Parameters
    ----------
    sweep_dir : str or Path
        Folder of the robustness sweep's store, absent or empty (``pbrlab reproduce`` puts it
        inside the reproduction, at ``pbrlab.report.reproduce.SWEEP_DIR``).
    say : callable, optional
        Progress messages, one line each.
    """
    t0 = time.perf_counter()
    spec = robustness_spec()
    if say:
        say(f"robustness map: {spec.n_runs} closed loops ...")
    robustness = robustness_study(sweep_dir, spec)
    if say:
        say("following X*(q0(t)) on the day/night cycle ...")
    followed = followed_setpoint_study()
    return BeyondStudy(robustness=robustness, followed=followed, seconds=time.perf_counter() - t0)
