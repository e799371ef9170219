"""The sampled-data simulator: accuracy against solve_ivp, determinism, noise streams, checks."""

import numpy as np
import pytest

from pbrlab.control import Bounds, LinearizingController, ModelFreeController, PIController
from pbrlab.metrics import run_metrics
from pbrlab.scenarios import Scenario, StepProfile, get_scenario
from pbrlab.simulate import simulate, simulate_many
from tests.replay import replay_solve_ivp


@pytest.mark.parametrize("name,ctrl,Ts", [("light-step", ModelFreeController, 0.1),
                                          ("daylight", ModelFreeController, 0.1),
                                          ("daylight", LinearizingController, 0.5)])
def test_plant_integration_matches_solve_ivp(name, ctrl, Ts):
    # Replay the recorded ZOH input with solve_ivp (DOP853, rtol 1e-11) interval by interval.
    sc = get_scenario(name)
    kw = {"Ts": Ts} if ctrl is ModelFreeController else {}
    tr = simulate(sc, ctrl(**kw), noise=0.01, Ts=Ts)
    X = replay_solve_ivp(sc, tr.t, tr.D)
    np.testing.assert_allclose(tr.X, X, rtol=1e-8, atol=0)


def test_steps_off_the_sampling_grid_are_refused():
    sc = Scenario("x", 1, StepProfile((600.0, 100.0), (30.05,)), StepProfile((0.3,)), duration=50.0)
    with pytest.raises(ValueError, match="30.05"):
        simulate(sc, PIController())


