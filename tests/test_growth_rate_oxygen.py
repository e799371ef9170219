"""The growth-rate kind's oxygen route (issue 19, item 2): mu from the oxygen sensor fused with the y/D estimate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pbrlab import TakacheModel, get_scenario, simulate
from pbrlab.control import Sample, check_controller
from pbrlab.control.growth_rate import OXYGEN_FLOOR, GrowthRateController
from pbrlab.scenarios import StepProfile
from pbrlab.sensors import oxygen_conversion
from pbrlab.study.light import CASE1, case1_mu_references, mu_figures

PLANT = TakacheModel()
CONV = oxygen_conversion(PLANT)


def test_without_an_oxygen_reading_the_route_is_the_y_d_law_bit_for_bit():
    sc = get_scenario(CASE1)
    plain = simulate(sc, GrowthRateController(mu_ref=0.05), seed=4)
    routed = simulate(sc, GrowthRateController(mu_ref=0.05, oxygen_conversion=CONV), seed=4)
    photodiode = simulate(sc, GrowthRateController(mu_ref=0.05, oxygen_conversion=CONV), seed=4,
                          sensors=("light_back",))  # stepped from Python, Sample.oxygen_rate None
    for tr in (routed, photodiode):
        np.testing.assert_array_equal(tr.D, plain.D)
        np.testing.assert_array_equal(tr.extras["mu_est"], plain.extras["mu_est"])
    assert routed.settings["controller"]["oxygen_conversion"] == CONV
    assert "oxygen_conversion" not in plain.settings["controller"]


def test_the_oxygen_reading_gives_mu_at_once_and_a_bad_one_is_skipped():
    c = GrowthRateController(mu_ref=0.07, oxygen_conversion=CONV)
    mu_true = float(PLANT.specific_growth_rate(0.3, 600.0))
    o2 = mu_true * 0.3 / CONV  # <J_O2> X [mol m^-3 s^-1] of a culture at that mu (eq. 2)
    D = c.step(Sample(t=0.0, y=0.3, y_ref=0.0, q0=600.0, oxygen_rate=o2))
    # the window is empty: the filter starts on the oxygen reading alone, mu_hat = mu_O2
    assert c.mu_est == pytest.approx(mu_true, rel=1e-14)
    assert mu_true < 0.07 and D == pytest.approx(0.07 + c.K_mu * (0.07 - mu_true), rel=1e-14)
    c.step(Sample(t=0.1, y=0.3, y_ref=0.0, q0=600.0, oxygen_rate=math.nan, u_prev=D))
    assert c.mu_est == pytest.approx(mu_true, rel=1e-14)  # nothing to update with: the estimate is held
    c.reset()
    assert math.isnan(c.mu_est)
    check_controller(GrowthRateController(oxygen_conversion=CONV))


@pytest.mark.parametrize("kw,exc", [({"oxygen_conversion": -1.0}, ValueError),
                                    ({"oxygen_conversion": True}, TypeError),
                                    ({"oxygen_conversion": math.nan}, ValueError),
                                    ({"oxygen_noise": 1.0}, ValueError), ({"y_noise": -0.1}, ValueError),
                                    ({"mu_drift": 0.0}, ValueError), ({"mu_drift": "0.1"}, TypeError),
                                    ({"oxygen_floor": 0.0}, ValueError), ({"oxygen_floor": True}, TypeError)])
def test_bad_tunings_of_the_route_are_one_clear_error(kw, exc):
    with pytest.raises(exc, match=next(iter(kw))):
        GrowthRateController(**kw)


def test_the_oxygen_sensor_tracks_mu_better_on_the_papers_case():
    # case 1 with mu as the regulated variable (pbrlab.study.light), 1 % noise on y, 5 % on the oxygen rate
    mu_ref, times = case1_mu_references(PLANT)
    prof = StepProfile(mu_ref, times)
    sc = get_scenario(CASE1)
    without, with_o2 = [], []
    for seed in range(5):
        a = simulate(sc, GrowthRateController(mu_ref=prof), plant=PLANT, noise=0.01, seed=seed)
        b = simulate(sc, GrowthRateController(mu_ref=prof, oxygen_conversion=CONV), plant=PLANT, noise=0.01,
                     seed=seed, sensors=("oxygen_rate",), sensor_noise={"oxygen_rate": 0.05})
        without.append(mu_figures(a, prof, PLANT)["IAE_mu"])
        with_o2.append(mu_figures(b, prof, PLANT)["IAE_mu"])
    without, with_o2 = np.array(without), np.array(with_o2)
    # measured (5 seeds): IAE_mu per phase 0.260 / 0.174 without, 0.206 / 0.150 with the sensor (sum: 0.82x)
    assert np.all(with_o2 < without)  # every seed, every phase
    assert with_o2.sum(axis=1).mean() < 0.9 * without.sum(axis=1).mean()


def _run(readings, y=0.5, mu_ref=0.03, **kw):
    c = GrowthRateController(mu_ref=mu_ref, oxygen_conversion=CONV, **kw)
    return c, [c.step(Sample(t=0.1 * k, y=y, y_ref=0.0, q0=600.0, oxygen_rate=o)) for k, o in enumerate(readings)]


@pytest.mark.parametrize("bad", [0.0, -0.0, -1e-4, 1e-300, OXYGEN_FLOOR, math.inf, -math.inf, math.nan])
def test_a_reading_not_finite_or_not_above_the_floor_is_skipped_like_nan(bad):
    # review 3, finding 1: one zero (or 1e-300) reading took mu_hat = 0 with P = 0 and sent D to mu_ref (1 + K_mu)
    good = 0.03 * 0.5 / CONV  # the oxygen rate of mu = 0.03 h^-1 at X = 0.5 (eq. 2)
    c, D = _run([bad] * 3 + [good] * 3)
    assert D[:3] == [0.03] * 3  # nothing but the empty window: the chemostat at mu_ref
    assert c.mu_est == pytest.approx(0.03, rel=1e-12) and D[-1] == pytest.approx(0.03, rel=1e-12)
    _, D2 = _run([2 * OXYGEN_FLOOR])  # just above the floor: a reading
    assert D2[0] > 0.03


def test_no_reading_pins_the_filter_even_without_relative_noise():
    # review 3, finding 1: a variance (s_O2^2 + s_y^2) z^2 of 0 gave P = 0 (every later reading at full weight)
    good = 0.03 * 0.5 / CONV
    c, D = _run([good] * 5, oxygen_noise=0.0, y_noise=0.0)
    floor = (CONV * OXYGEN_FLOOR / 0.5) ** 2  # the floor alone (module docstring)
    assert 0.0 < c._P < floor and D[-1] == pytest.approx(0.03, rel=1e-12)


def test_the_floor_is_the_sensors_absolute_noise_in_the_variance():
    good = 0.03 * 0.5 / CONV
    c, _ = _run([good], oxygen_floor=2e-6)
    z = 0.03
    R = (c.oxygen_noise ** 2 + c.y_noise ** 2) * z * z + (CONV * 2e-6 / 0.5) ** 2  # module docstring
    assert c._P == pytest.approx(R, rel=1e-12)  # the first reading starts the filter with its own variance


@pytest.mark.parametrize("bad", [True, np.True_, "0.1"])
def test_a_reading_that_is_not_a_number_is_a_type_error(bad):
    c = GrowthRateController(mu_ref=0.03, oxygen_conversion=CONV)
    with pytest.raises(TypeError, match="oxygen_rate"):
        c.step(Sample(t=0.0, y=0.5, y_ref=0.0, q0=600.0, oxygen_rate=bad))
