"""The I/O feedback-linearizing law (eq. 11)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pbrlab import SimplifiedModel, TakacheModel
from pbrlab.control import Bounds, LinearizingController, Sample
from pbrlab.metrics import run_metrics
from pbrlab.scenarios import Scenario, StepProfile, get_scenario
from pbrlab.simulate import simulate, simulate_many


def exact_model_run(Ts):
    plant = TakacheModel()
    sc = Scenario("const", 1, StepProfile((600.0,)), StepProfile((0.30,)), X0=0.36, duration=3.0)
    ctrl = LinearizingController(plant, lam=1.0)
    return simulate(sc, ctrl, plant=plant, noise=0.0, Ts=Ts)


def test_error_decays_as_exp_minus_lambda_t():
    # With the plant model in the law and no noise, e' = -lambda e holds in continuous time;
    # under a ZOH of period Ts the deviation from e0 exp(-lambda t) is O(lambda Ts) and shrinks
    # linearly with Ts (first-order hold error).
    devs = []
    for Ts in (0.01, 0.005):
        tr = exact_model_run(Ts)
        assert np.all((tr.D > 0.0) & (tr.D < 0.5))  # never saturated
        e = tr.X - tr.y_ref
        dev = np.max(np.abs(e - e[0] * np.exp(-tr.t)))
        devs.append(dev / abs(e[0]))
    # first-order prediction: lambda Ts / 2 * max_t (lambda t e^-lambda t) = 0.0025 / e = 0.00092
    assert devs[1] < 1.1 * 0.0025 / np.e
    assert devs[1] / devs[0] == pytest.approx(0.5, abs=0.05)


def test_offset_monotone_in_mu0_with_opposite_signs():
    sc = get_scenario("light-step")
    mu0 = [0.07, 0.105, 0.14, 0.175, 0.21]
    trs = simulate_many(sc, [LinearizingController(SimplifiedModel(mu0=m)) for m in mu0], noise=0.0)
    offs = np.array([[p.offset for p in run_metrics(tr, sc.phases()).phases] for tr in trs])
    assert np.all(np.diff(offs, axis=0) < 0)  # each phase: more mu0 -> lower X
    assert np.all(offs[0] > 0) and np.all(offs[-1] < 0)


def test_law_matches_formula():
    m = SimplifiedModel()
    c = LinearizingController(m, lam=1.0)
    y, r, q = 0.35, 0.38, 600.0
    expected = float(m.growth_rate(y, q)) / y + (y - r) / y
    assert c.step(Sample(0.0, y, r, q0=q)) == pytest.approx(max(expected, 0.0))
    y = 0.40
    expected = float(m.growth_rate(y, q)) / y + (y - r) / y
    assert c.step(Sample(0.1, y, r, q0=q)) == pytest.approx(expected, rel=1e-12)


def test_nonpositive_and_nonfinite_measurements():
    c = LinearizingController()
    assert c.step(Sample(0.0, 0.40, 0.38, q0=600.0)) > 0
    held = c._last
    assert c.step(Sample(0.1, float("nan"), 0.38, q0=600.0)) == held
    assert c.step(Sample(0.2, 0.4, 0.38, q0=float("inf"))) == held
    assert c.step(Sample(0.3, -0.01, 0.38, q0=600.0)) == 0.0
    assert c.step(Sample(0.4, 0.0, 0.38, q0=600.0)) == 0.0


def test_bad_lambda():
    with pytest.raises(ValueError, match="lambda"):
        LinearizingController(lam=0.0)


@given(y=st.floats(allow_nan=True, allow_infinity=True), r=st.floats(0.01, 2.0),
       q=st.floats(allow_nan=True, allow_infinity=True))
def test_output_within_bounds(y, r, q):
    c = LinearizingController(bounds=Bounds(0.0, 0.5))
    D = c.step(Sample(0.0, y, r, q0=q))
    assert math.isfinite(D) and 0.0 <= D <= 0.5
