"""The adaptive economic MPC and its joint state/parameter EKF: bad input, convergence, holds, the NLP's parameters."""

import dataclasses
import math
import pickle

import casadi as ca
import numpy as np
import pytest

from pbrlab import SimplifiedModel, TakacheModel, get_scenario, simulate
from pbrlab.control import Sample, check_controller
from pbrlab.fit.predict import packed_symbolic as fit_packed_symbolic
from pbrlab.models import PlantParams
from pbrlab.models import kernels as K
from pbrlab.models.flow import flow
from pbrlab.optimal.adaptive import AdaptiveMPC
from pbrlab.optimal.mpc import EconomicMPC
from pbrlab.optimal.param_estimator import ParamEKF, adaptable, packed_symbolic
from pbrlab.sampling import stage_light

TS = 0.25


@pytest.fixture(scope="module")
def half_day():
    return dataclasses.replace(get_scenario("daylight"), duration=12.0)


@pytest.mark.parametrize("model, adapt, name", [(SimplifiedModel(), ["mu0", "K"], "'K'"),
                                                (TakacheModel(), ["mu0"], "'mu0'"),
                                                (TakacheModel(), ["Ea_slope"], "'Ea_slope'")])
def test_a_parameter_the_model_lacks_is_one_line_naming_it_and_what_is_allowed(model, adapt, name):
    allowed = adaptable(model.params)
    with pytest.raises(ValueError, match=rf"no adaptable parameter {name}; allowed: {', '.join(allowed)}$"):
        AdaptiveMPC(model, adapt=adapt, light=get_scenario("daylight"))


@pytest.mark.parametrize("adapt, exc, match", [("mu0", TypeError, "adapt must be a sequence"),
                                               ([], ValueError, "at least one"),
                                               (["mu0", "mu0"], ValueError, "twice"),
                                               ([1.0], TypeError, "parameter names")])
def test_bad_adapt_lists_are_one_line(adapt, exc, match):
    with pytest.raises(exc, match=match):
        AdaptiveMPC(SimplifiedModel(), adapt=adapt, light=get_scenario("daylight"))


@pytest.mark.parametrize("model, adapt", [(TakacheModel(), ["q0_fit_min"]), (TakacheModel(), ["M_x"]),
                                          (TakacheModel(), ["L"]), (TakacheModel(), ["nu_O2X"]),
                                          (SimplifiedModel(), ["L"])])
def test_geometry_constants_and_fit_ranges_are_not_adaptable(model, adapt):
    with pytest.raises(ValueError, match=rf"no adaptable parameter '{adapt[0]}'; allowed: "):
        AdaptiveMPC(model, adapt=adapt, light=get_scenario("daylight"))


def test_the_adaptable_parameters_are_the_kinetic_and_optical_ones_of_tables_1_and_2():
    assert adaptable(TakacheModel().params) == ("b", "K", "K_R", "Phi", "J_resp", "rho_m")
    assert adaptable(SimplifiedModel().params) == ("mu0", "mu_r", "alpha_hat", "Ea_hat", "K_I", "K_II")


def test_bytes_are_refused_and_a_str_array_or_np_str_is_stored_as_plain_str():
    with pytest.raises(TypeError, match="not bytes; allowed: mu0"):
        ParamEKF(SimplifiedModel(), get_scenario("daylight").light, adapt=b"mu0")
    with pytest.raises(TypeError, match="1-d of str"):
        ParamEKF(SimplifiedModel(), get_scenario("daylight").light, adapt=np.array([["mu0"]]))
    for adapt in (np.array(["mu0", "mu_r"]), [np.str_("mu0"), np.str_("mu_r")]):
        names = ParamEKF(SimplifiedModel(), get_scenario("daylight").light, adapt=adapt).names
        assert names == ("mu0", "mu_r") and all(type(n) is str for n in names)


def test_at_the_prior_the_estimates_are_the_models_exact_values():
    ekf = ParamEKF(SimplifiedModel(), get_scenario("daylight").light, adapt=["mu0", "mu_r"])
    p = SimplifiedModel().params
    assert ekf.estimates == {"mu0": p.mu0, "mu_r": p.mu_r}


