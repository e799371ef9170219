"""The productivity-optimal setpoint map (Section III.B)."""

import numpy as np
import pytest

from pbrlab import SimplifiedModel, TakacheModel, optimal_setpoint

MODELS = [TakacheModel(), SimplifiedModel(), SimplifiedModel(mu0=0.21)]
Q0 = np.array([100.0, 250.0, 600.0, 1000.0])


@pytest.mark.parametrize("model", MODELS)
def test_setpoint_is_a_steady_state(model):
    sp = optimal_setpoint(model, Q0)
    np.testing.assert_allclose(model.growth_rate(sp.X, Q0), sp.D * sp.X, rtol=1e-14)
    np.testing.assert_allclose(sp.P, sp.D * sp.X, rtol=1e-15)
    assert np.all((sp.D > 0) & (sp.D <= 0.5))


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("h", [1e-3, 1e-5])
def test_setpoint_is_a_maximum(model, h):
    sp = optimal_setpoint(model, Q0)
    assert np.all(model.growth_rate(sp.X * (1 + h), Q0) < sp.P)
    assert np.all(model.growth_rate(sp.X * (1 - h), Q0) < sp.P)


def test_vectorized_equals_scalar_and_keeps_shape():
    m = TakacheModel()
    grid = optimal_setpoint(m, Q0.reshape(2, 2))
    assert grid.X.shape == (2, 2)
    for q, x in zip(Q0, grid.X.ravel()):
        assert float(optimal_setpoint(m, q).X) == pytest.approx(x, rel=1e-9)


def test_dilution_bound_is_respected():
    m = TakacheModel()
    free = optimal_setpoint(m, 600.0)
    capped = optimal_setpoint(m, 600.0, D_max=0.5 * float(free.D))
    assert float(capped.D) == pytest.approx(0.5 * float(free.D), rel=1e-9)
    assert float(capped.X) > float(free.X)  # the bound forces a denser culture


def grid_optimum(model, q0, D_min=0.0, D_max=0.5):
    """Reference by brute force: the best steady state on a fine grid of X."""
    X = np.linspace(1e-4, 40.0, 800_001)
    mu = model.specific_growth_rate(X, q0)
    P = np.where((mu >= D_min) & (mu <= D_max), mu * X, -np.inf)
    return X[np.argmax(P)], P.max()


@pytest.mark.parametrize("q0,kw", [(3000.0, {}), (5000.0, {}), (4000.0, {"D_max": 0.02}),
                                   (4000.0, {"D_min": 0.02}), (10000.0, {"D_max": 0.025})])
def test_photoinhibited_simplified_model_against_grid(q0, kw):
    # above G_bar = sqrt(K_I K_II) ~ 245 the Haldane term makes mu rise with X before it falls
    m = SimplifiedModel()
    sp = optimal_setpoint(m, q0, **kw)
    X_ref, P_ref = grid_optimum(m, q0, **kw)
    # the grid (spacing 5e-5) brackets the optimum; the optimizer may only do better than it
    assert float(sp.X) == pytest.approx(X_ref, abs=1e-4)
    assert P_ref <= float(sp.P) * (1 + 1e-12) and float(sp.P) == pytest.approx(P_ref, rel=1e-5)
    assert kw.get("D_min", 0.0) - 1e-12 <= float(sp.D) <= kw.get("D_max", 0.5) + 1e-12


def test_darkness_has_no_productive_steady_state():
    sp = optimal_setpoint(TakacheModel(), [0.0, 600.0])
    assert sp.X[0] == 0 and sp.D[0] == 0 and sp.P[0] == 0 and sp.X[1] > 0


def test_compensation_concentration_has_zero_growth():
    m = TakacheModel()
    sp = optimal_setpoint(m, Q0)
    np.testing.assert_allclose(m.specific_growth_rate(sp.X_max, Q0), 0.0, atol=1e-15)
    assert np.all(sp.X_max > sp.X)


@pytest.mark.parametrize("kw", [{"D_max": -1.0}, {"D_min": 0.4, "D_max": 0.3}, {"D_max": np.nan}])
def test_bad_bounds(kw):
    with pytest.raises(ValueError, match="D_m"):
        optimal_setpoint(TakacheModel(), 100.0, **kw)


def test_bad_q0():
    with pytest.raises(ValueError, match="q0"):
        optimal_setpoint(TakacheModel(), [100.0, -5.0])
