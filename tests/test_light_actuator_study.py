"""The dynamic value of light in ``pbrlab study light``: the periodic optima with and without light control."""

from __future__ import annotations

import pytest

pytest.importorskip("casadi")

from pbrlab.light_value import Prices, optimal_light  # noqa: E402
from pbrlab.study.light_actuator import CASES, led_of, periodic_rows  # noqa: E402


def test_the_cases_leds():
    assert CASES == ("daylight", "led")
    assert (led_of("daylight").q_min, led_of("daylight").q_init) == (0.0, 0.0)  # a supplement may go dark
    assert (led_of("led").q_min, led_of("led").q_max) == (100.0, 1000.0)  # the config's LED range
    with pytest.raises(ValueError, match="case"):
        led_of("sun")


@pytest.mark.slow
def test_light_control_is_worth_something_under_daylight_and_nothing_in_the_dark():
    rows, plans = periodic_rows((0.15,))
    day, dark = ({r["case"]: r for r in rows}[c] for c in CASES)
    assert day["control"]["value_day"] >= day["best"]["value_day"] > day["none"]["value_day"]
    assert day["gain_best"] > 0.01  # cu m^-2 d^-1: the optimum moves the LED over the day
    spread = plans["daylight, 0.15"]["q_led"]
    assert spread.max() - spread.min() > 100.0
    # in the dark (constant ambient 0) the regime is the steady state of light_value.optimal_light
    ss = optimal_light(Prices(electricity=0.15))
    assert dark["control"]["value_day"] == pytest.approx(24.0 * ss.value, rel=1e-8)
    assert dark["best"]["value_day"] == pytest.approx(24.0 * ss.value, rel=1e-8)
    assert dark["none"] is None and dark["gain_none"] is None


def test_the_pages_tables_of_the_actuator_rows():
    """The report's section from rows of the study's shape: gains within 1e-8 of 0 read +0.0000, one seed n = 1."""
    import types

    from pbrlab.report.document import Document
    from pbrlab.report.light import _actuator_section

    brief = {"value_day": 1.5, "q_led_mean": 700.0, "energy_day": 7.0}
    rows = [{"case": "led", "electricity": 0.15, "control": brief, "best": brief, "none": None,
             "gain_best": -1e-9, "gain_none": None}]
    mpc = [{"case": "led", "electricity": 0.15, "optimum": 3.06, "share": {"mean": 0.9966, "sd": 0.0},
            "q_led_mean": 654.0, "q_led_opt": 676.0, "failures": 0, "solve_time": 1.2, "seeds": 1}]
    doc = Document("t")
    _actuator_section(doc, types.SimpleNamespace(actuator={"periodic": rows, "mpc": mpc}, noise=0.01), None)
    text = doc.markdown()
    assert "| led | 0.15 | 1.5000 (700) | 1.5000 (700) | — | +0.0000 | — | 7.000 |" in text
    assert "| led | 0.15 | 3.0600 | 99.66 (n = 1) | 654 / 676 | 0 | 1.20 |" in text
