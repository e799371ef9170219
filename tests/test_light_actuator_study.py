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
