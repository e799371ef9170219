"""The CasADi rate of pbrlab.optimal.rate against the compiled one of pbrlab.models.kernels, over the whole domain."""

import casadi as ca
import numpy as np
import pytest

from pbrlab.models import Q0_MAX, X_MAX, SimplifiedModel, TakacheModel, kernels
from pbrlab.optimal import rate

X = np.concatenate([[0.0, 1e-300, 1e-12, 1e-6, 19.0 / 0.05 / 200.0], np.geomspace(1e-4, X_MAX, 240), [X_MAX]])
Q = np.concatenate([[0.0, 1e-10, 1e-3, 1.0, 99.9, 100.0, 100.1, 600.0, 999.0, 1000.0, 1001.0, Q0_MAX],
                    np.geomspace(1e-2, Q0_MAX, 50)])
MODELS = [TakacheModel(), TakacheModel(q0_fit_min=50.0, K=100.0), SimplifiedModel(), SimplifiedModel(mu0=0.07),
          SimplifiedModel(mu0=0.21)]


def _terms(P, x, q):
    """|growth term| + |respiration term| of mu, each from the compiled kernel (the scale of the difference mu)."""
    A, B = P.copy(), P.copy()
    if P[0] == kernels.TAKACHE:
        A[kernels.P_C2], B[kernels.P_C1] = 0.0, 0.0
    else:
        A[kernels.M_MUR], B[kernels.M_MU0] = 0.0, 0.0
    return np.abs(kernels.mu_ufunc(x, q, A)) + np.abs(kernels.mu_ufunc(x, q, B))


@pytest.mark.parametrize("model", MODELS, ids=lambda m: f"{type(m).__name__}")
def test_casadi_rate_matches_compiled(model):
    """|mu_casadi - mu_compiled| <= 1e-13 (|growth term| + |respiration term|) on the whole grid, and <= 1e-13 |mu|
    where |mu| >= 1e-2 of that sum.

    mu is the difference of the two terms (:func:`_terms`): where they cancel (near the compensation
    point) mu itself is small and only the scale of the terms bounds a rounding difference; the tolerance
    is relative to their sum there, plainly relative to mu elsewhere.
    """
    x, q = (a.ravel() for a in np.meshgrid(X, Q))
    P = model.packed
    got = np.array(rate.mu_function(P)(x[None, :], q[None, :])).ravel()
    want = kernels.mu_ufunc(x, q, P)
    assert np.all(np.isfinite(got)) and np.all(np.isfinite(want))
    scale = _terms(P, x, q)
    # mu is a difference of two terms: where they cancel only their scale is meaningful; elsewhere plain relative
    assert np.max(np.abs(got - want) / scale) <= 1e-13
    well = np.abs(want) >= 1e-2 * scale
    assert np.max(np.abs(got - want)[well] / np.abs(want[well])) <= 1e-13


@pytest.mark.parametrize("model", [TakacheModel(), SimplifiedModel()], ids=["plant", "simplified"])
def test_casadi_derivative_is_finite_and_matches_a_difference(model):
    """d mu / dX of the graph is finite on both branches (no nan leaks from the discarded one) and right."""
    Xs, qs = ca.SX.sym("X"), ca.SX.sym("q")
    f = ca.Function("d", [Xs, qs], [ca.jacobian(rate.mu(Xs, qs, model.packed), Xs)])
    x, q = (a.ravel() for a in np.meshgrid(np.geomspace(1e-3, 50.0, 60), [0.0, 100.0, 600.0, 1000.0, 5000.0]))
    d = np.array(f(x[None, :], q[None, :])).ravel()
    assert np.all(np.isfinite(d))
    e = 1e-5  # central difference in ln X: X dmu/dX [h^-1] to ~1e-10 (truncation) and ~1e-11 h^-1 (rounding)
    P = model.packed
    fd = (kernels.mu_ufunc(x * np.exp(e), q, P) - kernels.mu_ufunc(x * np.exp(-e), q, P)) / (2 * e)
    assert np.allclose(x * d, fd, rtol=1e-6, atol=1e-9)


def test_bad_packed_vector_is_one_line():
    with pytest.raises(ValueError, match="packed model"):
        rate.mu(1.0, 1.0, np.zeros(3))
