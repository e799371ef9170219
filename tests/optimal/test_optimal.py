"""The dynamic optimum (pbrlab.optimal) held to answers known without it, to the simulator, and to itself."""

import dataclasses
import itertools

import numpy as np
import pytest

from pbrlab import TakacheModel, get_scenario, optimal_setpoint, simulate
from pbrlab.control import Bounds
from pbrlab.optimal import Playback, evaluate, make_problem, solve, solve_adjoint
from pbrlab.scenarios import Scenario, StepProfile


def _case(light, X0=0.3, duration=4.0):
    return Scenario("test", 1, light, StepProfile((0.3,)), X0=X0, duration=duration)


@pytest.fixture(scope="module")
def short_day():
    """The daylight light over its first 20 h (night, morning, afternoon): 200 intervals."""
    return dataclasses.replace(get_scenario("daylight"), duration=20.0)


def test_constant_light_periodic_optimum_is_the_steady_state_of_fig1():
    """At constant q0 the periodic optimum holds X*(q0) and harvests P*(q0) per hour (pbrlab.setpoint)."""
    q0 = 600.0
    pr = make_problem(_case(StepProfile((q0,))), "periodic", Ts=0.5, period=4.0)
    opt = solve(pr)
    sp = optimal_setpoint(TakacheModel(), q0)
    # the harvest is P* T up to the RK4 error; X sits where r_X peaks, so the value is flat in X
    assert opt.value / pr.horizon == pytest.approx(float(sp.P), rel=1e-9)
    assert np.allclose(opt.X, float(sp.X), rtol=1e-4)
    assert np.allclose(opt.D, float(sp.D), rtol=1e-3)


def test_brute_force_over_three_intervals():
    """3 intervals of 1 h, D on a grid of step 0.025: the optimizer is at least the best grid point, and close.

    From X0 = 0.6 kg m^-3 (above X*) the optimum has all three kinds of interval: D_max, inside, D_min.
    An interior-point method ends ~1e-9 h^-1 inside its bounds, hence the 1e-9 relative slack.
    """
    pr = make_problem(_case(StepProfile((1000.0, 300.0, 800.0), (1.0, 2.0)), X0=0.6, duration=3.0), "net", Ts=1.0)
    grid = np.linspace(0.0, 0.5, 21)

    def net(D):
        X, H = evaluate(pr, np.asarray(D))
        return H + X[-1] - X[0]

    brute = max(net(D) for D in itertools.product(grid, repeat=3))
    opt = solve(pr)
    assert opt.value >= brute * (1 - 1e-9)
    assert opt.value - brute <= 1e-3 * brute  # a grid step of 0.025 h^-1 loses at most this (quadratic)
    assert net(opt.D) == pytest.approx(opt.value, rel=1e-12)  # the optimizer's value is the policy's
    refined = max(net(opt.D + d) for d in itertools.product((-1e-3, 0.0, 1e-3), repeat=3)
                  if np.all(opt.D + d >= 0.0) and np.all(opt.D + d <= 0.5))
    assert refined <= opt.value * (1 + 1e-9)  # no neighbour of the optimum is better
    assert opt.D[0] == pytest.approx(0.5, abs=1e-7) and 1e-3 < opt.D[1] < 0.49 and opt.D[2] < 1e-7


@pytest.mark.parametrize("objective", ["net", "harvest", "periodic"])
def test_replay_through_simulate(short_day, objective):
    """The optimal D played back through pbrlab.simulate (noise 0) gives the optimizer's X to 1e-9."""
    pr = make_problem(short_day, objective, period=12.0)
    opt = solve(pr)
    case = dataclasses.replace(short_day, duration=pr.horizon, X0=float(opt.X[0]))
    tr = simulate(case, Playback(opt.D), noise=0.0)
    assert np.max(np.abs(tr.X - opt.X) / opt.X) <= 1e-9
    assert np.all((opt.D >= pr.D_min) & (opt.D <= pr.D_max))
    if objective == "harvest":
        assert opt.X[-1] >= pr.X0 * (1 - 1e-12)
    if objective == "periodic":
        assert opt.X[-1] == pytest.approx(opt.X[0], rel=1e-12)


