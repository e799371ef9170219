"""Maximum-likelihood fits on data of the simulator's plant: recovery, intervals, ridges, identifiability."""

import dataclasses
import json
import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import least_squares

from pbrlab import get_scenario
from pbrlab.fit.design import design, simulate_design
from pbrlab.fit.estimate import default_bounds, fit
from pbrlab.fit.experiment import Experiment
from pbrlab.fit.gauss_newton import decrement
from pbrlab.fit.predict import predictor, to_fit
from pbrlab.fit.synthetic import simulated_experiment
from pbrlab.models import PlantParams, SimplifiedParams, TakacheModel
from pbrlab.report.fit import NOT_IDENTIFIABLE, PROFILE_FAILED, text_table

TS, HOURS = 0.1, 50.0
N = round(HOURS / TS)
T = TS * np.arange(N)
BASE = PlantParams()  # Table 1
TRUE = dataclasses.replace(BASE, K=1.3 * BASE.K, Phi=0.8 * BASE.Phi, J_resp=1.2 * BASE.J_resp)
D_STEPS = np.repeat([0.02, 0.06, 0.03, 0.08, 0.01, 0.05, 0.04, 0.07, 0.02, 0.05], N // 10)  # h^-1, a step each 5 h
DAYLIGHT = get_scenario("daylight").light(T)  # the daylight case's light, held over each interval (100..1000)


def _experiment(q0, plant=TRUE, seed=3, D=D_STEPS, X0=0.3):
    return simulated_experiment(D, q0, X0, plant=TakacheModel(plant), Ts=TS, noise=0.01, seed=seed)


@pytest.fixture(scope="module")
def daylight_fit():
    """K, Phi, J_resp from Table 1 on 50 h of daylight with D steps, 1 % noise (the issue's experiment)."""
    return _experiment(DAYLIGHT), fit(_experiment(DAYLIGHT), "takache", ("K", "Phi", "J_resp"), starts=3)


@pytest.mark.slow
def test_fit_recovers_the_plant_inside_its_intervals(daylight_fit):
    exp, r = daylight_fit
    for name in ("K", "Phi", "J_resp"):
        lo, hi = r.intervals[name]
        truth = getattr(TRUE, name)
        assert lo < truth < hi, f"{name}: truth {truth:g} outside the 95 % interval ({lo:g}, {hi:g})"
        assert lo < r.values[name] < hi and r.identifiable[name]
        assert r.bounds[name] == default_bounds("takache", name, getattr(BASE, name), BASE)
    # sigma of 501 samples: its standard error is 0.01 / sqrt(2 N) = 3 %
    assert abs(r.sigma / 0.01 - 1.0) < 0.15
    assert abs(r.X0[0] / 0.3 - 1.0) < 0.01
    assert r.params == dataclasses.replace(BASE, **r.values)
    assert all(o >= r.objective - 1e-6 for o, _ in r.starts) and len(r.starts) == 3
    # normalized residuals of the right model are white noise of unit variance
    res = r.residuals[0]
    assert abs(np.std(res) - 1.0) < 0.1 and np.all(np.abs(r.autocorrelation[0][1:]) < 4.0 / math.sqrt(res.size))
    np.testing.assert_allclose(r.predicted[0], exp.X, rtol=0.02)


@pytest.mark.slow
def test_fisher_errors_agree_with_near_quadratic_profiles(daylight_fit):
    """Where the profile is near-quadratic (its rise within 25 % of (v - v_hat)^2 / (2 se^2) at every grid point
    below the threshold), the interval's half-width is 1.96 se to 10 % (in the fit coordinate, ln p)."""
    _, r = daylight_fit
    checked = 0
    for name in r.names:
        grid, nll = r.profiles[name]
        se = r.se[name] / r.values[name]  # of ln p (delta method)
        u = np.log(grid / r.values[name])
        rise = nll - r.objective
        inside = (rise < r.threshold) & (np.abs(u) > 0.2 * se)
        quad = u[inside] ** 2 / (2 * se**2)
        if not np.all(np.abs(rise[inside] / quad - 1.0) < 0.25):
            continue
        lo, hi = r.intervals[name]
        half = 0.5 * math.log(hi / lo)
        assert half == pytest.approx(1.959964 * se, rel=0.10), name
        checked += 1
    assert checked >= 2
    assert np.all(np.diff(r.profiles["K"][0]) > 0) and r.threshold == pytest.approx(1.920729, rel=1e-6)


def test_K_and_Phi_ride_a_ridge_under_constant_high_light():
    """Constant q0 = 1000 (a paper-like run): the growth term is C1 Ea (1 - K I_K) with C1 = rho_m Phi K, and high
    light nearly saturates the K-dependence of the rest, so the data see K^a Phi for one a (about 0.6 here):
    ln K and ln Phi are anti-correlated beyond -0.99 and their best-known combination (the covariance's short
    axis) is known over 50 times better than the long one, a thin ridge. The daylight's varying light loosens it."""
    r = fit(_experiment(np.full(N, 1000.0)), "takache", ("K", "Phi"), starts=1, profiles=False)
    assert r.corr[0, 1] < -0.99, r.corr
    s = np.array([r.se["K"] / r.values["K"], r.se["Phi"] / r.values["Phi"]])  # of ln K, ln Phi (delta method)
    axes, V = np.linalg.eigh(r.corr * np.outer(s, s))
    assert math.sqrt(axes[0]) < math.sqrt(axes[1]) / 50.0
    a = V[0, 0] / V[1, 0]  # the short axis: a ln K + ln Phi
    assert 0.2 < a < 1.0, a
    r2 = fit(_experiment(DAYLIGHT), "takache", ("K", "Phi"), starts=1, profiles=False)
    assert abs(r2.corr[0, 1]) < abs(r.corr[0, 1])


@pytest.mark.slow
def test_q0_fit_max_is_not_identifiable_under_light_inside_the_fit_range():
    """Light between 200 and 800 < q0_fit_max (a plant that differs from Table 1 in K only): the model does not
    depend on q0_fit_max above 800, so its profile stays flat up to its bound: no interval, not identifiable, an
    infinite standard error; K keeps its interval."""
    q0 = np.repeat([800.0, 200.0, 500.0, 300.0, 700.0], N // 5)
    plant = dataclasses.replace(BASE, K=1.3 * BASE.K)
    r = fit(_experiment(q0, plant=plant), "takache", ("K", "q0_fit_max"), starts=1)
    assert r.intervals["q0_fit_max"] is None and not r.identifiable["q0_fit_max"]
    assert r.se["q0_fit_max"] == math.inf and math.isnan(r.corr[0, 1])
    grid, nll = r.profiles["q0_fit_max"]
    assert grid.max() == pytest.approx(r.bounds["q0_fit_max"][1]) and np.ptp(nll[grid > 800.0]) < 1e-6
    assert r.identifiable["K"] and r.intervals["K"][0] < plant.K < r.intervals["K"][1]
    assert "q0_fit_max" not in r.model_file()["intervals"]
    assert r.model_file()["fit"]["not_identifiable"] == ["q0_fit_max"]


def test_simplified_model_fitted_to_takache_data():
    """The simplified model (mu0, mu_r; Table 2 elsewhere) on Table 1 plant data under daylight and D steps: the
    mu0 that best explains them, beside the paper's 0.14, explains them better than 0.14 does (mu_r and X0
    refitted there); both estimates lie inside their bounds (none is on a bound, so nothing is conditional on
    one), while bounds that exclude the data's mu_r put it on one, said so, at a higher NLL."""
    exp = _experiment(DAYLIGHT, plant=BASE)
    r = fit(exp, "simplified", ("mu0", "mu_r"), starts=3, profiles=False)
    at_paper = fit(exp, "simplified", ("mu_r",), base=SimplifiedParams(mu0=0.14), starts=1, profiles=False)
    for name in ("mu0", "mu_r"):
        lo, hi = r.bounds[name]
        assert lo * (1 + 1e-3) < r.values[name] < hi * (1 - 1e-3), f"{name} = {r.values[name]:.4g} h^-1 on a bound"
    assert r.at_bound == {} and r.note == ""
    assert r.objective < at_paper.objective, (f"mu0 = {r.values['mu0']:.4f} h^-1 (paper: 0.14): NLL {r.objective:.2f}"
                                              f" against {at_paper.objective:.2f} at 0.14")
    top = 0.5 * (SimplifiedParams().mu_r + r.values["mu_r"])  # between Table 2's start and the free estimate
    capped = fit(exp, "simplified", ("mu0", "mu_r"), bounds={"mu_r": (1e-3, top)}, starts=1, profiles=False)
    assert capped.at_bound == {"mu_r": "upper"} and capped.values["mu_r"] == pytest.approx(top, rel=1e-6)
    assert capped.objective > r.objective  # the bound binds: the free optimum lies beyond it
    assert capped.note.startswith(f"intervals conditional on mu_r at its upper bound {top:.6g}")


def test_an_estimate_on_its_bound_is_said_so_not_called_unidentifiable(tmp_path):
    """The review's case: the simplified model's mu0, mu_r on a closed-loop light-step run of the Table 1 plant
    (``pbrlab simulate light-step``). The data want less respiration than the default lower bound of mu_r (a
    tenth of Table 2's 0.013): the estimate sits on it, its side of the profile is "bound" (not "open"), the table
    says so in place of "not identifiable", and a note says mu0's interval is conditional on it. With the bound
    widened the NLL is lower (the bound binds) and mu0 leaves that conditional interval."""
    from pbrlab.cli import main
    from pbrlab.fit.data import read_experiment
    from pbrlab.report.fit import AT_BOUND

    assert main(["simulate", "light-step", "--out", str(tmp_path / "s")]) == 0
    exp = read_experiment(tmp_path / "s" / "trajectory.csv")
    r = fit(exp, "simplified", ("mu0", "mu_r"))
    lo = r.bounds["mu_r"][0]
    assert lo == default_bounds("simplified", "mu_r", 0.013, SimplifiedParams())[0]
    assert r.at_bound == {"mu_r": "lower"} and r.values["mu_r"] == pytest.approx(lo, rel=1e-6)
    assert r.sides["mu_r"][0] == "bound" and r.identifiable["mu_r"] is None and r.intervals["mu_r"] is None
    assert r.profiles["mu_r"][0].min() == pytest.approx(lo, rel=1e-6)  # not stepped below the estimate
    assert r.identifiable["mu0"] is True and r.at_bound.get("mu0") is None
    table = text_table(r)
    row = next(line for line in table.splitlines() if line.startswith("mu_r "))
    assert AT_BOUND.format("lower") in row and NOT_IDENTIFIABLE not in table and PROFILE_FAILED not in table
    assert table.splitlines()[-1] == f"note: {r.note}" and f"mu_r at its lower bound {lo:.6g}" in r.note
    assert r.model_file()["fit"]["at_bound"] == {"mu_r": "lower"} and r.model_file()["fit"]["not_identifiable"] == []
    wide = fit(exp, "simplified", ("mu0", "mu_r"), bounds={"mu_r": (1e-7, 0.13)}, profiles=False)
    assert wide.objective < r.objective - r.threshold and wide.values["mu_r"] < lo
    a, b = r.intervals["mu0"]
    assert not a <= wide.values["mu0"] <= b  # the conditional interval did not hold the freer optimum


def test_ipopt_agrees_with_scipy_least_squares():
    """The likelihood with sigma profiled out is (N/2) ln of the mean square of G (y/X - 1), G the geometric mean
    of X: scipy's least_squares (TRF) on those residuals, with the CasADi Jacobian, finds IPOPT's optimum."""
    exp = _experiment(DAYLIGHT, seed=5)
    names = ("K", "J_resp")
    r = fit(exp, "takache", names, starts=1, profiles=False)
    f = predictor("takache", names, BASE, TS, N)
    w = ca.MX.sym("w", 3)
    lnX = f(w[:2], w[2], exp.D, exp.q0)
    rho = ca.exp(ca.sum1(lnX) / (N + 1)) * (exp.y * ca.exp(-lnX) - 1.0)
    F = ca.Function("F", [w], [rho, ca.jacobian(rho, w)])
    w0 = np.concatenate([to_fit("takache", names, (BASE.K, BASE.J_resp)), [math.log(exp.y[0])]])
    sol = least_squares(lambda x: np.array(F(x)[0]).ravel(), w0, jac=lambda x: np.array(F(x)[1]), method="trf",
                        x_scale="jac", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    np.testing.assert_allclose(np.exp(sol.x[:2]), [r.values["K"], r.values["J_resp"]], rtol=1e-5)
    assert math.exp(sol.x[2]) == pytest.approx(r.X0[0], rel=1e-7)
    nll = 0.5 * (N + 1) * (math.log(2 * sol.cost / (N + 1)) + 1 + math.log(2 * math.pi))
    assert nll == pytest.approx(r.objective, abs=1e-6)


def test_missing_samples_drop_out_of_the_likelihood():
    """NaN samples: the objective is the NLL of the finite ones, computed here from the simulator's X at the fit
    (an independent path: the compiled flow) with the fitted sigma; residuals are NaN there."""
    exp = _experiment(DAYLIGHT, seed=7)
    y = exp.y.copy()
    y[[0, 1, 2, 40, 41, 300]] = np.nan
    gappy = Experiment(0.0, TS, y, exp.D, exp.q0, name="gappy")
    lines = []
    r = fit(gappy, "takache", ("K",), starts=2, profiles=False, progress=lines.append)
    assert [s.split(":")[0] for s in lines] == ["start 1/2", "start 2/2"]
    X = simulated_experiment(exp.D, exp.q0, r.X0[0], plant=TakacheModel(r.params), Ts=TS, noise=0.0).X
    good = np.isfinite(y)
    z = y[good] / X[good] - 1.0
    sigma = math.sqrt(np.mean(z**2))
    nll = np.sum(np.log(sigma * X[good]) + z**2 / (2 * sigma**2)) + 0.5 * good.sum() * math.log(2 * math.pi)
    assert r.sigma == pytest.approx(sigma, rel=1e-9) and r.objective == pytest.approx(nll, abs=1e-7)
    assert np.all(np.isnan(r.residuals[0][~good])) and np.all(np.isfinite(r.residuals[0][good]))
    json.dumps(r.to_dict(), allow_nan=False)


def test_experiments_of_different_Ts_fit_together():
    """Two experiments (Ts 0.1 h and 0.2 h) of a plant that differs from Table 1 in K only: one K, two X0."""
    plant = dataclasses.replace(BASE, K=1.3 * BASE.K)
    a = _experiment(DAYLIGHT, plant=plant, seed=11)
    b = simulated_experiment(D_STEPS[::2], DAYLIGHT[::2], 0.2, plant=TakacheModel(plant), Ts=0.2, noise=0.01, seed=12)
    r = fit([a, b], "takache", ("K",), starts=1, profiles=False)
    assert abs(r.values["K"] - plant.K) < 3.0 * r.se["K"]
    assert len(r.X0) == 2 and r.X0[1] == pytest.approx(0.2, rel=0.01) and r.X0[0] == pytest.approx(0.3, rel=0.01)
    assert len(r.predicted[1]) == b.n + 1 and len(r.residuals[1]) == b.n + 1


SHORT = Experiment(0.0, TS, [0.3, 0.31, 0.32, 0.33], [0.02] * 3, [500.0] * 3)


@pytest.mark.parametrize(("kwargs", "exc", "match"), [
    ({"params": ("K", "mu0")}, ValueError, r"unknown parameter 'mu0' of the takache model; it has L, b, "),
    ({"params": ("K", "K")}, ValueError, "'K' is named twice"),
    ({"params": ()}, ValueError, "at least one parameter"),
    ({"model": "simplified", "params": ("K",)}, ValueError, "'K' of the simplified model; it has mu0"),
    ({"bounds": {"K": (150.0, 300.0)}}, ValueError, r"bounds\['K'\] = \(150, 300\) exclude the start K = 120"),
    ({"bounds": {"K": (-1.0, 300.0)}}, ValueError, r"bounds\['K'\] must be > 0"),
    ({"bounds": {"K": (1.0, math.inf)}}, ValueError, r"bounds\['K'\]"),
    ({"bounds": {"K": (300.0, 1.0)}}, ValueError, r"bounds\['K'\] must have low < high"),
    ({"bounds": {"J_resp": (1e-4, 1e-3)}}, ValueError, "bounds name 'J_resp', which is not fitted"),
    ({"base": PlantParams(J_resp=0.0), "params": ("J_resp",)}, ValueError, "J_resp"),
    ({"base": SimplifiedParams()}, TypeError, "base must be a PlantParams"),
    ({"starts": True}, TypeError, "starts"),
    ({"starts": 0}, ValueError, "starts"),
    ({"seed": -1}, ValueError, "seed"),
    ({"profiles": 1}, TypeError, "profiles"),
    ({"progress": "loud"}, TypeError, "progress"),
])
def test_bad_arguments_name_what_is_wrong(kwargs, exc, match):
    args = {"model": "takache", "params": ("K", "Phi")} | kwargs
    with pytest.raises(exc, match=match):
        fit(_experiment(DAYLIGHT[:50], D=D_STEPS[:50]), **args)


def test_too_short_data_and_bad_experiments_are_refused():
    with pytest.raises(ValueError, match="too short: 4 finite samples for 2 parameters, 1 initial states"):
        fit(SHORT, "takache", ("K", "Phi"))
    with pytest.raises(TypeError, match="experiments"):
        fit("run.csv", "takache", ("K",))
    with pytest.raises(TypeError, match="experiments"):
        fit([SHORT, 3], "takache", ("K",))
    with pytest.raises(ValueError, match="experiments must hold 1 to"):
        fit([], "takache", ("K",))


def test_one_parameter_one_experiment_profile():
    """The smallest profile (K and X0 alone, 12 h): its interval holds the estimate, and K (whose profile is
    near-quadratic in ln K) has a half-width of 1.96 se to 10 %."""
    plant = dataclasses.replace(BASE, K=1.3 * BASE.K)
    r = fit(_experiment(DAYLIGHT[:120], plant=plant, D=D_STEPS[:120]), "takache", ("K",), starts=1)
    lo, hi = r.intervals["K"]
    assert lo < r.values["K"] < hi and r.identifiable["K"]
    assert 0.5 * math.log(hi / lo) == pytest.approx(1.959964 * r.se["K"] / r.values["K"], rel=0.10)


def test_gauss_newton_decrement_is_what_the_least_squares_step_gains():
    """On linear residuals r - J dx the decrement (N / 2Q) |P r|^2 is (N/2)(Q - Q_min)/Q, Q_min the least-squares
    minimum (numpy's lstsq); 0 at that minimum; a column that carries no information (zeros) changes nothing."""
    rng = np.random.default_rng(4)
    J, r = rng.normal(size=(60, 3)), rng.normal(size=60)
    Q, Q_min = r @ r, float(np.linalg.lstsq(J, r, rcond=None)[1][0])
    assert decrement(r, J, 60) == pytest.approx(30.0 * (Q - Q_min) / Q, rel=1e-12)
    at_min = r - J @ np.linalg.lstsq(J, r, rcond=None)[0]
    assert decrement(at_min, J, 60) < 1e-25
    assert decrement(r, np.hstack([J, np.zeros((60, 1))]), 60) == pytest.approx(decrement(r, J, 60), rel=1e-12)


@pytest.mark.slow
def test_profiles_close_on_a_designed_experiment():
    """Data simulated under a D-optimal design for K, Phi, J_resp (50 h, 5 segments; Table 1, 1 % noise): the data
    are informative (Fisher se 1-3 %), and each profile must close on both sides with the truth inside. Before
    IPOPT's tiny-step ends were certified by the Gauss-Newton decrement, the re-optimization along the K and J_resp
    profiles "failed" at points that were optima to rounding (gradient ~1e-9, decrement ~1e-24)."""
    d = design("takache", ["K", "Phi", "J_resp"], 50.0, segments=5, starts=1)
    r = fit([simulate_design(d, seed=0)], "takache", d.names, starts=1)
    for name in d.names:
        assert r.sides[name] == ("closed", "closed") and r.identifiable[name] is True, (name, r.sides[name])
        lo, hi = r.intervals[name]
        assert lo < getattr(BASE, name) < hi, f"{name}: truth {getattr(BASE, name):g} outside ({lo:g}, {hi:g})"
        # near-quadratic there: the profile's half-width is 1.96 Fisher standard errors to 25 %
        assert 0.5 * math.log(hi / lo) == pytest.approx(1.959964 * r.se[name] / r.values[name], rel=0.25)
    assert r.model_file()["fit"]["profile_failed"] == [] and r.model_file()["fit"]["not_identifiable"] == []
    # a side that could not be computed is said so, in the table and the model file, and not called unidentifiable
    failed = dataclasses.replace(r, intervals={**r.intervals, "K": None}, identifiable={**r.identifiable, "K": None},
                                 sides={**r.sides, "K": ("closed", "failed")})
    row = next(line for line in text_table(failed).splitlines() if line.startswith("K "))
    assert PROFILE_FAILED in row and NOT_IDENTIFIABLE not in text_table(failed)
    mf = failed.model_file()["fit"]
    assert mf["profile_failed"] == ["K"] and mf["not_identifiable"] == []
