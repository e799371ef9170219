"""The economic MPC with the LED as a second input: the open-loop optimum in closed loop, the LED's limits."""

import dataclasses
import math
import pickle
import types

import numpy as np
import pytest

pytest.importorskip("casadi")

from pbrlab import get_scenario, simulate  # noqa: E402
from pbrlab.control import LightBounds, Move  # noqa: E402
from pbrlab.light_value import Prices  # noqa: E402
from pbrlab.optimal import make_problem  # noqa: E402
from pbrlab.optimal.light import solve_light, value_of  # noqa: E402
from pbrlab.optimal.light_mpc import LightMPC  # noqa: E402
from pbrlab.optimal.mpc import EconomicMPC  # noqa: E402

TS = 0.25
LED = LightBounds(q_min=0.0, q_max=1000.0, q_init=0.0)


@pytest.fixture(scope="module")
def half_day():
    """daylight's first 12 h with an LED supplement (0.15 cu/kWh) and the open-loop optimum over (D, q_led)."""
    sc = dataclasses.replace(get_scenario("daylight"), duration=12.0)
    pr = make_problem(sc, "net", Ts=TS)
    p = Prices()
    return sc, pr, p, solve_light(pr, LED, p)


def test_led_makes_the_two_input_mpc_and_its_settings_are_checked():
    sc = get_scenario("daylight")
    c = EconomicMPC(sc, Ts=TS, horizon=3.0, led=LED)
    assert type(c) is LightMPC and c.prices == Prices() and c.led is LED
    assert type(EconomicMPC(sc, Ts=TS, horizon=3.0)) is EconomicMPC
    with pytest.raises(ValueError, match="led"):
        EconomicMPC(sc, Ts=TS, horizon=3.0, prices=Prices())
    with pytest.raises(TypeError, match="led"):
        EconomicMPC(sc, Ts=TS, horizon=3.0, led=(0.0, 1000.0))
    with pytest.raises(TypeError, match="prices"):
        EconomicMPC(sc, Ts=TS, horizon=3.0, led=LED, prices=0.15)
    with pytest.raises(ValueError, match="biomass"):
        EconomicMPC(sc, Ts=TS, horizon=3.0, led=LED, prices=Prices(biomass=0.0))


@pytest.mark.slow
def test_the_mpc_with_a_known_end_replays_the_open_loop_optimum(half_day):
    """Model = plant, no noise, horizon shrinking to the known end: by the principle of optimality the closed
    loop is the open-loop optimum over (D, q_led), up to IPOPT's tolerance; the LED keeps its range and rate."""
    sc, pr, p, opt = half_day
    c = EconomicMPC(sc, Ts=TS, horizon=12.0, end=12.0, led=LED, prices=p)
    tr = simulate(sc, c, led=LED, noise=0.0, Ts=TS)
    q = tr.q_led[: pr.n]
    assert c.failures == 0
    assert np.all((q >= 0.0) & (q <= 1000.0))
    assert np.all(np.abs(np.diff(np.concatenate([[LED.q_init], q]))) <= LED.rate * TS * (1 + 1e-9))
    got = value_of(pr, tr.D[: pr.n], q, p)
    assert got.value == pytest.approx(opt.value, rel=1e-5)
    assert got.value <= opt.value * (1 + 1e-9)  # nothing beats the optimum
    assert np.allclose(tr.extras["X_est"], tr.X, rtol=1e-10)  # the estimator sees the LED's light


def _sample(t, y, D, q):
    return types.SimpleNamespace(t=t, y=y, u_prev=D, q_led=q)


def test_its_steps_are_moves_within_the_leds_limits_and_a_bad_reading_holds():
    sc = get_scenario("daylight")
    c = EconomicMPC(sc, Ts=TS, horizon=3.0, led=LightBounds(q_min=0.0, q_max=1000.0, rate=40.0, q_init=500.0))
    m = c.step(_sample(0.0, 0.175, 0.0, 500.0))
    assert isinstance(m, Move) and 0.0 <= m.D <= 0.5 and abs(m.q_led - 500.0) <= 40.0 * TS + 1e-12
    for k, q in enumerate((math.nan, None, "x"), start=1):
        held = c.step(_sample(k * TS, 0.175, m.D, q))  # the LED's last move is taken as applied
        assert abs(held.q_led - m.q_led) <= 40.0 * TS + 1e-12
        m = held


def test_a_pickled_two_input_mpc_restores_the_same_moves(half_day):
    sc, pr, p, _ = half_day
    c = EconomicMPC(sc, Ts=TS, horizon=6.0, led=LED, prices=p)
    moves, x, D, q = [], 0.175, 0.0, 0.0
    for k in range(3):
        moves.append(c.step(_sample(k * TS, x, D, q)))
        D, q = moves[-1]
    d = pickle.loads(pickle.dumps(c))
    assert d.step(_sample(3 * TS, x, D, q)) == c.step(_sample(3 * TS, x, D, q))


def test_the_two_input_mpc_refuses_a_run_with_another_led():
    """One source of the LED's bounds (review finding 1): the MPC's own led must be the run's."""
    sc = get_scenario("daylight")
    c = EconomicMPC(sc, Ts=TS, horizon=3.0, led=LED)
    with pytest.raises(ValueError, match=r"LightMPC was built with led=LightBounds\(.*the run's LED is"):
        simulate(sc, c, led=dataclasses.replace(LED, q_max=500.0), Ts=TS)
    c.bind_led(LED)  # the same LED (or none given): fine
    c.bind_led(None)
