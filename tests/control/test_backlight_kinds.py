"""The two back-light rules as registered kinds: the compiled loop equals the Python controller, bit for bit.

The reference is each controller stepped from Python over the same compiled step (a subclass is not packed,
so simulate steps it in its Python loop with its own sensor and LED), and simulate's batch of one against a row
of simulate_batch.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pbrlab import get_scenario, registry, simulate
from pbrlab.batch import simulate_batch
from pbrlab.control import Bounds, LightBounds
from pbrlab.control.backlight import BacklightController
from pbrlab.control.backlight_led import BacklightLEDController
from pbrlab.scenarios import StepProfile


class SlowD(BacklightController):
    """Stepped from Python."""


class SlowLED(BacklightLEDController):
    """Stepped from Python."""


def _constant(q0, hours=30.0):
    return dataclasses.replace(get_scenario("light-step"), name="constant", light=StepProfile((q0,)),
                               duration=hours)


@pytest.mark.parametrize("kw", [{}, {"G_target": 12.0, "tau_c": 2.0}])
def test_the_rule_by_d_compiled_is_its_python_controller(kw):
    sc, b = get_scenario("light-step"), Bounds(0.0, 0.3)  # the light steps: the default target is the first's
    fast = simulate(sc, BacklightController(bounds=b, **kw), seed=5, bounds=b, sensors=("light_back",))
    slow = simulate(sc, SlowD(bounds=b, **kw), seed=5, bounds=b, sensors=("light_back",))
    assert fast.settings.controller == "backlight" and slow.settings.controller == "SlowD"
    for k in ("X", "y", "D", "light_back"):
        np.testing.assert_array_equal(getattr(fast, k), getattr(slow, k))
    np.testing.assert_array_equal(fast.extras["target"], slow.extras["target"])
    # without asking for the sensor the compiled kind reads its photodiode all the same (it is its law's sensor)
    quiet = simulate(sc, BacklightController(bounds=b, **kw), seed=5, bounds=b)
    np.testing.assert_array_equal(quiet.D, fast.D)


def test_the_rule_by_the_led_compiled_is_its_python_controller():
    led = LightBounds(q_min=50.0, q_max=900.0, rate=200.0, q_init=400.0)
    sc = dataclasses.replace(get_scenario("daylight"), duration=72.0)  # ambient light moving under the LED
    fast = simulate(sc, BacklightLEDController(D_fixed=0.04, led=led), seed=2, led=led, sensors=("light_back",))
    slow = simulate(sc, SlowLED(D_fixed=0.04, led=led), seed=2, led=led, sensors=("light_back",))
    assert fast.settings.controller == "backlight-led"
    for k in ("X", "D", "q_led", "q0", "light_back"):
        np.testing.assert_array_equal(getattr(fast, k), getattr(slow, k))
    assert np.all(fast.D == 0.04) and np.ptp(fast.q_led) > 100.0
    prev = np.concatenate([[led.q_init], fast.q_led[:-1]])
    assert np.all(np.abs(fast.q_led - prev) <= led.rate * 0.1 + 1e-9)
    assert np.all((fast.q_led >= 50.0) & (fast.q_led <= 900.0))


def test_a_batch_row_is_simulate():
    sc = _constant(600.0)
    led = LightBounds()
    a = simulate(sc, BacklightController(tau_c=1.5), seed=1, sensors=("light_back",))
    b = simulate(get_scenario("led"), BacklightLEDController(D_fixed=0.04, tau_ratio=2.0, led=led), seed=1,
                 led=led, sensors=("light_back",))
    ra = simulate_batch({"controller": ["backlight"], "tau_c": [1.5], "seed": [1]}, sc, record=True)
    rb = simulate_batch({"controller": ["backlight-led"], "D_fixed": [0.04], "tau_ratio": [2.0], "seed": [1],
                         "q_led_init": [led.q_init], "q_led_min": [led.q_min], "q_led_max": [led.q_max],
                         "q_led_rate": [led.rate]}, get_scenario("led"), record=True)
    np.testing.assert_array_equal(ra.X[0], a.X)
    np.testing.assert_array_equal(ra.D[0], a.D)
    np.testing.assert_array_equal(rb.X[0], b.X)
    np.testing.assert_array_equal(rb.q_led[0], b.q_led)


def test_the_kinds_and_their_tunings():
    assert registry.get_kind("backlight").sensors == ("light_back",)
    led = registry.get_kind("backlight-led")
    assert led.actuators == ("D", "q_led") and led.sensors == ("light_back",)
    assert led.defaults() == {"D_fixed": 0.045, "tau_ratio": 1.0}
    c = led.make(D_fixed=0.05)
    assert isinstance(c, BacklightLEDController) and c.D_fixed == 0.05
    assert registry.unit("D_fixed") == "h^-1"
