"""Light and growth rate past the paper (computed here, drawn in :mod:`pbrlab.report.light`).

* **The back-light rule at steady state**: at each light, the steady state where the back light G(L)
  equals the compensation irradiance G_c (gamma = 1) against the productivity-optimal X*(q0)
  (:func:`pbrlab.light_value.backlight_setpoint`), at q0 = 100, 600, 1000 and over the range.
* **The value of light as an actuator**: the steady state of largest net value (biomass value minus the
  LEDs' electricity, per m^2 of lit face and per m^3 of culture) over (X, q0) in the LED range
  (:func:`pbrlab.light_value.optimal_light`) against the light held at the paper's 600 and at the top of
  the range (:func:`pbrlab.light_value.fixed_light`), at three electricity prices.
* **Specific-growth-rate control on the paper's case 1** (q0 600 -> 100 at 30 h): the references of mu
  are those of the paper's X references on the plant, mu_ref = mu(0.38, 600) then mu(0.17, 100)
  (:func:`case1_mu_references`). The model-free ``growth-rate`` law (:mod:`pbrlab.control.growth_rate`)
  tracks them, at its default gain and at :data:`FAST_K_MU`; the paper's iP, which regulates X on the X
  references, is scored on the same mu figures (:func:`mu_figures`) for comparison.
* **The same on the paper's case 2** (``daylight``), mu_ref(t) = mu(0.175, q0(t)) (:func:`case2_mu_reference`),
  the iP on the paper's X_ref = 0.175.
* **The back-light rule in closed loop**: :func:`pbrlab.study.backlight.backlight_loop`.
* **Light as an actuator, dynamic**: the optimum over (D, q_led) on ``daylight`` + LED and on ``led``
  against the LED held, and the two-input MPC (:mod:`pbrlab.study.light_actuator`).

:func:`run_light` computes them.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import checks, config
from ..control.growth_rate import NAME, GrowthRateController
from ..light_value import BacklightSetpoint, Prices, backlight_setpoint, fixed_light, net_value, optimal_light
from ..metrics import LAST_HOURS, run_metrics
from ..models import GrowthModel, TakacheModel
from ..registry import get_kind
from ..scenarios import StepProfile, TabulatedProfile, get_scenario
from ..setpoint import check_model, optimal_setpoint
from ..simulate import Trajectory, simulate
from .backlight import LIGHTS, MAX_SEEDS, backlight_loop, led_loop
from .light_actuator import mpc_rows, periodic_rows

ELECTRICITY_PRICES = (0.05, 0.15, 0.30)
"""The three electricity prices [cu kWh^-1]: cheap, the default, dear."""
FIXED_LIGHTS = (600.0, 1000.0)
"""The lights held without light control [µmol m^-2 s^-1]: the paper's 600 and the LEDs' top."""
CASE1 = "light-step"
CASE2 = "daylight"
FAST_K_MU = 8.0
"""The faster gain of the growth-rate law run beside its default [-] (less gain margin: :func:`gain_margin`)."""


def gain_margin(K_mu: float, q0: float, mu_ref: float) -> float | None:
    """The gain margin of the growth-rate loop [-] (:func:`pbrlab.interop.lti.law_loop`), None without python-control.

    Parameters
    ----------
    K_mu : float
        The law's gain [-].
    q0 : float
        Light [µmol m^-2 s^-1].
    mu_ref : float
        Reference [h^-1].
    """
    try:
        from ..interop import lti
    except ModuleNotFoundError:
        return None
    return float(lti.law_loop(NAME, q0, 1.0, mu_ref=mu_ref, K_mu=K_mu).margins()["gain_margin"])


def case1_mu_references(plant: TakacheModel | None = None) -> tuple[tuple[float, float], tuple[float]]:
    """The mu references of case 1: the plant's mu at the paper's X references and lights.

    Parameters
    ----------
    plant : TakacheModel, optional
        The plant (Table 1 by default).

    Returns
    -------
    mu_ref : (float, float)
        mu(0.38, 600) and mu(0.17, 100) [h^-1], before and after the step.
    times : (float,)
        The step [h].
    """
    plant = TakacheModel() if plant is None else checks.instance("plant", plant, TakacheModel, "a TakacheModel")
    sc = get_scenario(CASE1)
    t_step = sc.reference.times[0]
    q = sc.light(np.array([0.0, t_step]))
    X = sc.reference(np.array([0.0, t_step]))
    mu = plant.specific_growth_rate(X, q)
    return (float(mu[0]), float(mu[1])), (float(t_step),)


def mu_figures(tr: Trajectory, mu_ref: Any, plant: GrowthModel | None = None,
               last_hours: float | None = None) -> dict[str, list[float]]:
    """Figures of mu tracking, per phase of the run, from its trajectory and the plant's mu(X, q0).

    The true mu_k = mu(X_k, q0_k) of the plant at each sample, e = mu - mu_ref:

    * ``IAE_mu`` = int |e| dt [-] (h^-1 x h), trapezoid on the samples of the phase: the IAE of
      :func:`pbrlab.metrics.run_metrics` on the run with mu in place of X and mu_ref in place of y_ref;
    * ``offset_mu`` = mean e over the last ``last_hours`` of the phase [h^-1], ``offset_mu_pct`` = 100
      offset / mu_ref there [%];
    * ``X_end`` = X at the phase's last sample [kg m^-3].

    Parameters
    ----------
    tr : Trajectory
        The run (t [h], X [kg m^-3], q0 [µmol m^-2 s^-1]).
    mu_ref : StepProfile, TabulatedProfile or float
        The mu reference [h^-1]; a step profile's switching times split the run into phases (a tabulated
        one makes one phase, and its offset is relative to its mean over the window).
    plant : GrowthModel, optional
        The plant the run used (Table 1 by default; a TakacheModel or SimplifiedModel).
    last_hours : float, optional
        Window of the offset [h] (default :data:`pbrlab.metrics.LAST_HOURS`, 5 h).

    Returns
    -------
    dict of str to list of float
        ``start``, ``end`` [h] and each figure, one entry per phase.
    """
    plant = TakacheModel() if plant is None else check_model(plant, "plant")
    ref = (mu_ref if isinstance(mu_ref, StepProfile | TabulatedProfile)
           else StepProfile((checks.real("mu_ref", mu_ref, "h^-1"),)))
    w = checks.positive("last_hours", LAST_HOURS if last_hours is None else last_hours, "h")
    t, X, q0 = np.asarray(tr.t), np.asarray(tr.X), np.asarray(tr.q0)
    mu = plant.specific_growth_rate(X, q0)
    edges = [float(t[0]), *[s for s in ref.times if t[0] < s < t[-1]], float(t[-1])]
    as_mu = dataclasses.replace(tr, X=mu, y=mu, y_ref=ref(t))  # metrics' integrals of the error, on mu
    iae = [p.IAE for p in run_metrics(as_mu, list(zip(edges[:-1], edges[1:]))).phases]
    out: dict[str, list[float]] = {k: [] for k in ("start", "end", "IAE_mu", "offset_mu", "offset_mu_pct", "X_end")}
    for a, b, iae_p in zip(edges[:-1], edges[1:], iae):
        inside = (t >= a) & (t <= b)  # the phase's intervals: the sample at b closes the last one
        last = (t >= max(a, b - w)) & (t < b)
        r = (float(ref(np.array([a]))[0]) if isinstance(ref, StepProfile)  # constant within a phase
             else float(np.mean(ref(t[last]))))  # a varying reference: its mean over the window
        out["start"].append(a)
        out["end"].append(b)
        out["IAE_mu"].append(float(iae_p))
        out["offset_mu"].append(float(np.mean(mu[last] - r)))
        out["offset_mu_pct"].append(100.0 * out["offset_mu"][-1] / r)
        out["X_end"].append(float(X[inside][-1]))
    return out


@dataclass(frozen=True)
class LightStudy:
    """The three studies of this module.

    Attributes
    ----------
    backlight : BacklightSetpoint
        At :data:`LIGHTS`.
    backlight_range : BacklightSetpoint
        Over the LED range ``config`` ``light.q0_min`` .. ``light.q0_max`` (19 lights, geometric).
    value : list of dict
        One row per electricity price: the optimum and the fixed lights (:class:`~pbrlab.light_value.LightOptimum`
        fields), and the gain of light control, the optimum's value less the held light's [cu m^-2 h^-1]
        (a difference: the held value may be near 0 or negative).
    prices : Prices
        The biomass price and LED efficiency used (electricity varies).
    mu_ref : (float, float)
        The case-1 mu references [h^-1].
    mu_rows : list of dict
        Per design: mean and sample standard deviation (ddof = 1) over seeds of each phase's mu figures.
    runs : dict of str to Trajectory
        One run of each design (the first seed) for the figure.
    mu_runs : dict of str to ndarray
        The plant's mu(X(t), q0(t)) [h^-1] of each of ``runs``.
    value_curves : dict
        ``q0`` [µmol m^-2 s^-1] (a grid of the LED range) and, per electricity price (its str), the net value
        v*(q0) of X*(q0) [cu m^-2 h^-1].
    mu_law : dict
        The growth-rate law's tunings (``K_mu`` [-], ``tau_mu`` [h]) and ``margins``: the loop's gain margin
        [-] at each K_mu run, at the first phase's light ``q0`` and mu_ref (None without python-control).
    loop : dict
        The back-light controller in closed loop (:func:`pbrlab.study.backlight.backlight_loop`).
    case2 : dict
        mu tracking on case 2 (``daylight``, mu_ref = :func:`case2_mu_reference`): ``rows``, ``runs``,
        ``mu_runs`` as ``mu_rows``, ``runs``, ``mu_runs`` of case 1.
    actuator : dict
        Light as an actuator, dynamic (:mod:`pbrlab.study.light_actuator`): ``periodic`` and ``plans`` of
        ``periodic_rows``, ``led_loop`` (the back-light rule by the LED, :func:`pbrlab.study.backlight.led_loop`),
        ``mpc`` of ``mpc_rows`` (each absent where not computed).
    noise, seeds : float, int
        The case-1 runs' noise (a fraction of X) and seed count (the back-light loops' too).
    seconds : float
        Wall time [s].
    """

    backlight: BacklightSetpoint
    backlight_range: BacklightSetpoint
    value: list[dict[str, Any]]
    prices: Prices
    mu_ref: tuple[float, float]
    mu_rows: list[dict[str, Any]]
    runs: dict[str, Trajectory] = field(default_factory=dict)
    mu_runs: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    value_curves: dict[str, Any] = field(default_factory=dict)
    mu_law: dict[str, Any] = field(default_factory=dict)
    loop: dict[str, Any] = field(default_factory=dict)
    noise: float = 0.0
    seeds: int = 1
    case2: dict[str, Any] = field(default_factory=dict)
    actuator: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0


def value_rows(prices: Prices | None = None, electricity: tuple[float, ...] = ELECTRICITY_PRICES,
               fixed: tuple[float, ...] = FIXED_LIGHTS) -> list[dict[str, Any]]:
    """The optimum of net value with light control and with the light held, at each electricity price.

    Parameters
    ----------
    prices : Prices, optional
        Biomass price [cu kg^-1] and LED efficiency [µmol J^-1] (``config`` defaults); its electricity price
        is replaced by each of ``electricity``.
    electricity : tuple of float
        Electricity prices [cu kWh^-1], each >= 0.
    fixed : tuple of float
        Lights held without light control [µmol m^-2 s^-1].
    """
    base = Prices() if prices is None else checks.instance("prices", prices, Prices, "a pbrlab.light_value.Prices")
    rows = []
    for pe in checks.reals("electricity", electricity, "cu kWh^-1", low=0.0, max_size=100):
        p = Prices(electricity=float(pe), biomass=base.biomass, efficiency=base.efficiency)
        best = optimal_light(p)
        held = {f"{q:g}": vars(fixed_light(float(q), p)) for q in fixed}
        rows.append({"electricity": float(pe), "optimum": vars(best), "fixed": held,
                     "gain": {k: best.value - h["value"] for k, h in held.items()}})
    return rows


def case2_mu_reference(plant: TakacheModel | None = None, Ts: float | None = None) -> TabulatedProfile:
    """The mu reference of case 2: the plant's mu at the paper's X reference (0.175) under the daylight.

    mu_ref(t) = mu(0.175, q0(t)) at the samples, linear in between: holding it is holding X at 0.175 (D = mu).

    Parameters
    ----------
    plant : TakacheModel, optional
        The plant (Table 1 by default).
    Ts : float, optional
        Sampling period of the knots [h] (default ``config`` ``loop.Ts``).
    """
    plant = TakacheModel() if plant is None else checks.instance("plant", plant, TakacheModel, "a TakacheModel")
    Ts = checks.positive("Ts", config.get("loop.Ts", Ts), "h")
    sc = get_scenario(CASE2)
    t = np.linspace(0.0, sc.duration, round(sc.duration / Ts) + 1)
    mu = plant.specific_growth_rate(sc.reference(t), sc.light(t))
    return TabulatedProfile(tuple(t), tuple(mu))


def mu_tracking(scenario: str, prof: Any, plant: TakacheModel, seeds: int, noise: float,
                say=None) -> tuple[list[dict[str, Any]], dict[str, Trajectory], dict[str, NDArray[np.float64]]]:
    """The growth-rate law at its default and at :data:`FAST_K_MU` on ``prof``, and the paper's iP on X_ref.

    Parameters
    ----------
    scenario : str
        The case's scenario (its light, X0 and X reference for the iP).
    prof : StepProfile or TabulatedProfile
        The mu reference [h^-1].
    plant : TakacheModel
        The plant.
    seeds : int
        Noise seeds (a count, >= 1).
    noise : float
        Measurement noise of y, a fraction of X.
    say : callable, optional
        Progress lines.

    Returns
    -------
    rows, runs, mu_runs
        Per design the mean and sd (ddof = 1) over seeds of each phase's :func:`mu_figures`; the first seed's
        run and the plant's mu(X(t), q0(t)) [h^-1] along it.
    """
    say = say or (lambda m: None)
    sc = get_scenario(scenario)
    K = GrowthRateController(mu_ref=prof).K_mu
    designs = {f"growth-rate K_mu={K:g} (mu_ref)": lambda: GrowthRateController(mu_ref=prof),
               f"growth-rate K_mu={FAST_K_MU:g} (mu_ref)": lambda: GrowthRateController(mu_ref=prof, K_mu=FAST_K_MU),
               "model-free iP (X_ref, the paper)": lambda: get_kind("model-free").make()}
    mu_rows, runs, mu_runs = [], {}, {}
    for name, make in designs.items():
        figs = []
        for s in range(seeds):
            tr = simulate(sc, make(), plant=plant, noise=noise, seed=s)
            if s == 0:
                runs[name] = tr
                mu_runs[name] = plant.specific_growth_rate(tr.X, tr.q0)
            figs.append(mu_figures(tr, prof, plant))
        row: dict[str, Any] = {"design": name, "start": figs[0]["start"], "end": figs[0]["end"]}
        for k in ("IAE_mu", "offset_mu", "offset_mu_pct", "X_end"):
            row[k], row[f"{k}_sd"] = _stats([f[k] for f in figs])
        mu_rows.append(row)
        say(f"{scenario}, {name}: IAE_mu " + ", ".join(f"{v:.4f}" for v in row["IAE_mu"]) + " per phase")
    return mu_rows, runs, mu_runs


def _stats(values: list[list[float]]) -> tuple[list[float], list[float]]:
    a = np.asarray(values, dtype=float)
    sd = a.std(axis=0, ddof=1) if a.shape[0] > 1 else np.zeros(a.shape[1])
    return a.mean(axis=0).tolist(), sd.tolist()


def run_light(*, seeds: int = 5, noise: float | None = None, actuator_rows: bool = True, mpc: bool = False,
              mpc_seeds: int = 1, say=None) -> LightStudy:
    """Compute the study.

    Parameters
    ----------
    seeds : int
        Noise seeds of the case-1 runs and of each case of the back-light loops (a count, 1..MAX_SEEDS).
    noise : float, optional
        Measurement noise of y in those runs, a fraction of X (default ``config`` ``loop.noise``, 1 %).
    actuator_rows : bool
        The periodic optima over (D, q_led) (:func:`pbrlab.study.light_actuator.periodic_rows`, some 20 s).
    mpc : bool
        The two-input MPC in closed loop (:func:`pbrlab.study.light_actuator.mpc_rows`, minutes).
    mpc_seeds : int
        Its noise seeds per case and price (a count, >= 1).
    say : callable, optional
        Progress lines.
    """
    seeds = checks.integer("seeds", seeds, low=1, high=MAX_SEEDS)
    actuator_rows, mpc = checks.flag("actuator_rows", actuator_rows), checks.flag("mpc", mpc)
    mpc_seeds = checks.integer("mpc_seeds", mpc_seeds, low=1, high=MAX_SEEDS)
    noise = checks.fraction("noise", config.get("loop.noise", noise), high_open=True)
    say = say or (lambda m: None)
    t0 = time.perf_counter()
    loop = backlight_loop(seeds=seeds, noise=noise, say=say)  # first: without the optimal extra, at once
    plant = TakacheModel()
    bl = backlight_setpoint(LIGHTS, plant)
    rng = backlight_setpoint(np.geomspace(config.get("light.q0_min"), config.get("light.q0_max"), 19), plant)
    say("back-light rule: P_gamma / P* = " + ", ".join(f"{r:.4f} at {q:g}" for q, r in zip(bl.q0, bl.ratio)))
    rows = value_rows()
    grid = np.linspace(config.get("light.q0_min"), config.get("light.q0_max"), 46)
    X_opt = optimal_setpoint(plant, grid).X
    curves: dict[str, Any] = {"q0": grid}
    for pe in ELECTRICITY_PRICES:
        curves[f"{pe:g}"] = net_value(X_opt, grid, Prices(electricity=pe), plant)
    say("net value of light: " + ", ".join(f"q0* = {r['optimum']['q0']:.0f} at {r['electricity']:g}/kWh"
                                            for r in rows))
    mu_ref, times = case1_mu_references(plant)
    prof = StepProfile(mu_ref, times)
    q_first = float(get_scenario(CASE1).light(np.array([0.0]))[0])
    law = GrowthRateController(mu_ref=prof)
    mu_rows, runs, mu_runs = mu_tracking(CASE1, prof, plant, seeds, noise, say)
    case2 = mu_tracking(CASE2, case2_mu_reference(plant), plant, seeds, noise, say)
    actuator: dict[str, Any] = {}
    if actuator_rows:
        actuator["periodic"], actuator["plans"] = periodic_rows(ELECTRICITY_PRICES, say=say)
        actuator["led_loop"] = led_loop(seeds=seeds, noise=noise, say=say)
    if mpc:
        actuator["mpc"] = mpc_rows(ELECTRICITY_PRICES, seeds=mpc_seeds, noise=noise, say=say)
    return LightStudy(backlight=bl, backlight_range=rng, value=rows, prices=Prices(), mu_ref=mu_ref,
                      mu_rows=mu_rows, runs=runs, mu_runs=mu_runs, value_curves=curves, noise=noise,
                      mu_law={"K_mu": law.K_mu, "tau_mu": law.tau_mu, "q0": q_first,
                              "margins": {K: gain_margin(K, q_first, mu_ref[0]) for K in (law.K_mu, FAST_K_MU)}},
                      loop=loop, seeds=seeds, case2=dict(zip(("rows", "runs", "mu_runs"), case2)),
                      actuator=actuator, seconds=time.perf_counter() - t0)


__all__ = ["CASE1", "CASE2", "ELECTRICITY_PRICES", "FAST_K_MU", "FIXED_LIGHTS", "LIGHTS", "LightStudy",
           "case1_mu_references", "case2_mu_reference", "gain_margin", "mu_figures", "mu_tracking", "run_light",
           "value_rows"]
