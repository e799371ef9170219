"""The back-light rule by the LED: its schedule from the model's steady state, its step, its controller.

References: the steady-state gain K of ln G(L) to ln q0 at D fixed is checked against an independent
steady-state map (brentq on mu(X, q0) = D at each light, then G(L) there, differenced in ln q0); the step's
PI against its formulas (the module docstring); where the loop settles against brentq on
mu(X_t(q), q) = D with X_t the closed form of G(L) = G_t (:func:`pbrlab.models.backlight.backlight_biomass`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from pbrlab.control import Bounds, LightBounds, Move, Sample
from pbrlab.control.backlight import N_FS, TARGET
from pbrlab.control.backlight_led import (
    FP_KC,
    FP_TI,
    INTEGRAL,
    NO_LED,
    NO_SENSOR,
    BacklightLEDController,
    led_reset,
    led_schedule,
    led_step,
)
from pbrlab.models import TakacheModel
from pbrlab.models.backlight import back_irradiance, compensation_irradiance

PLANT = TakacheModel()


def _X_ss(q, D):
    return brentq(lambda x: float(PLANT.specific_growth_rate(x, q)) - D, 1e-4, 5.0, xtol=1e-14, rtol=1e-15)


@pytest.mark.parametrize("D", [0.035, 0.045, 0.05])
def test_the_steady_state_gain_is_that_of_the_steady_state_map(D):
    s = led_schedule(D)
    # the independent map: at D fixed, the steady state at each light, and ln G(L) there
    h = 1e-4

    def lnG(lq):
        q = math.exp(lq)
        return math.log(float(back_irradiance(_X_ss(q, D), q)))

    K = (lnG(math.log(s.q_e) + h) - lnG(math.log(s.q_e) - h)) / (2 * h)
    assert s.K == pytest.approx(K, rel=1e-4)
    assert s.K < 0.0 < s.z and s.Kc * s.b == pytest.approx(1.0 / 2.0, rel=0.02)  # tau_ratio 1: Kc b ~ 1/2
    # the steady state the schedule is taken at: mu = D and G(L) = G_c there (gamma = 1)
    assert float(PLANT.specific_growth_rate(s.X_e, s.q_e)) == pytest.approx(D, rel=1e-9)
    assert float(back_irradiance(s.X_e, s.q_e)) == pytest.approx(float(compensation_irradiance(s.q_e)), rel=1e-9)


def _st(c):
    st, fp = np.zeros(N_FS), c._fp.copy()
    led_reset(st, fp, c.led_in_use.q_init)
    return st, fp


def test_one_step_is_the_pi_in_ln_q0_with_the_ambient_fed_forward():
    c = BacklightLEDController(D_fixed=0.045, G_target=9.0)
    st, fp = _st(c)
    q0, q_prev, G = 500.0, 300.0, 12.0  # ambient 200 under an LED at 300
    D, q = led_step(st, fp, q0, G, q_prev, 100.0, 1000.0, 900.0, 0.1, 0.0, 0.5)  # no rate limit this sample
    e = math.log(G) - math.log(9.0)
    integral = math.log(q0) + fp[FP_KC] * 0.1 / fp[FP_TI] * e
    assert D == 0.045 and st[INTEGRAL] == pytest.approx(integral, rel=1e-14)
    assert q == pytest.approx(math.exp(fp[FP_KC] * e + integral) - 200.0, rel=1e-12)
    assert q > q_prev  # more light at the back than the target: more light (the steady-state sign)
    # beyond what the LED can reach this sample (its rate limit): the integral is frozen
    st2, _ = _st(c)
    led_step(st2, fp, q0, G, q_prev, 100.0, 1000.0, 10.0, 0.1, 0.0, 0.5)
    assert st2[INTEGRAL] == math.log(q0)


def test_the_integral_does_not_wind_up_at_the_led_bounds():
    c = BacklightLEDController(D_fixed=0.045, G_target=9.0)
    st, fp = _st(c)
    for _ in range(5000):  # far too much light at the back for long: the LED at its top
        D, q = led_step(st, fp, 1000.0, 200.0, 1000.0, 100.0, 1000.0, 50.0, 0.1, 0.0, 0.5)
        assert q == 1000.0
    assert st[INTEGRAL] <= math.log(1000.0) + 1e-12
    _, q = led_step(st, fp, 1000.0, 1.0, 1000.0, 100.0, 1000.0, 50.0, 0.1, 0.0, 0.5)
    assert q < 1000.0  # the first sample of the other sign leaves the bound at once


@pytest.mark.parametrize("G, q0, q_prev, lo", [(math.nan, 500.0, 300.0, 100.0), (0.0, 500.0, 300.0, 100.0),
                                               (5.0, math.nan, 300.0, 100.0), (5.0, 500.0, math.nan, 100.0),
                                               (5.0, 500.0, 300.0, math.nan)])
def test_a_bad_sample_or_no_led_holds_the_led_and_the_integral(G, q0, q_prev, lo):
    c = BacklightLEDController(D_fixed=0.045, G_target=9.0, bounds=Bounds(0.0, 0.04))
    st, fp = _st(c)
    before = st.copy()
    D, q = led_step(st, fp, q0, G, q_prev, lo, 1000.0, 50.0, 0.1, 0.0, 0.04)
    assert D == 0.04 and math.isnan(q)  # D fixed, within the pump's bounds
    assert np.array_equal(st, before, equal_nan=True)


def test_the_controller_returns_a_move_and_is_the_step():
    c = BacklightLEDController(D_fixed=0.04)
    st, fp = _st(c)
    rng = np.random.default_rng(2)
    first = None
    for k in range(200):
        q_prev, G = float(rng.uniform(100, 1000)), float(rng.choice([math.nan, 3.0, 30.0]))
        first = q_prev + 50.0 if first is None else first
        m = c.step(Sample(t=0.1 * k, y=0.2, y_ref=0.0, q0=q_prev + 50.0, light_back=G, q_led=q_prev))
        assert isinstance(m, Move)
        ref = led_step(st, fp, q_prev + 50.0, G, q_prev, 100.0, 1000.0, 50.0, 0.1, 0.0, 0.5)
        assert (m.D, m.q_led) == pytest.approx(ref, nan_ok=True, rel=0, abs=0)
    # the default target: G_c where a culture at gamma = 1 grows at D_fixed, whatever the first light
    assert c.target == st[TARGET] == c.schedule.G_t == float(compensation_irradiance(c.schedule.q_e))
    assert first != c.schedule.q_e


def test_without_the_sensor_or_the_led_it_keeps_the_protocol_and_says_so():
    c = BacklightLEDController(D_fixed=0.04)
    with pytest.warns(RuntimeWarning, match="light_back"):
        m = c.step(Sample(t=0.0, y=0.2, y_ref=0.0, q0=300.0, q_led=300.0))
    assert m.D == 0.04 and math.isnan(m.q_led)  # no photodiode: the LED held
    with pytest.warns(RuntimeWarning, match=r"led=LightBounds"):
        assert c.step(Sample(t=0.0, y=0.2, y_ref=0.0, q0=300.0, light_back=5.0)) == 0.04  # no LED: a plain D
    assert "light_back" in NO_SENSOR and "LightBounds" in NO_LED


@pytest.mark.parametrize("kw, err", [({"D_fixed": 0.0}, ValueError), ({"D_fixed": True}, TypeError),
                                     ({"tau_ratio": -1.0}, ValueError), ({"G_target": math.nan}, ValueError),
                                     ({"led": (100, 1000)}, TypeError), ({"bounds": 0.5}, TypeError)])
def test_bad_tunings_are_refused_up_front(kw, err):
    with pytest.raises(err, match=next(iter(kw))):
        BacklightLEDController(**kw)


def test_led_bounds_default():
    c = BacklightLEDController()  # no LED of its own: the run's (bind_led), else the default
    assert c.led is None and c.led_in_use == LightBounds()