def test_both_methods_agree(short_day):
    """IPOPT (multiple shooting) and the adjoint with L-BFGS-B (single shooting), two first guesses."""
    pr = make_problem(short_day, "net")
    opt = solve(pr)
    for g in (0.0, 0.25):
        chk = solve_adjoint(pr, np.full(pr.n, g))
        assert chk.value == pytest.approx(opt.value, rel=1e-6)


def test_infeasible_harvest_and_solver_failure_are_one_line(capfd):
    dark = make_problem(_case(StepProfile((0.0,)), duration=2.0), "harvest", Ts=0.5)
    with pytest.raises(ValueError, match="infeasible"):
        solve(dark)
    pr = make_problem(_case(StepProfile((600.0,)), duration=2.0), "net", Ts=0.5)
    with pytest.raises(RuntimeError, match="IPOPT did not solve.*Maximum_Iterations_Exceeded"):
        solve(pr, max_iter=1)
    out, _ = capfd.readouterr()
    assert out == ""  # no IPOPT banner or log on stdout


def test_bad_settings():
    sc = get_scenario("daylight")
    with pytest.raises(ValueError, match="objective must be one of"):
        make_problem(sc, "profit")
    with pytest.raises(ValueError, match="period must be"):
        make_problem(sc, "periodic", period=-1.0)
    with pytest.raises(ValueError, match="D0 must hold"):
        solve(make_problem(sc, "net"), np.zeros(3))


@pytest.mark.parametrize("solver", [solve, solve_adjoint], ids=["ipopt", "adjoint"])
def test_no_periodic_orbit_and_infeasible_harvest_are_the_same_error_for_both_solvers(solver):
    # in the dark mu < 0 at every X (respiration): X(T) < X(0) for every X(0) even at D = D_min = 0
    dark = _case(StepProfile((0.0,)), duration=2.0)
    with pytest.raises(ValueError, match=r"no periodic orbit X\(T\) = X\(0\) > 0 on test/v1: even D = D_min = 0 "):
        solver(make_problem(dark, "periodic", Ts=0.5, period=2.0))
    night = dataclasses.replace(get_scenario("light-step"), light=StepProfile((0.0,)), duration=5.0)
    with pytest.raises(ValueError, match="no periodic orbit"):  # the adjoint divided by 1 - dxi_N/dxi_0 = 0 here
        solver(make_problem(night, "periodic", Ts=0.1, period=5.0))
    with pytest.raises(ValueError, match=r"infeasible: X\(T\) >= X\(0\) = 0.3 kg m\^-3 cannot hold, even D = D_min "
                                         r"ends at X\(T\) = 0.2863"):  # 0.3 exp(-2 h x 0.0233 h^-1)
        solver(make_problem(dark, "harvest", Ts=0.5))
    # the bounds alone may make them so: a pump that never stops (D_min = 0.3 h^-1 above any growth rate)
    lit = _case(StepProfile((600.0,)), duration=2.0)
    with pytest.raises(ValueError, match="no periodic orbit"):
        solver(make_problem(lit, "periodic", Ts=0.5, period=2.0, bounds=Bounds(0.3, 0.5)))
    assert solver(make_problem(lit, "periodic", Ts=0.5, period=2.0, bounds=Bounds(0.1, 0.5))).X[0] > 0.0


def test_make_problem_checks_X0_bounds_and_scenario_up_front():
    sc = get_scenario("daylight")
    for X0 in (0.0, 1e-9, 2e4, float("nan")):
        with pytest.raises(ValueError, match=r"X0 = .* of scenario daylight/v1 is not allowed; allowed: 1e-08 to 1"):
            make_problem(dataclasses.replace(sc, X0=X0))
    assert make_problem(dataclasses.replace(sc, X0=1e-8, duration=1.0)).X0 == 1e-8
    with pytest.raises(TypeError, match=r"bounds must be a pbrlab.control.Bounds, .*got \(0, 0.5\)"):
        make_problem(sc, bounds=(0, 0.5))
    with pytest.raises(TypeError, match="scenario must be a pbrlab Scenario"):
        make_problem("daylight")
