"""The back-light rule in closed loop: the photodiode controller against X*(q0) and the dynamic optimum.

The :class:`~pbrlab.control.backlight.BacklightController` runs on the plant's photodiode (``light_back``,
:mod:`pbrlab.sensors`) at constant light q0 = 100, 600, 1000 for :data:`LOOP_HOURS` and on ``daylight``
(50 h), several seeds:

* at constant light its productivity is the net production per hour over the last :data:`LOOP_WINDOW`
  hours (harvest + X(T) - X(T - window), the RK4 quadrature of :func:`pbrlab.optimal.evaluate` under
  the D applied), beside the model-based law holding X*(q0) (the scenario's reference) and the two
  steady states P_gamma (gamma = 1) and P* (the setpoint map) of
  :func:`pbrlab.light_value.backlight_setpoint`;
* on ``daylight`` it is the net production over the run as a share of the dynamic optimum
  (:func:`pbrlab.optimal.solve`), as in ``pbrlab study adaptive``, beside the model-based law on X*(q0(t))
  (``daylight-followed``) and at the paper's 0.175 kg m^-3.

Needs the ``optimal`` extra (CasADi), imported where it is used. Drawn in :mod:`pbrlab.report.light`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, cast

import numpy as np

from .. import checks, config
from ..control.backlight import BacklightController
from ..light_value import backlight_setpoint
from ..metrics import WASHOUT_X, run_metrics
from ..models import TakacheModel
from ..registry import get_kind
from ..scenarios import Scenario, StepProfile, get_scenario
from ..simulate import Trajectory, simulate

LIGHTS = (100.0, 600.0, 1000.0)
"""The constant lights of the loops [µmol m^-2 s^-1] (those of the steady-state table)."""
LOOP_HOURS = 96.0
"""Length of the constant-light closed loops [h] (X0 = 0.17 kg m^-3, the scenarios' own)."""
LOOP_WINDOW = 24.0
"""Their productivity is counted over the last this many hours [h]."""
DAYLIGHT = "daylight"
CASE = "light-step"
"""The scenario the constant-light cases are made from (its X0)."""
MAX_SEEDS = 10_000
"""Most noise seeds per case (a count)."""


def constant_light(q0: float, X_ref: float, hours: float = LOOP_HOURS) -> Scenario:
    """The constant-light case of the back-light loops: q0 held, y_ref = X_ref (what a model-based law holds).

    Parameters
    ----------
    q0 : float
        Incident light [µmol m^-2 s^-1].
    X_ref : float
        Reference [kg m^-3] (the back-light controller does not read it).
    hours : float
        Horizon [h], > 0.
    """
    q0 = checks.positive("q0", q0, "µmol m^-2 s^-1")
    X_ref = checks.positive("X_ref", X_ref, "kg m^-3")
    hours = checks.positive("hours", hours, "h")
    return dataclasses.replace(get_scenario(CASE), name=f"constant light {q0:g}", light=StepProfile((float(q0),)),
                               reference=StepProfile((float(X_ref),)), duration=float(hours),
                               description="constant light, the back-light study")


def window_production(sc: Scenario, tr: Trajectory, hours: float = LOOP_WINDOW) -> float:
    """Net production per hour over the last ``hours`` of a run at constant light [kg m^-3 h^-1].

    (harvest + X(T) - X(T - hours)) / hours, the harvest int D X dt by the RK4 quadrature of
    :func:`pbrlab.optimal.evaluate` from the run's X(T - hours) under the D it applied.

    Parameters
    ----------
    sc : Scenario
        The run's scenario (its light held over the window).
    tr : Trajectory
        The run.
    hours : float
        The window [h], a whole number of sampling periods within the run.

    Raises
    ------
    ValueError
        On a window that is not > 0, not a whole number of sampling periods or longer than the run.
    """
    from ..optimal import make_problem
    from .adaptive import net_production  # the adaptive study's, here over the window

    sc = checks.instance("sc", sc, Scenario, "a pbrlab Scenario")
    tr = checks.instance("tr", tr, Trajectory, "a pbrlab Trajectory")
    hours = checks.positive("hours", hours, "h")
    if tr.t.size < 2:
        raise ValueError(f"tr must hold at least two samples, got {tr.t.size}")
    Ts = float(tr.t[1] - tr.t[0])
    k0 = int(round((tr.t[-1] - hours) / Ts))
    if k0 < 0 or abs((tr.t[-1] - tr.t[k0]) - hours) > 1e-6 * hours:
        raise ValueError(f"hours must be a whole number of sampling periods Ts = {Ts:g} h within the run "
                         f"({float(tr.t[-1] - tr.t[0]):g} h), got {checks.show(hours)}")
    window = dataclasses.replace(sc, duration=float(tr.t[-1] - tr.t[k0]), X0=float(tr.X[k0]))
    return net_production(make_problem(window, "net", Ts=Ts), np.asarray(tr.D[k0:-1])) / float(hours)


def _figures(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {"mean": float(a.mean()), "sd": float(a.std(ddof=1)) if a.size > 1 else 0.0,
            "min": float(a.min()), "max": float(a.max())}


def backlight_loop(*, seeds: int = 5, noise: float | None = None, light_noise: float | None = None,
                   daylight: bool = True, say=None) -> dict[str, Any]:
    """The back-light controller in closed loop on the plant's photodiode (module docstring).

    Parameters
    ----------
    seeds : int
        Noise seeds per case (a count, 1..MAX_SEEDS).
    noise : float, optional
        Noise of y, a fraction of X (default ``config`` ``loop.noise``); the model-based law reads y.
    light_noise : float, optional
        Noise of the photodiode, a fraction of G(L) (default ``config`` ``sensor.light_back``, 2 %).
    daylight : bool
        Also the ``daylight`` case and its dynamic optimum (IPOPT, about 20 s).
    say : callable, optional
        Progress lines.

    Returns
    -------
    dict
        ``constant``: per light of :data:`LIGHTS`, the steady states (``G_c``, ``X_gamma``, ``P_gamma``, ``X_opt``,
        ``P_opt``) and per controller (``backlight``, ``model-based``) the figures (``mean``, ``sd`` with ddof 1,
        ``min``, ``max``) over seeds of ``X`` (mean over the window) [kg m^-3], ``P`` [kg m^-3 h^-1] and ``D``
        [h^-1]; ``daylight``: rows of ``share`` of the dynamic optimum, ``TV`` of D [h^-1] and ``X_min``
        [kg m^-3]; ``optimum_net`` [kg m^-3]; ``runs``: seed 0's (t, X, D, light_back) of each case.
    """
    from ..optimal import make_problem, solve  # here, before any work: the optimal extra (CasADi)
    from .adaptive import net_production, replayed_tv

    seeds = checks.integer("seeds", seeds, low=1, high=MAX_SEEDS)
    noise = checks.noise_level("noise", config.get("loop.noise", noise))
    s_G = checks.noise_level("light_noise", config.get("sensor.light_back", light_noise))
    daylight = checks.instance("daylight", daylight, bool, "True or False")
    say = say or (lambda m: None)
    plant, no_sensor = TakacheModel(), cast(dict[str, Any], {})
    sens: dict[str, Any] = {"sensors": ("light_back",), "sensor_noise": {"light_back": s_G}}
    ss = backlight_setpoint(LIGHTS, plant)
    out: dict[str, Any] = {"constant": [], "daylight": [], "runs": {}, "noise": noise, "light_noise": s_G,
                           "seeds": seeds, "hours": LOOP_HOURS, "window": LOOP_WINDOW,
                           "X0": float(get_scenario(CASE).X0)}
    for i, q0 in enumerate(LIGHTS):
        sc = constant_light(q0, float(ss.X_opt[i]))
        row: dict[str, Any] = {"q0": q0, **{k: float(getattr(ss, a)[i]) for k, a in (
            ("G_c", "G_c"), ("X_gamma", "X"), ("D_gamma", "D"), ("P_gamma", "P"), ("X_opt", "X_opt"),
            ("P_opt", "P_opt"))}}
        for name, make, kw in (("backlight", BacklightController, sens), ("model-based", get_kind("model-based").make,
                                                                           no_sensor)):
            figs: dict[str, list[float]] = {"X": [], "P": [], "D": []}
            for s in range(seeds):
                tr = simulate(sc, make(), plant=plant, noise=noise, seed=s, **kw)
                last = tr.t >= tr.t[-1] - LOOP_WINDOW - 1e-9
                figs["X"].append(float(np.mean(tr.X[last])))
                figs["D"].append(float(np.mean(tr.D[last])))
                figs["P"].append(window_production(sc, tr))
                if s == 0:
                    out["runs"][f"{name}, q0 = {q0:g}"] = (tr.t, tr.X, tr.D, tr.light_back)
            row[name] = {k: _figures(v) for k, v in figs.items()}
        out["constant"].append(row)
        say(f"back-light loop at q0 = {q0:g}: P = {row['backlight']['P']['mean']:.5f} kg m^-3 h^-1 "
            f"({100 * row['backlight']['P']['mean'] / row['P_opt']:.2f} % of P*), model-based on X* "
            f"{100 * row['model-based']['P']['mean'] / row['P_opt']:.2f} %")
    if daylight:
        sc = get_scenario(DAYLIGHT)
        say("dynamic optimum of daylight (IPOPT) ...")
        problem = make_problem(sc, "net", Ts=config.get("loop.Ts"))
        opt = solve(problem)
        out["optimum_net"] = float(opt.net)
        designs = (("back-light rule (G_t = G_c at the first light)", sc, BacklightController, sens),
                   ("model-based law on X*(q0(t)) (daylight-followed)", get_scenario("daylight-followed"),
                    get_kind("model-based").make, no_sensor),
                   ("model-based law at the paper's 0.175", sc, get_kind("model-based").make, no_sensor))
        for label, case, make, kw in designs:
            share, tv, X_min, G_t = [], [], [], None
            for s in range(seeds):
                c = make()
                tr = simulate(case, c, plant=plant, noise=noise, seed=s, **kw)
                share.append(net_production(problem, np.asarray(tr.D[:-1])) / opt.net)
                tv.append(run_metrics(tr, case.phases()).total_variation_D)
                X_min.append(float(tr.X[1:].min()))
                G_t = getattr(c, "target", None)
                if s == 0:
                    out["runs"][f"{label}, daylight"] = (tr.t, tr.X, tr.D, tr.light_back)
            out["daylight"].append({"design": label, "share": _figures(share), "TV": _figures(tv),
                                    "X_min": float(min(X_min)), "washouts": int(sum(x < WASHOUT_X for x in X_min)),
                                    "G_target": G_t})
            say(f"{label} on daylight: {100 * np.mean(share):.2f} % of the dynamic optimum")
        out["daylight"].append({"design": "dynamic optimum (no noise)", "share": _figures([1.0]), "TV": _figures(
            [replayed_tv(sc, opt.D, config.get("loop.Ts"))]), "X_min": float(opt.X[1:].min()), "washouts": 0,
            "G_target": None})
        out["runs"]["dynamic optimum, daylight"] = (opt.t, opt.X, opt.D, None)
    return out


__all__ = ["DAYLIGHT", "LIGHTS", "LOOP_HOURS", "LOOP_WINDOW", "backlight_loop", "constant_light",
           "window_production"]
