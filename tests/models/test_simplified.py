"""The simplified model of eqs. (12)-(13), Table 2."""

import numpy as np
import pytest
from scipy import integrate

from pbrlab import SimplifiedModel, SimplifiedParams

S = SimplifiedModel()
p = S.params


def test_table2_defaults():
    assert (p.mu0, p.mu_r, p.alpha_hat, p.Ea_hat, p.K_I, p.K_II) == (0.14, 0.013, 0.71, 151, 120, 500)


@pytest.mark.parametrize("X,q0", [(1e-5, 100.0), (0.17, 100.0), (0.38, 600.0), (5.0, 1000.0)])
def test_mean_light_matches_quadrature(X, q0):
    k = (1 + p.alpha_hat) / (2 * p.alpha_hat) * p.Ea_hat
    ref, _ = integrate.quad(lambda z: q0 * np.exp(-k * X * z), 0, p.L, epsabs=0, epsrel=1e-13)
    assert S.mean_light(X, q0) == pytest.approx(ref / p.L, rel=1e-12)


def test_thin_culture_rate_is_haldane_at_q0():
    q0 = np.array([0.0, 50.0, 120.0, 600.0])
    expected = p.mu0 * q0 / (p.K_I + q0 + q0**2 / p.K_II) - p.mu_r
    np.testing.assert_allclose(S.specific_growth_rate(0.0, q0), expected, rtol=1e-14)


def test_mu0_override_scales_growth_term():
    G = S.mean_light(0.3, 600.0)
    h = G / (p.K_I + G + G * G / p.K_II)
    assert SimplifiedModel(mu0=0.21).specific_growth_rate(0.3, 600.0) == pytest.approx(0.21 * h - p.mu_r)


@pytest.mark.parametrize("field,value", [("mu0", -0.1), ("alpha_hat", 0.0), ("alpha_hat", 1.2),
                                         ("K_II", 0.0), ("Ea_hat", float("nan"))])
def test_bad_parameters(field, value):
    with pytest.raises(ValueError, match=field):
        SimplifiedParams(**{field: value})
