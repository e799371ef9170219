"""The compensation irradiance, the gamma = 1 biomass and the back-light rule's productivity against X*(q0).

Every reference value is computed here from the paper's printed formulas and Table 1 values (eq. 2-5),
independently of pbrlab: J_O2(G) of eq. (4) and its root by brentq; the printed two-flux profile of
eq. (5) (with exp(+delta (L - z))) and the X where it gives G_c at z = L by brentq; the productivity
r_X = <J_O2> M_x X / nu_O2-X by Gauss-Legendre quadrature of eq. (3) over depth, its maximum over X by
bounded Brent.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq, minimize_scalar

from pbrlab import TakacheModel
from pbrlab.light_value import backlight_setpoint
from pbrlab.models.backlight import back_irradiance, backlight_biomass, compensation_irradiance

# Table 1 of the paper ("log" read as the natural logarithm, as PlantParams documents)
L, b, K, K_R, PHI, J_RESP, NU, M_X, RHO = 0.05, 0.08, 120.0, 6.0, 1.12e-7, 3.19e-4, 1.183, 24e-3, 0.8
LIGHTS = (100.0, 600.0, 1000.0)


def Ea(q0):
    return -28.0 * math.log(q0) + 337.0


def Es(q0):
    return 28.9 * math.log(q0) + 708.0


def J(G, q0):  # eq. (4) [mol kg^-1 s^-1]
    return RHO * K / (K + G) * PHI * Ea(q0) * G - J_RESP * K_R / (K_R + G)


def G_printed(z, X, q0):  # eq. (5) as printed
    a = math.sqrt(Ea(q0) / (Ea(q0) + 2 * b * Es(q0)))
    d = X * math.sqrt(Ea(q0) * (Ea(q0) + 2 * b * Es(q0)))
    return 2 * q0 * ((1 + a) * np.exp(d * (L - z)) - (1 - a) * np.exp(-d * (L - z))) / (
        (1 + a) ** 2 * math.exp(d * L) - (1 - a) ** 2 * math.exp(-d * L))


NODES, WEIGHTS = np.polynomial.legendre.leggauss(400)


def r_X(X, q0):  # eq. (2)-(3) [kg m^-3 h^-1]
    z = 0.5 * L * (NODES + 1)
    mean_J = 0.5 * float(np.dot(WEIGHTS, J(G_printed(z, X, q0), q0)))
    return mean_J * M_X * X / NU * 3600.0


def G_c_ref(q0):
    return brentq(J, 1e-9, q0, args=(q0,), xtol=1e-14, rtol=1e-15)


def X_gamma_ref(q0):
    g = G_c_ref(q0)
    return brentq(lambda X: G_printed(L, X, q0) - g, 1e-6, 20.0, xtol=1e-15, rtol=1e-15)


def P_opt_ref(q0):  # the best steady state: the maximum of r_X over X (D = mu stays in [0, 0.5] here)
    res = minimize_scalar(lambda X: -r_X(X, q0), bounds=(0.05, 2.0), method="bounded",
                          options={"xatol": 1e-9})
    return -res.fun


@pytest.mark.parametrize("q0", LIGHTS)
def test_compensation_irradiance_is_the_root_of_the_local_rate(q0):
    g = float(compensation_irradiance(q0))
    assert g == pytest.approx(G_c_ref(q0), rel=1e-12)
    assert J(0.999 * g, q0) < 0.0 < J(1.001 * g, q0)  # the sign changes there


def test_compensation_irradiance_broadcasts_and_has_its_limits():
    q = np.array([[100.0, 600.0], [1000.0, 300.0]])
    G = compensation_irradiance(q)
    assert G.shape == (2, 2)
    np.testing.assert_allclose(G, np.vectorize(G_c_ref)(q), rtol=1e-12)
    assert float(compensation_irradiance(600.0, TakacheModel(J_resp=0.0))) == 0.0  # no respiration
    assert math.isinf(float(compensation_irradiance(600.0, TakacheModel(rho_m=0.0))))  # no photosynthesis
    # the acclimated absorption falls with q0, so more light is needed to compensate respiration
    assert np.all(np.diff(compensation_irradiance([100.0, 300.0, 600.0, 1000.0])) > 0)


@pytest.mark.parametrize("q0", LIGHTS)
def test_the_gamma_one_biomass_puts_the_back_light_at_compensation(q0):
    X = float(backlight_biomass(q0))
    assert X == pytest.approx(X_gamma_ref(q0), rel=1e-10)
    assert float(back_irradiance(X, q0)) == pytest.approx(G_c_ref(q0), rel=1e-10)
    assert float(back_irradiance(X, q0)) == pytest.approx(G_printed(L, X, q0), rel=1e-12)


def test_a_chosen_back_light_and_the_ends():
    # G(L) = 50 at q0 = 600: the printed profile at the X returned
    X = float(backlight_biomass(600.0, G_back=50.0))
    assert G_printed(L, X, 600.0) == pytest.approx(50.0, rel=1e-12)
    assert math.isnan(float(backlight_biomass(600.0, G_back=600.0)))  # no culture transmits all the light
    assert math.isinf(float(backlight_biomass(600.0, G_back=0.0)))
    assert float(back_irradiance(0.0, 600.0)) == pytest.approx(600.0, rel=1e-14)  # no culture: q0 at the back


def test_bad_arguments_are_refused_by_name():
    with pytest.raises(ValueError, match="q0"):
        compensation_irradiance(-1.0)
    with pytest.raises(TypeError, match="q0"):
        compensation_irradiance(True)
    with pytest.raises(TypeError, match="plant"):
        backlight_biomass(600.0, plant="Table 1")
    with pytest.raises(ValueError, match="G_back"):
        backlight_biomass(600.0, G_back=-1.0)
    with pytest.raises(ValueError, match="X"):
        back_irradiance(-0.1, 600.0)
    with pytest.raises(ValueError, match="q0"):
        backlight_setpoint(0.0)


def test_the_back_light_rule_is_within_a_fraction_of_a_percent_of_the_optimum():
    s = backlight_setpoint(LIGHTS)
    for i, q0 in enumerate(LIGHTS):
        P_gamma = r_X(X_gamma_ref(q0), q0)
        assert s.P[i] == pytest.approx(P_gamma, rel=1e-9)
        assert s.P_opt[i] == pytest.approx(P_opt_ref(q0), rel=1e-9)
        assert s.ratio[i] == pytest.approx(P_gamma / P_opt_ref(q0), rel=1e-9)
        assert s.D[i] == pytest.approx(P_gamma / X_gamma_ref(q0), rel=1e-9)  # D = mu at the steady state
    assert s.attainable.all()
    # the rule loses less than 0.3 % at each light, and the optimum keeps a thin dark zone (X* > X_gamma)
    assert np.all(s.ratio > 0.997) and np.all(s.ratio < 1.0) and np.all(s.X_opt > s.X)


def test_over_a_range_of_light():
    q = np.geomspace(100.0, 1000.0, 5)
    s = backlight_setpoint(q)
    ref = np.array([r_X(X_gamma_ref(x), x) / P_opt_ref(x) for x in q])
    np.testing.assert_allclose(s.ratio, ref, rtol=1e-9)
    # the productivity at gamma = 1 by scipy's adaptive quadrature at one light, a second reference
    q0, X = 600.0, X_gamma_ref(600.0)
    mean_J = quad(lambda z: J(G_printed(z, X, q0), q0), 0.0, L, epsabs=0.0, epsrel=1e-12, limit=200)[0] / L
    assert float(backlight_setpoint(q0).P) == pytest.approx(mean_J * M_X * X / NU * 3600.0, rel=1e-9)


def test_the_back_light_is_the_one_formula_of_g_at_z_equals_l():
    """Review 4 finding 5: back_irradiance and light.irradiance(z = L) were two formulas of eq. (5), apart by up to
    7e-14; both are now pbrlab.models.light.local_irradiance, hence equal bit for bit."""
    from pbrlab.models import light

    p = TakacheModel().params
    X = np.linspace(0.0, 5.0, 101)[:, None]
    q0 = np.array([0.0, 1.0, 50.0, 333.3, 1000.0, 2500.0])[None, :]
    np.testing.assert_array_equal(back_irradiance(X, q0), light.irradiance(p.L, X, q0, p))
