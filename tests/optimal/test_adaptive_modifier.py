"""The adaptive MPC's first-order modifier in X: bad options, the estimator's step, recovery of a known
modifier, and the NLP's prediction with it."""

import dataclasses
import math

import numpy as np
import pytest

from pbrlab import SimplifiedModel, TakacheModel, get_scenario
from pbrlab.control import Sample
from pbrlab.models.flow import flow
from pbrlab.optimal.adaptive import AdaptiveMPC
from pbrlab.optimal.param_estimator import Q_B, Q_B_SLOPE, ParamEKF
from pbrlab.sampling import stage_light

LIGHT = get_scenario("daylight").light


@pytest.mark.parametrize("settings, exc, match", [
    ({"slope": True, "bias": False}, ValueError, "slope=True needs bias=True"),
    ({"slope": 1}, TypeError, "slope"),
    ({"q_slope": -1e-4}, ValueError, "q_slope"),
    ({"q_slope": True}, TypeError, "q_slope"),
    ({"sd_slope0": 0.0}, ValueError, "sd_slope0"),
    ({"slope_max": math.nan}, ValueError, "slope_max"),
    ({"X_c": 0.0}, ValueError, "X_c"),
    ({"X_c": 1e9}, ValueError, "X_c"),
])
def test_a_modifier_option_out_of_range_is_one_line_naming_it(settings, exc, match):
    with pytest.raises(exc, match=match):
        ParamEKF(SimplifiedModel(), LIGHT, **settings)
    with pytest.raises(exc, match=match):
        AdaptiveMPC(SimplifiedModel(), light=get_scenario("daylight"), estimator=settings)


def test_the_slope_is_on_by_default_for_the_simplified_model_only():
    s = ParamEKF(SimplifiedModel(), LIGHT)
    assert s.with_slope and s.q_b == Q_B_SLOPE and s.z.size == 3 + 2  # xi, b, b1, ln mu0, ln mu_r
    t = ParamEKF(TakacheModel(), LIGHT)
    assert not t.with_slope and t.z.size == 1 + 2 and t.slope == 0.0
    assert ParamEKF(SimplifiedModel(), LIGHT, slope=False).q_b == Q_B
    assert not ParamEKF(SimplifiedModel(), LIGHT, bias=False).with_slope


def test_the_estimators_step_is_the_simulators_with_the_modifier_held_at_the_start_x():
    """Reference: flow with D - b - b1 (X0 - X_c), the modifier's value at the step's start X0."""
    ekf = ParamEKF(SimplifiedModel(mu0=0.1), LIGHT, X_c=0.25)
    X0, b, b1, D, h = 0.31, 0.01, -0.2, 0.03, 0.1
    q = stage_light(LIGHT, np.array([10.0]), h, 1)[0]
    z = np.array([math.log(X0), b, b1, *ekf.prior])
    ref = flow(X0, D - b - b1 * (X0 - 0.25), q, h, SimplifiedModel(mu0=0.1).packed)
    assert ekf._step_at(z, D, q, h) == pytest.approx(math.log(ref), rel=0, abs=1e-12)


def _modifier_truth_run(ekf, b, b1, X_c, hours=60.0, Ts=0.1, seed=4):
    """Truth: the EKF's own model with the modifier b + b1 (X - X_c) held over each step (so that the filter's
    structure is right); open loop, D steps between 0.01 and 0.04 h^-1 every 6 h (X moves), 1 % noise."""
    model = SimplifiedModel()
    rng = np.random.default_rng(seed)
    x = 0.25
    for k in range(round(hours / Ts) + 1):
        D = 0.01 if (k * Ts // 6) % 2 == 0 else 0.04
        ekf.update(k * Ts, x * (1 + 0.01 * rng.standard_normal()), D)
        q = stage_light(LIGHT, np.array([k * Ts]), Ts, 1)[0]
        x = flow(x, D - b - b1 * (x - X_c), q, Ts, model.packed)


def test_the_ekf_recovers_a_known_modifier():
    """The model's parameters pinned (prior sd 1e-6) and b, b1 constant in truth, so slow walks (1e-7): b1 within
    0.03 of -0.15 (its posterior sd is about 0.008), b within 0.005 of 0.01 h^-1 (sd about 0.001)."""
    ekf = ParamEKF(SimplifiedModel(), LIGHT, adapt=["mu0"], h_max=0.1, noise=0.01, sd_theta0=1e-6, q_theta=1e-12,
                   X_c=0.3, q_b=1e-7, q_slope=1e-7)
    _modifier_truth_run(ekf, b=0.01, b1=-0.15, X_c=0.3)
    assert ekf.slope == pytest.approx(-0.15, abs=0.03)
    assert ekf.bias == pytest.approx(0.01, abs=0.005)
    assert ekf.alarms == 0


def test_the_nlps_plan_is_the_models_prediction_with_the_modifier():
    """After a solve with b1 = -0.2, the plan's X is flow's with D - b - b1 (X_start - X_c) per interval."""
    sc = dataclasses.replace(get_scenario("daylight"), duration=6.0)
    c = AdaptiveMPC(SimplifiedModel(), light=sc, Ts=0.25, horizon=3.0, every=1, n_sub=1)
    c.step(Sample(t=0.0, y=0.2, y_ref=0.175, u_prev=None))
    c.estimator.z[2] = -0.2
    seen = []
    solve = AdaptiveMPC._solve

    def spy(self, t, xi0, b):
        seen.append((t, xi0, b))
        return solve(self, t, xi0, b)

    c._solve = spy.__get__(c)
    c.step(Sample(t=0.25, y=0.2, y_ref=0.175, u_prev=None))
    t, xi0, b = seen[-1]
    assert c._slope == c.estimator.slope != 0.0
    t0, D, xi, _, _ = c._plan
    q = stage_light(sc.light, t + c.Ts * np.arange(c.N), c.Ts, 1)
    x = math.exp(xi0)
    for k in range(c.N):
        x = flow(x, D[k] - b - c._slope * (x - c.estimator.X_c), q[k], c.Ts, c.P_model)
        assert math.log(x) == pytest.approx(xi[k], abs=1e-6)


def test_without_the_slope_the_nlp_has_only_the_parameters():
    c = AdaptiveMPC(SimplifiedModel(), light=get_scenario("daylight"), Ts=0.25, horizon=2.0, estimator={"slope": False})
    s = AdaptiveMPC(SimplifiedModel(), light=get_scenario("daylight"), Ts=0.25, horizon=2.0)
    assert s._warm.size1_in("p") == c._warm.size1_in("p") + 2
    assert c._extra_values().size == 2 and s._extra_values().size == 4
