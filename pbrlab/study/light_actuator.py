"""The value of light as an actuator, dynamic: the optimum over (D, q_led) against the LED held, and the MPC.

Two cases (:data:`CASES`): ``daylight`` with an LED supplement (ambient day/night light + q_led, the LED
0..``light.q0_max``: it may go dark) and ``led`` (ambient 0, the LED alone within ``light.q0_min`` ..
``light.q0_max``), each at the three electricity prices of :data:`pbrlab.study.light.ELECTRICITY_PRICES`:

* the periodic 24 h regime (X(24 h) = X(0), :func:`pbrlab.optimal.light.solve_light` on the ``"periodic"``
  problem) with light control, with the LED held at its best constant, and without an LED (``daylight``
  only: in the dark nothing grows); net value per day and m^2 of lit face;
* with ``mpc``: the two-input economic MPC (``EconomicMPC(..., led=, prices=)``) in closed loop over each
  scenario's horizon from its X0, under noise, as a share of the open-loop optimum of net value over the same
  horizon (``"net"`` problem, the same X0 and first LED light), its inputs replayed through the RK4
  quadrature (:func:`pbrlab.optimal.light.value_of`).

Needs the ``optimal`` extra (CasADi), imported where it is used. Drawn in :mod:`pbrlab.report.light`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import checks, config
from ..control import LightBounds
from ..light_value import Prices
from ..scenarios import get_scenario
from ..simulate import simulate

CASES = ("daylight", "led")
"""The scenarios: the day/night light with an LED supplement, and the LED alone."""
PERIOD = 24.0
"""The period of the periodic regime [h]."""
MPC_HORIZON = 24.0
"""The closed-loop MPC's horizon [h]."""
MPC_EVERY = 5
"""The closed-loop MPC re-solves every this many samples (a count; 0.5 h at Ts = 0.1 h)."""


def led_of(case: str) -> LightBounds:
    """The LED of a case: from 0 on ``daylight`` (a supplement), the config's range on ``led``.

    Parameters
    ----------
    case : str
        One of :data:`CASES`.
    """
    checks.choice("case", case, CASES)
    return LightBounds(q_min=0.0, q_init=0.0) if case == "daylight" else LightBounds()


def _brief(plan: Any) -> dict[str, float]:
    day = 24.0 / plan.horizon
    return {"value_day": plan.value * day, "q_led_mean": plan.q_led_mean, "q_led_min": float(np.min(plan.q_led)),
            "q_led_max": float(np.max(plan.q_led)), "energy_day": plan.energy * day,
            "production_day": plan.production * day, "X_mean": float(np.mean(plan.X)), "iterations": plan.iterations}


