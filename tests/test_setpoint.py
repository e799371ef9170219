"""The productivity-optimal setpoint map (Section III.B)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pbrlab import SimplifiedModel, TakacheModel, optimal_setpoint
from pbrlab.models import Q0_MAX, X_MAX

MODELS = [TakacheModel(), SimplifiedModel(), SimplifiedModel(mu0=0.21)]
Q0 = np.array([100.0, 250.0, 600.0, 1000.0])


@pytest.mark.parametrize("model", MODELS)
def test_setpoint_is_a_steady_state(model):
    # independent of the map's arithmetic: an adaptive ODE solver started at X* with the pump at D*
    # stays at X* (the optimum lies on the falling side of mu, where the steady state is stable)
    sp = optimal_setpoint(model, Q0)
    assert np.all((sp.D > 0) & (sp.D <= 0.5))
    for q, X, D in zip(Q0, sp.X, sp.D):
        sol = solve_ivp(lambda t, x, q=q, D=D: model.growth_rate(x, q) - D * x, (0.0, 100.0), [X], method="DOP853",
                        rtol=1e-12, atol=1e-15, dense_output=False)
        assert sol.success
        np.testing.assert_allclose(sol.y[0], X, rtol=1e-9)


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


def grid_reference(model, q0, D_min=0.0, D_max=0.5):
    """Best steady state by brute force over the whole domain: r_X = mu X on 200,001 log-spaced X in
    [1e-6, X_MAX] (relative spacing 1.2e-4) and X = 0, kept where D_min <= mu <= D_max; (0, 0) if no
    culture grows there."""
    X = np.concatenate(([0.0], np.logspace(-6.0, np.log10(X_MAX), 200_001)))
    mu = model.specific_growth_rate(X, q0)
    P = np.where((mu >= D_min) & (mu <= D_max), mu * X, -np.inf)
    i = int(np.argmax(P))
    return (X[i], P[i]) if P[i] > 0 else (0.0, 0.0)


EDGE_Q0 = [0.0, 1e-320, 1e-3, 1.0, 50.0, 100.0, 600.0, 1000.0, 1e4, 1e5, Q0_MAX]


@pytest.mark.parametrize("model", MODELS, ids=["plant", "simplified", "simplified-mu0-0.21"])
def test_every_q0_of_the_domain_against_a_grid(model):
    # q0 = 0 up to Q0_MAX, subnormal light included: a result everywhere, the grid's best steady state
    sp = optimal_setpoint(model, EDGE_Q0)
    assert np.all(np.isfinite(sp.X) & np.isfinite(sp.D) & np.isfinite(sp.P) & np.isfinite(sp.X_max))
    for q, X, D, P in zip(EDGE_Q0, sp.X, sp.D, sp.P):
        X_ref, P_ref = grid_reference(model, q)
        if P_ref == 0.0:  # no culture can be kept
            assert X == D == P == 0.0, q
            continue
        assert P_ref <= P * (1 + 1e-12), q  # the optimizer may only do better than the grid
        assert P == pytest.approx(P_ref, rel=1e-6), q
        assert X == pytest.approx(X_ref, rel=1e-3), q
        assert 0.0 < D <= 0.5


def test_no_culture_in_the_dark_for_either_model():
    for model in (TakacheModel(), SimplifiedModel()):
        sp = optimal_setpoint(model, [0.0, 1e-320])
        assert np.all(sp.X == 0) and np.all(sp.D == 0) and np.all(sp.P == 0) and np.all(sp.X_max == 0)


def test_the_better_end_when_D_min_binds():
    # mu0 = 0.07 with D_min = 0.02: r_X grows up to the compensation concentration, where D = D_min
    m = SimplifiedModel(mu0=0.07)
    sp = optimal_setpoint(m, 600.0, D_min=0.02)
    X_ref, P_ref = grid_reference(m, 600.0, D_min=0.02)
    assert float(sp.X) == pytest.approx(X_ref, rel=1e-3) and float(sp.D) == pytest.approx(0.02, rel=1e-9)
    assert P_ref <= float(sp.P) * (1 + 1e-12) and float(sp.P) == pytest.approx(P_ref, rel=1e-3)


@pytest.mark.parametrize("q0", [Q0_MAX * (1 + 1e-15), 1e7, np.inf])
def test_light_above_the_domain_is_one_clear_line(q0):
    with pytest.raises(ValueError, match=r"^q0 must be finite and in \[0, 1e\+06\] µmol m\^-2 s\^-1, got ") as exc:
        optimal_setpoint(SimplifiedModel(), [600.0, q0])
    assert "\n" not in str(exc.value)
