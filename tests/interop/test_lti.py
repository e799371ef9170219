"""python-control interop: the nlsys against pbrlab's rate and simulator, the linearized loops and their margins."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from pbrlab import (
    LinearizingController,
    ModelFreeController,
    PIController,
    SimplifiedModel,
    TakacheModel,
    optimal_setpoint,
    simulate,
)
from pbrlab.control import Bounds, Sample
from pbrlab.interop import lti
from pbrlab.models import X_MAX
from pbrlab.scenarios import Scenario, StepProfile

MODELS = [TakacheModel(), TakacheModel(K=100.0), SimplifiedModel(), SimplifiedModel(mu0=0.21)]


def richardson(f, x, h):
    """df/dx by the 4th-order central difference (error ~ h^4 f^(5) / 30)."""
    return (8.0 * (f(x + h) - f(x - h)) - (f(x + 2 * h) - f(x - 2 * h))) / (12.0 * h)


@pytest.mark.parametrize("model", MODELS, ids=["plant", "plant K=100", "simplified", "simplified mu0=0.21"])
@pytest.mark.parametrize("q0", [150.0, 300.0, 600.0, 900.0])
@pytest.mark.parametrize("scale", [0.5, 1.0, 1.5])
def test_linearization_matches_finite_differences_of_the_rate(model, q0, scale):
    Xs = float(optimal_setpoint(model, q0).X)
    X = scale * Xs
    lin = lti.linearize(model, q0, X)
    D = float(model.specific_growth_rate(X, q0))
    A_ref = richardson(lambda x: float(model.growth_rate(x, q0)), X, 1e-4) - D
    B_ref = richardson(lambda q: float(model.growth_rate(X, q)), q0, 1e-1)
    assert lin.A[0, 0] == pytest.approx(A_ref, rel=1e-6)
    assert lin.B[0, 1] == pytest.approx(B_ref, rel=1e-6)
    assert lin.B[0, 0] == pytest.approx(-X, rel=1e-12)  # D enters as -D X
    G = lti.transfer_function(model, q0, X)
    assert float(np.real(G(0))) == pytest.approx(X / A_ref, rel=1e-6)  # -X / (0 - A)
    if scale == 1.0:  # at the optimum dr_X/dX = 0: the pole is -D*
        assert lin.A[0, 0] == pytest.approx(-D, rel=1e-5, abs=1e-9)


class ConstantD:
    """A controller that always asks for the same D [h^-1]."""

    def __init__(self, D):
        self.D = D

    def reset(self):
        pass

    def step(self, sample):
        return self.D


@pytest.mark.parametrize("model, D", [(TakacheModel(), 0.03), (TakacheModel(K=140.0), 0.0), (SimplifiedModel(), 0.05)])
def test_nlsys_open_loop_matches_simulate(model, D):
    # light-step's light: 600 until 30 h, 100 after; python-control (DOP853, rtol 1e-11) on each constant-light piece
    sys_ = lti.nonlinear_system(model)
    sc = Scenario("open-loop", 1, StepProfile((600.0, 100.0), (30.0,)), StepProfile((0.38,)), X0=0.17, duration=50.0)
    tr = simulate(sc, ConstantD(D), plant=model, noise=0.0)
    kw = {"solve_ivp_method": "DOP853", "solve_ivp_kwargs": {"rtol": 1e-11, "atol": 1e-14}}
    X, x0 = [], [0.17]
    for t0, t1, q in ((0.0, 30.0, 600.0), (30.0, 50.0, 100.0)):
        T = tr.t[(tr.t >= t0 - 1e-9) & (tr.t <= t1 + 1e-9)]
        resp = control.input_output_response(sys_, T, np.vstack([np.full(T.size, D), np.full(T.size, q)]), x0, **kw)
        out = np.asarray(resp.outputs).reshape(-1)
        X.append(out[:-1] if t1 < 50.0 else out)  # the piece's end is the next piece's start
        x0 = [out[-1]]
    # pbrlab's RK4 in ln X is within 1e-8 of solve_ivp at rtol 1e-11 (pbrlab.simulate's documented accuracy)
    np.testing.assert_allclose(np.concatenate(X), tr.X, rtol=1e-8, atol=0)


def test_perfect_model_law_has_the_closed_loop_pole_of_its_design():
    # with the plant itself as the law's model, dX/dt linearizes to -lam dX: the sampled loop's pole is
    # z = 1 - lam (exp(A Ts) - 1) / A (A = dr_X/dX - D at the equilibrium X = y_ref), and L(z) = k / (z - Phi)
    # crosses the negative real axis at z = -1 only: gain margin (1 + Phi) / k
    q0, y_ref, lam, Ts = 600.0, 0.38, 1.0, 0.1
    lp = lti.model_based_loop(q0, y_ref, model=TakacheModel(), lam=lam, Ts=Ts)
    assert lp.X == pytest.approx(y_ref, rel=1e-12)
    A = float(lti.linearize(TakacheModel(), q0, y_ref).A[0, 0])
    Phi = math.exp(A * Ts)
    assert np.abs(lp.closed_loop_poles) == pytest.approx([abs(1.0 - lam * (Phi - 1.0) / A)], rel=1e-6)
    k = float(np.real(np.squeeze(lp.loop_gain(1e6)))) * 1e6  # L(z) ~ k / z for large z
    m = lp.margins()
    assert m["gain_margin"] == pytest.approx((1.0 + Phi) / k, rel=1e-6) and m["stable"]


def difference_response(lp, dy0, n):
    """dX_k of the linear loop from dX_0 = dy0: plant x+ = Phi x + Gamma u, controller by its difference equation."""
    (gn,), (gd,) = lp.plant.num, lp.plant.den
    Gamma, Phi = gn[0][-1] / gd[0][0], -gd[0][1] / gd[0][0]
    num, den = (np.atleast_1d(np.squeeze(v)) for v in (lp.controller.num, lp.controller.den))
    num = np.concatenate([np.zeros(den.size - num.size), num])
    x, u = np.zeros(n + 1), np.zeros(n + 1)
    x[0] = dy0
    for k in range(n + 1):
        acc = sum(num[p] * x[k - p] for p in range(num.size) if k - p >= 0)
        acc -= sum(den[p] * u[k - p] for p in range(1, den.size) if k - p >= 0)
        u[k] = acc / den[0]
        if k < n:
            x[k + 1] = Phi * x[k] + Gamma * u[k]
    return x


@pytest.mark.parametrize("kind", ["model-based", "pi"])
def test_linearized_loop_predicts_the_nonlinear_closed_loop(kind):
    q0, y_ref = 600.0, 0.38
    if kind == "model-based":
        lp = lti.model_based_loop(q0, y_ref, model=SimplifiedModel(mu0=0.07))
        make = lambda: LinearizingController(SimplifiedModel(mu0=0.07))  # noqa: E731
    else:
        lp = lti.pi_loop(q0, y_ref)
        make = lambda: PIController(D_init=lp.D)  # noqa: E731  (the integral starts at the equilibrium)
    errs = []
    for delta in (2e-3, 1e-3):
        sc = Scenario("near", 1, StepProfile((q0,)), StepProfile((y_ref,)), X0=lp.X * (1 + delta), duration=20.0)
        dX = simulate(sc, make(), noise=0.0).X - lp.X
        lin = difference_response(lp, lp.X * delta, dX.size - 1)
        errs.append(np.max(np.abs(dX - lin)) / np.max(np.abs(lin)))
    assert errs[1] < 1e-3  # relative to the deviation: below delta = 1e-3 (an O(delta) second-order term)
    assert 1.8 < errs[0] / errs[1] < 2.2  # the absolute error is second order: halving delta quarters it


def test_ip_transfer_function_is_the_controllers_difference_equation():
    # with a full window and no saturation the iP is linear: den(z) D = num(z) y + const, D its own outputs
    lp = lti.ip_loop(600.0, 0.38)
    num, den = (np.atleast_1d(np.squeeze(v)) for v in (lp.controller.num, lp.controller.den))
    c = ModelFreeController(D_init=0.05)
    k = np.arange(120)
    y = 0.38 * (1.0 + 1e-3 * np.sin(0.3 * k) + 5e-4 * np.cos(1.1 * k))
    D = np.array([c.step(Sample(t=0.1 * j, y=float(y[j]), y_ref=0.38)) for j in k])
    assert np.all((D > 0.0) & (D < 0.5))  # never saturated
    n = den.size - 1
    const = [den @ D[j - np.arange(n + 1)] - num @ y[j - np.arange(num.size)] for j in range(2 * n, k.size)]
    assert np.ptp(const) < 1e-12
    assert np.polyval(den, 1.0) == pytest.approx(0.0, abs=1e-12)  # the estimator makes an integrator


@pytest.mark.parametrize("make", [lambda: lti.model_based_loop(600.0, 0.38), lambda: lti.pi_loop(100.0, 0.17),
                                  lambda: lti.ip_loop(600.0, 0.38)], ids=["model-based", "pi", "model-free"])
def test_margins_are_where_the_loop_loses_stability(make):
    lp = make()
    m = lp.margins()
    assert m["stable"] and 1.0 < m["gain_margin"] < math.inf
    assert lp.stable_with_gain(m["gain_margin"] * (1 - 1e-4)) and not lp.stable_with_gain(m["gain_margin"] * (1 + 1e-4))
    # the phase margin, evaluated independently of python-control: |L| = 1 and 180 + arg L at the gain crossover
    z = np.exp(1j * m["w_gain_crossover"] * 0.1)
    num, den = (np.atleast_1d(np.squeeze(v)) for v in (lp.loop_gain.num, lp.loop_gain.den))
    L = np.polyval(num, z) / np.polyval(den, z)
    assert abs(L) == pytest.approx(1.0, rel=1e-6)
    assert 180.0 + math.degrees(np.angle(L)) == pytest.approx(m["phase_margin_deg"], abs=1e-4)


def test_margins_table_for_the_papers_tunings():
    rows = lti.margins_table()
    assert len(rows) == len(lti.SETPOINTS) * (len(lti.MODEL_MU0) + 2)
    assert all(r["stable"] and r["gain_margin"] > 1.0 and r["phase_margin_deg"] > 0.0 for r in rows)
    pi = [r for r in rows if r["loop"] == "pi"]
    assert all(r["X"] == r["y_ref"] for r in pi)  # integral action: no offset
    mb = [r for r in rows if r["loop"] == "model-based" and r["setpoint"] == lti.SETPOINTS[0][0]]
    assert [r["tuning"]["model.mu0"] for r in mb] == list(lti.MODEL_MU0)
    assert mb[0]["X"] > mb[2]["X"]  # a slower model under-predicts growth and over-harvests less: offset sign


def test_ip_margins_over_window_and_gain():
    g = lti.ip_margins(windows=(2, 15), Kps=(1.0, 5.0, 20.0))
    assert g["stable"].shape == (2, 3)
    assert g["stable"][:, :2].all()
    assert not g["stable"][:, 2].any()  # Kp Ts = 2: the error dynamics e+ = (1 - Kp Ts) e sit on the unit circle


@pytest.mark.parametrize("model, q0, X", [
    (TakacheModel(), 600.0, 1e-2), (TakacheModel(), 600.0, 1e-3), (TakacheModel(), 600.0, 1e-5),
    (SimplifiedModel(), 600.0, 1e-2), (SimplifiedModel(), 600.0, 1e-5),
    (SimplifiedModel(mu0=0.21), 1e6, 0.99 * X_MAX),  # mu(X, 1e6) > 0 up to X_MAX: a steady state near the edge
], ids=["plant 1e-2", "plant 1e-3", "plant 1e-5", "simplified 1e-2", "simplified 1e-5", "simplified near X_MAX"])
def test_linearization_is_accurate_for_thin_and_dense_cultures(model, q0, X):
    # A = dr_X/dX - D is small where mu is nearly flat (thin cultures: A ~ X dmu/dX): a step relative to X is needed
    lin = lti.linearize(model, q0, X)
    D = float(model.specific_growth_rate(X, q0))
    assert D > 0.0
    A_ref = richardson(lambda x: float(model.growth_rate(x, q0)), X, 1e-4 * X) - D
    assert lin.A[0, 0] == pytest.approx(A_ref, rel=1e-6)
    assert lin.B[0, 0] == -X
    assert lin.C[0, 0] == 1.0 and lin.D[0, 0] == 0.0  # the output is the state: exactly


@pytest.mark.parametrize("call", [
    lambda: lti.steady_state(None, 100.0, X=5.0),  # beyond the compensation point: mu < 0
    lambda: lti.linearize(None, 100.0, X=5.0),
    lambda: lti.pi_loop(100.0, 3.0),
    lambda: lti.ip_loop(100.0, 3.0),
    lambda: lti.model_based_loop(100.0, 3.0, model=TakacheModel()),
], ids=["steady_state", "linearize", "pi", "ip", "model-based"])
def test_equilibrium_with_negative_dilution_is_refused(call):
    with pytest.raises(ValueError, match=r"X = .* q0 = .* D = .*"):
        call()


def test_equilibrium_outside_bounds_and_domain_is_refused():
    X, D = lti.steady_state(None, 600.0, X=0.38)
    assert D > 0.05
    with pytest.raises(ValueError, match=r"X = 0.38 kg m\^-3, q0 = 600 .*D = .*outside \[0, 0.05\]"):
        lti.steady_state(None, 600.0, X=0.38, bounds=Bounds(0.0, 0.05))
    with pytest.raises(ValueError, match=r"X must be finite and in \(0, 10000\] kg m\^-3, got 20000.0"):
        lti.linearize(None, 600.0, X=2e4)
    with pytest.raises(ValueError, match=r"no productive setpoint at q0 = 5 .*give X"):
        lti.linearize(q0=5.0)
    with pytest.raises(ValueError, match="model must be"):
        lti.linearize(model="x")


def test_linearize_at_the_upper_edge_of_the_fit_range_takes_the_side_inside():
    # issue 16, item 12: at q0 = 1000 the q0 column was the right derivative (1.0034e-5, optics held flat
    # above the fit range); the left one, inside the range, is 8.64e-6 (a backward difference of 1e-3 here)
    from pbrlab.models.kernels import mu

    P = TakacheModel().packed
    lin = lti.linearize(q0=1000.0)
    X = float(lin.B[0, 0]) * -1.0
    left = X * (mu(X, 1000.0, P) - mu(X, 1000.0 - 1e-3, P)) / 1e-3
    assert lin.B[0, 1] == pytest.approx(left, rel=1e-4)
    assert lin.B[0, 1] == pytest.approx(8.64e-6, rel=2e-3)


@pytest.mark.parametrize("call,error,match", [
    (lambda: lti.linearize(q0="600"), TypeError, "q0 must be a real number"),
    (lambda: lti.ip_controller(-0.2, 5.0, 0, 0.1), ValueError, "n must be an integer >= 1"),
    (lambda: lti.ip_controller(-0.2, 5.0, 15, 0.0), ValueError, "Ts must be finite and > 0"),
    (lambda: lti.ip_controller(float("nan"), 5.0, 15, 0.1), ValueError, "a must be finite"),
    (lambda: lti.ip_controller(-0.2, float("nan"), 15, 0.1), ValueError, "Kp must be finite"),
    (lambda: lti.pi_loop(600.0, 0.38, tau_c=float("nan")), ValueError, "tau_c must be finite"),
    (lambda: lti.model_based_loop(600.0, 0.38, lam=True), TypeError, "lambda must be a real number"),
])
def test_bad_inputs_name_the_argument(call, error, match):
    # issue 16, item 16: a string q0 gave a many-line numba TypingError, n = 0 or Ts = 0 a ZeroDivisionError,
    # nan gains a transfer function of nans
    with pytest.raises(error, match=match) as exc:
        call()
    assert "\n" not in str(exc.value)
