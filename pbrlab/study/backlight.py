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

The back-light rule by the LED (:func:`led_loop`, drawn by :func:`pbrlab.report.backlight.led_section`): the
:class:`~pbrlab.control.backlight_led.BacklightLEDController` at the fixed dilution rates :data:`LED_DS` in the
``led`` reactor (ambient light 0, the LED's range of ``config``) for :data:`LED_HOURS`, and on ``daylight`` with
the LED as a supplement (range 0 .. q0_max) for :data:`LED_DAY_HOURS`. At constant D its productivity over the
last :data:`LOOP_WINDOW` hours and the light it settles at are set beside the model's steady state at D fixed
with G(L) = G_t (the reference, :func:`~pbrlab.control.backlight_led.led_schedule`'s brentq), the setpoint map's
P*(q0) at the light it settles at, and the optimum of net value over (D, q0) of
:func:`pbrlab.light_value.optimal_light` (the long-run optimum with light as an actuator: cheap, at steady
state). On daylight, beside the back-light rule by D (no LED): the production per day over days 3 to the end,
the LEDs' energy and the net value (:class:`pbrlab.light_value.Prices`); the dynamic optimum over (D, q_led)
is not computed here (no cheap one).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, cast

import numpy as np

from .. import checks, config
from ..control import LightBounds
from ..control.backlight import BacklightController
from ..control.backlight_led import BacklightLEDController, led_schedule
from ..light_value import KWH_PER_WATT_HOUR, Prices, backlight_setpoint, fixed_light, optimal_light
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
LED_DS = (0.035, 0.045, 0.05)
"""The fixed dilution rates of the LED loops [h^-1] (they settle near q0 = 120, 250 and 420 µmol m^-2 s^-1)."""
LED_HOURS = 480.0
"""Length of the constant-D LED loops [h]: the loop's inverse response makes it slow (days)."""
LED_DAY_HOURS = 240.0
"""Length of the daylight runs with the LED supplement [h] (10 days; counted from day 3)."""
LED_DAY_D = 0.045
"""The fixed D of the daylight runs [h^-1]."""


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
                tr = simulate(sc, cast(Any, make()), plant=plant, noise=noise, seed=s, **kw)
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
                # the target the law used: its diagnostic column (a compiled run leaves the object's state untouched)
                G_t = float(tr.extras["target"][-1]) if "target" in tr.extras else None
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


def led_production(tr: Trajectory, t0: float, t1: float) -> float:
    """Net production per hour over [t0, t1] of a run [kg m^-3 h^-1]: (int D X dt + X(t1) - X(t0)) / (t1 - t0).

    The harvest by the trapezoid rule on the samples under the D held over each interval (an error of order
    Ts^2 X''; the runs here are near steady state or slow). t0, t1 [h] are sample times of the run.

    Parameters
    ----------
    tr : Trajectory
        The run.
    t0, t1 : float
        The window [h], t0 < t1, within the run.
    """
    tr = checks.instance("tr", tr, Trajectory, "a pbrlab Trajectory")
    t0 = checks.real("t0", t0, "h")
    t1 = checks.real("t1", t1, "h", low=t0, low_open=True)
    k0, k1 = int(np.searchsorted(tr.t, t0 - 1e-9)), int(np.searchsorted(tr.t, t1 - 1e-9))
    if k1 >= tr.t.size or k0 >= k1:
        raise ValueError(f"the window [{t0:g}, {t1:g}] h must lie within the run (0 .. {float(tr.t[-1]):g} h)")
    X, D, dt = np.asarray(tr.X[k0:k1 + 1]), np.asarray(tr.D[k0:k1]), np.diff(tr.t[k0:k1 + 1])
    harvest = float(np.sum(D * 0.5 * (X[:-1] + X[1:]) * dt))
    return (harvest + float(X[-1] - X[0])) / float(tr.t[k1] - tr.t[k0])


def _led_scenario(hours: float) -> Scenario:
    return dataclasses.replace(get_scenario("led"), duration=float(hours))


def led_loop(*, seeds: int = 3, noise: float | None = None, light_noise: float | None = None,
             daylight: bool = True, prices: Prices | None = None, say=None) -> dict[str, Any]:
    """The back-light rule by the LED in closed loop, D fixed (module docstring).

    Parameters
    ----------
    seeds : int
        Noise seeds per case (a count, 1..MAX_SEEDS).
    noise : float, optional
        Noise of y, a fraction of X (default ``config`` ``loop.noise``; no law here reads y).
    light_noise : float, optional
        Noise of the photodiode, a fraction of G(L) (default ``config`` ``sensor.light_back``, 2 %).
    daylight : bool
        Also the ``daylight`` runs with the LED supplement.
    prices : Prices, optional
        Prices and LED efficiency of the net values (the ``config`` defaults).
    say : callable, optional
        Progress lines.

    Returns
    -------
    dict
        ``constant``: per D of :data:`LED_DS`, the reference (``q_ref`` [µmol m^-2 s^-1], ``X_ref`` [kg m^-3],
        ``P_ref`` [kg m^-3 h^-1]), the loop's figures over seeds (``q``, ``X``, ``G`` over the window, ``P``,
        ``value`` [cu m^-2 h^-1]), ``P_star`` (P*(q) at the light it settles at) and ``schedule``; ``optimum``
        (:func:`~pbrlab.light_value.optimal_light`'s q0, X, D, P and value); ``daylight``: rows per design of
        ``per_day`` [kg m^-3 d^-1], ``energy`` [kWh m^-2 d^-1] and ``value`` [cu m^-2 d^-1] over days 3 to the
        end; ``runs``: seed 0's (t, X, q_led) of each case.
    """
    seeds = checks.integer("seeds", seeds, low=1, high=MAX_SEEDS)
    noise = checks.noise_level("noise", config.get("loop.noise", noise))
    s_G = checks.noise_level("light_noise", config.get("sensor.light_back", light_noise))
    daylight = checks.instance("daylight", daylight, bool, "True or False")
    prices = Prices() if prices is None else checks.instance("prices", prices, Prices, "a pbrlab.light_value.Prices")
    say = say or (lambda m: None)
    plant = TakacheModel()
    L = float(plant.params.L)
    sens: dict[str, Any] = {"sensors": ("light_back",), "sensor_noise": {"light_back": s_G}}
    led = LightBounds()
    opt = optimal_light(prices, plant)
    out: dict[str, Any] = {"constant": [], "daylight": [], "runs": {}, "noise": noise, "light_noise": s_G,
                           "seeds": seeds, "hours": LED_HOURS, "window": LOOP_WINDOW, "day_hours": LED_DAY_HOURS,
                           "led": dataclasses.asdict(led), "prices": dataclasses.asdict(prices),
                           "optimum": {k: float(getattr(opt, k)) for k in ("q0", "X", "D", "P", "value")}}
    sc = _led_scenario(LED_HOURS)
    for D in LED_DS:
        figs: dict[str, list[float]] = {"q": [], "X": [], "G": [], "P": [], "value": []}
        G_t = math.nan
        for s in range(seeds):
            c = BacklightLEDController(D_fixed=D, led=led)
            tr = simulate(sc, cast(Any, c), plant=plant, noise=noise, seed=s, led=led, **sens)  # it returns a Move
            ql = np.asarray(tr.q_led)
            last = (tr.t >= tr.t[-1] - LOOP_WINDOW - 1e-9) & (tr.t < tr.t[-1] - 1e-9)  # the window's intervals
            q = float(np.mean(ql[last]))
            P = led_production(tr, float(tr.t[-1]) - LOOP_WINDOW, float(tr.t[-1]))
            figs["q"].append(q)
            figs["X"].append(float(np.mean(tr.X[last])))
            figs["G"].append(float(np.mean(np.asarray(tr.light_back)[last])))
            figs["P"].append(P)
            figs["value"].append(prices.biomass * L * P - float(np.mean(prices.light_cost(ql[last]))))
            G_t = c.target
            if s == 0:
                out["runs"][f"D = {D:g}"] = (tr.t, tr.X, tr.q_led)
        ref = led_schedule(D, G_target=G_t)  # the model's steady state at D fixed with G(L) = G_t (brentq)
        q_mean = float(np.mean(figs["q"]))
        row: dict[str, Any] = {"D": D, "G_t": G_t, "q_ref": ref.q_e, "X_ref": ref.X_e, "P_ref": D * ref.X_e,
               "P_star": float(fixed_light(q_mean, prices, plant).P),
               "schedule": {"Kc": ref.Kc, "Ti": ref.Ti, "theta": ref.theta, "K": ref.K, "z": ref.z},
               **{k: _figures(v) for k, v in figs.items()}}
        out["constant"].append(row)
        say(f"LED loop at D = {D:g}: q settles at {q_mean:.1f} (reference {ref.q_e:.1f}), P = "
            f"{row['P']['mean']:.5f} ({100 * row['P']['mean'] / row['P_star']:.2f} % of P*(q))")
    if daylight:
        sc = dataclasses.replace(get_scenario(DAYLIGHT), duration=LED_DAY_HOURS)
        sup = LightBounds(q_min=0.0, q_init=0.0)
        designs = ((f"back-light rule by the LED, D = {LED_DAY_D:g} (LED supplement)",
                    lambda: BacklightLEDController(D_fixed=LED_DAY_D, led=sup), sup),
                   ("back-light rule by D (no LED)", BacklightController, None))
        for label, make, bounds in designs:
            per_day, energy, value = [], [], []
            for s in range(seeds):
                kw = dict(sens, led=bounds) if bounds is not None else sens
                tr = simulate(sc, cast(Any, make()), plant=plant, noise=noise, seed=s, **kw)
                t0, t1 = 48.0, float(tr.t[-1])
                days = (t1 - t0) / 24.0
                P = led_production(tr, t0, t1) * 24.0
                ql = np.zeros(tr.t.size) if tr.q_led is None else np.asarray(tr.q_led)
                k = (tr.t >= t0 - 1e-9) & (tr.t < t1 - 1e-9)
                Ts = float(tr.t[1] - tr.t[0])
                per_day.append(P)
                energy.append(float(np.sum(prices.power(ql[k]))) * Ts * KWH_PER_WATT_HOUR / days)  # kWh m^-2 d^-1
                value.append(prices.biomass * L * P - float(np.sum(prices.light_cost(ql[k]))) * Ts / days)
                if s == 0:
                    out["runs"][f"{label}, daylight"] = (tr.t, tr.X, ql)
            out["daylight"].append({"design": label, "per_day": _figures(per_day), "energy": _figures(energy),
                                    "value": _figures(value)})
            say(f"{label} on daylight: {np.mean(per_day):.4f} kg m^-3 per day, {np.mean(energy):.3f} kWh m^-2 "
                "per day")
    return out


__all__ = ["DAYLIGHT", "LED_DAY_D", "LED_DAY_HOURS", "LED_DS", "LED_HOURS", "LIGHTS", "LOOP_HOURS", "LOOP_WINDOW",
           "backlight_loop", "constant_light", "led_loop", "led_production", "window_production"]
