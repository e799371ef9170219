"""The back-light controller in closed loop (``pbrlab.study.backlight``) against references written from the paper.

The references are those of tests/test_backlight.py, computed from the printed eqs. (2)-(5) and Table 1
independently of pbrlab: X_gamma by brentq on the printed profile at z = L, r_X by Gauss-Legendre over
depth, P* the bounded-Brent maximum of r_X over X.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pbrlab.study.backlight import LIGHTS, LOOP_WINDOW, backlight_loop, constant_light, window_production
from tests.test_backlight import G_c_ref, P_opt_ref, X_gamma_ref, r_X

pytest.importorskip("casadi")  # the productivity is pbrlab.optimal's RK4 quadrature


@pytest.fixture(scope="module")
def noiseless():
    return backlight_loop(seeds=1, noise=0.0, light_noise=0.0, daylight=False)


@pytest.mark.slow  # the fixture runs six 96 h loops (about 5 s)
@pytest.mark.parametrize("i", range(len(LIGHTS)))
def test_the_loop_settles_at_gamma_one_and_gives_its_productivity(noiseless, i):
    r = noiseless["constant"][i]
    q0 = r["q0"]
    X_ref = X_gamma_ref(q0)
    assert r["backlight"]["X"]["mean"] == pytest.approx(X_ref, rel=1e-8)
    # at the steady state the harvest per hour is D X = r_X(X_gamma): the printed eqs. (2)-(3)
    assert r["backlight"]["P"]["mean"] == pytest.approx(r_X(X_ref, q0), rel=1e-6)
    # within 0.3 % of the best steady state, and the model-based law holding X*(q0) cannot beat that best
    share = r["backlight"]["P"]["mean"] / P_opt_ref(q0)
    assert 0.997 < share < 1.0
    assert r["model-based"]["P"]["mean"] <= P_opt_ref(q0) * (1 + 1e-9)
    assert r["backlight"]["P"]["mean"] < r["model-based"]["P"]["mean"]


def test_the_window_production_of_a_constant_culture_is_d_x():
    # a culture held at X by D = mu(X) (no controller: a constant D from the plant's own steady state) harvests D X
    from pbrlab import TakacheModel, simulate
    from pbrlab.optimal import Playback

    plant, q0 = TakacheModel(), 600.0
    X = X_gamma_ref(q0)
    D = r_X(X, q0) / X
    sc = dataclasses.replace(constant_light(q0, X, hours=48.0), X0=X)
    tr = simulate(sc, Playback(np.full(480, D)), plant=plant, noise=0.0)
    assert window_production(sc, tr, LOOP_WINDOW) == pytest.approx(D * X, rel=1e-6)


def test_under_noise_the_loop_settles_within_the_noise():
    out = backlight_loop(seeds=2, daylight=False)
    for r in out["constant"]:
        X = r["backlight"]["X"]
        assert X["sd"] > 0.0  # the photodiode's 2 % noise moves it
        assert X["mean"] == pytest.approx(X_gamma_ref(r["q0"]), rel=2e-3)


@pytest.mark.slow
def test_on_daylight_every_policy_is_below_the_dynamic_optimum():
    out = backlight_loop(seeds=1, noise=0.0, light_noise=0.0)
    rows = {r["design"]: r for r in out["daylight"]}
    assert rows["dynamic optimum (no noise)"]["share"]["mean"] == 1.0
    for r in out["daylight"]:
        assert 0.5 < r["share"]["mean"] <= 1.0 + 1e-6 and r["washouts"] == 0
    bl = next(r for r in out["daylight"] if r["design"].startswith("back-light"))
    assert bl["G_target"] == pytest.approx(G_c_ref(100.0), rel=1e-9)  # G_c at the first light, the night's 100


@pytest.mark.parametrize("kw, err", [({"seeds": 0}, ValueError), ({"seeds": True}, TypeError),
                                     ({"noise": 1.0}, ValueError), ({"light_noise": -0.1}, ValueError),
                                     ({"daylight": 1}, TypeError)])
def test_bad_arguments_are_refused(kw, err):
    with pytest.raises(err):
        backlight_loop(**kw)


def test_window_production_refuses_a_window_outside_the_run():
    # review 3, finding 9: 15 h on a 10 h run wrapped k0 round to the end and returned 0.0061; -3 IndexError
    from pbrlab import simulate
    from pbrlab.optimal import Playback

    sc = constant_light(600.0, 0.3, hours=10.0)
    tr = simulate(sc, Playback(np.full(100, 0.03)), noise=0.0)
    for hours, err in ((15.0, ValueError), (-3.0, ValueError), (0.0, ValueError), (0.15, ValueError),
                       (True, TypeError)):
        with pytest.raises(err, match="hours"):
            window_production(sc, tr, hours)
    with pytest.raises(TypeError, match="tr"):
        window_production(sc, "run", 5.0)
    assert window_production(sc, tr, 10.0) > 0.0  # the whole run is a window


@pytest.mark.parametrize("args,err", [((-600.0, 0.3), ValueError), ((600.0, 0.3, -5.0), ValueError),
                                      ((600.0, 0.0), ValueError), ((True, 0.3), TypeError)])
def test_constant_light_refuses_bad_arguments(args, err):
    with pytest.raises(err):
        constant_light(*args)
