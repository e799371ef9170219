"""The back-light-by-LED study: where the loop settles against the model's steady state, its section.

The reference is written here from the model: at D fixed, the light q where the culture with G(L) = G_t
(the closed form X_t(q) of :func:`pbrlab.models.backlight.backlight_biomass`) grows at mu = D (brentq on q);
its productivity D X_t(q). The setpoint map's P*(q) from :func:`pbrlab.setpoint.optimal_setpoint`.
"""

from __future__ import annotations

import dataclasses
import math

import pytest
from scipy.optimize import brentq

from pbrlab import get_scenario, simulate
from pbrlab.models import TakacheModel
from pbrlab.models.backlight import backlight_biomass
from pbrlab.report.backlight import led_figure, led_rows, led_section
from pbrlab.report.document import Document
from pbrlab.setpoint import optimal_setpoint
from pbrlab.study import backlight as study

PLANT = TakacheModel()


class Constant:
    """D = 0.04 h^-1 at every sample."""

    def reset(self):
        pass

    def step(self, sample):
        return 0.04


def _reference(D, G_t):
    q = brentq(lambda q: float(PLANT.specific_growth_rate(backlight_biomass(q, G_back=G_t), q)) - D, 100.0, 1000.0,
               xtol=1e-10)
    return q, float(backlight_biomass(q, G_back=G_t))


@pytest.mark.slow
def test_the_noiseless_loop_settles_at_the_models_steady_state(monkeypatch):
    monkeypatch.setattr(study, "LED_DS", (0.035,))
    monkeypatch.setattr(study, "LED_HOURS", 240.0)
    out = study.led_loop(seeds=1, noise=0.0, light_noise=0.0, daylight=False)
    (row,) = out["constant"]
    q, X = _reference(0.035, row["G_t"])
    assert row["q_ref"] == pytest.approx(q, rel=1e-8) and row["X_ref"] == pytest.approx(X, rel=1e-8)
    assert row["q"]["mean"] == pytest.approx(q, rel=2e-3)
    assert row["P"]["mean"] == pytest.approx(0.035 * X, rel=2e-3)
    P_star = float(optimal_setpoint(PLANT, row["q"]["mean"]).P)
    assert row["P_star"] == pytest.approx(P_star, rel=1e-12)
    assert 0.99 < row["P"]["mean"] / P_star < 1.0 + 1e-6  # the rule within 1 % of the setpoint map, never above
    doc = Document("t")
    led_section(doc, out)
    text = doc.markdown()
    assert "The back-light rule by the LED" in text and f"{q:.1f}" in text
    assert led_rows(out)[0]["q"] == row["q"]["mean"]
    fig = led_figure(out)
    assert len(fig.axes) == 2 and len(fig.axes[1].lines) == len(out["runs"]) == 1


def test_the_production_of_a_constant_culture_is_d_x():
    sc = dataclasses.replace(get_scenario("light-step"), duration=10.0, X0=0.3)
    tr = simulate(sc, Constant(), noise=0.0, seed=0)
    t0, t1 = 2.0, 8.0
    k0, k1 = int(round(t0 / 0.1)), int(round(t1 / 0.1))
    harvest = sum(0.04 * 0.5 * (tr.X[k] + tr.X[k + 1]) * 0.1 for k in range(k0, k1))  # the trapezoid, by hand
    assert study.led_production(tr, t0, t1) == pytest.approx((harvest + tr.X[k1] - tr.X[k0]) / 6.0, rel=1e-12)


@pytest.mark.parametrize("t0, t1", [(5.0, 5.0), (2.0, 1e3), (math.nan, 3.0)])
def test_led_production_refuses_a_window_outside_the_run(t0, t1):
    sc = dataclasses.replace(get_scenario("light-step"), duration=10.0)
    tr = simulate(sc, Constant(), noise=0.0, seed=0)
    with pytest.raises(ValueError):
        study.led_production(tr, t0, t1)


@pytest.mark.parametrize("kw", [{"seeds": 0}, {"noise": -0.1}, {"daylight": 1}, {"prices": 3}])
def test_led_loop_refuses_bad_arguments(kw):
    with pytest.raises((TypeError, ValueError)):
        study.led_loop(**kw)
