"""The uncertainty formulas on cases with known answers."""

import math

import numpy as np
import pytest
from scipy.stats import chi2

from pbrlab.fit.uncertainty import (
    AT_BOUND,
    BOUND,
    CLOSED,
    FAILED,
    MAX_FAILED,
    OPEN,
    THRESHOLD,
    at_bound,
    autocorrelation,
    correlation,
    covariance,
    fisher_information,
    normalized_residuals,
    profile,
)


def _expected_nll(theta, log_sigma, J, u_true, sigma_true):
    """E[NLL] over y = X (1 + sigma_true eps) of the model ln X = u_true + J (theta - 0), sigma = exp(log_sigma):
    E[(a (1 + s eps) - 1)^2] = (a - 1)^2 + a^2 s^2 with a = X_true / X."""
    u = u_true + J @ theta
    a = np.exp(u_true - u)
    s2 = math.exp(2 * log_sigma)
    return float(np.sum(log_sigma + u + ((a - 1) ** 2 + a**2 * sigma_true**2) / (2 * s2)))


def test_fisher_information_is_the_curvature_of_the_expected_likelihood():
    """At the truth the Fisher information of (theta, ln sigma) is the Hessian of the expected NLL (central
    differences, step 1e-4); the information on theta with sigma estimated is its Schur complement."""
    rng = np.random.default_rng(0)
    J = rng.normal(size=(40, 3))
    u_true, sigma = rng.normal(size=40), 0.05
    z0 = np.zeros(4)
    z0[3] = math.log(sigma)
    f = lambda z: _expected_nll(z[:3], z[3], J, u_true, sigma)  # noqa: E731
    e, H = 1e-4, np.empty((4, 4))
    for i in range(4):
        for j in range(4):
            zpp, zpm, zmp, zmm = (z0.copy() for _ in range(4))
            zpp[i] += e; zpp[j] += e; zpm[i] += e; zpm[j] -= e  # noqa: E702
            zmp[i] -= e; zmp[j] += e; zmm[i] -= e; zmm[j] -= e  # noqa: E702
            H[i, j] = (f(zpp) - f(zpm) - f(zmp) + f(zmm)) / (4 * e * e)
    schur = H[:3, :3] - np.outer(H[:3, 3], H[3, :3]) / H[3, 3]
    np.testing.assert_allclose(fisher_information(J, sigma), schur, rtol=1e-5)


def test_covariance_of_a_singular_information_marks_what_it_cannot_see():
    """A parameter with no information (a zero column of J) has an infinite variance and nan covariances; the
    others keep the inverse of their own block."""
    J = np.array([[1.0, 0.0, 2.0], [0.5, 0.0, 1.0], [0.2, 0.0, -1.0], [1.0, 0.0, 0.3]])
    F = fisher_information(J, 0.1)
    C = covariance(F)
    assert C[1, 1] == math.inf and np.all(np.isnan(C[1, [0, 2]]))
    keep = [0, 2]
    np.testing.assert_allclose(C[np.ix_(keep, keep)], np.linalg.inv(F[np.ix_(keep, keep)]), rtol=1e-10)
    R = correlation(C)
    assert np.isnan(R[1, 1]) and R[0, 0] == 1.0 and -1.0 <= R[0, 2] <= 1.0


def test_profile_of_a_quadratic_is_its_exact_interval():
    """A quadratic NLL whose minimum over the other variable is analytic: the interval is v_hat +- sqrt(chi2(1,
    0.95)) se (the signed-root interpolation is exact there), from any first step; a flat side has no end."""
    se, rho = 0.3, 0.9  # a correlated pair: the profile of x0 re-optimizes x1

    def solve(x, i, value):
        x1 = rho * value * 2.0  # argmin over x1 of the pair's quadratic (x1 regressed on x0)
        return 0.5 * value**2 / se**2, np.array([value, x1])

    for step in (0.05, 0.3, 1.0):
        lines = []
        p = profile(solve, np.zeros(2), 0, (-5.0, 5.0), 0.0, step, progress=lines.append, label="x0")
        half = math.sqrt(chi2.ppf(0.95, 1)) * se
        assert p.interval == pytest.approx((-half, half), rel=1e-9)
        assert len(lines) == p.grid.size - 1 and all(s.startswith("profile x0: ") for s in lines)
        assert np.all(np.diff(p.grid) > 0) and np.all(p.nll >= 0.0)

    def flat_above(x, i, value):
        return (0.5 * value**2 / se**2 if value < 0 else 0.0), np.array([value, 0.0])

    p = profile(flat_above, np.zeros(2), 0, (-5.0, 5.0), 0.0, 0.3)
    assert p.interval is None and p.grid.max() == 5.0 and THRESHOLD == pytest.approx(chi2.ppf(0.95, 1) / 2)
    assert p.sides == (CLOSED, OPEN)


