"""The algebraic estimator of F and the iP (Section III.D)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pbrlab.control import Bounds, ModelFreeController, Sample, estimate_F, estimator_weights

Ts = 0.1


def ultra_local(F, a, u, y0=0.3):
    """Samples of y' = F + a u with u_j held on [t_j, t_j+1): exact (piecewise linear y)."""
    return y0 + np.concatenate([[0.0], np.cumsum(Ts * (F + a * np.asarray(u)))])


@pytest.mark.parametrize("n", [2, 3, 15, 16])
def test_simpson_is_exact_on_ultra_local_signals(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        F, a = rng.normal(0, 0.05), rng.normal(0, 0.3)
        u = rng.uniform(0, 0.5, n)  # a varying ZOH input
        y = ultra_local(F, a, u)
        assert estimate_F(y, u, a, Ts, "simpson") == pytest.approx(F, abs=1e-12)


@pytest.mark.parametrize("n", [2, 5, 15])
def test_trapezoid_bias_matches_formula(n):
    # constant u: integrand quadratic with second derivative -(4F + 6 a u) -> bias (2F + 3au)/n^2
    F, a, u0 = 0.013, -0.2, 0.07
    y = ultra_local(F, a, np.full(n, u0))
    F_trap = estimate_F(y, np.full(n, u0), a, Ts, "trapezoid")
    assert F_trap - F == pytest.approx((2 * F + 3 * a * u0) / n**2, rel=1e-9)


def test_window_orientation_oldest_first():
    F, a, n = 0.02, -0.2, 15
    u = np.full(n, 0.05)
    y = ultra_local(F, a, u)
    assert estimate_F(y, u, a, Ts) == pytest.approx(F, rel=1e-12)
    # the same samples newest-first are a signal with slope -(F + a u): its "F" is -F - 2 a u
    assert estimate_F(y[::-1], u[::-1], a, Ts) == pytest.approx(-F - 2 * a * 0.05, abs=1e-12)


def test_weights_ignore_a_constant_output_level():
    for q in ("simpson", "trapezoid"):
        c, d = estimator_weights(15, Ts, q)
        assert abs(c.sum()) < 1e-15  # int (tau - 2 sigma) dsigma = 0
        # int sigma (tau - sigma) = tau^3/6; the trapezoid rule misses tau h^2/6 of it (w'' = -2)
        exact = (15 * Ts) ** 3 / 6 * (1.0 if q == "simpson" else 1 - 1 / 15**2)
        assert d.sum() == pytest.approx(exact, rel=1e-12)


def run_ultra_local(ctrl, F, a_true, y0, y_ref, steps, actuator=lambda u: u):
    """Close the loop on y' = F + a_true u; the actuator may apply something else."""
    y, out, applied = y0, [], None
    for k in range(steps):
        D = ctrl.step(Sample(k * Ts, y, y_ref, u_prev=applied))
        applied = actuator(D)
        out.append((D, applied, ctrl.F_est, y))
        y = y + Ts * (F + a_true * applied)
    return out


def test_estimator_is_fed_the_applied_saturated_input():
    # a start far below the reference saturates D at 0 for a while; F_est stays exact
    ctrl = ModelFreeController(a=-0.2, Kp=5.0, tau=15 * Ts, Ts=Ts)
    hist = run_ultra_local(ctrl, F=0.01, a_true=-0.2, y0=0.2, y_ref=0.38, steps=200)
    F_est = np.array([h[2] for h in hist])
    D = np.array([h[0] for h in hist])
    assert np.all(np.isnan(F_est[:2])) and np.all(D[:2] == 0.0)  # start-up: D_init, batch
    np.testing.assert_allclose(F_est[2:], 0.01, atol=1e-12)
    assert np.any(D == 0.0) and np.all((D >= 0) & (D <= 0.5))
    # and with F exact, e' = -Kp e once D is off its bounds
    y = np.array([h[3] for h in hist])
    assert abs(y[-1] - 0.38) < 1e-9


def test_actuator_report_u_prev_is_used():
    # the pump delivers 80 % of what is asked; with u_prev the estimate stays exact
    ctrl = ModelFreeController(Ts=Ts)
    hist = run_ultra_local(ctrl, 0.01, -0.2, 0.38, 0.38, 60, actuator=lambda u: 0.8 * u)
    np.testing.assert_allclose([h[2] for h in hist[2:]], 0.01, atol=1e-12)


def test_growing_window_at_start_up():
    ctrl = ModelFreeController(Ts=Ts)
    hist = run_ultra_local(ctrl, 0.01, -0.2, 0.30, 0.30, 20)
    assert math.isnan(hist[1][2]) and not math.isnan(hist[2][2])  # 2 intervals are enough


def test_nonfinite_sample_holds_and_restarts():
    ctrl = ModelFreeController(Ts=Ts)
    last = run_ultra_local(ctrl, 0.01, -0.2, 0.30, 0.30, 30)[-1][0]
    assert ctrl.step(Sample(30 * Ts, float("nan"), 0.30)) == last
    assert ctrl.step(Sample(31 * Ts, 0.30, 0.30)) == last  # window refilling: hold
    assert math.isnan(ctrl.F_est)


def test_closed_loop_estimator_holds_a_constant_error():
    # the paper's closed-loop form only sees changes of e: a constant error is an equilibrium
    ctrl = ModelFreeController(estimator="closed-loop", Ts=Ts)
    hist = run_ultra_local(ctrl, 0.01, -0.2, 0.30, 0.38, 300)
    y = np.array([h[3] for h in hist])
    assert abs(y[-1] - 0.38) > 0.05
    algebraic = run_ultra_local(ModelFreeController(Ts=Ts), 0.01, -0.2, 0.30, 0.38, 300)
    assert abs(algebraic[-1][3] - 0.38) < 1e-6


def test_wrong_sign_of_a_runs_away():
    # a = +0.2 against a true gain -0.2: the error grows until D sits on a bound
    hist = run_ultra_local(ModelFreeController(a=0.2, Ts=Ts), 0.0, -0.2, 0.30, 0.38, 100)
    assert hist[-1][1] in (0.0, 0.5) and abs(hist[-1][3] - 0.38) > 0.08


@pytest.mark.parametrize("kw,match", [({"tau": 0.15}, "tau"), ({"tau": 0.1}, "tau"), ({"a": 0.0}, "a"),
                                      ({"Kp": -1.0}, "Kp"), ({"Ts": 0.0}, "Ts"),
                                      ({"quadrature": "gauss"}, "quadrature"),
                                      ({"estimator": "kalman"}, "estimator")])
def test_bad_settings(kw, match):
    with pytest.raises(ValueError, match=match):
        ModelFreeController(**kw)


def test_default_a_is_negative():
    assert ModelFreeController().a == -0.2


measurements = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                         st.floats(-1.0, 5.0))


