"""The closed-form growth rates, point by point, against adaptive quadrature over the whole model domain.

The reference integrates the paper's local laws over the depth with ``scipy.integrate.quad`` at
epsrel 1e-13: eq. (4) of the two-flux light of eq. (5) for the plant (the formulas of the public
``TakacheModel.irradiance`` and ``local_oxygen_rate``, their constants of (X, q0) taken from the public
``light.two_flux_constants`` and ``optical_properties`` once per point rather than at each of quad's
nodes; a test holds this integrand to the two public methods), and the Beer-Lambert integrand of eq. (13)
for the simplified model. The depth is split at half-decades, from 1e-9 L to L, so that quad
resolves the lit layer, of depth 1/delta down to 4e-7 m at X_MAX, wherever it lies.
(``TakacheModel.mean_oxygen_rate_quadrature(method="quad")`` splits only at 3/delta and misses the
tail of that layer above X ~ 1000 kg m^-3: 2e-4 of the rate at X_MAX and q0 = Q0_MAX.)

Tolerance: 1e-13, the accuracy asked of quad, relative to the scale of the terms that make the rate.
The plant's <J_O2> is photosynthesis minus respiration, each at most |<J_O2>| + J_resp, and the two
cancel at the compensation point; rounding errors, of the closed form and of quad alike, follow the
terms, not their difference. So the scale is |<J_O2>| + 2 J_resp, and |mu| + 2 mu_r for the simplified
model (its mean light, a positive integral, is held to 1e-13 of itself). The closed form measures
below 1e-15 of that scale; quad's own error estimates, checked against 1e-13, measure below 3e-14.
"""

import math
import warnings

import numpy as np
import pytest
from scipy import integrate

from pbrlab import SimplifiedModel, TakacheModel
from pbrlab.models import Q0_MAX, SECONDS_PER_HOUR, X_MAX, light

EPSREL = 1e-13
TOL = 1e-13
M = TakacheModel()
S = SimplifiedModel()

X_GRID = [0.0, 1e-300, 1e-100, 1e-12, 1e-6, 1e-3, 0.05, 0.38, 2.0, 20.0, 100.0, 1e3, X_MAX]  # kg m^-3
Q0_GRID = [0.0, 1e-3, 1.0, 50.0, 100.0, 600.0, 1000.0, 1500.0, 1e5, Q0_MAX]  # µmol m^-2 s^-1; fit range [100, 1000]


def _points() -> tuple[np.ndarray, np.ndarray]:
    """The grid X_GRID x Q0_GRID, 100 log-uniform draws over the domain and 50 in the paper's range."""
    X, q0 = (a.ravel() for a in np.meshgrid(X_GRID, Q0_GRID, indexing="ij"))
    rng = np.random.default_rng(20240601)
    X_log, q_log = 10.0 ** rng.uniform(-6, math.log10(X_MAX), 100), 10.0 ** rng.uniform(-3, math.log10(Q0_MAX), 100)
    X_lin, q_lin = rng.uniform(0.01, 5.0, 50), rng.uniform(0.0, 2000.0, 50)
    return np.concatenate([X, X_log, X_lin]), np.concatenate([q0, q_log, q_lin])


X_PTS, Q0_PTS = _points()


def _depth_average(f, L: float) -> tuple[float, float]:
    """(1/L) int_0^L f(z) dz [unit of f] and quad's summed error estimate, on half-decade pieces of depth."""
    edges = np.concatenate(([0.0], L * np.logspace(-9, 0, 19)))
    total = err = 0.0
    with warnings.catch_warnings():
        # on pieces where f is flat to rounding, quad reports that it cannot see 1e-13; its error
        # estimate, which is returned and checked, still bounds what it achieved
        warnings.simplefilter("ignore", integrate.IntegrationWarning)
        for a, b in zip(edges[:-1], edges[1:]):
            v, e = integrate.quad(f, a, b, epsabs=0.0, epsrel=EPSREL, limit=200)
            total, err = total + v, err + e
    return total / L, err / L


def _plant_integrand(X: float, q0: float):
    """J_O2(z) [mol kg^-1 s^-1] of eq. (4) at the two-flux light G(z) of eq. (5), z [m]: the formulas of
    ``TakacheModel.local_oxygen_rate(TakacheModel.irradiance(z, X, q0), q0)`` (light.irradiance), in the same
    order, with the constants of (X, q0) computed once by the public light functions."""
    p = M.params
    kappa, alpha = (float(v) for v in light.two_flux_constants(q0, p))
    Ea = float(light.optical_properties(q0, p)[0])
    delta = X * kappa
    den = (1.0 + alpha) ** 2 - (1.0 - alpha) ** 2 * math.exp(-2.0 * delta * p.L)

    def J(z: float) -> float:
        G = 2.0 * q0 * ((1.0 + alpha) * math.exp(-delta * z) - (1.0 - alpha) * math.exp(-delta * (2.0 * p.L - z))) / den
        return p.rho_m * p.K / (p.K + G) * p.Phi * Ea * G - p.J_resp * p.K_R / (p.K_R + G)

    return J