def test_a_failed_reoptimization_is_a_failed_side_not_an_open_one():
    """The quadratic of the test above, whose re-optimization fails (inf) above v = 0.2, short of the upper end
    (+0.59): that side is "failed", not "open" (not identifiable), and the lower one still closes."""
    se, calls = 0.3, []

    def solve(x, i, value):
        calls.append(value)
        return (0.5 * value**2 / se**2 if value <= 0.2 else math.inf), np.array([value])

    p = profile(solve, np.zeros(1), 0, (-5.0, 5.0), 0.0, 0.1)
    half = math.sqrt(chi2.ppf(0.95, 1)) * se
    assert p.sides == (CLOSED, FAILED) and p.interval is None
    assert p.grid.min() < -half and p.grid.max() <= 0.2
    assert sum(v > 0.2 for v in calls) == MAX_FAILED + 1  # each failure halves the step, then the side gives up


def test_an_estimate_on_its_bound_is_a_bound_side_not_an_open_one():
    """The quadratic of the tests above cut off at its minimum by the lower bound (v >= 0): the estimate sits on
    the bound, so that side is "bound" and never stepped (no solve below the estimate; an "open" side would have
    called it not identifiable), and the upper side still closes (steps past sqrt(chi2(1, 0.95)) se)."""
    se, calls = 0.3, []

    def solve(x, i, value):
        calls.append(value)
        return 0.5 * value**2 / se**2, np.array([value])

    half = math.sqrt(chi2.ppf(0.95, 1)) * se
    for x_hat in (0.0, 0.5 * AT_BOUND * 5.0):  # on the bound, and within the tolerance of it (span 5)
        calls.clear()
        p = profile(solve, np.array([x_hat]), 0, (0.0, 5.0), 0.0, 0.1)
        assert p.sides == (BOUND, CLOSED) and p.interval is None
        assert min(calls) > x_hat and p.grid.min() == x_hat
        assert p.grid.max() >= half
    assert at_bound(0.0, (0.0, 5.0)) == -1 and at_bound(5.0, (0.0, 5.0)) == 1
    assert at_bound(2.0 * AT_BOUND * 5.0, (0.0, 5.0)) == 0 and at_bound(2.5, (0.0, 5.0)) == 0
    # mirrored: an estimate on the upper bound
    p = profile(lambda x, i, v: (0.5 * v**2 / se**2, np.array([v])), np.array([0.0]), 0, (-5.0, 0.0), 0.0, 0.1)
    assert p.sides == (CLOSED, BOUND) and p.grid.max() == 0.0 and p.grid.min() <= -half


def test_profile_reports_a_better_optimum_it_meets():
    def solve(x, i, value):
        return (value - 1.0) ** 2 - 1.0, np.array([value])

    p = profile(solve, np.zeros(1), 0, (-3.0, 3.0), 0.0, 0.5)
    assert p.best[0] < -0.5 and p.best[1][0] > 0.4


def test_autocorrelation_of_white_and_correlated_residuals():
    rng = np.random.default_rng(1)
    white = rng.standard_normal(5000)
    a = autocorrelation(white)
    assert a.shape == (21,) and a[0] == 1.0 and np.all(np.abs(a[1:]) < 4 / math.sqrt(5000))
    ar = np.empty(5000)  # AR(1) with phi = 0.8: rho(l) = 0.8^l
    ar[0] = 0.0
    for k in range(1, 5000):
        ar[k] = 0.8 * ar[k - 1] + rng.standard_normal()
    b = autocorrelation(ar, 3)
    np.testing.assert_allclose(b, 0.8 ** np.arange(4), atol=0.05)
    gappy = white.copy()
    gappy[::7] = np.nan  # missing samples drop out of the pairs
    assert np.all(np.abs(autocorrelation(gappy)[1:]) < 5 / math.sqrt(5000))
    assert np.isnan(autocorrelation(np.array([1.0, 2.0]), 3)[2])


def test_normalized_residuals():
    r = normalized_residuals([1.1, np.nan, 0.9], [1.0, 1.0, 1.0], 0.1)
    np.testing.assert_allclose(r, [1.0, np.nan, -1.0])
    with pytest.raises(ValueError, match="sigma"):
        normalized_residuals([1.0], [1.0], 0.0)
    with pytest.raises(ValueError, match="J must be a 2-d"):
        fisher_information(np.ones(3), 0.1)
