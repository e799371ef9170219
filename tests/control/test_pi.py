"""The PI baseline: SIMC tuning and conditional integration."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pbrlab.control import Bounds, PIController, Sample
from pbrlab.metrics import run_metrics
from pbrlab.scenarios import get_scenario
from pbrlab.simulate import simulate


def _setpoint_response(tau_c: float, Ts: float, y_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """t / tau_c and the normalized response of the PI to a 5 % setpoint step, over 15 tau_c.

    The process is the one the SIMC rule assumes: dy/dt = g - y_ref D, an integrator with gain
    -y_ref from D to y' and a constant growth g = 0.1 h^-1 y_ref, under a zero-order hold (so
    integrated exactly). The loop starts balanced (D = 0.1 h^-1) at y = 0.95 y_ref, and stays
    away from the bounds, so it is linear.
    """
    pi = PIController(tau_c=tau_c, Ts=Ts, D_init=0.1)
    n = round(15 * tau_c / Ts)
    y, out = 0.95 * y_ref, np.empty(n + 1)
    for k in range(n + 1):
        out[k] = y
        D = pi.step(Sample(k * Ts, y, y_ref))
        assert 0.0 < D < 0.5
        y += Ts * (0.1 * y_ref - y_ref * D)
    return np.arange(n + 1) * Ts / tau_c, (out - 0.95 * y_ref) / (0.05 * y_ref)


def simc_closed_loop(x: np.ndarray) -> np.ndarray:
    """Step response of the SIMC PI on k/s in continuous time, at x = t / tau_c.

    SIMC (Skogestad 2003) on an integrator: k Kc = 1/tau_c and Ti = 4 tau_c, so the loop gain is
    (1 + 4 tau_c s)/(4 tau_c^2 s^2) and y/r = (4 tau_c s + 1)/(2 tau_c s + 1)^2: a critically damped
    double pole at -1/(2 tau_c), y = 1 - (1 - x/2) e^{-x/2}, peaking at 1 + e^-2 at t = 4 tau_c.
    """
    return 1.0 - (1.0 - 0.5 * x) * np.exp(-0.5 * x)


def test_simc_closed_loop_on_the_integrating_process():
    # The sampled loop follows the continuous design of time constant tau_c. The rule's delay
    # theta = Ts/2 stands for the hold; what it leaves is O(Ts/tau_c): 0.047 Ts/tau_c measured,
    # 0.1 Ts/tau_c allowed. (Without theta the miss is 0.28 Ts/tau_c; Ti = 3 (tau_c + theta), or Kc
    # 5 % off, miss by 2.5 % of the step or more at the paper's Ts/tau_c = 0.1.)
    base = None
    for tau_c in (0.5, 1.0, 2.0):
        for y_ref in (0.17, 0.38):
            x, r = _setpoint_response(tau_c, 0.1 * tau_c, y_ref)
            assert np.max(np.abs(r - simc_closed_loop(x))) < 0.1 * 0.1
            # one shape in t / tau_c, whatever tau_c and (the gain being scheduled on it) y_ref
            base = r if base is None else base
            np.testing.assert_allclose(r, base, rtol=0, atol=1e-12)
    x, r = _setpoint_response(1.0, 0.01, 0.38)  # the miss shrinks with Ts
    assert np.max(np.abs(r - simc_closed_loop(x))) < 0.1 * 0.01
    assert r.max() == pytest.approx(1.0 + np.exp(-2.0), abs=0.1 * 0.01)
    assert x[np.argmax(r)] == pytest.approx(4.0, abs=0.02)


def test_no_windup_during_batch_phase():
    pi = PIController()
    for k in range(100):  # 10 h far below the reference: output pinned at D_min
        assert pi.step(Sample(k * 0.1, 0.17, 0.38)) == 0.0
    assert pi.integral == 0.0
    # the first positive error acts at once (a wound-up integral would hold D at 0)
    assert pi.step(Sample(10.0, 0.39, 0.38)) > 0.0


def test_offset_free_on_light_step_without_noise():
    sc = get_scenario("light-step")
    m = run_metrics(simulate(sc, PIController(), noise=0.0), sc.phases())
    assert all(abs(p.offset_pct) < 0.5 for p in m.phases)


@given(y=st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=30),
       r=st.floats(-1.0, 2.0))
def test_output_within_bounds(y, r):
    pi = PIController(bounds=Bounds(0.0, 0.5))
    for k, v in enumerate(y):
        D = pi.step(Sample(k * 0.1, v, r))
        assert math.isfinite(D) and 0.0 <= D <= 0.5
    assert np.isfinite(pi.integral)


@pytest.mark.parametrize("kw,error", [({"tau_c": True}, TypeError), ({"tau_c": "1"}, TypeError),
                                      ({"Ts": True}, TypeError), ({"tau_c": float("nan")}, ValueError),
                                      ({"D_init": "0.1"}, TypeError)])
def test_tunings_are_checked_by_the_one_rule(kw, error):
    # issue 15, item 6: PIController(tau_c=True) gave tau_c = 1.0
    with pytest.raises(error, match=next(iter(kw))):
        PIController(**kw)
