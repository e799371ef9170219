"""The economic MPC and its estimator: the open-loop optimum, the safe hold on a failed solve, the EKF, the protocol."""

import dataclasses
import math

import numpy as np
import pytest

from pbrlab import SimplifiedModel, get_scenario, simulate
from pbrlab.control import Bounds, Sample, check_controller
from pbrlab.models.flow import flow
from pbrlab.optimal import evaluate, make_problem, solve
from pbrlab.optimal.estimator import BiasEKF
from pbrlab.optimal.mpc import EconomicMPC
from pbrlab.sampling import stage_light

TS = 0.25


@pytest.fixture(scope="module")
def half_day():
    """The daylight light over its first 12 h (night until 6 h, then the morning): 48 intervals of 0.25 h."""
    sc = dataclasses.replace(get_scenario("daylight"), duration=12.0)
    return sc, solve(make_problem(sc, "net", Ts=TS))


def _net(sc, D):
    X, H = evaluate(make_problem(sc, "net", Ts=TS), D)
    return H + X[-1] - X[0]


@pytest.mark.parametrize("end, rel", [(None, 1e-2), (12.0, 1e-5)])
def test_mpc_on_the_plant_without_noise_reaches_the_open_loop_optimum(half_day, end, rel):
    """Closed loop (model = plant, noise 0) against IPOPT's open-loop optimum of the same net problem.

    Receding 12 h horizon: within 1 % (it optimises past the run's end). Horizon shrinking to the known
    end: by the principle of optimality it replays the open-loop optimum, up to IPOPT's tolerance (1e-8).
    """
    sc, opt = half_day
    c = EconomicMPC(sc, Ts=TS, horizon=12.0, end=end)
    tr = simulate(sc, c, noise=0.0, Ts=TS)
    assert np.all((tr.D >= 0.0) & (tr.D <= 0.5))
    assert c.failures == 0 and c.solves == tr.t.size
    assert _net(sc, tr.D[:-1]) == pytest.approx(opt.value, rel=rel)
    assert _net(sc, tr.D[:-1]) <= opt.value * (1 + 1e-9)  # nothing beats the optimum
    assert np.nanmax(np.abs(tr.extras["bias_est"])) < 1e-12  # the model is the plant: no bias is seen
    assert np.allclose(tr.extras["X_est"], tr.X, rtol=1e-12)


def test_every_m_samples_plays_the_plan_between_solves(half_day):
    sc, opt = half_day
    c = EconomicMPC(sc, Ts=TS, horizon=12.0, end=12.0, every=4)
    tr = simulate(sc, c, noise=0.0, Ts=TS)
    assert c.solves == math.ceil(tr.t.size / 4)
    assert np.isfinite(tr.extras["solve_time"]).sum() == c.solves
    assert _net(sc, tr.D[:-1]) == pytest.approx(opt.value, rel=1e-5)


def test_a_solver_that_fails_holds_the_safe_D_and_is_counted(half_day):
    sc, _ = half_day
    c = EconomicMPC(sc, Ts=TS, horizon=3.0, max_iter=1, safe_D=0.123)
    tr = simulate(sc, c, noise=0.01, Ts=TS)
    assert np.all(tr.D == 0.123)
    assert c.failures == c.solves == tr.t.size and c.timeouts == 0
    assert c.statuses["Maximum_Iterations_Exceeded"] == c.solves
    assert np.all(tr.extras["solve_failed"] == 1.0)
    t = EconomicMPC(sc, Ts=TS, horizon=3.0, time_limit=1e-9)
    tr = simulate(sc, t, noise=0.01, Ts=TS)
    assert np.all(tr.D == 0.0)  # no plan ever: D_min
    assert t.timeouts == t.failures == t.solves > 0


def test_a_failed_solve_after_a_good_one_plays_the_last_good_plan(half_day):
    sc, _ = half_day
    c = EconomicMPC(sc, Ts=TS, horizon=3.0)
    D0 = c.step(Sample(t=0.0, y=0.17, y_ref=0.175, q0=100.0))
    plan = c._plan[1].copy()
    assert D0 == plan[0] and c.failures == 0

    def broken(**kw):
        raise RuntimeError("solver crashed")

    c._warm = c._cold = broken
    D1 = c.step(Sample(t=TS, y=0.17, y_ref=0.175, q0=100.0))
    D2 = c.step(Sample(t=2 * TS, y=0.17, y_ref=0.175, q0=100.0))
    assert (D1, D2) == (plan[1], plan[2])
    assert c.failures == 2 and c.statuses["exception: RuntimeError"] == 2


def test_the_ekf_tracks_a_known_growth_bias():
    """Truth: the model's rate plus b = +0.02 h^-1 (flow with D - b), 1 % noise; the EKF starts at b = 0."""
    model, light = SimplifiedModel(mu0=0.14), get_scenario("daylight").light
    b_true, Ts, n = 0.02, 0.1, 300
    ekf = BiasEKF(model, light, h_max=0.05, noise=0.01)
    rng = np.random.default_rng(7)
    x, D, est, sd = 0.2, 0.05, [], []
    for k in range(n + 1):
        ekf.update(k * Ts, x * (1 + 0.01 * rng.standard_normal()), D)
        est.append(ekf.bias)
        sd.append(math.sqrt(ekf.cov[1, 1]))
        x = flow(x, D - b_true, stage_light(light, np.array([k * Ts]), Ts, 2)[0], Ts / 2, model.packed)
    late = np.array(est[-50:])  # the last 5 h of 30
    assert abs(np.mean(late) - b_true) < 0.004
    assert np.all(np.abs(late - b_true) < 3 * np.array(sd[-50:]))
    assert abs(est[0]) == 0.0 and sd[-1] < 0.01


def test_the_mpc_keeps_the_controller_protocol():
    c = EconomicMPC(get_scenario("daylight"), SimplifiedModel(mu0=0.14), Ts=0.1, horizon=1.0, every=5,
                    bounds=Bounds(0.0, 0.5))
    check_controller(c, Ts=0.1)


@pytest.mark.parametrize("kw, match", [({"horizon": 0.35}, "horizon must be a whole number"),
                                       ({"every": 0}, "every must be an integer >= 1"),
                                       ({"safe_D": 0.9}, "safe_D must lie within"),
                                       ({"light": 3.0}, "light must be a function")])
def test_bad_settings_are_one_clear_line(kw, match):
    args = {"light": get_scenario("daylight"), "Ts": 0.1} | kw
    with pytest.raises(ValueError, match=match):
        EconomicMPC(**args)
