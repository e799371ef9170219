"""The fit's predictor: the simulator's step on symbolic parameters, and its exact derivatives."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

from pbrlab.fit.predict import FITTABLE, packed_symbolic, predictor, sensitivities, to_fit, to_natural, transform
from pbrlab.fit.synthetic import simulated_experiment
from pbrlab.models import PlantParams, SimplifiedModel, SimplifiedParams, TakacheModel
from pbrlab.models.flow import flow
from pbrlab.models.kernels import NPACK, pack
from pbrlab.optimal import rate
from pbrlab.optimal.shooting import interval_function

RNG = np.random.default_rng(17)
N = 120
D_SEQ = np.repeat(RNG.uniform(0.0, 0.12, N // 10), 10)  # steps every 10 samples
Q_SEQ = np.repeat(RNG.uniform(40.0, 1400.0, N // 20), 20)  # inside and outside the optics' fit range


def _natural(model, names, theta, base):
    return dataclasses.replace(base, **dict(zip(names, to_natural(model, names, theta))))


CASES = [
    ("takache", ("K", "Phi", "J_resp"), PlantParams(), (1.3 * 120.0, 0.8 * 1.12e-7, 1.2 * 3.19e-4), 0.1),
    ("takache", ("K_R", "Ea_slope", "b", "q0_fit_max"), PlantParams(), (5.0, -26.0, 0.1, 900.0), 0.25),
    ("simplified", ("mu0", "mu_r", "K_II"), SimplifiedParams(), (0.12, 0.015, 450.0), 0.1),
]


@pytest.mark.parametrize(("model", "names", "base", "values", "Ts"), CASES, ids=lambda c: str(c)[:20])
def test_predictor_is_the_simulators_step(model, names, base, values, Ts):
    """lnX of the predictor == ln X of the simulator's plant (PlantStepper, open loop, D and q0 held per interval;
    the one RK4 flow of pbrlab.models.flow) to 1e-12: X to 1e-12 relative; with the simulator's default n_sub."""
    theta = to_fit(model, names, values)
    params = _natural(model, names, theta, base)
    plant = TakacheModel(params) if model == "takache" else SimplifiedModel(params)
    exp = simulated_experiment(D_SEQ, Q_SEQ, 0.3, plant=plant, Ts=Ts, noise=0.0)
    lnX = np.array(predictor(model, names, base, Ts, N)(theta, np.log(0.3), D_SEQ, Q_SEQ)).ravel()
    assert lnX.shape == (N + 1,)
    np.testing.assert_allclose(lnX, np.log(exp.X), rtol=0, atol=1e-12)
    assert np.ptp(np.log(exp.X)) > 0.1  # the inputs move the culture


def test_predictor_substeps_are_the_flows():
    """An explicit n_sub: lnX == the compiled flow (pbrlab.models.flow.flow) with the same substeps."""
    base = PlantParams()
    theta = to_fit("takache", ("K",), (150.0,))
    P = pack(_natural("takache", ("K",), theta, base))
    X = [0.5]
    for k in range(N):
        X.append(flow(X[-1], D_SEQ[k], np.full(2 * 4 + 1, Q_SEQ[k]), 0.2 / 4, P))
    lnX = np.array(predictor("takache", ("K",), base, 0.2, N, n_sub=4)(theta, np.log(0.5), D_SEQ, Q_SEQ)).ravel()
    np.testing.assert_allclose(lnX, np.log(X), rtol=0, atol=1e-12)


@pytest.mark.parametrize(("model", "base"), [("takache", PlantParams(K=100.0, Phi=1e-7)),
                                             ("simplified", SimplifiedParams(mu0=0.2))])
def test_symbolic_pack_is_pack(model, base):
    """Every field fitted at once: the symbolic layout evaluated == kernels.pack of the same values (the DERIVED
    products formed by the same functions), bit for bit but for exp(ln p) (1e-15 relative)."""
    names = FITTABLE[model]
    theta = to_fit(model, names, [getattr(base, n) for n in names])
    th = ca.SX.sym("th", len(names))
    got = np.array(ca.Function("P", [th], [packed_symbolic(model, names, base, th)])(theta)).ravel()
    want = pack(_natural(model, names, theta, base))
    assert got.shape == (NPACK,)
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=0)


