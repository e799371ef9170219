"""The optimum of net value over (D, q_led): its steady-state limit, the plant's step, the constraints, the holds."""

import dataclasses

import numpy as np
import pytest

pytest.importorskip("casadi")

from pbrlab import get_scenario, simulate  # noqa: E402
from pbrlab.control import LightBounds, Move  # noqa: E402
from pbrlab.light_value import Prices, optimal_light  # noqa: E402
from pbrlab.models import Q0_MAX, TakacheModel  # noqa: E402
from pbrlab.models.flow import flow  # noqa: E402
from pbrlab.optimal import make_problem, solve  # noqa: E402
from pbrlab.optimal.light import BEST, lit, replay, solve_light, value_of  # noqa: E402

TS = 0.25
L = TakacheModel().params.L


def _dark(hours):
    """The LED alone: the `led` scenario (ambient 0) over ``hours``."""
    return dataclasses.replace(get_scenario("led"), duration=hours)


def _value(p, H, X, q, Ts):
    """Net value [cu m^-2] written from the formula: p_X L (H + X(T) - X(0)) - p_E q / (1000 eta) Ts summed."""
    return p.biomass * L * (H + X[-1] - X[0]) - np.sum(p.electricity * q / p.efficiency / 1000.0) * Ts


@pytest.mark.parametrize("electricity", [0.05, 0.15, 0.30])
def test_the_periodic_optimum_in_the_dark_is_the_steady_state_optimum_of_light_value(electricity):
    """Constant ambient light (0): the periodic regime over (D, q_led) is the steady state of optimal_light.

    The reference, light_value.optimal_light, is the setpoint map X*(q0) and a bounded Brent search over q0,
    code that shares nothing with the NLP but the plant. The optimum is flat in q0, so q_led agrees to the
    square root of the value's tolerance.
    """
    p = Prices(electricity=electricity)
    ss = optimal_light(p)
    pr = make_problem(_dark(12.0), "periodic", Ts=TS, period=12.0)
    for hold in (None, BEST):
        o = solve_light(pr, LightBounds(), p, hold=hold)
        assert o.per_hour == pytest.approx(ss.value, rel=1e-8)
        assert np.allclose(o.q_led, ss.q0, atol=0.5)
        assert np.allclose(o.X, ss.X, rtol=1e-3)


def test_the_net_optimum_started_on_the_steady_state_optimum_stays_there():
    """From X*(q0*) with the LED at q0* (light_value.optimal_light), the optimum of net value over 12 h in the
    dark is that steady state held: value per hour, D and q_led all the steady state's (a turnpike without ends,
    since X(T) is valued like the harvest)."""
    p = Prices()
    ss = optimal_light(p)
    sc = dataclasses.replace(_dark(12.0), X0=ss.X)
    o = solve_light(make_problem(sc, "net", Ts=TS), LightBounds(q_init=ss.q0), p)
    assert o.per_hour == pytest.approx(ss.value, rel=1e-9)
    assert np.allclose(o.q_led, ss.q0, atol=0.5) and np.allclose(o.D, ss.D, rtol=1e-3)


@pytest.fixture(scope="module")
def morning():
    """daylight's first 12 h (night, then the morning) with an LED supplement from 0, cheap electricity."""
    sc = dataclasses.replace(get_scenario("daylight"), duration=12.0)
    pr = make_problem(sc, "net", Ts=TS)
    led = LightBounds(q_min=0.0, q_max=1000.0, q_init=0.0)
    p = Prices(electricity=0.05)
    return sc, pr, led, p, solve_light(pr, led, p)


def test_the_optimum_moves_the_plant_by_its_own_step_on_the_summed_light(morning):
    """The NLP's states are the compiled flow's under q_amb + q_led at every RK4 stage (written here again)."""
    _, pr, _, _, o = morning
    X = [o.X[0]]
    for k in range(pr.n):
        X.append(flow(X[-1], float(o.D[k]), pr.q_stage[k] + o.q_led[k], pr.h, pr.P))
    assert np.allclose(X, o.X, rtol=1e-9, atol=0.0)
    assert np.array_equal(replay(pr, o.D, o.q_led, o.X[0]), np.array(X))
    assert np.array_equal(lit(pr, o.q_led).q_stage, pr.q_stage + o.q_led[:, None])