@given(ys=st.lists(measurements, min_size=1, max_size=40), y_ref=st.floats(0.01, 2.0))
def test_output_within_bounds_whatever_the_measurement(ys, y_ref):
    b = Bounds(0.0, 0.5)
    for ctrl in (ModelFreeController(bounds=b), ModelFreeController(estimator="closed-loop", bounds=b)):
        for k, y in enumerate(ys):
            D = ctrl.step(Sample(k * Ts, y, y_ref))
            assert math.isfinite(D) and 0.0 <= D <= 0.5


def test_the_estimate_sums_in_its_one_fixed_order():
    # F_est = -(6/tau^3) (c . y + a d . u), each dot product as four partial sums over j mod 4, then
    # (s0 + s1) + (s2 + s3), then the tail (estimator.ordered_dot): Python's floats give those IEEE operations exactly,
    # so the compiled estimate (called, and inlined in the engine) has these bits, not a compiler's reordering
    from pbrlab.control.model_free import algebraic_estimate, estimator_weights

    def dot(w, v):
        s = [0.0, 0.0, 0.0, 0.0]
        q = len(w) - len(w) % 4
        for j in range(0, q, 4):
            for i in range(4):
                s[i] += w[j + i] * v[j + i]
        acc = (s[0] + s[1]) + (s[2] + s[3])
        for j in range(q, len(w)):
            acc += w[j] * v[j]
        return acc

    rng = np.random.default_rng(7)
    for n in (2, 3, 4, 5, 15, 17):
        Ts, a = 0.1, -0.2
        y, u = rng.uniform(0.1, 2.0, n + 1), rng.uniform(0.0, 0.5, n)
        c, d = estimator_weights(n, Ts)
        tau = n * Ts
        want = -6.0 / (tau * tau * tau) * (dot(c.tolist(), y.tolist()) + a * dot(d.tolist(), u.tolist()))
        assert algebraic_estimate(y, 0, u, 0, n, a, Ts, c, d) == want, n
