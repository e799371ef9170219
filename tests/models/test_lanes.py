"""The rate in SIMD lanes: held to the closed form of issue 8 and to itself alone, in a group, and in the array API.

Reference: the growth rates as pbrlab computed them before the lanes (the commit before issue 15; see the
formulas of pbrlab.models.takache), transcribed here in plain Python with math.exp and math.log: the
depth average with f = 2 q0 / den, one division for I_K and I_R on the usual branch, the thin-culture
form for delta L <= 1, then mu = <J_O2> M_x / nu_O2X * 3600. The lanes must agree within 1e-12 of the
value, or within 1e-15 of the scale of the terms that make it, where these cancel: mu is the sum of
rho_m Phi K Ea, -rho_m Phi K Ea K I(K) and -J_resp K_R I(K_R) (times M_x / nu_O2X * 3600); in weak light the
first two nearly cancel (K I(K) -> 1), at the compensation point all three do, and an ulp of I(K) then
moves mu by up to K / q0 ulps of mu, in either formula. Measured: at most 4.5e-16 of the scale.
"""

import dataclasses
import math

import numpy as np
import pytest

from pbrlab.models import PlantParams, SimplifiedModel, SimplifiedParams, TakacheModel, fill, flow, kernels
from pbrlab.models.params import SECONDS_PER_HOUR


def _reference_terms(X: float, q0: float, p: PlantParams) -> tuple[float, float]:
    """(mu, the sum of the magnitudes of its terms) [h^-1] by the formulas before the lanes."""
    lq = math.log(min(max(q0, p.q0_fit_min), p.q0_fit_max))
    Ea, Es = p.Ea_intercept + p.Ea_slope * lq, p.Es_intercept + p.Es_slope * lq
    kappa = math.sqrt(Ea * (Ea + 2.0 * p.b * Es))
    alpha = Ea / kappa
    dL = X * (kappa * p.L)
    E = math.exp(-dL)
    E2 = E * E
    ap, am = 1.0 + alpha, 1.0 - alpha
    f = 2.0 * q0 / (ap * ap - am * am * E2)
    a2 = 2.0 * f * ap
    a2E, G_L, s4ab = a2 * E, 2.0 * alpha * f * E, a2 * a2 * (am / ap) * E2
    K, KR = p.K, p.K_R
    sK, sR = math.sqrt(K * K + s4ab), math.sqrt(KR * KR + s4ab)
    RK = sK * (a2E + K + sK) / ((G_L + K) * (a2 + K + sK))
    RR = sR * (a2E + KR + sR) / ((G_L + KR) * (a2 + KR + sR))

    def thin(s: float, R: float) -> float:
        x = (1.0 - E) * R / E
        lr = 1.0 if x == 0.0 else math.log1p(x) / x
        ex = 1.0 if dL == 0.0 else math.expm1(-dL) / (-dL)
        return lr * ex * (R / s) / E

    if dL > 1.0:
        inv = 1.0 / (dL * sK * sR)
        I_K = (math.log((1.0 - E) * RK + E) + dL) * sR * inv
        I_R = (math.log((1.0 - E) * RR + E) + dL) * sK * inv
    else:
        I_K, I_R = thin(sK, RK), thin(sR, RR)
    conv = p.M_x / p.nu_O2X * SECONDS_PER_HOUR
    A, B = p.rho_m * p.Phi * K * Ea, p.J_resp * KR
    return (A * (1.0 - K * I_K) - B * I_R) * conv, (A + A * K * I_K + B * I_R) * conv


def _reference_simplified(X: float, q0: float, s: SimplifiedParams) -> tuple[float, float]:
    """(mu, the sum of the magnitudes of its terms) [h^-1] of eqs. (12)-(13) as before the lanes."""
    k = (1.0 + s.alpha_hat) * s.Ea_hat / (2.0 * s.alpha_hat)
    x = -k * X * s.L
    G = q0 * (1.0 if x == 0.0 else math.expm1(x) / x)
    growth = s.mu0 * G / (s.K_I + G + G * G / s.K_II)
    return growth - s.mu_r, growth + s.mu_r


X_GRID = np.concatenate([[0.0, 1e-300, 1e-12, 1e-6], np.geomspace(1e-4, 1e4, 60), np.linspace(0.05, 2.0, 25)])
Q_GRID = np.concatenate([[0.0, 1e-3, 1.0], np.geomspace(10.0, 1e6, 40), np.linspace(90.0, 1100.0, 15)])
PLANTS = [PlantParams(), PlantParams(K=60.0, K_R=20.0), PlantParams(b=0.3, L=0.1), PlantParams(Phi=2e-7, rho_m=1.0),
          PlantParams(q0_fit_min=50.0, q0_fit_max=2000.0, J_resp=1e-3), PlantParams(L=0.01, Ea_slope=-20.0)]
SIMPLE = [SimplifiedParams(), SimplifiedParams(mu0=0.21, alpha_hat=0.4), SimplifiedParams(K_II=200.0, L=0.1)]


def _check(new: np.ndarray, terms: np.ndarray) -> None:
    ref, scale = terms[:, 0], terms[:, 1]
    bad = np.abs(new - ref) > np.maximum(1e-12 * np.abs(ref), 1e-15 * scale)
    assert not bad.any(), (new[bad][:3], ref[bad][:3])


@pytest.mark.parametrize("p", PLANTS, ids=range(len(PLANTS)))
def test_plant_rate_within_1e_12_of_the_formula_before_the_lanes(p):
    X, q = (a.ravel() for a in np.meshgrid(X_GRID, Q_GRID, indexing="ij"))
    terms = np.array([_reference_terms(x, y, p) for x, y in zip(X, q)])
    _check(TakacheModel(p).specific_growth_rate(X, q), terms)


