"""Case 1 with mu as the regulated variable: its mu references, the figures of mu tracking, the study's run."""

from __future__ import annotations

import numpy as np
import pytest

from pbrlab import TakacheModel
from pbrlab.scenarios import StepProfile
from pbrlab.study.light import case1_mu_references, case2_mu_reference, mu_figures, run_light
from pbrlab.trajectory import Trajectory

from .test_backlight import r_X

PLANT = TakacheModel()


def test_case1_mu_references_are_the_plants_mu_at_the_papers_X_references():
    (mu1, mu2), times = case1_mu_references()
    assert times == (30.0,)
    # the paper's text: y_ref 0.38 at q0 = 600, 0.17 at q0 = 100; mu = r_X / X by quadrature of eqs. 2-5
    assert mu1 == pytest.approx(r_X(0.38, 600.0) / 0.38, rel=1e-9)
    assert mu2 == pytest.approx(r_X(0.17, 100.0) / 0.17, rel=1e-9)


def test_case2_mu_reference_is_the_plants_mu_at_0175_under_the_daylight():
    ref = case2_mu_reference(Ts=0.1)
    assert ref.knots[0] == 0.0 and ref.knots[-1] == 50.0 and len(ref.knots) == 501
    # night (q0 = 100 until 6 h) and noon (q0 = 1000 at 12 h): mu = r_X / X by quadrature of eqs. 2-5
    assert ref(np.array([3.0]))[0] == pytest.approx(r_X(0.175, 100.0) / 0.175, rel=1e-9)
    assert ref(np.array([12.0]))[0] == pytest.approx(r_X(0.175, 1000.0) / 0.175, rel=1e-9)
    f = mu_figures(_trajectory(np.full(61, 0.3)), ref, PLANT)  # a tabulated reference makes one phase
    assert f["start"] == [0.0] and f["end"] == [6.0]


def _trajectory(X, step=True):
    t = np.arange(X.size) * 0.1
    q0 = np.where((t < 3.0) | (not step), 600.0, 100.0)
    return Trajectory(t=t, q0=q0, X=X, y=X, y_ref=X, D=np.zeros_like(X))


def test_mu_figures_by_hand():
    ref = StepProfile((0.05, 0.03), (3.0,))
    X = np.linspace(0.2, 0.4, 61)  # 6 h of samples, a step of the reference at 3 h
    tr = _trajectory(X)
    f = mu_figures(tr, ref, PLANT, last_hours=1.0)
    mu = np.array([r_X(x, q) / x for x, q in zip(X, tr.q0)])  # the plant's mu by quadrature
    e1, e2 = mu[:31] - 0.05, mu[30:] - 0.03  # phase 1 closes with the sample at 3 h, phase 2 starts there
    assert f["start"] == [0.0, 3.0] and f["end"] == [3.0, 6.0]
    assert f["IAE_mu"][0] == pytest.approx(np.trapezoid(np.abs(e1), dx=0.1), rel=1e-8)
    assert f["IAE_mu"][1] == pytest.approx(np.trapezoid(np.abs(e2), dx=0.1), rel=1e-8)
    assert f["offset_mu"][0] == pytest.approx(np.mean(mu[20:30] - 0.05), rel=1e-8)  # [2, 3) h
    assert f["offset_mu_pct"][1] == pytest.approx(100 * np.mean(mu[50:60] - 0.03) / 0.03, rel=1e-8)
    assert f["X_end"] == [X[30], X[-1]]
    # a culture held exactly where mu = mu_ref has no error
    held = mu_figures(_trajectory(np.full(61, 0.3), step=False), float(PLANT.specific_growth_rate(0.3, 600.0)), PLANT)
    assert held["IAE_mu"] == [0.0] and held["offset_mu"] == [0.0]