def test_same_seed_identical_arrays():
    sc = get_scenario("light-step")
    a = simulate(sc, ModelFreeController(), seed=7)
    b = simulate(sc, ModelFreeController(), seed=7)
    for k in ("X", "y", "D", "q0", "y_ref"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    np.testing.assert_array_equal(a.F_est, b.F_est)
    c = simulate(sc, ModelFreeController(), seed=8)
    assert not np.array_equal(a.y, c.y)


def test_noise_stream_is_the_seeded_generator():
    sc = get_scenario("daylight")
    tr = simulate(sc, PIController(), noise=0.03, seed=11)
    eps = np.random.default_rng(11).standard_normal(tr.t.size)
    np.testing.assert_allclose(tr.y / tr.X - 1.0, 0.03 * eps, rtol=1e-9, atol=1e-15)


def test_side_by_side_runs_equal_single_runs():
    sc = get_scenario("light-step")
    ctrls = [ModelFreeController(), LinearizingController(), PIController()]
    many = simulate_many(sc, ctrls, noise=[0.01, 0.0, 0.02], seed=[1, 2, 3])
    for c, n, s, tr in zip([ModelFreeController(), LinearizingController(), PIController()],
                           [0.01, 0.0, 0.02], [1, 2, 3], many):
        one = simulate(sc, c, noise=n, seed=s)
        np.testing.assert_array_equal(one.X, tr.X)
        np.testing.assert_array_equal(one.D, tr.D)


def test_zero_noise_measures_the_state():
    tr = simulate(get_scenario("light-step"), PIController(), noise=0.0)
    np.testing.assert_array_equal(tr.y, tr.X)


def test_model_free_offset_free_on_light_step_without_noise():
    sc = get_scenario("light-step")
    m = run_metrics(simulate(sc, ModelFreeController(), noise=0.0), sc.phases())
    assert all(abs(p.offset_pct) < 0.5 for p in m.phases)


def test_dilution_within_simulator_bounds_and_zoh():
    b = Bounds(0.0, 0.3)
    tr = simulate(get_scenario("light-step"), ModelFreeController(bounds=Bounds(0.0, 0.5)), bounds=b)
    assert tr.D.min() >= 0.0 and tr.D.max() <= 0.3  # the actuator clips a controller's wider bounds
    assert tr.D.max() == 0.3


def test_light_step_acts_from_the_sampling_instant():
    tr = simulate(get_scenario("light-step"), PIController(), noise=0.0)
    k = int(round(30.0 / tr.Ts))
    assert tr.q0[k - 1] == 600.0 and tr.q0[k] == 100.0
    assert tr.y_ref[k - 1] == 0.38 and tr.y_ref[k] == 0.17


@pytest.mark.parametrize("kw,match", [({"Ts": 0.0}, "Ts"), ({"Ts": -0.1}, "Ts"), ({"Ts": 0.07}, "whole"),
                                      ({"noise": -0.01}, "noise"), ({"noise": float("nan")}, "noise"),
                                      ({"n_sub": 0}, "n_sub")])
def test_bad_settings(kw, match):
    with pytest.raises(ValueError, match=match):
        simulate(get_scenario("light-step"), PIController(Ts=kw.get("Ts", 0.1) if kw.get("Ts", 0.1) > 0
                                                          else 0.1), **kw)


def test_controller_built_for_another_period():
    with pytest.raises(ValueError, match="Ts"):
        simulate(get_scenario("light-step"), ModelFreeController(Ts=0.05), Ts=0.1)


def test_bad_initial_state():
    sc = Scenario("x", 1, StepProfile((600.0,)), StepProfile((0.3,)), X0=-1.0, duration=1.0)
    with pytest.raises(ValueError, match="X0"):
        simulate(sc, PIController())


@pytest.mark.parametrize("n_sub,error", [(10**9, ValueError), (0, ValueError), (True, TypeError), (2.0, TypeError)])
def test_substeps_are_a_bounded_count(n_sub, error):
    # issue 16, item 16: n_sub was unbounded (10**9 substeps a sample: a hang)
    from pbrlab import PIController, get_scenario, simulate
    from pbrlab.batch import simulate_batch

    with pytest.raises(error, match="n_sub"):
        simulate(get_scenario("light-step"), PIController(), n_sub=n_sub)
    with pytest.raises(error, match="n_sub"):
        simulate_batch({"controller": ["pi"]}, n_sub=n_sub)


@pytest.mark.parametrize("scenario", ["light-step", "daylight"])
def test_the_compiled_loop_gives_the_bits_of_the_controllers_own_step(scenario):
    # a subclass is not packed, so it runs in the Python loop on the controller's step(); the compiled loop must
    # give the same bits (an inlined copy of the iP's step once differed by 1e-15 in D: the gym env and the
    # docs' tutorial, which step the controller, then left simulate by an ulp)
    from pbrlab import LinearizingController, ModelFreeController, PIController

    sc = get_scenario(scenario)
    for cls in (ModelFreeController, LinearizingController, PIController):
        slow = type(f"Slow{cls.__name__}", (cls,), {})
        a = simulate(sc, cls(), noise=0.01, seed=3)
        b = simulate(sc, slow(), noise=0.01, seed=3)
        np.testing.assert_array_equal(a.X, b.X, err_msg=cls.__name__)
        np.testing.assert_array_equal(a.D, b.D, err_msg=cls.__name__)


def test_one_core_stepped_from_python_gives_the_compiled_loops_bits():
    # issue 15, item 2: one core advances N reactors one interval; stepped from Python (Core, the plant of a user's
    # controller) under the D the compiled loop applied, it gives that loop's X and y bit for bit, for every run
    from pbrlab.batch import simulate_batch
    from pbrlab.core import Core
    from pbrlab.models import TakacheModel
    from pbrlab.sampling import sampling_grid
    from pbrlab.simulate import case_of

    sc = get_scenario("daylight")
    noise, seed = np.array([0.01, 0.02, 0.0]), np.array([1, 2, 3])
    res = simulate_batch({"controller": ["model-free", "model-based", "pi"], "seed": seed, "noise": noise}, sc,
                         record=True)
    case = case_of(sc, sampling_grid(sc, res.Ts), Bounds())
    n = case.t.size - 1
    eps = np.array([np.random.default_rng(s).standard_normal(n + 1) for s in seed])  # the documented stream
    core = Core(np.full(3, sc.X0), noise, eps, np.tile(TakacheModel().packed, (3, 1)), case.t, case.q_stage,
                case.h, case.D_min, case.D_max)
    X, y = [core.x.copy()], [core.y.copy()]
    for k in range(n):
        np.testing.assert_array_equal(core.step(res.D[:, k]), res.D[:, k])
        X.append(core.x.copy()), y.append(core.y.copy())
    assert core.done
    np.testing.assert_array_equal(np.array(X).T, res.X)
    np.testing.assert_array_equal(np.array(y).T, res.y)
    # the pump: out of bounds is the bound, a non-finite D is D_min (pbrlab.control.base.clip)
    np.testing.assert_array_equal(core.clip(np.array([0.7, -0.1, np.nan])), [case.D_max, case.D_min, case.D_min])
    with pytest.raises(RuntimeError, match="horizon"):
        core.step(0.1)
