"""The attainable reference X*(q0(t)) and the tabulated profile that carries it."""

import numpy as np
import pytest

from pbrlab import TakacheModel, optimal_setpoint
from pbrlab.reference import attainable_reference
from pbrlab.scenarios import TabulatedProfile, get_scenario
from tests.replay import QuadratureRate, replay_interval


def test_tabulated_profile_values_and_right_continuous_slopes():
    p = TabulatedProfile((0.0, 1.0, 3.0), (1.0, 3.0, 2.0))
    np.testing.assert_allclose(p([-1.0, 0.0, 0.5, 1.0, 2.0, 3.0, 9.0]), [1.0, 1.0, 2.0, 3.0, 2.5, 2.0, 2.0])
    np.testing.assert_allclose(p.derivative([-1.0, 0.0, 0.5, 1.0, 2.9, 3.0, 9.0]), [0, 2, 2, -0.5, -0.5, 0, 0])
    assert p.times == ()
    with pytest.raises(ValueError, match="increase"):
        TabulatedProfile((0.0, 0.0), (1.0, 1.0))


@pytest.fixture(scope="module")
def ref():
    return attainable_reference(get_scenario("daylight"))


def test_reference_is_the_plant_under_its_own_pump_sequence(ref):
    # Every 5th interval replayed from X_k under D_k by solve_ivp (DOP853, rtol 1e-11) on a rate from
    # Gauss-Legendre quadrature of eq. (4), not the closed form the reference is built on: X_k+1 is
    # met within 1e-8, the simulator's documented accuracy against solve_ivp (3.8e-10 measured).
    sc = get_scenario("daylight")
    assert ref.D.min() >= 0.0 and ref.D.max() <= 0.5
    rate = QuadratureRate()
    for k in range(0, ref.D.size, 5):
        x1 = replay_interval(sc, ref.X[k], ref.t[k], ref.t[k + 1], ref.D[k], rate)
        assert x1 == pytest.approx(ref.X[k + 1], rel=1e-8, abs=0), k


def test_reference_is_as_close_to_the_target_as_the_bounds_allow(ref):
    # Where D is strictly inside the bounds the target is met; at D = 0 the culture is below
    # it (growing as fast as it can), at D = D_max above it (diluted as fast as it can).
    target = optimal_setpoint(TakacheModel(), get_scenario("daylight").light(ref.t)).X
    np.testing.assert_allclose(ref.target, target)
    inner = (ref.D > 1e-9) & (ref.D < 0.5 - 1e-9)
    assert inner.sum() > 100
    np.testing.assert_allclose(ref.X[1:][inner], target[1:][inner], rtol=1e-9)
    assert np.all(ref.X[1:][ref.D <= 1e-9] <= target[1:][ref.D <= 1e-9] * (1 + 1e-9))
    assert np.all(ref.X[1:][ref.D >= 0.5 - 1e-9] >= target[1:][ref.D >= 0.5 - 1e-9] * (1 - 1e-9))


def test_followed_scenario_carries_the_reference(ref):
    sc = get_scenario("daylight-followed")
    np.testing.assert_allclose(sc.reference(ref.t), ref.X)
    assert sc.phases() == [(0.0, sc.duration)]