def test_sensitivities_match_central_differences():
    """J = d lnX / d(theta, lnX0): against central differences of the predictor (step 1e-5, truncation ~1e-10)."""
    names = ("K", "Phi", "Ea_slope")
    base = PlantParams()
    f = predictor("takache", names, base, 0.1, N)
    theta = to_fit("takache", names, (140.0, 1.0e-7, -27.0))
    lnX, J = sensitivities(f, theta, np.log(0.2), D_SEQ, Q_SEQ)
    assert J.shape == (N + 1, len(names) + 1)
    np.testing.assert_array_equal(lnX, np.array(f(theta, np.log(0.2), D_SEQ, Q_SEQ)).ravel())
    x0 = np.concatenate([theta, [np.log(0.2)]])
    for j in range(x0.size):
        e = 1e-5 * max(1.0, abs(x0[j]))
        hi, lo = x0.copy(), x0.copy()
        hi[j] += e
        lo[j] -= e
        fd = (np.array(f(hi[:-1], hi[-1], D_SEQ, Q_SEQ)) - np.array(f(lo[:-1], lo[-1], D_SEQ, Q_SEQ))).ravel() / (2 * e)
        np.testing.assert_allclose(J[:, j], fd, rtol=1e-6, atol=1e-8 * np.abs(fd).max())
    assert J[0, -1] == 1.0 and np.all(J[0, :-1] == 0.0)


def test_transform():
    """ln p where the field is nonnegative (Table 1's K, Phi, b; Table 2's mu_r), p itself for the optics fits."""
    assert transform("takache", "K") == "log" and transform("takache", "b") == "log"
    assert transform("simplified", "mu_r") == "log"
    assert transform("takache", "Ea_slope") == "identity" and transform("takache", "Es_intercept") == "identity"
    assert set(FITTABLE["takache"]) == {f.name for f in dataclasses.fields(PlantParams)}
    np.testing.assert_allclose(to_natural("takache", ("K", "Ea_slope"), to_fit("takache", ("K", "Ea_slope"),
                                                                                 (120.0, -28.0))), (120.0, -28.0))


@pytest.mark.parametrize(("call", "exc", "match"), [
    (lambda: predictor("takache", ("K", "mu0"), PlantParams(), 0.1, 10), ValueError, "mu0.*it has L, b"),
    (lambda: predictor("takache", ("K", "K"), PlantParams(), 0.1, 10), ValueError, "'K' is named twice"),
    (lambda: predictor("takache", "K", PlantParams(), 0.1, 10), TypeError, "sequence of parameter names"),
    (lambda: predictor("monod", ("K",), PlantParams(), 0.1, 10), ValueError, "unknown model 'monod'"),
    (lambda: predictor("takache", ("K",), SimplifiedParams(), 0.1, 10), TypeError, "base must be a PlantParams"),
    (lambda: predictor("takache", ("K",), PlantParams(), 0.0, 10), ValueError, "Ts"),
    (lambda: predictor("takache", ("K",), PlantParams(), 0.1, 0), ValueError, "n"),
    (lambda: predictor("takache", ("K",), PlantParams(), 0.1, True), TypeError, "n"),
    (lambda: to_fit("takache", ("K",), (-1.0,)), ValueError, "K"),
    (lambda: sensitivities(predictor("takache", ("K",), PlantParams(), 0.1, 3), [4.8], 0.0, [0.1] * 2, [9.0] * 3),
     ValueError, "D"),
    (lambda: sensitivities(ca.Function("g", [ca.SX.sym("x")], [1]), [1.0], 0.0, [0.1], [1.0]), TypeError,
     "predictor"),
])
def test_bad_inputs_name_the_argument(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


def test_symbolic_packed_plant_in_the_shooting_step():
    """interval_function on a symbolic P: the numeric step at the same values (the optimizer's, kept as it was),
    and one line where theta is missing or the kind is not a constant."""
    base = PlantParams()
    th = ca.SX.sym("th", 1)
    P = packed_symbolic("takache", ("K",), base, th)
    sym = interval_function(P, 2, 0.05, theta=th)
    num = interval_function(pack(dataclasses.replace(base, K=float(np.exp(4.9)))), 2, 0.05)
    q = np.full(5, 300.0)
    np.testing.assert_allclose(np.array(sym(np.log(0.4), 0.05, q, 4.9)[0]), np.array(num(np.log(0.4), 0.05, q)[0]),
                               rtol=1e-15)
    with pytest.raises(ValueError, match="needs theta"):
        interval_function(P, 2, 0.05)
    with pytest.raises(ValueError, match="kind code"):
        rate.mu(1.0, 100.0, ca.vertcat(th, ca.SX.zeros(NPACK - 1)))
