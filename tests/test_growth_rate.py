"""The model-free specific-growth-rate law: its estimator of mu, its steady state, one engine, bad samples."""

from __future__ import annotations

import dataclasses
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
    # offset-free (D = mu at a steady state)
    assert mu[-1] == pytest.approx(mu_ref, rel=1e-10)
    assert tr.D[-1] == pytest.approx(mu_ref, rel=1e-10)
    # its X is the steady state of the plant at D = mu_ref, found here by brentq on the plant's mu
    from scipy.optimize import brentq

    X_ss = brentq(lambda x: float(PLANT.specific_growth_rate(x, 600.0)) - mu_ref, 0.05, 2.0, xtol=1e-14)
    assert tr.X[-1] == pytest.approx(X_ss, rel=1e-10)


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
    assert res.settings(0)["controller"] == {"kind": NAME, "mu_ref": 0.045, "K_mu": 4.0, "tau_mu": 3.0}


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
    assert D == pytest.approx(0.05 + 4.0 * (0.05 - 0.055), rel=1e-12)  # D = mu_ref + K_mu (mu_ref - mu_hat)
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
    with pytest.raises(ValueError, match=r"^K_mu must be finite and > 0, got 0.0$"):  # no dangling unit
        GrowthRateController(K_mu=0.0)
    with pytest.raises(ValueError, match="> 0 dimensionless$"):
        simulate_batch({"controller": [NAME], "K_mu": [0.0]}, constant_light())
    with pytest.raises(ValueError, match=r"^tau_mu must be a whole number .* got tau_mu = 0.25 h$"):  # one name
        GrowthRateController(tau_mu=0.25)
    with pytest.raises(ValueError, match="tau_mu"):
        simulate_batch({"controller": [NAME], "tau_mu": [0.25]}, constant_light())


@pytest.mark.slow
def test_the_linearization_is_the_compiled_steps():
    control = pytest.importorskip("control")
    from pbrlab.control.growth_rate import mu_linearization

    mu_ref, Ts = 0.045, 0.1
    X, num, den, rec = mu_linearization(600.0, 0.38, Ts, lambda x: float(PLANT.specific_growth_rate(x, 600.0)),
                                        mu_ref=mu_ref)
    assert float(PLANT.specific_growth_rate(X, 600.0)) == pytest.approx(mu_ref, rel=1e-12)
    # the response of the compiled step to one sample of y raised by eps, at a steady state, against C(z)'s
    c, eps, n = GrowthRateController(mu_ref=mu_ref), 1e-7, 90

    def run(k_pert):
        c.reset()
        return np.array([c.step(Sample(k * Ts, X * (1 + (eps if k == k_pert else 0.0)), 0.0)) for k in range(n)])

    response = (run(40) - run(-1))[40:] / (eps * X)
    pulse = np.zeros(n - 40)
    pulse[0] = 1.0
    _, h = control.forced_response(control.tf(list(num), list(den), Ts), U=pulse)
    np.testing.assert_allclose(response, h, rtol=0, atol=1e-6 * np.abs(h).max())


class MiscalibratedPump:
    """The law behind a pump that delivers g times the D it is told (the law sees only what it commanded)."""

    def __init__(self, g, K_mu):
        self.g, self.inner, self.bounds = g, GrowthRateController(mu_ref=0.045, K_mu=K_mu), Bounds()

    def reset(self):
        self.inner.reset()

    def step(self, sample):
        return self.g * self.inner.step(dataclasses.replace(sample, u_prev=None))


def pump_run(g, K_mu):
    """The plant's mu over the last 60 h of 150 h behind the miscalibrated pump (the last 30 h, the 30 h before)."""
    tr = simulate(constant_light(hours=150.0), MiscalibratedPump(g, K_mu), noise=0.0)
    mu = PLANT.specific_growth_rate(tr.X, tr.q0)
    return mu[-300:], mu[-600:-300]


@pytest.mark.parametrize("K_mu, g, settles", [(4.0, 1.1, True), (4.0, 1.2, True), (8.0, 1.1, False),
                                               (4.0, 1.3, False)])
def test_a_pump_much_stronger_than_commanded_makes_the_loop_oscillate(K_mu, g, settles):
    mu, _ = pump_run(g, K_mu)
    assert (np.ptp(mu) < 1e-3) == settles
    if settles:  # biased: mu_hat = mu + (1 - g) D, so the culture settles at mu = g mu_ref
        assert mu[-1] == pytest.approx(g * 0.045, rel=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize("K_mu", [4.0, 8.0])
def test_the_sampled_loops_gain_margin_is_where_a_simulated_pump_starts_to_oscillate(K_mu):
    # the margin of the linearization closed by lti (the sampled loop with the estimator's window), not the
    # static 1 + 1/K_mu: the nonlinear closed loop behind a pump 2 % below it rings down, 2 % above it does not
    lti = pytest.importorskip("pbrlab.interop.lti")
    gm = lti.law_loop(NAME, 600.0, 0.38, mu_ref=0.045, K_mu=K_mu).margins()["gain_margin"]
    last, before = pump_run(0.98 * gm, K_mu)
    assert np.ptp(last) < 0.5 * np.ptp(before)  # decays
    last, before = pump_run(1.02 * gm, K_mu)
    assert np.ptp(last) > 0.99 * np.ptp(before) and np.ptp(last) > 1e-2  # a limit cycle
    assert abs(gm - (1.0 + 1.0 / K_mu)) > 0.001  # the static approximation is not the margin


def test_simulate_from_the_cli_scores_mu_not_the_x_reference(tmp_path, capsys):
    import json

    from pbrlab.cli import main
    from pbrlab.scenarios import get_scenario
    from pbrlab.study.light import mu_figures

    out = tmp_path / "run"
    argv = ["simulate", "light-step", "--controller", NAME, "--mu-ref", "0.045", "--out", str(out)]
    assert main([*argv, "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    # the figures of the plant's true mu against mu_ref, those of the same run from the library
    tr = simulate(get_scenario("light-step"), GrowthRateController(mu_ref=0.045), seed=0)
    assert printed["regulates"] == "mu" and printed["mu_tracking"] == mu_figures(tr, 0.045)
    saved = json.loads((out / "metrics.json").read_text())["metrics"]
    assert saved["mu_tracking"] == printed["mu_tracking"]
    assert main([*argv[:-1], str(tmp_path / "text")]) == 0
    text = capsys.readouterr().out
    assert "do not apply" in text and f"IAE_mu {printed['mu_tracking']['IAE_mu'][0]:.4f}" in text
    assert "  phase " not in text and " IAE 3" not in text.replace("IAE_mu", "")  # no X-tracking figure printed
    assert main(["simulate", "light-step", "--controller", "model-free", "--out", str(tmp_path / "mf")]) == 0
    assert "  phase 0-30 h" in capsys.readouterr().out  # what that assert looks for, with a law of X
