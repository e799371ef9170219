"""The LED's bounds have one source, the run's: a controller that reads them (backlight-led, the two-input MPC)
is given the run's LED on the compiled and the Python path and in the live runtime, and refused (one ValueError
naming both) where it was built with another; an LED move that is not a number is a TypeError naming q_led."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from pbrlab import get_scenario, simulate
from pbrlab.control import LightBounds, Move
from pbrlab.control.backlight_led import BacklightLEDController
from pbrlab.live.config import RuntimeConfig, SafetyConfig
from pbrlab.live.historian import Historian
from pbrlab.live.memory import MemoryPlant, MemoryTransport
from pbrlab.live.runtime import run
from pbrlab.live.tick import Readings, TickState, decide

LED = LightBounds(q_min=50.0, q_max=900.0, rate=200.0, q_init=300.0)
TS = 0.1


class _Sub(BacklightLEDController):
    """The same controller, stepped from Python (a subclass is not packed for the compiled loop)."""


def test_both_paths_of_simulate_read_the_run_s_led():
    """The review's repro (bl_led_paths.py): a default controller (led=None) under the run's LED gave other LED
    moves compiled than from Python (273 of 501 samples); both now read the run's LED."""
    sc = get_scenario("light-step")
    a = simulate(sc, BacklightLEDController(), led=LED, noise=0.02, seed=4)
    b = simulate(sc, _Sub(), led=LED, noise=0.02, seed=4, sensors=["light_back"])
    assert np.ptp(a.q_led) > 1.0  # the LED did move
    np.testing.assert_array_equal(a.q_led, b.q_led)
    np.testing.assert_array_equal(a.D, b.D)
    c = simulate(sc, BacklightLEDController(led=LED), led=LED, noise=0.02, seed=4)  # its own = the run's: fine
    np.testing.assert_array_equal(a.q_led, c.q_led)


@pytest.mark.parametrize("cls", [BacklightLEDController, _Sub])
def test_a_controller_built_with_another_led_is_refused_on_both_paths(cls):
    with pytest.raises(ValueError, match=r"led=LightBounds\(q_min=50.*the run's LED is LightBounds\(q_min=0"):
        simulate(get_scenario("light-step"), cls(led=LED), led=LightBounds(q_min=0.0, q_max=900.0, rate=200.0,
                                                                          q_init=300.0))


def test_bind_led_checks_its_argument_and_an_unbound_controller_uses_the_default():
    c = BacklightLEDController()
    assert c.led is None and c.led_in_use == LightBounds()
    c.bind_led(LED)
    assert c.led_in_use == LED
    c.bind_led(None)
    assert c.led_in_use == LightBounds()
    with pytest.raises(TypeError, match="led"):
        c.bind_led((50.0, 900.0))


def test_the_live_runtime_gives_the_controller_the_safety_led_and_refuses_another(tmp_path):
    sc = get_scenario("light-step")
    cfg = RuntimeConfig(Ts=TS, reference=0.38, safety=SafetyConfig(led=LED))
    c = BacklightLEDController(Ts=TS)
    with Historian(tmp_path / "a.sqlite") as h:
        asyncio.run(asyncio.wait_for(run(MemoryTransport(MemoryPlant(sc, seed=4, led=LED)), c, h, cfg, ticks=2), 60))
    assert c.led_in_use == LED
    other = BacklightLEDController(Ts=TS, led=LightBounds(q_min=0.0, q_max=400.0))
    with Historian(tmp_path / "b.sqlite") as h, pytest.raises(ValueError, match="the run's LED is LightBounds"):
        asyncio.run(asyncio.wait_for(run(MemoryTransport(MemoryPlant(sc, seed=4, led=LED)), other, h, cfg,
                                         ticks=2), 60))


class _Bad:
    """A Python controller whose LED move is not a number."""

    diagnostics = ()

    def __init__(self, q):
        self.q = q

    def reset(self):
        pass

    def step(self, sample):
        return Move(0.1, self.q)


@pytest.mark.parametrize("q", ["500", True, None])
def test_an_led_move_that_is_not_a_number_is_refused(q):
    """Move(0.1, '500') was applied as 500 and Move(0.1, True) as 1 (bare float()); None a raw TypeError."""
    with pytest.raises(TypeError, match="q_led"):
        simulate(get_scenario("light-step"), _Bad(q), led=LED)
    s = TickState(_Bad(q), RuntimeConfig(Ts=TS, reference=0.38, safety=SafetyConfig(led=LED)))
    d = decide(Readings(k=0, t_clock=0.0, y=0.3, status=0, source=0.0, q0=500.0), s)
    assert d.response == "safe" and isinstance(d.error, TypeError) and "q_led" in str(d.error)
    assert math.isnan(d.q_led_asked)
