"""The model-free specific-growth-rate law: its estimator of mu, its steady state, one engine, bad samples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pbrlab import TakacheModel, registry, simulate
from pbrlab.batch import simulate_batch
from pbrlab.control import Bounds, Sample, check_controller
from pbrlab.control.growth_rate import NAME, GrowthRateController
from pbrlab.scenarios import Scenario, StepProfile

PLANT = TakacheModel()


def constant_light(q0=600.0, X0=0.3, hours=30.0):
    return Scenario("constant", 1, StepProfile((q0,)), StepProfile((X0,)), X0=X0, duration=hours)


class Slow(GrowthRateController):
    """The same law stepped from Python (a subclass is not packed)."""


def test_the_estimate_is_exact_on_an_exponential_with_held_D():
    # d ln X/dt = mu - D with mu constant and D piecewise constant: X known in closed form at each sample
    mu, Ts = 0.06, 0.1
    c = GrowthRateController(mu_ref=0.05, tau_mu=1.0, bounds=Bounds(0.0, 0.5))
    rng = np.random.default_rng(1)
    lnX, D = math.log(0.3), 0.0
    for k in range(40):
        D_next = c.step(Sample(t=k * Ts, y=math.exp(lnX), y_ref=0.0, u_prev=D if k else None))
        if k >= 10:  # a full window of 10 intervals
            assert c.mu_est == pytest.approx(mu, abs=1e-12)
        D = D_next if k % 3 else float(rng.uniform(0.0, 0.2))  # the actuator applies something else at times
        lnX += (mu - D) * Ts


def test_the_law_holds_mu_on_its_reference_without_offset():
    mu_ref = 0.045  # below the plant's mu of a thin culture at 600 (0.103 h^-1)
    tr = simulate(constant_light(hours=60.0), GrowthRateController(mu_ref=mu_ref), noise=0.0, seed=0)
    mu = PLANT.specific_growth_rate(tr.X, tr.q0)
    # offset-free (D = mu at a steady state); the loop's damped oscillation has decayed to ~1e-9 at 60 h
    assert mu[-1] == pytest.approx(mu_ref, rel=1e-8)
    assert tr.D[-1] == pytest.approx(mu_ref, rel=1e-8)
    # its X is the steady state of the plant at D = mu_ref, found here by brentq on the plant's mu
    from scipy.optimize import brentq

    X_ss = brentq(lambda x: float(PLANT.specific_growth_rate(x, 600.0)) - mu_ref, 0.05, 2.0, xtol=1e-14)
    assert tr.X[-1] == pytest.approx(X_ss, rel=1e-8)


def test_compiled_equals_the_python_loop_and_the_batch_row():
    sc = constant_light()
    tr = simulate(sc, GrowthRateController(mu_ref=0.045), seed=3)
    slow = simulate(sc, Slow(mu_ref=0.045), seed=3)
    np.testing.assert_array_equal(tr.X, slow.X)
    np.testing.assert_array_equal(tr.D, slow.D)
    np.testing.assert_array_equal(tr.extras["mu_est"], slow.extras["mu_est"])
    res = simulate_batch({"controller": [NAME, NAME], "mu_ref": [0.045, 0.03], "seed": [3, 3]}, sc, record=True)
    np.testing.assert_array_equal(res.X[0], tr.X)
    assert not np.array_equal(res.X[1], tr.X)  # the reference matters
    assert res.settings(0)["controller"] == {"kind": NAME, "mu_ref": 0.045, "K_mu": 8.0, "tau_mu": 3.0}


def test_a_reference_profile_runs_from_python_and_steps():
    prof = StepProfile((0.045, 0.03), (15.0,))
    tr = simulate(constant_light(), GrowthRateController(mu_ref=prof), noise=0.0)
    mu = PLANT.specific_growth_rate(tr.X, tr.q0)
    assert abs(mu[tr.t == 15.0][0] - 0.045) < 1e-3 and abs(mu[-1] - 0.03) < 1e-3
    assert tr.settings["controller"]["mu_ref"] == "StepProfile"


def test_start_up_bad_samples_and_bounds():
    c = GrowthRateController(mu_ref=0.05, tau_mu=0.3)
    assert c.step(Sample(0.0, 0.3, 0.0)) == 0.05  # start-up: the chemostat at mu_ref
    for k in range(1, 5):  # d ln y/dt = 0.005 under D = 0.05 applied: mu = 0.055
        D = c.step(Sample(0.1 * k, 0.3 * math.exp(0.005 * 0.1 * k), 0.0, u_prev=0.05))
    assert c.mu_est == pytest.approx(0.055, rel=1e-12)
    assert D == pytest.approx(0.05 + 8.0 * (0.05 - 0.055), rel=1e-12)  # D = mu_ref + K_mu (mu_ref - mu_hat)
    for bad in (math.nan, math.inf, -0.1, 0.0):
        assert c.step(Sample(0.6, bad, 0.0)) == 0.05  # the window restarts: mu_ref again
    hot = GrowthRateController(mu_ref=0.6, bounds=Bounds(0.0, 0.5))
    assert hot.step(Sample(0.0, 0.3, 0.0)) == 0.5  # clipped
    check_controller(GrowthRateController())


def test_the_registry_and_the_checks():
    law = registry.get_kind(NAME)
    assert law.tunings == ("mu_ref", "K_mu", "tau_mu") and registry.unit("mu_ref") == "h^-1"
    with pytest.raises(TypeError, match="mu_ref"):
        GrowthRateController(mu_ref=True)
    with pytest.raises(ValueError, match="K_mu"):
        GrowthRateController(K_mu=0.0)
    with pytest.raises(ValueError, match="tau_mu"):
        GrowthRateController(tau_mu=0.25)
    with pytest.raises(ValueError, match="tau_mu"):
        simulate_batch({"controller": [NAME], "tau_mu": [0.25]}, constant_light())