def test_the_optimum_keeps_the_leds_range_and_rate_and_is_worth_its_formula(morning):
    _, pr, led, p, o = morning
    step = led.rate * pr.Ts
    assert np.all((o.q_led >= led.q_min) & (o.q_led <= led.q_max))
    assert np.all(np.abs(np.diff(np.concatenate([[led.q_init], o.q_led]))) <= step * (1 + 1e-9))
    assert o.q_led.max() > 100.0  # cheap light is used (the rate limit binds while it ramps up)
    assert o.value == pytest.approx(_value(p, o.harvested, o.X, o.q_led, pr.Ts), rel=1e-12)
    assert o.energy == pytest.approx(np.sum(o.q_led / p.efficiency) * pr.Ts / 1000.0, rel=1e-12)
    again = value_of(pr, o.D, o.q_led, p)
    assert again.value == pytest.approx(o.value, rel=1e-9)


def test_light_control_beats_the_best_constant_and_no_led(morning):
    _, pr, led, p, o = morning
    best = solve_light(pr, dataclasses.replace(led, q_init=1000.0), p, hold=BEST)
    free = solve_light(pr, dataclasses.replace(led, q_init=float(best.q_led[0])), p)  # may hold best's light
    none = solve_light(pr, led, p, hold=0.0)
    assert free.value >= best.value * (1 - 1e-9) and best.value > none.value
    assert np.all(best.q_led == best.q_led[0]) and none.light_cost == 0.0


def test_the_led_held_is_the_pump_only_optimum_under_the_summed_light(morning):
    """hold = c: pbrlab.optimal.solve on the light q_amb + c, less the light's cost c over the horizon."""
    _, pr, led, p, _ = morning
    for c in (0.0, 250.0):
        o = solve_light(pr, led, p, hold=c)
        ref = solve(dataclasses.replace(pr, q_stage=pr.q_stage + c))
        assert o.value == pytest.approx(p.biomass * L * ref.value - float(p.light_cost(c)) * pr.horizon, rel=1e-9)
        assert np.allclose(o.D, ref.D, atol=1e-9)


class Plays:
    """Plays back (D_k, q_led,k) as Moves."""

    def __init__(self, D, q):
        self.D, self.q, self.k = D, q, 0

    def reset(self):
        self.k = 0

    def step(self, sample):
        k = min(self.k, self.D.size - 1)
        self.k += 1
        return Move(float(self.D[k]), float(self.q[k]))


def test_the_optimum_replayed_through_simulate_with_an_led_gives_its_states(morning):
    sc, pr, led, _, o = morning
    tr = simulate(sc, Plays(o.D, o.q_led), led=led, noise=0.0, Ts=TS)
    assert np.allclose(tr.X, o.X, rtol=1e-9, atol=0.0)
    assert np.allclose(tr.q_led[: pr.n], o.q_led, rtol=0.0, atol=1e-9)


@pytest.mark.parametrize("kw, exc, match", [
    ({"hold": "worst"}, ValueError, "hold"),
    ({"hold": True}, TypeError, "hold"),
    ({"hold": -1.0}, ValueError, "hold"),
    ({"led": (0.0, 1000.0)}, TypeError, "led"),
    ({"prices": 0.15}, TypeError, "prices"),
    ({"q_led0": [1.0, 2.0]}, ValueError, "q_led0"),
    ({"tol": 0.0}, ValueError, "tol"),
    # review finding 8: up front, not inside IPOPT (ambient + LED within the model's range, models.Q0_MAX)
    ({"hold": 1e300}, ValueError, "hold = 1e.300.*Q0_MAX"),
    ({"hold": Q0_MAX}, ValueError, "hold .*Q0_MAX"),  # daylight's morning has ambient light above 0
    ({"led": LightBounds(q_min=0.0, q_max=Q0_MAX - 1.0, q_init=0.0)}, ValueError, "led.q_max .*Q0_MAX"),
])
def test_bad_arguments_are_one_clear_line(morning, kw, exc, match):
    _, pr, _, _, _ = morning
    with pytest.raises(exc, match=match):
        solve_light(pr, **kw)


def test_bad_policies_are_one_clear_line(morning):
    _, pr, _, _, o = morning
    with pytest.raises(ValueError, match="q_led"):
        lit(pr, [1.0, 2.0])
    with pytest.raises(ValueError, match="q_led"):
        value_of(pr, o.D, -o.q_led - 1.0)
    with pytest.raises(TypeError, match="problem"):
        solve_light("daylight")
    with pytest.raises(TypeError, match="D"):  # review finding 7: strings were converted before any check
        value_of(pr, [str(d) for d in o.D], o.q_led)
    with pytest.raises(ValueError, match="D"):
        value_of(pr, o.D[:-1], o.q_led)
    with pytest.raises(ValueError, match="q_led .*Q0_MAX"):
        value_of(pr, o.D, np.full(pr.n, Q0_MAX))
