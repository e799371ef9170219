"""A two-input law from the test folder (tests/laws/toy_led_law.py): the LED and a sensor through the compiled loop."""

from __future__ import annotations

import numpy as np
import pytest

from pbrlab import get_scenario, registry, simulate
from pbrlab.batch import simulate_batch
from pbrlab.control import LightBounds
from pbrlab.control.base import clip_light
from pbrlab.loop import dispatch_source

from . import toy_led_law
from .toy_led_law import NAME, LedController


@pytest.fixture(scope="module", autouse=True)
def toy():
    registry.register(toy_led_law.LAW)
    yield toy_led_law.LAW
    registry.unregister(NAME)


class Slow(LedController):
    """The same law stepped from Python (a subclass is not packed): the reference for the compiled loop."""


LED = LightBounds(q_min=50.0, q_max=900.0, rate=400.0, q_init=300.0)


def test_the_extended_step_is_dispatched_with_its_z_row():
    src = dispatch_source()[0]
    assert f"U[g], qu[g] = _step{registry.code(NAME)}(" in src and "back_light(x[g]" in src
    with pytest.raises(ValueError, match="actuators"):
        toy_led_law.Law(**{**vars(toy_led_law.LAW), "name": "x", "actuators": ("q_led",)})
    with pytest.raises(ValueError, match="sensors"):
        toy_led_law.Law(**{**vars(toy_led_law.LAW), "name": "x", "sensors": ("ph",)})


def test_compiled_equals_the_python_loop_and_records_the_sensor():
    sc = get_scenario("light-step")
    tr = simulate(sc, LedController(), seed=4, led=LED, sensors=("light_back",))
    slow = simulate(sc, Slow(), seed=4, led=LED, sensors=("light_back",))  # the Python loop, same compiled step
    for k in ("X", "y", "D", "q_led", "q0"):
        np.testing.assert_array_equal(getattr(tr, k), getattr(slow, k))
    np.testing.assert_array_equal(tr.light_back, slow.light_back)  # the loop's reading = simulate's sensor
    np.testing.assert_array_equal(tr.extras["G_read"], tr.light_back)  # what the law read is what was recorded
    # the LED moved (rate limit and range held), from q_init
    prev = np.concatenate([[LED.q_init], tr.q_led[:-1]])
    assert np.all(np.abs(tr.q_led - prev) <= LED.rate * tr.Ts + 1e-9)
    assert np.all((tr.q_led >= LED.q_min) & (tr.q_led <= LED.q_max)) and np.ptp(tr.q_led) > 100.0
    exp = [clip_light(prev[k] + 2.0 * (20.0 - tr.light_back[k]), prev[k], 50.0, 900.0, 40.0) for k in range(tr.t.size)]
    np.testing.assert_array_equal(tr.q_led, exp)


def test_a_batch_of_one_and_the_led_columns():
    sc = get_scenario("light-step")
    tr = simulate(sc, LedController(kq=1.0), seed=2, led=LED)
    res = simulate_batch({"controller": [NAME, "pi", NAME], "kq": [1.0, 1.0, 1.0], "seed": [2, 2, 2],
                          "q_led_init": [300.0, 300.0, np.nan], "q_led_min": [50.0, 50.0, np.nan],
                          "q_led_max": [900.0, 900.0, np.nan], "q_led_rate": [400.0, 400.0, np.nan]}, sc, record=True)
    np.testing.assert_array_equal(res.X[0], tr.X)
    np.testing.assert_array_equal(res.q_led[0], tr.q_led)
    assert np.all(res.q_led[1] == 300.0)  # a one-input law in a run with an LED: the LED holds
    assert np.all(np.isnan(res.q_led[2]))  # no LED: the light is the scenario's
    no = simulate(sc, LedController(kq=1.0), seed=2)  # no LED: the request is not read
    np.testing.assert_array_equal(res.X[2], no.X)
    assert no.q_led is None