def test_bad_estimator_settings_name_the_allowed_ones():
    with pytest.raises(ValueError, match="estimator has no setting 'foo'; allowed: .*q_theta"):
        AdaptiveMPC(SimplifiedModel(), light=get_scenario("daylight"), estimator={"foo": 1})
    with pytest.raises(TypeError, match="bias must be"):
        AdaptiveMPC(SimplifiedModel(), light=get_scenario("daylight"), estimator={"bias": 1})


def test_the_symbolic_pack_is_the_numeric_pack():
    """At numbers, the symbolic layout (fields and DERIVED products) equals kernels.pack, entry for entry."""
    p = dataclasses.replace(PlantParams(), K=150.0, Phi=1.3e-7)
    th = ca.SX.sym("th", 2)
    f = ca.Function("f", [th], [packed_symbolic(PlantParams(), {"K": th[0], "Phi": th[1]})])
    np.testing.assert_allclose(np.array(f([150.0, 1.3e-7])).ravel(), K.pack(p), rtol=1e-15, atol=0.0)
    g = ca.Function("g", [th], [fit_packed_symbolic("takache", ["K", "Phi"], PlantParams(), th)])
    np.testing.assert_allclose(np.array(g(np.log([150.0, 1.3e-7]))).ravel(), K.pack(p), rtol=1e-14, atol=0.0)


