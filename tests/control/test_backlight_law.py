"""The back-light rule's compiled steps alone: the PI on the optical depth, the default target in the step.

The references: the SIMC PI written from its formulas (:mod:`pbrlab.control.pi`'s docstring) and the
compensation irradiance of :func:`pbrlab.models.backlight.compensation_irradiance` (itself checked against
brentq on the printed eq. 4 in tests/test_backlight.py).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pbrlab.control import Sample
from pbrlab.control.backlight import (
    FP_PLANT,
    FP_TARGET,
    N_FP,
    N_FS,
    TARGET,
    BacklightController,
    backlight_reset,
    backlight_step,
    backlight_target,
    table1,
)
from pbrlab.control.pi import INTEGRAL, LAST
from pbrlab.models.backlight import compensation, compensation_irradiance


def _fp(G_target=math.nan, tau_c=1.0):
    return np.concatenate([[G_target, tau_c], table1()])


def test_the_packed_layout():
    fp = _fp(7.0, 2.0)
    assert fp.size == N_FP and fp[FP_TARGET] == 7.0 and np.array_equal(fp[FP_PLANT:], table1())


@pytest.mark.parametrize("q0", [30.0, 100.0, 600.0, 1000.0, 1500.0])
def test_the_step_takes_the_default_target_from_the_first_light(q0):
    st, fp = np.zeros(N_FS), _fp()
    backlight_reset(st, fp, 0.1)
    assert math.isnan(st[TARGET])
    assert math.isnan(backlight_target(st, fp, math.nan))  # no light: still unknown
    assert backlight_target(st, fp, q0) == float(compensation_irradiance(q0)) == compensation(q0, table1())
    assert backlight_target(st, fp, 2 * q0) == float(compensation_irradiance(q0))  # held


def test_one_step_is_the_simc_pi_on_the_optical_depth():
    G_t, q0, G, D0, Ts, tau = 9.0, 600.0, 5.0, 0.1, 0.1, 1.5
    st, fp = np.zeros(N_FS), _fp(G_t, tau)
    backlight_reset(st, fp, D0)
    e = math.log(G_t) - math.log(G)
    Kc = 1.0 / (math.log(q0 / G_t) * (tau + Ts / 2))
    integral = D0 + Kc * Ts / (4.0 * (tau + Ts / 2)) * e
    assert backlight_step(st, fp, q0, G, Ts, 0.0, 0.5) == pytest.approx(Kc * e + integral, rel=1e-12)
    assert st[INTEGRAL] == pytest.approx(integral, rel=1e-12) and st[LAST] == pytest.approx(Kc * e + integral)


@pytest.mark.parametrize("G, q0", [(math.nan, 600.0), (0.0, 600.0), (-1.0, 600.0), (math.inf, 600.0),
                                   (5.0, math.nan), (5.0, 0.0), (5.0, 9.0)])
def test_a_bad_sample_holds_d_and_freezes_the_integral(G, q0):
    st, fp = np.zeros(N_FS), _fp(9.0)
    backlight_reset(st, fp, 0.2)
    before = st.copy()
    assert backlight_step(st, fp, q0, G, 0.1, 0.0, 0.5) == 0.2
    assert np.array_equal(st, before)


def test_the_controller_is_the_step_on_its_own_state():
    rng = np.random.default_rng(4)
    c, st, fp = BacklightController(), np.zeros(N_FS), _fp()
    backlight_reset(st, fp, 0.0)
    for k in range(300):
        G, q0 = float(rng.uniform(1.0, 40.0)), float(rng.choice([math.nan, 300.0, 600.0]))
        assert c.step(Sample(t=0.1 * k, y=0.2, y_ref=0.0, q0=q0, light_back=G)) == \
            backlight_step(st, fp, q0, G, c.Ts, 0.0, 0.5)
    assert c.target == st[TARGET]
