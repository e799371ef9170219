"""The back-light controller: it settles the plant at gamma = 1, holds D on a bad reading, refuses bad tunings.

The reference of where it settles is :func:`pbrlab.models.backlight.backlight_biomass`, the closed form of
G(L) = G_c in X (itself checked against brentq on the printed eq. 5 in tests/test_backlight.py); the
controller never calls it and knows only the photodiode and q0.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pbrlab import get_scenario, simulate
from pbrlab.control import Bounds, Sample
from pbrlab.control.backlight import NO_SENSOR, TAU_C, BacklightController, default_target
from pbrlab.models.backlight import backlight_biomass, compensation_irradiance
from pbrlab.scenarios import StepProfile

LIGHTS = (100.0, 600.0, 1000.0)


def _constant(q0: float, hours: float = 96.0):
    return dataclasses.replace(get_scenario("light-step"), name="constant light", light=StepProfile((q0,)),
                               reference=StepProfile((0.2,)), duration=hours)


def _sample(G, q0=600.0, t=0.0):
    return Sample(t=t, y=0.2, y_ref=0.0, q0=q0, light_back=G)


@pytest.mark.parametrize("q0", LIGHTS)
def test_it_settles_the_plant_at_the_back_light_biomass(q0):
    # noise-free photodiode: the PI is offset-free, so X ends where G(L) = G_c(q0), the closed form
    tr = simulate(_constant(q0), BacklightController(), seed=0, sensors=("light_back",),
                  sensor_noise={"light_back": 0.0})
    X_gamma = float(backlight_biomass(q0))
    assert tr.X[-1] == pytest.approx(X_gamma, rel=1e-9)
    assert tr.light_back[-1] == pytest.approx(float(compensation_irradiance(q0)), rel=1e-9)
    assert np.all(tr.D >= 0.0) and np.all(tr.D <= 0.5)


@pytest.mark.parametrize("q0", LIGHTS)
def test_under_the_photodiode_noise_it_settles_within_the_noise(q0):
    # 2 % noise on G(L) is 0.02 on ln G, i.e. 0.02 / (kappa L X) ~ 0.4-0.8 % of X per sample: the mean over
    # the last 24 h (240 samples, of a loop of time constant ~1 h) lies well inside that
    tr = simulate(_constant(q0), BacklightController(), seed=3, sensors=("light_back",))
    last = tr.t >= 72.0
    assert float(np.mean(tr.X[last])) == pytest.approx(float(backlight_biomass(q0)), rel=4e-3)
    assert float(np.std(tr.D[last])) > 0.0  # the noise moves the pump


def test_one_step_is_the_simc_pi_on_the_optical_depth():
    # written from the module's formulas: e = ln G_t - ln G, Kc = 1/(ln(q0/G_t)(tau_c + Ts/2)), Ti = 4 (tau_c + Ts/2)
    G_t, q0, G, D0, Ts = 9.0, 600.0, 5.0, 0.1, 0.1
    c = BacklightController(G_target=G_t, D_init=D0, Ts=Ts)
    e = math.log(G_t) - math.log(G)
    Kc = 1.0 / (math.log(q0 / G_t) * (TAU_C + Ts / 2))
    integral = D0 + Kc * Ts / (4.0 * (TAU_C + Ts / 2)) * e
    assert c.step(_sample(G, q0)) == pytest.approx(Kc * e + integral, rel=1e-12)
    assert c.integral == pytest.approx(integral, rel=1e-12)
    assert c.gain(q0) == pytest.approx(Kc, rel=1e-12)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 0.0, -3.0])
def test_a_bad_reading_holds_d_and_freezes_the_integral(bad):
    c, ref = BacklightController(G_target=9.0), BacklightController(G_target=9.0)
    for G in (4.0, 5.0, 6.0):
        D = c.step(_sample(G))
        ref.step(_sample(G))
    held = c.integral
    assert c.step(_sample(bad)) == D and c.integral == held
    # and the next good sample gives what a controller that never saw the bad one gives
    assert c.step(_sample(7.0)) == ref.step(_sample(7.0))


def test_a_bad_light_or_a_target_at_the_light_holds_d():
    c = BacklightController(G_target=9.0, D_init=0.07)
    assert c.step(_sample(5.0, q0=math.nan)) == 0.07
    assert c.step(_sample(5.0, q0=9.0)) == 0.07  # q0 <= G_t: no culture transmits that much
    assert c.step(_sample(5.0, q0=0.0)) == 0.07


def test_without_the_sensor_d_is_held_and_a_warning_says_so_once():
    # the protocol (pbrlab.control.check): a D whatever the sample holds; the missing sensor said once a run
    c = BacklightController(G_target=9.0, D_init=0.07)
    with pytest.warns(RuntimeWarning, match=r"light_back.*sensors=\('light_back',\)"):
        assert c.step(_sample(None)) == 0.07
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert c.step(_sample(None)) == 0.07  # said once
    assert c.step(_sample(12.0)) < 0.07  # the first good reading moves the PI (more light than G_t: less D)
    assert "light_back" in NO_SENSOR

    # a registered kind since the compiled loop carries sensors: simulate reads the photodiode the law declares
    # (tests/control/test_backlight_kinds.py); stepped from Python without the sensor, D is held at D_init
    class Python(BacklightController):
        pass

    with pytest.warns(RuntimeWarning, match="light_back"):
        tr = simulate(_constant(600.0, 1.0), Python(D_init=0.1), seed=0)
    assert np.all(tr.D[:-1] == 0.1)


def test_the_default_target_is_the_compensation_irradiance_at_the_first_light_once():
    c = BacklightController()
    assert math.isnan(c.target)
    c.step(_sample(5.0, q0=600.0))
    assert c.target == float(compensation_irradiance(600.0)) == default_target(600.0)
    c.step(_sample(5.0, q0=1000.0))
    assert c.target == float(compensation_irradiance(600.0))  # held: the law uses no model
    c.reset()
    c.step(_sample(5.0, q0=100.0))
    assert c.target == float(compensation_irradiance(100.0))
    late = BacklightController(D_init=0.1)  # no light yet: D held, the target taken from the first good light
    assert late.step(_sample(5.0, q0=math.nan)) == 0.1 and math.isnan(late.target)
    late.step(_sample(5.0, q0=1000.0))
    assert late.target == float(compensation_irradiance(1000.0))
    assert BacklightController(G_target=8.0).target == 8.0


def test_anti_windup_at_the_pump_bound():
    c = BacklightController(G_target=9.0, bounds=Bounds(0.0, 0.2))
    for k in range(200):  # far too dense for long: D saturates at D_max, the integral does not run away
        assert c.step(_sample(0.5, t=0.1 * k)) <= 0.2
    assert c.step(_sample(0.5)) == 0.2 and c.integral <= 0.2
    assert c.step(_sample(20.0)) < 0.2  # the first sample of the other sign leaves the bound at once


@pytest.mark.parametrize("kw, err, text", [
    ({"G_target": 0.0}, ValueError, "G_target"), ({"G_target": -1.0}, ValueError, "G_target"),
    ({"G_target": math.nan}, ValueError, "G_target"), ({"G_target": True}, TypeError, "G_target"),
    ({"G_target": "9"}, TypeError, "G_target"), ({"tau_c": 0.0}, ValueError, "tau_c"),
    ({"tau_c": math.inf}, ValueError, "tau_c"), ({"Ts": False}, TypeError, "Ts"),
    ({"bounds": (0.0, 0.5)}, TypeError, "bounds"), ({"D_init": math.nan}, ValueError, "D_init"),
])
def test_bad_tunings_are_refused_up_front(kw, err, text):
    with pytest.raises(err, match=text):
        BacklightController(**kw)


@pytest.mark.parametrize("q0", LIGHTS)
def test_the_gain_schedule_is_the_loop_gain_of_the_plant(q0):
    # the SIMC rule wants the process gain X |d ln G(L)/dX| at the target; the law uses y_t = ln(q0/G_t) in its
    # place (module docstring: within 1 % on Table 1). The plant's gain by a central difference of G(L)
    from pbrlab.models.backlight import back_irradiance

    X, h = float(backlight_biomass(q0)), 1e-6
    gain = -(math.log(back_irradiance(X * (1 + h), q0)) - math.log(back_irradiance(X * (1 - h), q0))) / (2 * h)
    c = BacklightController()
    c.step(_sample(5.0, q0=q0))
    assert math.log(q0 / c.target) == pytest.approx(gain, rel=0.01)


@pytest.mark.parametrize("q0,err", [(0.0, ValueError), (-1.0, ValueError), (math.nan, ValueError),
                                    (True, TypeError), ("600", TypeError), (5.0, ValueError)])
def test_gain_refuses_a_bad_light(q0, err):
    # review 3, finding 10: gain(0.0) was "math domain error", gain(True) a number; 5 is below the target 9.4
    with pytest.raises(err, match="q0"):
        BacklightController(G_target=9.4).gain(q0)


def test_gain_is_the_simc_gain_on_the_optical_depth_and_nan_before_the_target():
    assert math.isnan(BacklightController().gain(600.0))
    c = BacklightController(G_target=9.4)
    assert c.gain(600.0) == pytest.approx(1.0 / (math.log(600.0 / 9.4) * (c.tau_c + c.Ts / 2)), rel=1e-14)  # SIMC


@pytest.mark.parametrize("bad", [True, np.True_, "30"])
def test_a_reading_that_is_not_a_number_is_a_type_error(bad):
    # review 3, finding 12: light_back=True was read as 1 (D = 0.5)
    with pytest.raises(TypeError, match="light_back"):
        BacklightController(G_target=9.4).step(_sample(bad))
