"""Bad inputs of pbrlab.optimal (issue 16 items 14 and 16): each one line, a TypeError or ValueError naming the
argument, the value and what is allowed, raised before any work; the two inputs that hung return at once."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from pbrlab import get_scenario
from pbrlab.control import Bounds
from pbrlab.optimal import BiasEKF, EconomicMPC, Playback, compare, evaluate, hold, make_problem, solve, solve_adjoint
from pbrlab.optimal.compare import setpoint_bound
from pbrlab.optimal.shooting import forward, interval_function
from pbrlab.scenarios import StepProfile

DAY = get_scenario("daylight")
SHORT = dataclasses.replace(DAY, duration=2.0)
PR = make_problem(SHORT, Ts=0.5)  # 4 intervals
GOOD_D = np.full(PR.n, 0.1)


def _nan_light(t):
    return np.full(np.shape(t), np.nan)


# (call, exception, text the message must hold: the argument's name, the value, what is allowed)
BAD = {
    "make_problem light nan": (lambda: make_problem(dataclasses.replace(SHORT, light=_nan_light)),
                               ValueError, r"light q0\(t\) of daylight/v1 .*must be finite and >= 0.*got nan"),
    "make_problem light negative": (lambda: make_problem(dataclasses.replace(SHORT, light=StepProfile((-5.0,)))),
                                    ValueError, r"light q0\(t\) of daylight/v1 .*>= 0.*got -5.0"),
    "make_problem light above Q0_MAX": (lambda: make_problem(dataclasses.replace(SHORT, light=StepProfile((2e6,)))),
                                        ValueError, r"<= 1e\+06 µmol m\^-2 s\^-1, got 2000000.0"),
    "make_problem Ts string": (lambda: make_problem(SHORT, Ts="0.1"), TypeError, r"^Ts must be a real number > 0 h, "
                                                                                r"got '0.1'$"),
    "make_problem Ts bool": (lambda: make_problem(SHORT, Ts=True), TypeError, r"^Ts must .* got True \(a bool\)$"),
    "make_problem Ts nan": (lambda: make_problem(SHORT, Ts=float("nan")), ValueError, r"^Ts must be finite and > 0 h"),
    "make_problem bounds string": (lambda: make_problem(SHORT, bounds="x"), TypeError,
                                   r"^bounds must be a pbrlab.control.Bounds.*got 'x'$"),
    "make_problem bounds tuple": (lambda: make_problem(SHORT, bounds=(0, 0.5)), TypeError,
                                  r"^bounds must be a pbrlab.control.Bounds.*got \(0, 0.5\)$"),
    "make_problem plant": (lambda: make_problem(SHORT, plant="takache"), TypeError, r"^plant must be a TakacheModel"),
    "make_problem objective": (lambda: make_problem(SHORT, 3), TypeError, r"^objective must be one of net"),
    "make_problem scenario": (lambda: make_problem("daylight"), TypeError, r"^scenario must be a pbrlab Scenario"),
    "make_problem n_sub huge": (lambda: make_problem(SHORT, n_sub=10**7), ValueError,
                                r"^n_sub must be an integer >= 1 and <= 10000, got 10000000$"),
    "make_problem n_sub float": (lambda: make_problem(SHORT, n_sub=2.0), TypeError, r"^n_sub must be an integer"),
    "make_problem period string": (lambda: make_problem(SHORT, "periodic", period="24"), TypeError, r"^period must"),
    "evaluate D too short": (lambda: evaluate(PR, np.zeros(3)), ValueError, r"^D must hold .* shape \(4,\), got "
                                                                           r"shape \(3,\)$"),
    "evaluate D nan": (lambda: evaluate(PR, np.full(PR.n, np.nan)), ValueError,
                       r"^every entry of D must be finite and >= 0 and <= 0.5 h\^-1, got nan at index 0$"),
    "evaluate D negative": (lambda: evaluate(PR, np.full(PR.n, -0.1)), ValueError, r"^every entry of D .*got -0.1"),
    "evaluate D strings": (lambda: evaluate(PR, ["0.1"] * PR.n), TypeError, r"^D must hold numbers"),
    "evaluate X0 nan": (lambda: evaluate(PR, GOOD_D, X0=float("nan")), ValueError,
                        r"^X0 must be finite and >= 1e-08 and <= 10000 kg m\^-3, got nan$"),
    "evaluate X0 bool": (lambda: evaluate(PR, GOOD_D, X0=True), TypeError, r"^X0 must .*\(a bool\)$"),
    "evaluate problem": (lambda: evaluate("p", GOOD_D), TypeError, r"^problem must be a Problem"),
    "forward D nan": (lambda: forward(PR, np.full(PR.n, np.nan)), ValueError, r"^every entry of D"),
    "hold X_target nan": (lambda: hold(PR, float("nan")), ValueError, r"^X_target must be finite"),
    "solve tol 0": (lambda: solve(PR, tol=0.0), ValueError, r"^tol must be finite and > 0, got 0.0$"),
    "solve tol negative": (lambda: solve(PR, tol=-1e-8), ValueError, r"^tol must be finite and > 0"),
    "solve tol nan": (lambda: solve(PR, tol=float("nan")), ValueError, r"^tol must be finite and > 0, got nan$"),
    "solve constr_tol nan": (lambda: solve(PR, constr_tol=float("nan")), ValueError, r"^constr_tol must be finite"),
    "solve max_iter 0": (lambda: solve(PR, max_iter=0), ValueError, r"^max_iter must be an integer >= 1"),
    "solve max_iter string": (lambda: solve(PR, max_iter="10"), TypeError, r"^max_iter must be an integer"),
    "solve D0 nan": (lambda: solve(PR, np.full(PR.n, np.nan)), ValueError, r"^every entry of D0 must be finite"),
    "solve problem": (lambda: solve(None), TypeError, r"^problem must be a Problem"),
    "solve_adjoint gtol nan": (lambda: solve_adjoint(PR, gtol=float("nan")), ValueError,
                               r"^gtol must be finite and > 0 kg m\^-3 h, got nan$"),
    "solve_adjoint gtol 0": (lambda: solve_adjoint(PR, gtol=0.0), ValueError, r"^gtol must be finite and > 0"),
    "solve_adjoint max_iter 0": (lambda: solve_adjoint(PR, max_iter=0), ValueError, r"^max_iter must be an integer"),
    "solve_adjoint max_iter bool": (lambda: solve_adjoint(PR, max_iter=True), TypeError, r"^max_iter .*\(a bool\)$"),
    "solve_adjoint outer 0": (lambda: solve_adjoint(PR, outer=0), ValueError, r"^outer must be an integer >= 1"),
    "interval_function n_sub": (lambda: interval_function(PR.P, 10**7, 0.01), ValueError,
                                r"^n_sub must be an integer >= 1 and <= 1000, got 10000000$"),
    "setpoint_bound nodes": (lambda: setpoint_bound(SHORT, None, None, PR.t, nodes=10**9), ValueError,
                             r"^nodes must be an integer >= 1 and <= 64"),
    "compare name": (lambda: compare("sunset"), ValueError, r"^name must be one of light-step"),
    "compare Ts string": (lambda: compare(Ts="0.1"), TypeError, r"^Ts must be a real number"),
    "compare bounds tuple": (lambda: compare(bounds=(0.0, 0.5)), TypeError, r"^bounds must be a pbrlab.control"),
    "compare guesses nan": (lambda: compare(guesses=(float("nan"),)), ValueError, r"^every entry of guesses"),
    "compare greedy_guess": (lambda: compare(greedy_guess="yes"), TypeError, r"^greedy_guess must be True or False"),
    "Playback D nan": (lambda: Playback([0.1, float("nan")]), ValueError, r"^every entry of D must be finite"),
    "Playback D strings": (lambda: Playback("0.1"), TypeError, r"^D must hold numbers"),
    "mpc Ts string": (lambda: EconomicMPC(DAY, Ts="0.1"), TypeError, r"^Ts must be a real number > 0 h, got '0.1'$"),
    "mpc Ts bool": (lambda: EconomicMPC(DAY, Ts=True), TypeError, r"^Ts must .*\(a bool\)$"),
    "mpc horizon string": (lambda: EconomicMPC(DAY, horizon="24"), TypeError, r"^horizon must be a real number > 0 h"),
    "mpc horizon nan": (lambda: EconomicMPC(DAY, horizon=float("nan")), ValueError, r"^horizon must be finite"),
    "mpc bounds string": (lambda: EconomicMPC(DAY, bounds="x"), TypeError, r"^bounds must be a pbrlab.control.Bounds"),
    "mpc bounds tuple": (lambda: EconomicMPC(DAY, bounds=(0, 0.5)), TypeError, r"^bounds must be a pbrlab.control"),
    "mpc model": (lambda: EconomicMPC(DAY, "takache"), TypeError, r"^model must be a TakacheModel"),
    "mpc every float": (lambda: EconomicMPC(DAY, every=1.5), TypeError, r"^every must be an integer"),
    "mpc n_sub huge": (lambda: EconomicMPC(DAY, Ts=0.1, horizon=2.4, n_sub=10**7), ValueError,
                       r"^n_sub must be an integer >= 1 and <= 1000, got 10000000$"),
    "mpc n_sub times horizon": (lambda: EconomicMPC(DAY, Ts=0.1, horizon=1000.0, n_sub=1000), ValueError,
                                r"^n_sub must keep the horizon within 100000 RK4 substeps"),
    "mpc tol nan": (lambda: EconomicMPC(DAY, tol=float("nan")), ValueError, r"^tol must be finite and > 0"),
    "mpc max_iter 0": (lambda: EconomicMPC(DAY, max_iter=0), ValueError, r"^max_iter must be an integer >= 1"),
    "mpc safe_D string": (lambda: EconomicMPC(DAY, safe_D="0.1"), TypeError, r"^safe_D must be a real number"),
    "mpc end bool": (lambda: EconomicMPC(DAY, end=True), TypeError, r"^end must .*\(a bool\)$"),
    "mpc time_limit 0": (lambda: EconomicMPC(DAY, time_limit=0.0), ValueError, r"^time_limit must be finite and > 0"),
    "mpc noise string": (lambda: EconomicMPC(DAY, noise="a"), TypeError, r"^noise must be a real number"),
    "mpc light": (lambda: EconomicMPC(3.0), TypeError, r"^light must be a function"),
    "mpc estimator": (lambda: EconomicMPC(DAY, estimator="x"), TypeError, r"^estimator must be a dict"),
    "ekf h_max string": (lambda: BiasEKF(None, DAY.light, h_max="0.05"), TypeError, r"^h_max must be a real number"),
    "ekf X0 bool": (lambda: BiasEKF(None, DAY.light, X0=True), TypeError, r"^X0 must .*\(a bool\)$"),
    "ekf gate nan": (lambda: BiasEKF(None, DAY.light, gate=float("nan")), ValueError, r"^gate must be finite"),
    "ekf max_rejects 2.5": (lambda: BiasEKF(None, DAY.light, max_rejects=2.5), TypeError, r"^max_rejects must be an "
                                                                                         r"integer >= 1"),
}


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_a_bad_argument_is_one_line_naming_it(case):
    call, exc, match = BAD[case]
    with pytest.raises(exc, match=match) as info:
        call()
    assert "\n" not in str(info.value)


def test_good_values_still_pass_and_the_defaults_come_from_the_config():
    X, H = evaluate(PR, GOOD_D, X0=0.2)
    assert X[0] == 0.2 and H > 0.0
    assert evaluate(PR, np.zeros(PR.n))[1] == 0.0  # D = 0 harvests nothing
    pr = make_problem(SHORT, Ts=np.float64(0.5), n_sub=np.int64(3), bounds=Bounds(0.0, 0.4))
    assert pr.q_stage.shape == (4, 7) and pr.D_max == 0.4
    assert make_problem(SHORT).Ts == pytest.approx(0.1, rel=1e-12)  # config "loop.Ts", the paper's 6 min


HANGS = """
import dataclasses, math
from pbrlab import get_scenario
from pbrlab.optimal import EconomicMPC, make_problem, solve
p = make_problem(dataclasses.replace(get_scenario("daylight"), duration=2.0), Ts=0.5)
for call in (lambda: solve(p, tol=float("nan")), lambda: EconomicMPC(get_scenario("daylight"), Ts=0.1, horizon=2.4,
                                                                      n_sub=10**7)):
    try:
        call()
        print("returned")
    except ValueError as exc:
        print(str(exc).split(",")[0])
"""


def test_the_inputs_that_hung_fail_at_once():
    # issue 16 item 14: both ran without end before; the limit is a generous hang guard, not a measurement
    out = subprocess.run([sys.executable, "-c", HANGS], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["tol must be finite and > 0", "n_sub must be an integer >= 1 and <= 1000"]
