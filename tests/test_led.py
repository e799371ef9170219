"""Light as a second actuator (issue 19 item 3): the LED of the core and of simulate's Python path."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pbrlab import ModelFreeController, get_scenario, simulate
from pbrlab.control import LightBounds, Move, Sample
from pbrlab.control.base import clip_light
from pbrlab.scenarios import Scenario, StepProfile
from pbrlab.simulate import PlantStepper, simulate_many
from tests.replay import QuadratureRate


class Asks:
    """D and an LED request per sample from fixed lists (a Move each; the last entries repeat); records samples."""

    def __init__(self, D, q):
        self.D, self.q, self.seen = list(D), list(q), []

    def reset(self):
        self.seen = []

    def step(self, s: Sample):
        k = len(self.seen)
        self.seen.append(s)
        return Move(self.D[min(k, len(self.D) - 1)], self.q[min(k, len(self.q) - 1)])


class HoldD:
    """A plain D, always the same (the LED then holds its light)."""

    def __init__(self, D):
        self.D = D

    def reset(self):
        pass

    def step(self, s):
        return self.D


def _short(light=(600.0, 100.0)):
    return Scenario("short", 1, StepProfile(light, (5.0,)), StepProfile((0.3,)), X0=0.2, duration=10.0)


def test_light_bounds_defaults_and_checks():
    lb = LightBounds()
    assert (lb.q_min, lb.q_max, lb.rate, lb.q_init) == (100.0, 1000.0, 500.0, 100.0)  # config light.q0_*
    assert LightBounds(q_min=0.0, q_max=50.0, q_init=20.0).q_init == 20.0
    with pytest.raises(ValueError, match="q_max"):
        LightBounds(q_min=500.0, q_max=400.0)
    with pytest.raises(ValueError, match="q_min"):
        LightBounds(q_min=-1.0)
    with pytest.raises(ValueError, match="rate"):
        LightBounds(rate=0.0)
    with pytest.raises(ValueError, match="q_init"):
        LightBounds(q_init=1200.0)
    with pytest.raises(TypeError, match="q_max"):
        LightBounds(q_max=True)
    with pytest.raises(TypeError, match="led"):
        simulate(_short(), HoldD(0.1), led=(100.0, 1000.0))


def test_clip_light_rule():
    # a non-finite request holds prev, then prev -/+ step, then the range
    assert clip_light(math.nan, 300.0, 100.0, 1000.0, 50.0) == 300.0
    assert clip_light(math.inf, 300.0, 100.0, 1000.0, 50.0) == 300.0
    assert clip_light(900.0, 300.0, 100.0, 1000.0, 50.0) == 350.0
    assert clip_light(0.0, 120.0, 100.0, 1000.0, 50.0) == 100.0
    assert LightBounds().clip(2000.0, 990.0, 0.1) == 1000.0
    with pytest.raises(TypeError, match="q"):
        LightBounds().clip("600", 300.0, 0.1)


def test_constant_led_is_the_summed_light_bit_for_bit():
    # ambient 600 -> 100 plus an LED held at 300 from the start is the plant under 900 -> 400 without an LED
    led = LightBounds(q_init=300.0)
    a = simulate(_short(), Asks([0.08], [300.0]), led=led, noise=0.01, seed=3)
    b = simulate(_short((900.0, 400.0)), HoldD(0.08), noise=0.01, seed=3)
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.y, b.y)
    np.testing.assert_array_equal(a.q0, b.q0)
    assert np.all(a.q_led == 300.0) and b.q_led is None


@pytest.mark.slow  # 6 s
def test_led_run_matches_solve_ivp_of_the_balance_under_the_summed_light():
    # the LED ramps at its rate limit then holds; an independent integration (DOP853, rtol 1e-11, the rate by
    # quadrature over depth) of dX/dt = (mu(X, q_amb + q_led[k]) - D[k]) X interval by interval
    sc, led = _short(), LightBounds(q_init=100.0, rate=500.0)
    tr = simulate(sc, Asks([0.05, 0.1, 0.15], [800.0]), led=led, noise=0.0)
    mu = QuadratureRate().specific_growth_rate
    x, X = sc.X0, [sc.X0]
    for k in range(tr.t.size - 1):
        q = float(sc.light(0.5 * (tr.t[k] + tr.t[k + 1]))) + tr.q_led[k]
        f = (lambda s, z, q=q, d=tr.D[k]: (mu(z, q) - d) * z)
        x = float(solve_ivp(f, (tr.t[k], tr.t[k + 1]), [x], method="DOP853", rtol=1e-11, atol=1e-14).y[0, -1])
        X.append(x)
    np.testing.assert_allclose(tr.X, X, rtol=1e-8, atol=0)
    assert tr.q_led[0] == 150.0 and tr.q_led[13] == 800.0  # 100 + 50 per sample, then the request


def test_rate_limit_range_and_bad_requests_hold():
    rng = np.random.default_rng(0)
    q = list(rng.uniform(-500.0, 2000.0, 101))
    for k in (3, 10, 11, 40):
        q[k] = [math.nan, math.inf, -math.inf, math.nan][(k // 3) % 4]
    led = LightBounds(q_min=150.0, q_max=900.0, rate=300.0, q_init=400.0)
    c = Asks([0.1], q)
    tr = simulate(_short(), c, led=led, noise=0.01, Ts=0.1)
    prev = np.concatenate([[400.0], tr.q_led[:-1]])
    assert np.all(np.abs(tr.q_led - prev) <= 300.0 * 0.1 + 1e-9)
    assert np.all((tr.q_led >= 150.0) & (tr.q_led <= 900.0))
    for k in (3, 10, 11, 40):
        assert tr.q_led[k] == prev[k]  # nan, inf: the LED holds
    # the samples: q_led applied over the last interval, q0 incident = ambient + LED
    seen = np.array([s.q_led for s in c.seen])
    np.testing.assert_array_equal(seen, prev)
    np.testing.assert_array_equal([s.q0 for s in c.seen], _short().light(tr.t) + prev)
    np.testing.assert_array_equal(tr.q0, _short().light(tr.t) + tr.q_led)


def test_a_plain_d_holds_the_led_and_a_move_needs_one():
    tr = simulate(_short(), HoldD(0.1), led=LightBounds(q_init=250.0), noise=0.0)
    assert np.all(tr.q_led == 250.0)
    with pytest.raises(ValueError, match="Asks.*led=LightBounds"):
        simulate(_short(), Asks([0.1], [300.0]))
    no = simulate(_short(), HoldD(0.1), noise=0.0)
    assert no.q_led is None and "led" not in no.settings and "q_led" not in no.columns()
    assert tr.settings["led"] == {"q_min": 100.0, "q_max": 1000.0, "rate": 500.0, "q_init": 250.0}


def test_a_compiled_law_in_a_led_run_holds_the_led():
    sc = get_scenario("led")
    assert float(sc.light(12.0)) == 0.0 and sc.name == "led"
    tr = simulate(sc, ModelFreeController(), led=LightBounds(q_init=600.0), seed=0)
    assert np.all(tr.q_led == 600.0) and np.all(np.isfinite(tr.X)) and tr.X[-1] > 0.1
    ref = simulate(Scenario("c", 1, StepProfile((600.0,)), sc.reference, sc.X0, sc.duration), ModelFreeController(),
                   seed=0)
    np.testing.assert_array_equal(tr.X, ref.X)
    np.testing.assert_array_equal(tr.D, ref.D)


def test_plant_stepper_and_many_runs():
    sc = _short()
    p = PlantStepper(sc, seed=0, led=LightBounds(q_init=200.0, rate=100.0))
    assert p.measurement()[1] == 800.0  # incident: 600 ambient + 200
    p.advance(0.1, 900.0)
    assert p.q_led[0] == 210.0 and p.measurement()[1] == 810.0
    p.advance(0.1)  # hold
    assert p.q_led[0] == 210.0
    with pytest.raises(ValueError, match="q_led"):
        PlantStepper(sc, seed=0).advance(0.1, 300.0)
    with pytest.raises(ValueError, match="q_led"):
        p.advance(0.1, [300.0, 400.0])
    trs = simulate_many(sc, [Asks([0.1], [300.0]), HoldD(0.2)], led=LightBounds(), seed=[1, 2])
    assert trs[0].q_led[-1] == 300.0 and np.all(trs[1].q_led == 100.0)


def test_led_figures_of_a_run():
    from pbrlab import config, run_metrics

    sc = _short()
    tr = simulate(sc, Asks([0.1], [900.0, 300.0, 700.0]), led=LightBounds(rate=1000.0), noise=0.0)
    m = run_metrics(tr, sc.phases())
    # the mean LED light over the intervals, and its electricity: power = q / efficiency [W m^-2] over the hours
    np.testing.assert_allclose(m.q_led_mean, np.mean(tr.q_led[:-1]), rtol=1e-12)
    eff = config.get("light.efficiency")
    np.testing.assert_allclose(m.led_energy, np.sum(tr.q_led[:-1] / eff * tr.Ts) / 1000.0, rtol=1e-12)
    no = run_metrics(simulate(sc, HoldD(0.1), noise=0.0), sc.phases())
    assert math.isnan(no.q_led_mean) and math.isnan(no.led_energy)


def test_batch_led_columns_are_checked_and_filled():
    from pbrlab.batch.led import split_led

    rest, led, cols = split_led({"controller": ["pi", "pi"], "q_led_init": [300.0, np.nan]}, 2)
    assert "q_led_init" not in rest and np.isnan(led[1]).all()
    np.testing.assert_array_equal(led[0], [300.0, 100.0, 1000.0, 500.0])  # LightBounds' defaults (config)
    assert split_led({"controller": ["pi"]}, 1)[1] is None
    with pytest.raises(ValueError, match="q_led_max"):
        split_led({"q_led_min": [500.0], "q_led_max": [400.0]}, 1)
    with pytest.raises(ValueError, match="q_led_init"):
        split_led({"q_led_init": [50.0]}, 1)
    with pytest.raises(ValueError, match="q_led_rate"):
        split_led({"q_led_rate": [0.0]}, 1)
    with pytest.raises(TypeError, match="q_led_init"):
        split_led({"q_led_init": [True]}, 1)
    with pytest.raises(ValueError, match="q_led_min"):
        split_led({"q_led_min": [1.0, 2.0]}, 1)


def test_batch_sensors_read_the_incident_light_of_a_led_run():
    from pbrlab import PIController
    from pbrlab.batch import simulate_batch

    sc, led = _short(), LightBounds(q_init=250.0)
    tr = simulate(sc, PIController(), seed=1, led=led, sensors=("light_back", "oxygen_rate"))
    res = simulate_batch({"controller": ["pi"], "seed": [1], "q_led_init": [250.0]}, sc, record=True,
                         sensors=("light_back", "oxygen_rate"))
    np.testing.assert_array_equal(res.X[0], tr.X)
    for s in ("light_back", "oxygen_rate"):
        np.testing.assert_array_equal(res.sensors[s][0], tr.sensors[s])


def test_the_led_range_stops_at_the_models_largest_light():
    """Review 4 finding 2: an LED above Q0_MAX (the models' domain) gave all-nan X silently; it is refused."""
    from pbrlab.models import Q0_MAX

    assert LightBounds(q_min=0.0, q_max=Q0_MAX, q_init=Q0_MAX).q_max == Q0_MAX
    for q_max in (1e300, math.inf, np.nextafter(Q0_MAX, math.inf)):
        with pytest.raises(ValueError, match="q_max"):
            LightBounds(q_max=q_max)
    # the one check names what the caller names
    with pytest.raises(ValueError, match="the LED's top"):
        LightBounds.check(None, 2e6, None, None, names=("a", "the LED's top", "b", "c"))
    assert LightBounds.check(None, None, None, None) == (100.0, 1000.0, 500.0, 100.0)  # config's defaults


def test_batch_led_columns_refuse_inf_huge_and_2d():
    """Review 4 findings 2, 3, 9: inf turned the run's LED off, 1e300 gave nan X, a 2-D column was flattened."""
    from pbrlab.batch.led import split_led

    for cols in ({"q_led_max": [math.inf, 500.0]}, {"q_led_init": [math.inf, math.nan]},
                 {"q_led_max": [1e300, 1e300], "q_led_init": [1e300, 1e300]}):
        with pytest.raises(ValueError, match="run column 'q_led_"):
            split_led(cols, 2)
    with pytest.raises(ValueError, match="1-D"):
        split_led({"q_led_max": [[500.0, 600.0]]}, 2)
    led = split_led({"q_led_max": [500.0, math.nan]}, 2)[1]  # only nan means "not given"
    np.testing.assert_array_equal(led[0], [100.0, 100.0, 500.0, 500.0])
    assert np.isnan(led[1]).all()


def test_the_three_q0_of_a_led_run_are_the_documented_ones():
    """Review 4 finding 4: BatchResult.q0 is the ambient light; trajectory(i).q0 = simulate's Trajectory.q0 =
    ambient + q_led[k]; Sample.q0 = ambient + the LED's light before (q_led[k-1], q_init at k = 0)."""
    from pbrlab import PIController
    from pbrlab.batch import simulate_batch

    sc, led = _short(), LightBounds(q_init=250.0)
    asks = Asks([0.03], [300.0, 420.0, 150.0, 900.0])
    tr = simulate(sc, asks, led=led, noise=0.0)
    ambient = sc.light(tr.t)
    np.testing.assert_array_equal(tr.q0, ambient + tr.q_led)
    seen = np.array([s.q0 for s in asks.seen])
    np.testing.assert_array_equal(seen, ambient[:len(seen)] + np.concatenate([[250.0], tr.q_led[:len(seen) - 1]]))
    res = simulate_batch({"controller": ["pi"], "seed": [1], "q_led_init": [250.0]}, sc, record=True)
    np.testing.assert_array_equal(res.q0, ambient)
    pi = simulate(sc, PIController(), seed=1, led=led)
    np.testing.assert_array_equal(res.trajectory(0).q0, pi.q0)


def test_an_led_that_would_light_past_the_models_domain_is_refused():
    """The ambient light's peak + q_max > Q0_MAX (pbrlab.models.domain) is one ValueError, in simulate and in a batch
    (the review's finding 2: light-step peaks at 600, so q_max = Q0_MAX - 100 passes LightBounds but not the run)."""
    from pbrlab.batch import simulate_batch
    from pbrlab.models import Q0_MAX
    from pbrlab.registry import get_kind

    led = LightBounds(q_min=0.0, q_max=Q0_MAX - 100.0, q_init=Q0_MAX - 100.0)
    with pytest.raises(ValueError, match="incident light above"):
        simulate(get_scenario("light-step"), get_kind("pi").make(), led=led)
    with pytest.raises(ValueError, match="run column 'q_led_max'.*incident light above"):
        simulate_batch({"controller": np.array(["pi", "pi"]), "q_led_max": np.array([500.0, Q0_MAX - 100.0])},
                       "light-step")
    ok = simulate(get_scenario("led"), get_kind("pi").make(), led=led)  # no ambient light: within the domain
    assert np.all(np.isfinite(ok.X))