def periodic_rows(electricity: tuple[float, ...], prices: Prices | None = None,
                  say=None) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The periodic regimes of each case and price, with light control, the LED at its best constant, no LED.

    Parameters
    ----------
    electricity : tuple of float
        Electricity prices [cu kWh^-1], each >= 0.
    prices : Prices, optional
        Biomass price and LED efficiency (``config`` defaults); its electricity price is replaced.
    say : callable, optional
        Progress lines.

    Returns
    -------
    rows : list of dict
        Per case and price: ``control``, ``best`` and ``none`` (None on ``led``) as value per day
        [cu m^-2 d^-1], LED light [µmol m^-2 s^-1], energy [kWh m^-2 d^-1], production [kg m^-3 d^-1]; the
        gains of control [cu m^-2 d^-1] over the two.
    plans : dict
        The regime with light control at each case and price (key ``"case, price"``): t [h], D [h^-1],
        q_led [µmol m^-2 s^-1], the ambient light at the samples [µmol m^-2 s^-1].
    """
    from ..optimal import make_problem
    from ..optimal.light import BEST, solve_light

    base = Prices() if prices is None else checks.instance("prices", prices, Prices, "a pbrlab.light_value.Prices")
    say = say or (lambda m: None)
    rows, plans = [], {}
    for case in CASES:
        sc = get_scenario(case)
        pr = make_problem(sc, "periodic", period=PERIOD)
        led = led_of(case)
        dark = not np.any(pr.q_stage > 0.0)
        for pe in checks.reals("electricity", electricity, "cu kWh^-1", low=0.0, max_size=100):
            p = Prices(electricity=float(pe), biomass=base.biomass, efficiency=base.efficiency)
            best = solve_light(pr, led, p, hold=BEST)
            free = solve_light(pr, led, p, D0=best.D, q_led0=best.q_led)
            none = None if dark else solve_light(pr, led, p, hold=0.0)
            row: dict[str, Any] = {"case": case, "electricity": float(pe), "control": _brief(free),
                                   "best": _brief(best), "none": None if none is None else _brief(none)}
            row["gain_best"] = row["control"]["value_day"] - row["best"]["value_day"]
            row["gain_none"] = None if none is None else row["control"]["value_day"] - row["none"]["value_day"]
            rows.append(row)
            plans[f"{case}, {pe:g}"] = {"t": pr.t, "D": free.D, "q_led": free.q_led, "ambient": sc.light(pr.t)}
            say(f"{case} at {pe:g}/kWh: {row['control']['value_day']:.4f} cu m^-2 d^-1 with light control, "
                f"{row['best']['value_day']:.4f} at the best constant {best.q_led[0]:.0f}")
    return rows, plans


def mpc_rows(electricity: tuple[float, ...], *, seeds: int = 1, noise: float | None = None,
             prices: Prices | None = None, say=None) -> list[dict[str, Any]]:
    """The two-input economic MPC in closed loop, as a share of the open-loop optimum over the same horizon.

    Parameters
    ----------
    electricity : tuple of float
        Electricity prices [cu kWh^-1], each >= 0.
    seeds : int
        Noise seeds per case and price (a count, >= 1).
    noise : float, optional
        Measurement noise of y, a fraction of X (default ``config`` ``loop.noise``); the MPC's estimator
        assumes the same.
    prices : Prices, optional
        Biomass price and LED efficiency (``config`` defaults); its electricity price is replaced.
    say : callable, optional
        Progress lines.

    Returns
    -------
    list of dict
        Per case and price: the optimum's value [cu m^-2], the MPC's per seed, their ``share`` (mean, sd),
        the MPC's mean LED light [µmol m^-2 s^-1], its failed solves and mean solve time [s].
    """
    from ..optimal import EconomicMPC, make_problem
    from ..optimal.light import solve_light, value_of

    seeds = checks.integer("seeds", seeds, low=1, high=10_000)
    noise = checks.fraction("noise", config.get("loop.noise", noise), high_open=True)
    base = Prices() if prices is None else checks.instance("prices", prices, Prices, "a pbrlab.light_value.Prices")
    say = say or (lambda m: None)
    rows = []
    for case in CASES:
        sc = get_scenario(case)
        pr = make_problem(sc, "net")
        led = led_of(case)
        for pe in checks.reals("electricity", electricity, "cu kWh^-1", low=0.0, max_size=100):
            p = Prices(electricity=float(pe), biomass=base.biomass, efficiency=base.efficiency)
            opt = solve_light(pr, led, p)
            values, q_mean, failures, times = [], [], 0, []
            for s in range(seeds):
                mpc = EconomicMPC(sc, led=led, prices=p, horizon=MPC_HORIZON, every=MPC_EVERY, end=sc.duration,
                                  noise=noise)
                tr = simulate(sc, mpc, led=led, noise=noise, seed=s)
                plan = value_of(pr, tr.D[: pr.n], np.asarray(tr.q_led)[: pr.n], p)
                values.append(plan.value)
                q_mean.append(plan.q_led_mean)
                failures += mpc.failures
                times.extend(mpc.solve_times)
            share = np.asarray(values) / opt.value
            rows.append({"case": case, "electricity": float(pe), "optimum": opt.value, "values": values,
                         "share": {"mean": float(share.mean()),
                                   "sd": float(share.std(ddof=1)) if seeds > 1 else 0.0},
                         "q_led_mean": float(np.mean(q_mean)), "q_led_opt": opt.q_led_mean, "failures": failures,
                         "solve_time": float(np.mean(times)) if times else float("nan"), "seeds": seeds})
            say(f"MPC on {case} at {pe:g}/kWh: {100 * share.mean():.2f} % of the optimum's net value")
    return rows


__all__ = ["CASES", "MPC_EVERY", "MPC_HORIZON", "PERIOD", "led_of", "mpc_rows", "periodic_rows"]