def test_mu_figures_refuse_bad_arguments():
    tr = _trajectory(np.full(61, 0.3))
    with pytest.raises(TypeError, match="plant"):
        mu_figures(tr, 0.05, plant="Table 1")
    with pytest.raises(ValueError, match="last_hours"):
        mu_figures(tr, 0.05, last_hours=0.0)
    with pytest.raises(TypeError, match="mu_ref"):
        mu_figures(tr, "0.05")


@pytest.mark.slow
def test_the_study_tracks_mu_on_case_1():
    st = run_light(seeds=1, noise=0.0, actuator_rows=False)
    assert st.mu_ref == case1_mu_references()[0]
    row = {r["design"]: r for r in st.mu_rows}["growth-rate K_mu=8 (mu_ref)"]
    # without noise the fast law holds mu within 0.1 % of each reference over the last 5 h of each phase
    assert all(abs(v) < 0.1 for v in row["offset_mu_pct"])
    slow = {r["design"]: r for r in st.mu_rows}["growth-rate K_mu=4 (mu_ref)"]
    assert slow["IAE_mu"][1] > row["IAE_mu"][1]  # the default gain tracks the light step more slowly
    # and so brings X to the paper's X references, which it never sees (mu(X) is monotone: one X per mu)
    assert row["X_end"][0] == pytest.approx(0.38, rel=1e-3) and row["X_end"][1] == pytest.approx(0.17, rel=1e-3)
    noisy = run_light(seeds=2, actuator_rows=False)  # under 1 % noise, the sample sd over seeds is reported
    assert all(sd > 0 for r in noisy.mu_rows for sd in r["IAE_mu_sd"])
    # case 2: mu_ref(t) = mu(0.175, q0(t)) moves all day and the mu estimate lags it (tau_mu / 2), so a few %
    # of mu offset remain; X still ends within 1 % of the paper's 0.175, which the law never sees
    case2 = {r["design"]: r for r in st.case2["rows"]}
    assert list(case2) == list({r["design"]: r for r in st.mu_rows})
    fast2 = case2["growth-rate K_mu=8 (mu_ref)"]
    assert abs(fast2["offset_mu_pct"][0]) < 5.0 and fast2["X_end"][0] == pytest.approx(0.175, rel=0.01)
    ip2 = case2["model-free iP (X_ref, the paper)"]  # holding X at 0.175 is holding mu at mu_ref
    assert abs(ip2["offset_mu_pct"][0]) < 0.01 and ip2["IAE_mu"][0] < 0.1 * fast2["IAE_mu"][0]
    assert st.actuator == {}
    assert np.all(st.backlight.ratio > 0.997)
    assert [r["electricity"] for r in st.value] == [0.05, 0.15, 0.30]
    assert all(r["optimum"]["value"] >= max(h["value"] for h in r["fixed"].values()) for r in st.value)
    # the gain of control is a difference of values (a ratio blows up where the held value is near 0)
    assert all(r["gain"][k] == r["optimum"]["value"] - h["value"] for r in st.value for k, h in r["fixed"].items())
    # the value curves are net_value at X*(q0), the margins the lti loop's at the first phase
    from pbrlab.light_value import Prices, net_value
    from pbrlab.setpoint import optimal_setpoint

    q = st.value_curves["q0"]
    np.testing.assert_array_equal(st.value_curves["0.3"],
                                  net_value(optimal_setpoint(PLANT, q).X, q, Prices(electricity=0.3), PLANT))
    lti = pytest.importorskip("pbrlab.interop.lti")
    for K, gm in st.mu_law["margins"].items():
        assert gm == lti.law_loop("growth-rate", 600.0, 0.38, mu_ref=st.mu_ref[0], K_mu=K).margins()["gain_margin"]
    from pbrlab.report.light import light_document

    text = light_document(st, {"backlight": "b.png", "value": "v.png", "mu": "m.png", "loop": "l.png"}).markdown()
    assert f"L = {PLANT.params.L:g} m" in text and f"{gm:.3f}" in text and "1.125" not in text
