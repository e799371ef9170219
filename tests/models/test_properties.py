"""Property tests (hypothesis) of the light profile and the growth rate."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pbrlab import SimplifiedModel, TakacheModel

M = TakacheModel()
S = SimplifiedModel()
L = M.params.L

X_st = st.floats(0.0, 100.0)
q0_st = st.floats(0.0, 3000.0)


@given(X=st.floats(1e-6, 100.0), q0=st.floats(1e-3, 3000.0))
def test_irradiance_positive_and_decreasing(X, q0):
    z = np.linspace(0.0, L, 41)
    G = M.irradiance(z, X, q0)
    assert np.all(G > 0) or (np.all(G >= 0) and G[0] > 0)  # deep layers may underflow to 0
    assert np.all(np.diff(G) <= 0)
    assert G[0] > G[-1]


@given(q0=q0_st)
def test_irradiance_tends_to_q0_as_X_vanishes(q0):
    z = np.linspace(0.0, L, 11)
    G = M.irradiance(z, 1e-9, q0)
    np.testing.assert_allclose(G, q0, rtol=1e-6, atol=1e-12)


@given(q0=q0_st, eps=st.floats(1e-12, 1e-6))
def test_rate_continuous_at_zero_biomass(q0, eps):
    mu0 = M.specific_growth_rate(0.0, q0)
    # no jump between the X = 0 limit and the thin-culture branch: |dmu/dX| stays below
    # kappa L mu-scale ~ 1 h^-1 per kg/m3 here, so a jump of more than eps would show
    assert abs(M.specific_growth_rate(eps, q0) - mu0) <= 1.0 * eps
    assert abs(M.growth_rate(eps, q0) / eps - mu0) <= 1.0 * eps


@settings(max_examples=200)
@given(X=X_st, q0=q0_st)
def test_rates_are_finite(X, q0):
    for model in (M, S):
        assert np.isfinite(model.growth_rate(X, q0))
        assert np.isfinite(model.specific_growth_rate(X, q0))


@given(X=st.floats(0.0, 50.0), q0=q0_st)
def test_rate_bounded_by_back_and_front_light(X, q0):
    # J_O2 increases with G (both terms of eq. 4 do), so the depth average lies between
    # J_O2 at the back face z = L and at the lit face z = 0.
    G = M.irradiance(np.array([0.0, L]), X, q0)
    mean = M.mean_oxygen_rate(X, q0)
    lo, hi = M.local_oxygen_rate(G[1], q0), M.local_oxygen_rate(G[0], q0)
    slack = 1e-13 * max(abs(hi), abs(lo))
    assert lo - slack <= mean <= hi + slack
