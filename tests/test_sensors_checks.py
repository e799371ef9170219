"""The argument checks of pbrlab.sensors (review 3, findings 3 and 10) and the one rule of a noise level."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pbrlab import checks, registry, sensors, trajectory
from pbrlab.models import TakacheModel
from pbrlab.sensors import measure_runs, measured, sensor_draws

LB = ("light_back",)


@pytest.mark.parametrize("args,exc,match", [
    ((0, LB, {"light_back": 0.1}, -1), ValueError, "n must be"),
    ((0, LB, {"light_back": 0.1}, True), TypeError, "n must be"),
    ((0, LB, {"light_back": 0.1}, 1.5), TypeError, "n must be"),
    ((0, LB, {"light_back": 0.1}, 10**13), ValueError, "n must be"),
    ((0, ("foo",), {"foo": 0.1}, 3), ValueError, "unknown sensor 'foo'"),
    ((0, LB, {}, 3), ValueError, "no level for the sensor 'light_back'"),
    ((0, LB, {"light_back": math.nan}, 3), ValueError, "noise"),
    ((0, LB, {"light_back": -1.0}, 3), ValueError, "noise"),
    ((0, LB, {"light_back": True}, 3), TypeError, "noise"),
    ((True, LB, {"light_back": 0.1}, 3), TypeError, "seed"),
])
def test_sensor_draws_checks_its_arguments(args, exc, match):
    with pytest.raises(exc, match=match):
        sensor_draws(*args)


def test_sensor_draws_are_the_documented_stream():
    d = sensor_draws(7, LB, {"light_back": 0.1}, 4)["light_back"]
    ss = np.random.SeedSequence(7, spawn_key=(sensors.SPAWN_KEY, sensors.SENSORS.index("light_back")))
    np.testing.assert_array_equal(d, np.random.default_rng(ss).standard_normal(5))  # the module docstring


@pytest.mark.parametrize("noise,exc", [([math.nan], ValueError), ([-5.0], ValueError), ([1.0], ValueError),
                                       ([True], TypeError), (["0.1"], TypeError)])
def test_measured_refuses_a_bad_noise_level(noise, exc):
    with pytest.raises(exc, match="noise"):
        measured([1.0], noise, [0.5])


def test_measured_is_true_times_one_plus_noise_eps():
    np.testing.assert_allclose(measured([2.0, 3.0], 0.1, [0.5, -1.0]), [2.0 * 1.05, 3.0 * 0.9], rtol=1e-15)


@pytest.mark.parametrize("kw,exc,match", [
    ({"plants": []}, ValueError, "plants must be"),  # was: uninitialised memory returned (finding 3)
    ({"plants": [TakacheModel()] * 2}, ValueError, "plants must be"),
    ({"plants": ["x", "y", "z"]}, TypeError, "plants"),
    ({"seeds": [0, 1.7, 2]}, TypeError, "seeds"),  # was: truncated to 1
    ({"seeds": [0, -1, 2]}, ValueError, "seeds"),
    ({"seeds": [0, 1]}, ValueError, "seeds"),
    ({"q0": np.full(3, 600.0)}, ValueError, "q0"),
    ({"X": np.ones(4)}, ValueError, "X must be 2-D"),
    ({"noise": {"light_back": [0.1, 0.2]}}, ValueError, "noise"),
    ({"noise": {"light_back": 1.5}}, ValueError, "noise"),
    ({"noise": {}}, ValueError, "noise"),
])
def test_measure_runs_checks_its_arguments(kw, exc, match):
    args = {"sensors": LB, "X": np.ones((3, 4)), "q0": np.full(4, 600.0), "plants": [TakacheModel()] * 3,
            "noise": {"light_back": 0.1}, "seeds": [0, 1, 2]} | kw
    with pytest.raises(exc, match=match):
        measure_runs(**args)


def test_measure_runs_reads_each_run_with_its_own_stream():
    p = TakacheModel()
    X, q0 = np.array([[0.5, 0.6], [0.7, 0.8]]), np.array([600.0, 300.0])
    out = measure_runs(LB, X, q0, [p, p], {"light_back": [0.0, 0.1]}, [3, 4])["light_back"]
    true = sensors.true_value("light_back", X, q0, p)
    np.testing.assert_array_equal(out[0], true[0])  # a level of 0: the true values
    eps = sensor_draws(4, LB, {"light_back": 0.1}, 1)["light_back"]
    np.testing.assert_allclose(out[1], true[1] * (1.0 + 0.1 * eps), rtol=1e-14)


def test_units_and_the_noise_rule_are_written_once():
    assert all(sensors.UNITS[s] == trajectory.UNITS[s] for s in sensors.SENSORS)
    assert sensors.NOISE_MAX is registry.NOISE_MAX is checks.NOISE_MAX
    for rule in (lambda v: checks.noise_level("x", v), lambda v: registry.check_noise(v),
                 lambda v: sensors.check_sensor_noise(LB, {"light_back": v})):
        rule(0.0)
        with pytest.raises(ValueError):
            rule(checks.NOISE_MAX)


def test_a_reading_is_a_number_or_nan_never_a_bool():
    assert checks.reading("r", 2) == 2.0 and math.isnan(checks.reading("r", math.nan))
    assert checks.reading("r", 10**400) == math.inf  # beyond the float range
    for bad in (True, np.False_, "1", None):
        with pytest.raises(TypeError, match="r must be a real number"):
            checks.reading("r", bad)
    np.testing.assert_array_equal(checks.noise_levels("x", [0.0, 0.5]), [0.0, 0.5])
    with pytest.raises(ValueError, match="x"):
        checks.noise_levels("x", [0.1, 1.0])