def _truth_run(plant, ekf, hours=60.0, Ts=0.1, seed=3):
    """Open loop on the daylight light: D steps between 0.01 and 0.04 h^-1 every 6 h, 1 % noise."""
    light = get_scenario("daylight").light
    rng = np.random.default_rng(seed)
    x, est = 0.2, []
    for k in range(round(hours / Ts) + 1):
        D = 0.01 if (k * Ts // 6) % 2 == 0 else 0.04
        ekf.update(k * Ts, x * (1 + 0.01 * rng.standard_normal()), D)
        est.append(dict(ekf.estimates))
        x = flow(x, D, stage_light(light, np.array([k * Ts]), Ts, 2)[0], Ts / 2, plant.packed)
    return est


@pytest.mark.slow
def test_the_ekf_recovers_the_plants_K_and_Phi_from_30_percent_off():
    """Truth: Table 1; the EKF's model has K and Phi +30 %, no bias. After 60 h both are within 5 % of Table 1."""
    p = PlantParams()
    ekf = ParamEKF(TakacheModel(K=1.3 * p.K, Phi=1.3 * p.Phi), get_scenario("daylight").light, h_max=0.05,
                   noise=0.01, bias=False)
    est = _truth_run(TakacheModel(), ekf)
    assert est[0] == pytest.approx({"K": 1.3 * p.K, "Phi": 1.3 * p.Phi})
    assert est[-1]["K"] == pytest.approx(p.K, rel=0.05)
    assert est[-1]["Phi"] == pytest.approx(p.Phi, rel=0.05)
    assert ekf.alarms == 0


@pytest.mark.slow
def test_with_a_bias_the_ekf_still_moves_K_and_Phi_most_of_the_way():
    """The bias takes part of the error (it walks faster): after 60 h each error is a third smaller than the prior's."""
    p = PlantParams()
    ekf = ParamEKF(TakacheModel(K=1.3 * p.K, Phi=1.3 * p.Phi), get_scenario("daylight").light, h_max=0.05,
                   noise=0.01, bias=True)
    est = _truth_run(TakacheModel(), ekf)
    assert abs(est[-1]["K"] / p.K - 1) < 0.2 and abs(est[-1]["Phi"] / p.Phi - 1) < 0.2


def test_the_ekf_recovers_mu0_and_mu_r_of_a_simplified_plant():
    """Truth: Table 2 (mu0 0.14, mu_r 0.013 h^-1); prior 0.21 and 0.02: within 5 % and 15 % after 60 h."""
    ekf = ParamEKF(SimplifiedModel(mu0=0.21, mu_r=0.02), get_scenario("daylight").light, h_max=0.05, noise=0.01,
                   bias=False)
    est = _truth_run(SimplifiedModel(), ekf)
    assert est[-1]["mu0"] == pytest.approx(0.14, rel=0.05)
    assert est[-1]["mu_r"] == pytest.approx(0.013, rel=0.15)


def test_a_non_finite_or_divergent_estimate_holds_the_last_good_one_and_counts_an_alarm():
    light = get_scenario("daylight").light
    ekf = ParamEKF(SimplifiedModel(), light, noise=0.01)
    for k in range(5):
        ekf.update(0.1 * k, 0.2, 0.02)
    good = ekf.good.copy()
    k = 1 + ekf.with_bias + ekf.with_slope  # where ln p starts in z
    ekf.z[k] = math.nan  # a non-finite parameter (however it came to be)
    ekf.update(0.5, 0.2, 0.02)
    assert ekf.alarms == 1 and np.array_equal(ekf.good, good) and np.all(np.isfinite(ekf.z))
    ekf.z[k] = ekf.prior[0] + 10.0  # far outside the box: held at its edge, which counts as divergence
    ekf.update(0.6, 0.2, 0.02)
    assert ekf.alarms == 2 and np.array_equal(ekf.good, good)
    assert all(math.isfinite(v) for v in ekf.estimates.values())


def test_the_mpc_never_feeds_nan_to_the_nlp(half_day):
    c = AdaptiveMPC(SimplifiedModel(), light=half_day, Ts=TS, horizon=3.0, every=1)
    seen = []
    solve = EconomicMPC._solve

    def spy(self, t, xi0, b):
        seen.append(self._extra_values().copy())
        return solve(self, t, xi0, b)

    c._solve = spy.__get__(c)
    for k in range(3):
        c.step(Sample(t=k * TS, y=0.2, y_ref=0.175, u_prev=None))
    c.estimator.z[:] = math.nan  # a poisoned estimator
    D = c.step(Sample(t=3 * TS, y=0.2, y_ref=0.175, u_prev=None))
    assert math.isfinite(D) and c.alarms >= 1
    assert all(np.all(np.isfinite(v)) for v in seen) and len(seen) == 4
    assert all(math.isfinite(getattr(c, f"est_{n}")) for n in c.names)


@pytest.mark.slow
def test_with_the_plants_parameters_it_plays_the_non_adaptive_mpc(half_day):
    """No noise, model = plant, no bias: the estimates stay at Table 1, and the NLP with ln K, ln Phi as
    parameters gives the moves of EconomicMPC's NLP with them as numbers (to IPOPT's tolerance)."""
    a = AdaptiveMPC(TakacheModel(), light=half_day, Ts=TS, horizon=6.0, every=1, estimator={"bias": False})
    e = EconomicMPC(half_day, TakacheModel(), Ts=TS, horizon=6.0, every=1)
    solver = a._warm
    ta = simulate(half_day, a, noise=0.0, Ts=TS)
    te = simulate(half_day, e, noise=0.0, Ts=TS)
    assert a._warm is solver  # built once, not per step
    assert a._warm.size1_in("p") == e._warm.size1_in("p") + 2
    np.testing.assert_allclose(ta.D, te.D, atol=1e-5)
    np.testing.assert_allclose(ta.extras["est_K"], PlantParams().K, rtol=1e-9)
    np.testing.assert_allclose(ta.extras["est_Phi"], PlantParams().Phi, rtol=1e-9)
    assert a.failures == 0 and a.alarms == 0


@pytest.mark.slow
def test_it_keeps_the_controller_protocol():
    c = AdaptiveMPC(SimplifiedModel(mu0=0.14), light=get_scenario("daylight"), Ts=0.1, horizon=1.0, every=5)
    check_controller(c, Ts=0.1)
    assert c.diagnostics == EconomicMPC.diagnostics + ("slope_est", "est_mu0", "est_mu_r")


def test_a_pickled_controller_is_small_and_restores_the_same_moves(half_day):
    c = AdaptiveMPC(SimplifiedModel(mu0=0.21), light=half_day, Ts=TS, horizon=2.0, every=2)
    for k in range(3):
        c.step(Sample(t=k * TS, y=0.17 + 0.002 * k, y_ref=0.175, u_prev=None))
    blob = pickle.dumps(c)
    assert len(blob) < 100_000
    twin = pickle.loads(blob)
    ys = 0.175 + 0.002 * np.sin(np.arange(3, 9))
    a = [c.step(Sample(t=k * TS, y=y, y_ref=0.175, u_prev=None)) for k, y in zip(range(3, 9), ys, strict=True)]
    b = [twin.step(Sample(t=k * TS, y=y, y_ref=0.175, u_prev=None)) for k, y in zip(range(3, 9), ys, strict=True)]
    assert a == b and twin.estimates == c.estimates
    c.reset()
    assert c.estimates == {"mu0": pytest.approx(0.21), "mu_r": pytest.approx(0.013)}
