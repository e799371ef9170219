"""The economic MPC and its estimator: the open-loop optimum, the safe hold on a failed solve, the EKF, the protocol."""

import dataclasses
import math
import pickle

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
    """Solves fall on samples 0, 4, 8, ...; in between, D is the move the last solve planned for that sample."""
    sc, opt = half_day
    plans = []

    class Recording(EconomicMPC):
        def _solve(self, t, xi0, b):
            D = super()._solve(t, xi0, b)
            plans.append((t, None if self._plan is None else self._plan[1].copy()))
            return D

    c = Recording(sc, Ts=TS, horizon=12.0, end=12.0, every=4)
    tr = simulate(sc, c, noise=0.0, Ts=TS)
    assert [round(t / TS) for t, _ in plans] == list(range(0, tr.t.size, 4))
    assert np.array_equal(np.flatnonzero(np.isfinite(tr.extras["solve_time"])), np.arange(0, tr.t.size, 4))
    for k in range(tr.t.size):
        t0, plan = plans[k // 4]
        assert tr.D[k] == float(np.clip(plan[k - round(t0 / TS)], 0.0, 0.5))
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
    assert D0 == float(np.clip(plan[0], 0.0, 0.5)) and c.failures == 0

    def broken(**kw):
        raise RuntimeError("solver crashed")

    c._warm = c._cold = broken
    D1 = c.step(Sample(t=TS, y=0.17, y_ref=0.175, q0=100.0))
    D2 = c.step(Sample(t=2 * TS, y=0.17, y_ref=0.175, q0=100.0))
    assert (D1, D2) == (float(np.clip(plan[1], 0.0, 0.5)), float(np.clip(plan[2], 0.0, 0.5)))
    assert c.failures == 2 and c.retries == 2 and c.statuses["exception: RuntimeError"] == 4  # warm, then cold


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
    assert sd[-1] < sd[0] / 2 and sd[-1] < 0.01  # the bias became observable
    assert abs(ekf.X / x - 1) < 3 * math.sqrt(ekf.cov[0, 0] + ekf.R)  # X itself within 3 sd of the truth


def test_the_mpc_keeps_the_controller_protocol():
    c = EconomicMPC(get_scenario("daylight"), SimplifiedModel(mu0=0.14), Ts=0.1, horizon=1.0, every=5,
                    bounds=Bounds(0.0, 0.5))
    check_controller(c, Ts=0.1)


@pytest.mark.parametrize("kw, match", [({"horizon": 0.35}, "horizon must be a whole number"),
                                       ({"every": 0}, "every must be an integer >= 1"),
                                       ({"safe_D": 0.9}, "safe_D must lie within"),
                                       ({"light": lambda t: 500.0}, r"light\(t\) must return"),
                                       ({"light": lambda t: np.full(2, 500.0)}, r"light\(t\) must return"),
                                       ({"horizon": 1000.1}, "at most 10000 intervals"),
                                       ({"estimator": {"noise": 0.02}}, "estimator must not set noise"),
                                       ({"estimator": {"h_max": 0.02}}, "estimator must not set h_max"),
                                       ({"estimator": {"foo": 1}}, "estimator has no setting 'foo'")])
def test_bad_settings_are_one_clear_line(kw, match):
    args = {"light": get_scenario("daylight"), "Ts": 0.1} | kw
    with pytest.raises(ValueError, match=match):
        EconomicMPC(**args)


@pytest.mark.parametrize("kw, match", [({"max_rejects": math.nan}, "max_rejects must be an integer >= 1"),
                                       ({"max_rejects": 2.5}, "max_rejects must be an integer >= 1"),
                                       ({"noise": "a"}, "noise must be a real number >= 0")])
def test_bad_estimator_settings_are_one_clear_line(kw, match):
    with pytest.raises(TypeError, match=match):
        BiasEKF(SimplifiedModel(mu0=0.14), get_scenario("daylight").light, **kw)


def test_the_default_time_limit_is_half_a_sampling_period():
    c = EconomicMPC(get_scenario("daylight"), Ts=0.1, horizon=1.0)
    assert c.time_limit == pytest.approx(0.5 * 360.0, rel=1e-12)  # 0.5 Ts = 0.05 h = 180 s


def _S(t, y=0.2, u=None):
    return Sample(t=t, y=y, y_ref=0.175, u_prev=u)


def test_a_pickled_controller_is_small_and_restores_the_same_moves(half_day):
    """The live runtime pickles the controller every tick: the IPOPT solvers are rebuilt, not stored."""
    sc, _ = half_day
    c = EconomicMPC(sc, Ts=TS, horizon=12.0, every=2)
    for k in range(3):
        c.step(_S(k * TS, 0.17 + 0.001 * k))
    blob = pickle.dumps(c)
    assert len(blob) < 100_000
    twin = pickle.loads(blob)
    ys = 0.172 + 0.002 * np.sin(np.arange(3, 9))
    a = [c.step(_S(k * TS, y)) for k, y in zip(range(3, 9), ys, strict=True)]
    b = [twin.step(_S(k * TS, y)) for k, y in zip(range(3, 9), ys, strict=True)]
    assert a == b and twin.solves == c.solves and twin.failures == c.failures == 0


def _raising_after(t_fail):
    def light(t):
        t = np.asarray(t, dtype=float)
        if np.any(t > t_fail):
            raise RuntimeError("forecast unavailable")
        return np.full(t.shape, 500.0)
    return light


def test_a_forecast_that_raises_holds_the_plan_and_is_counted():
    """The forecast fails past 0.45 h: the solve (0.4 h: its horizon crosses 0.45 h) and the estimator
    (0.5 h: its prediction over [0.4, 0.5] h) fail; neither reaches the loop, both are counted."""
    c = EconomicMPC(_raising_after(0.45), Ts=0.1, horizon=0.2)
    D = [c.step(_S(round(0.1 * k, 10))) for k in range(8)]
    assert all(0.0 <= d <= 0.5 for d in D)
    assert c.statuses["forecast exception: RuntimeError"] >= 1 and c.statuses["estimator exception: RuntimeError"] >= 1
    assert c.failures == sum(n for s, n in c.statuses.items() if "exception" in s)
    assert math.isfinite(c.X_est) and c.estimator.t == pytest.approx(0.7)  # the estimate is kept, the clock moves


@pytest.mark.parametrize("sample", [Sample(t=None, y=0.2, y_ref=0.175), Sample(t=0.1, y=None, y_ref=0.175),
                                    Sample(t="x", y="0.2", y_ref=0.175), Sample(t=0.1, y=0.2, y_ref=0.175, u_prev="a")])
def test_odd_samples_never_raise(half_day, sample):
    c = EconomicMPC(half_day[0], Ts=TS, horizon=3.0)
    first = c.step(_S(0.0))
    assert 0.0 <= c.step(sample) <= 0.5 and 0.0 <= first <= 0.5


def _hole(t):
    t = np.asarray(t, dtype=float)
    return np.where((t > 0.35) & (t < 0.55), np.nan, 500.0)


def test_a_gap_in_the_forecast_does_not_poison_the_estimator(capfd):
    """nan light on (0.35, 0.55) h: the filter keeps its estimate there, the MPC counts 'bad forecast'
    without calling IPOPT (nothing printed), and both recover once the forecast is finite again."""
    c = EconomicMPC(_hole, Ts=0.1, horizon=0.2)
    for k in range(12):
        c.step(_S(round(0.1 * k, 10), 0.2))
    assert c.statuses["bad forecast"] >= 1 and c.failures == c.statuses["bad forecast"]
    assert c.X_est == pytest.approx(0.2, rel=0.05) and math.isfinite(c.bias_est)
    assert c.last_status in ("Solve_Succeeded", "Solved_To_Acceptable_Level") and c.solve_failed == 0.0
    out = capfd.readouterr()
    assert out.err == "" and out.out == ""


def test_the_ekf_restarts_from_the_measurement_after_a_non_finite_state():
    ekf = BiasEKF(SimplifiedModel(mu0=0.14), _hole, h_max=0.05)
    for k in range(10):
        ekf.update(0.1 * k, 0.2, 0.0)
        assert np.all(np.isfinite(ekf.z)) and np.all(np.isfinite(ekf.cov))
    ekf.z = np.array([math.nan, 0.0])  # however it came to be
    ekf.update(1.0, 0.21, 0.0)
    assert ekf.X == pytest.approx(0.21, rel=1e-12)


def test_the_ekf_clock_never_runs_backward():
    """A sample at 9 h after 10.1 h (y nan: not used) changes nothing: the next one predicts 10.1 -> 10.2 h."""
    model, light = SimplifiedModel(mu0=0.14), get_scenario("daylight").light
    a, b = BiasEKF(model, light), BiasEKF(model, light)
    for t, y in ((10.0, 0.2), (10.1, 0.201), (9.0, math.nan), (10.2, 0.202)):
        a.update(t, y, 0.05)
        if t != 9.0:
            b.update(t, y, 0.05)
    assert a.t == b.t == 10.2 and np.array_equal(a.z, b.z) and np.array_equal(a.cov, b.cov)


class _FakeSolver:
    def __init__(self, status):
        self.status, self.calls = status, 0

    def __call__(self, **kw):
        self.calls += 1
        return {"x": np.full(kw["x0"].size, np.nan), "lam_x": kw["x0"] * 0, "lam_g": kw["x0"][: kw["x0"].size // 2] * 0}

    def stats(self):
        return {"return_status": self.status}


def test_a_failed_warm_solve_is_retried_cold_once_but_not_after_a_time_out(half_day):
    sc, _ = half_day
    c = EconomicMPC(sc, Ts=TS, horizon=3.0)
    c.step(_S(0.0, 0.17))
    fake = c._warm = _FakeSolver("Maximum_Iterations_Exceeded")
    D1 = c.step(_S(TS, 0.17))
    assert fake.calls == 1 and c.retries == 1 and c.failures == 0 and c.solve_failed == 0.0
    assert D1 == float(np.clip(c._plan[1][0], 0.0, 0.5)) and c._plan[0] == TS  # the cold retry's plan
    fake = c._warm = _FakeSolver("Maximum_CpuTime_Exceeded")
    planned = c._plan[1][1]
    D2 = c.step(_S(2 * TS, 0.17))
    assert fake.calls == 1 and c.retries == 1 and c.failures == c.timeouts == 1 and D2 == planned


def test_the_unclipped_move_is_recorded(half_day):
    sc, _ = half_day
    c = EconomicMPC(sc, Ts=TS, horizon=3.0, every=2)
    tr = simulate(sc, c, noise=0.01, Ts=TS)
    raw = tr.extras["D_raw"]
    assert np.all(np.isfinite(raw))
    assert np.array_equal(tr.D, np.clip(raw, 0.0, 0.5))
    assert np.max(np.abs(raw - tr.D)) < 1e-6  # IPOPT keeps D in its bounds up to its bound relaxation (1e-8)