@pytest.mark.parametrize("s", SIMPLE, ids=range(len(SIMPLE)))
def test_simplified_rate_within_1e_12_of_the_formula_before(s):
    X, q = (a.ravel() for a in np.meshgrid(X_GRID, Q_GRID, indexing="ij"))
    terms = np.array([_reference_simplified(x, y, s) for x, y in zip(X, q)])
    _check(SimplifiedModel(s).specific_growth_rate(X, q), terms)


def test_array_api_gives_the_bits_of_the_scalar_kernel():
    rng = np.random.default_rng(3)
    for p in (PLANTS[0], PLANTS[2], SIMPLE[0]):
        m = (TakacheModel if isinstance(p, PlantParams) else SimplifiedModel)(p)
        for n in (1, 63, 65, fill.PAR_MIN + 100):  # one thread and the parallel chunks
            X, q = 10.0 ** rng.uniform(-4, 3, n), 10.0 ** rng.uniform(-1, 4, n)
            np.testing.assert_array_equal(m.specific_growth_rate(X, q), kernels.mu_ufunc(X, q, m.packed))
            np.testing.assert_array_equal(m.growth_rate(X, q), kernels.mu_ufunc(X, q, m.packed) * X)
    X, q = 10.0 ** rng.uniform(-4, 3, 500), 10.0 ** rng.uniform(-1, 4, 500)
    P = TakacheModel().packed
    Ea, kappa, alpha = kernels.light_constants_ufunc(q, P)
    want = [kernels.mean_oxygen_rate(x, y, a, b, c, P) for x, y, a, b, c in zip(X, q, Ea, kappa, alpha)]
    np.testing.assert_array_equal(TakacheModel().mean_oxygen_rate(X, q), want)


def _group(n: int, seed: int = 5):
    """n runs of mixed plants (both kinds), X0 and D."""
    rng = np.random.default_rng(seed)
    kinds = PLANTS + SIMPLE
    P = np.array([kernels.pack(kinds[i % len(kinds)]) for i in range(n)])
    return 10.0 ** rng.uniform(-3, 1.5, n), rng.uniform(0.0, 0.3, n), P


@pytest.mark.parametrize("q_stage", [np.full(5, 600.0), np.array([0.0, 50.0, 300.0, 1200.0, 2000.0])])
def test_a_run_alone_gets_the_bits_it_gets_in_a_group(q_stage):
    X0, D, P = _group(150)
    x = X0.copy()
    lc, work = flow.scratch(150)
    flow.advance(x, D, q_stage, 0.05, P, lc, work, 150)
    alone = [flow.flow(X0[i], D[i], q_stage, 0.05, P[i]) for i in range(150)]
    np.testing.assert_array_equal(x, alone)
    for a, b in ((0, 64), (64, 70), (70, 150)):  # groups of other sizes, started from fresh scratch
        y = X0[a:b].copy()
        lc, work = flow.scratch(b - a)
        flow.advance(y, D[a:b], q_stage, 0.05, P[a:b], lc, work, b - a)
        np.testing.assert_array_equal(y, x[a:b])


def test_flow_is_the_rk4_of_the_kernel_rate():
    """One substep of RK4 in ln X on kernels.mu: what advance computes, to rounding of the exps."""
    p = PlantParams()
    P = kernels.pack(p)
    q = np.array([300.0, 500.0, 700.0])
    h, X0, D = 0.1, 0.4, 0.05
    k1 = kernels.mu(X0, q[0], P) - D
    k2 = kernels.mu(X0 * math.exp(0.5 * h * k1), q[1], P) - D
    k3 = kernels.mu(X0 * math.exp(0.5 * h * k2), q[1], P) - D
    k4 = kernels.mu(X0 * math.exp(h * k3), q[2], P) - D
    want = X0 * math.exp(h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4))
    assert flow.flow(X0, D, q, h, P) == pytest.approx(want, rel=1e-15)


def test_the_packed_layout_follows_the_dataclass_fields():
    for cls, index in ((PlantParams, kernels.PLANT_INDEX), (SimplifiedParams, kernels.SIMPLIFIED_INDEX)):
        p = cls()
        P = kernels.pack(p)
        for f in dataclasses.fields(cls):
            assert P[index[f.name]] == getattr(p, f.name)
        assert len(index) == len(dataclasses.fields(cls)) + len(kernels.DERIVED[cls])
    p = PlantParams()
    assert kernels.pack(p)[kernels.P_C1] == p.rho_m * p.Phi * p.K
    assert kernels.pack(SimplifiedParams(alpha_hat=0.5, Ea_hat=100.0))[kernels.M_K] == 1.5 * 100.0 / 1.0


@pytest.mark.parametrize("name", ["K", "K_R"])
@pytest.mark.parametrize("value", [1e-160, 1e-100, 1e100, 1e153])
def test_the_rate_is_finite_for_extreme_half_saturation_constants(name, value):
    """K, K_R from 1e-160 to 1e153 (valid PlantParams; K^2 stays a normal number there, as in the formula before the
    lanes): the rate is finite on the whole domain grid, in the array path and the scalar kernel alike. A shared
    reciprocal of both depth-average denominators, about (K K_R)^2 den^4, overflowed there from K near 1e147."""
    X, q = (a.ravel() for a in np.meshgrid(X_GRID, Q_GRID, indexing="ij"))
    m = TakacheModel(**{name: value})
    with np.errstate(all="ignore"):
        mu = m.specific_growth_rate(X, q)
    assert np.all(np.isfinite(mu)), (X[~np.isfinite(mu)][:3], q[~np.isfinite(mu)][:3])
    np.testing.assert_array_equal(mu, kernels.mu_ufunc(X, q, m.packed))
