"""The plant: closed-form depth average against quadrature and limits of eq. (4)-(5)."""

import dataclasses

import numpy as np
import pytest

from pbrlab import PlantParams, TakacheModel
from pbrlab.models import light

M = TakacheModel()
P = M.params


def printed_irradiance(z, X, q0):
    """Eq. (5) exactly as printed (overflows for large delta L; fine for moderate X)."""
    kappa, alpha = light.two_flux_constants(q0, P)
    d = X * kappa
    num = (1 + alpha) * np.exp(d * (P.L - z)) - (1 - alpha) * np.exp(-d * (P.L - z))
    den = (1 + alpha) ** 2 * np.exp(d * P.L) - (1 - alpha) ** 2 * np.exp(-d * P.L)
    return 2 * q0 * num / den


@pytest.mark.filterwarnings("ignore::scipy.integrate.IntegrationWarning")
def test_closed_form_matches_quad_on_grid():
    # Reference: scipy.integrate.quad of eq. (4) over z at epsrel 1e-13 (issue 2).
    X = np.geomspace(1e-4, 20.0, 9)[:, None]
    q0 = np.array([1.0, 10.0, 60.0, 150.0, 600.0, 1000.0, 2000.0])[None, :]
    exact = M.mean_oxygen_rate(X, q0)
    ref = M.mean_oxygen_rate_quadrature(X, q0, method="quad")
    err = np.abs(exact - ref)
    tiny = np.abs(ref) < 1e-6  # below 1e-6 mol/kg/s relative error is judged in absolute terms
    assert np.all(err[~tiny] <= 1e-10 * np.abs(ref[~tiny]))
    assert np.all(err[tiny] <= 1e-16)
    assert (~tiny).sum() > 50


def test_gauss_legendre_converges_to_closed_form():
    X, q0 = np.array([0.05, 0.4, 2.0]), np.array([100.0, 600.0, 1000.0])
    exact = M.mean_oxygen_rate(X, q0)
    errs = [np.max(np.abs(M.mean_oxygen_rate_quadrature(X, q0, "gauss", n) / exact - 1))
            for n in (4, 16, 64)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 1e-12


def test_darkness_is_respiration_only():
    # eq. (4) with G = 0 everywhere: J_O2 = -J_NADH2/nu (K_R/K_R) = -J_resp
    X = np.array([0.0, 1e-6, 0.3, 5.0, 100.0])
    np.testing.assert_allclose(M.mean_oxygen_rate(X, 0.0), -P.J_resp, rtol=1e-14)


def test_thin_culture_sees_uniform_light():
    # X -> 0: G(z) = q0 everywhere, so <J_O2> = J_O2(G = q0)
    q0 = np.array([0.0, 1.0, 100.0, 600.0, 3000.0])
    np.testing.assert_allclose(M.mean_oxygen_rate(0.0, q0), M.local_oxygen_rate(q0, q0), rtol=1e-14)


def test_irradiance_matches_printed_formula():
    z = np.linspace(0, P.L, 11)[:, None]
    X = np.array([0.01, 0.4, 3.0])
    q0 = 600.0
    np.testing.assert_allclose(M.irradiance(z, X, q0), printed_irradiance(z, X, q0), rtol=1e-12)


def test_units_of_the_growth_rate():
    # By hand from Table 1 in a thin culture (X -> 0), where the light is q0 at every depth and the
    # depth average of eq. (3) is eq. (4) at G = q0: Ea(600) = 337 - 28 ln 600 = 157.88597 m^2/kg,
    # J_O2 = 0.8 * 120/720 * 1.12e-7 mol/µmol * 157.88597 m^2/kg * 600 µmol/m^2/s - 3.19e-4 * 6/606
    #      = 1.4114999e-3 mol/kg/s, and eq. (2): mu = J_O2 * 0.024 kg/mol / 1.183 * 3600 s/h = 0.10308841 h^-1.
    assert M.specific_growth_rate(0.0, 600.0) == pytest.approx(0.10308841, rel=1e-7)
    assert M.growth_rate(1e-9, 600.0) == pytest.approx(0.10308841e-9, rel=1e-7)  # r_X = mu X [kg m^-3 h^-1]
    # a plausible specific growth rate for C. reinhardtii: 0.05..0.15 h^-1 at low X
    assert 0.05 < M.specific_growth_rate(1e-3, 600.0) < 0.15


def test_optics_use_natural_log_and_hold_outside_fit():
    Ea, Es = light.optical_properties(np.array([100.0, 1000.0]), P)
    np.testing.assert_allclose(Ea, 337 - 28 * np.log([100.0, 1000.0]))
    assert 207 < Ea[0] < 209 and 143 < Ea[1] < 145
    Ea_out, _ = light.optical_properties(np.array([0.0, 50.0, 5000.0]), P)
    np.testing.assert_array_equal(Ea_out, [Ea[0], Ea[0], Ea[1]])


def test_broadcasting_shapes():
    r = M.growth_rate(np.ones((3, 1)), np.ones((1, 4)) * 500)
    assert r.shape == (3, 4)
    assert M.irradiance(np.zeros((2, 1, 1)), np.ones((3, 1)), np.ones(4)).shape == (2, 3, 4)


@pytest.mark.parametrize("field,value", [("K", -1.0), ("L", 0.0), ("b", 1.5), ("Phi", float("nan")),
                                         ("rho_m", float("inf")), ("q0_fit_max", 10.0)])
def test_bad_parameters_raise_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(PlantParams(), **{field: value})


def test_fit_giving_negative_absorption_is_rejected():
    with pytest.raises(ValueError, match="Ea"):
        TakacheModel(Ea_intercept=100.0)


@pytest.mark.parametrize("X,q0", [(-0.1, 100.0), (0.1, -1.0), (np.nan, 100.0), (0.1, np.inf)])
def test_bad_state_raises(X, q0):
    with pytest.raises(ValueError):
        M.growth_rate(X, q0)


def test_model_overrides():
    assert TakacheModel(K=100.0).params.K == 100.0
    assert TakacheModel(K=100.0).growth_rate(0.3, 500) != M.growth_rate(0.3, 500)