def _plant_reference(X: float, q0: float) -> tuple[float, float]:
    """<J_O2> [mol kg^-1 s^-1] by quadrature of eq. (4) over the two-flux light G(z) of eq. (5)."""
    return _depth_average(_plant_integrand(X, q0), M.params.L)


def test_the_integrand_is_the_public_local_rate_at_the_public_irradiance():
    """At the surface, a depth inside the first piece (1e-9 L), L/3, L/2 and the back, at every point: the public
    methods, to rounding (numpy's exp and the C library's may differ in the last bit), relative to the scale of
    the rate's terms."""
    p = M.params
    z = np.array([0.0, 1.3e-11 * p.L, p.L / 3.0, 0.5 * p.L, p.L])
    for x, q in zip(X_PTS, Q0_PTS):
        want = M.local_oxygen_rate(M.irradiance(z, x, q), q)
        got = np.array([_plant_integrand(float(x), float(q))(float(v)) for v in z])
        np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-14 * (np.abs(want).max() + 2.0 * p.J_resp))


def _mean_light_reference(X: float, q0: float) -> tuple[float, float]:
    """G_bar [µmol m^-2 s^-1] of eq. (13): the mean over depth of q0 exp(-(1 + alpha) Ea X z / (2 alpha))."""
    p = S.params
    k = (1.0 + p.alpha_hat) / (2.0 * p.alpha_hat) * p.Ea_hat
    return _depth_average(lambda z: q0 * math.exp(-k * X * z), p.L)


@pytest.fixture(scope="module")
def plant_reference():
    ref = np.array([_plant_reference(x, q) for x, q in zip(X_PTS, Q0_PTS)])
    return ref[:, 0], ref[:, 1]


def test_the_points_cover_the_domain():
    assert X_PTS.min() == 0.0 and X_PTS.max() == X_MAX and Q0_PTS.min() == 0.0 and Q0_PTS.max() == Q0_MAX
    assert np.any((Q0_PTS > 0) & (Q0_PTS < 100.0)) and np.any(Q0_PTS > 1000.0)  # outside the fit range


def test_mean_oxygen_rate_against_quadrature(plant_reference):
    J_ref, J_err = plant_reference
    scale = np.abs(J_ref) + 2.0 * M.params.J_resp
    assert np.all(J_err <= TOL * scale)  # the reference met the accuracy asked of it
    err = np.abs(M.mean_oxygen_rate(X_PTS, Q0_PTS) - J_ref)
    assert np.all(err <= TOL * scale), (X_PTS[np.argmax(err / scale)], Q0_PTS[np.argmax(err / scale)])
    # the same values through broadcasting over the grid (the array path)
    n = len(X_GRID) * len(Q0_GRID)
    grid = M.mean_oxygen_rate(np.array(X_GRID)[:, None], np.array(Q0_GRID)[None, :]).ravel()
    assert np.all(np.abs(grid - J_ref[:n]) <= TOL * scale[:n])


def test_growth_rates_against_quadrature(plant_reference):
    # eq. (2): r_X = <J_O2> M_x X / nu_O2-X, with J_O2 per second and r_X per hour
    J_ref, _ = plant_reference
    p = M.params
    per_hour = p.M_x / p.nu_O2X * SECONDS_PER_HOUR
    scale = (np.abs(J_ref) + 2.0 * p.J_resp) * per_hour  # h^-1
    mu = M.specific_growth_rate(X_PTS, Q0_PTS)
    assert np.all(np.abs(mu - J_ref * per_hour) <= TOL * scale)
    r = M.growth_rate(X_PTS, Q0_PTS)
    assert np.all(np.abs(r - J_ref * per_hour * X_PTS) <= TOL * scale * X_PTS)
    assert np.all(r[X_PTS == 0.0] == 0.0) and np.all(r[X_PTS == 1e-300] != 0.0)  # no underflow at 1e-300


def test_simplified_model_against_quadrature_of_its_mean_light():
    p = S.params
    ref = np.array([_mean_light_reference(x, q) for x, q in zip(X_PTS, Q0_PTS)])
    G_ref, G_err = ref[:, 0], ref[:, 1]
    assert np.all(G_err <= TOL * G_ref)
    np.testing.assert_allclose(S.mean_light(X_PTS, Q0_PTS), G_ref, rtol=TOL, atol=0)
    # eq. (12): mu = mu0 G / (K_I + G + G^2 / K_II) - mu_r
    mu_ref = p.mu0 * G_ref / (p.K_I + G_ref + G_ref**2 / p.K_II) - p.mu_r
    scale = np.abs(mu_ref) + 2.0 * p.mu_r
    assert np.all(np.abs(S.specific_growth_rate(X_PTS, Q0_PTS) - mu_ref) <= TOL * scale)
    assert np.all(np.abs(S.growth_rate(X_PTS, Q0_PTS) - mu_ref * X_PTS) <= TOL * scale * X_PTS)
