"""The model-free productivity optimizer (pbrlab.control.extremum_seeking): its bookkeeping against the formulas of
its docstring, its compiled step against its Python controller, its properties (no model, bounded D and setpoint,
determinism), and its kind through every front end."""

from __future__ import annotations

import configparser
import dataclasses
import math
import re

import numpy as np
import pytest

from pbrlab import config, get_scenario, simulate
from pbrlab.batch import simulate_batch
from pbrlab.control import Bounds, Sample, check_controller
from pbrlab.control.extremum_seeking import MAX_STEP, NAME, THETA_RANGE, WINDOW, ExtremumSeekingController
from pbrlab.metrics import run_metrics
from pbrlab.registry import get_kind

from ..test_contracts import CONFIG, MARK, contract_names, copy_tree, inject, lint, report

MODULE = "pbrlab.control.extremum_seeking"
TS = 0.1


def days(n: int):
    """``daylight`` run for n days."""
    return dataclasses.replace(get_scenario("daylight"), duration=24.0 * n)


class Slow(ExtremumSeekingController):
    """The same law stepped from Python (a subclass is not packed): the reference for the compiled loop."""


def feed(c, y, D, hours, q0=500.0, y_ref=0.2, t0=0.0):
    """Step ``c`` every Ts over ``hours`` with the measurement y(t) and the applied D (u_prev); the D it returned."""
    out = []
    for k in range(int(round(hours / TS)) + 1):
        t = t0 + k * TS
        out.append(c.step(Sample(t, y(t), y_ref, 0.0, q0, D if k else None)))
    return out


# -- the bookkeeping ---------------------------------------------------------------------------------------------

def test_the_setpoint_starts_at_the_reference_and_follows_the_light():
    c = ExtremumSeekingController(q_scale=800.0)
    c.step(Sample(0.0, 0.2, 0.3, q0=400.0))
    assert c.setpoint == pytest.approx(0.3, rel=1e-15) and c.theta == pytest.approx(0.3 / 1.5, rel=1e-15)
    c.step(Sample(0.1, 0.2, 0.9, q0=1200.0))  # a later reference is not read; the light is: theta (1 + q0 / q_scale)
    assert c.setpoint == pytest.approx(0.2 * (1.0 + 1200.0 / 800.0), rel=1e-15)
    c.step(Sample(0.2, 0.2, 0.3, q0=math.nan))  # light not measured: the last measured one
    assert c.setpoint == pytest.approx(0.5, rel=1e-15)
    d = ExtremumSeekingController()
    d.step(Sample(0.0, 0.2, 0.25))  # no light at all: a constant setpoint, the reference
    assert d.setpoint == 0.25 and d.theta == 0.25


def test_a_period_s_production_is_its_harvest_plus_the_gain_of_the_window_means():
    # y constant, D applied constant: J = D y P (the trapezoid of a constant), the means of y equal
    P, D, y = 24.0, 0.1, 0.2
    c = ExtremumSeekingController(es_period=P)
    feed(c, lambda t: y, D, P + P / WINDOW + TS)  # past b_1 = t0 + w + P
    assert c.production == pytest.approx(D * y * P, rel=1e-12)
    assert c.theta == pytest.approx(0.2 / 1.5 * 1.25, rel=1e-12)  # the first move: up by es_step (no secant yet)
    # y rising linearly: the windows' means gain exactly the rise over one period
    c = ExtremumSeekingController(es_period=P)
    feed(c, lambda t: 0.2 + 0.001 * t, 0.0, P + P / WINDOW + TS)
    assert c.production == pytest.approx(0.001 * P, rel=1e-9)


def test_the_secant_moves_the_scale_and_the_step_is_bounded():
    P = 24.0
    w = P / WINDOW
    for gain, expect in ((1e-3, math.log1p(0.05)), (0.5, None), (1e3, math.log1p(0.25))):
        c = ExtremumSeekingController(es_gain=gain)
        # J_0 = 0.1 * 0.2 * 24 under y = 0.2; then y = 0.22 from the first move on, D unchanged
        feed(c, lambda t: 0.2, 0.1, P + w + TS)
        phi1 = math.log(c.theta)
        J0 = c.production
        feed(c, lambda t: 0.22, 0.1, P - 2 * TS, t0=P + w + 2 * TS)  # up to b_2 = t0 + w + 2 P
        J1 = c.production
        step = math.log(c.theta) - phi1
        g = (J1 - J0) / (0.5 * (abs(J1) + abs(J0))) / math.log1p(0.25)
        assert J1 > J0
        want = expect if expect is not None else min(max(gain * g, math.log1p(0.05)), math.log1p(0.25))
        assert step == pytest.approx(want, rel=1e-12), gain


def test_the_scale_stays_within_its_range():
    # production that grows period after period whatever the setpoint (y rising forever), a huge gain and step:
    # theta runs into the end of its range, THETA_RANGE theta_0, and never past it
    c = ExtremumSeekingController(es_period=2.4, es_step=1.0, es_gain=1e3)
    theta0, seen = None, []
    for k in range(4000):
        t = k * TS
        D = c.step(Sample(t, 0.2 * (1.0 + 0.01 * t), 0.2, 0.0, 100.0, 0.3))
        theta0 = theta0 or c.theta
        seen.append(c.theta)
        assert 0.0 <= D <= 0.5
    assert theta0 / THETA_RANGE * (1 - 1e-12) <= min(seen) and max(seen) <= theta0 * THETA_RANGE * (1 + 1e-12)
    assert max(seen) == pytest.approx(theta0 * THETA_RANGE, rel=1e-12)


def test_bounded_finite_D_whatever_the_samples():
    rng = np.random.default_rng(0)
    b = Bounds(0.02, 0.3)
    c = ExtremumSeekingController(es_period=2.4, bounds=b)
    bad = [math.nan, math.inf, -math.inf, -1.0, 0.0, 1e6]
    t = 0.0
    for k in range(3000):
        y = float(rng.choice(bad)) if rng.random() < 0.1 else float(rng.uniform(0.05, 0.6))
        q = float(rng.choice(bad)) if rng.random() < 0.1 else float(rng.uniform(0.0, 1500.0))
        t += TS if rng.random() < 0.97 else float(rng.choice([0.0, -TS, 5.0]))  # repeats, steps back, gaps
        ts = t if rng.random() < 0.99 else float(rng.choice([1e300, math.nan, -1e300]))  # now and then a wild clock
        u = None if rng.random() < 0.5 else float(rng.choice([0.1, math.nan, -1.0, 2.0]))
        D = c.step(Sample(ts, y, 0.2, 0.0, q, u))
        assert math.isfinite(D) and b.D_min <= D <= b.D_max, k
    check_controller(ExtremumSeekingController())


def test_a_wild_clock_sample_does_not_stop_the_bookkeeping():
    # one sample stamped 1e300 h (or going back) and the periods that follow are measured as before it
    P, D, y = 24.0, 0.1, 0.2
    c = ExtremumSeekingController(es_period=P)
    feed(c, lambda t: y, D, 5.0)
    c.step(Sample(1e300, y, 0.2, 0.0, 500.0, D))
    c.step(Sample(-5.0, y, 0.2, 0.0, 500.0, D))
    feed(c, lambda t: y, D, 2 * P, t0=5.1)
    assert c.production == pytest.approx(D * y * P, rel=1e-12)


def test_waits_for_a_good_sample_to_start():
    c = ExtremumSeekingController(D_init=0.05)
    assert c.step(Sample(0.0, math.nan, 0.2)) == 0.05 and math.isnan(c.setpoint)
    assert c.step(Sample(0.1, 0.2, math.nan)) == 0.05 and math.isnan(c.setpoint)
    c.step(Sample(0.2, 0.2, 0.3, q0=0.0))
    assert c.setpoint == 0.3


@pytest.mark.parametrize("kw, error, match", [
    ({"es_step": 1.5}, ValueError, "es_step"), ({"es_min_step": 0.3}, ValueError, "es_min_step must be at most"),
    ({"es_period": 0.5}, ValueError, "es_period"), ({"es_period": 2e4}, ValueError, "es_period"),
    ({"es_gain": 0.0}, ValueError, "es_gain"), ({"q_scale": -1.0}, ValueError, "q_scale"),
    ({"es_gain": True}, TypeError, "es_gain"), ({"q_scale": "1000"}, TypeError, "q_scale"),
    ({"tau": 0.15}, ValueError, "tau"), ({"a": 0.0}, ValueError, "a"), ({"bounds": (0.0, 0.5)}, TypeError, "bounds"),
])
def test_bad_settings(kw, error, match):
    with pytest.raises(error, match=match):
        ExtremumSeekingController(**kw)


def test_a_bad_run_column_is_named():
    with pytest.raises(ValueError, match="es_period"):
        simulate_batch({"controller": [NAME, NAME], "es_period": [24.0, 0.2]}, "light-step")
    with pytest.raises(ValueError, match="es_min_step must be at most es_step"):
        simulate_batch({"controller": [NAME], "es_min_step": [0.5]}, "light-step")
    with pytest.raises(ValueError, match="es_step"):
        simulate_batch({"controller": [NAME], "es_step": [MAX_STEP + 0.5]}, "light-step")


# -- one step, compiled or not ----------------------------------------------------------------------------------

def test_compiled_equals_the_python_step_bit_for_bit():
    sc = days(4)
    a = simulate(sc, ExtremumSeekingController(), noise=0.01, seed=3)
    b = simulate(sc, Slow(), noise=0.01, seed=3)
    for field in ("X", "D"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    np.testing.assert_array_equal(a.extras["setpoint"], b.extras["setpoint"])
    assert a.settings.to_dict()["controller"]["kind"] == NAME


def test_every_tuning_reaches_the_engine():
    # tests/batch/test_every_parameter.py leaves es_gain and es_min_step to this test (its 6 h cases give them no
    # secant to act on); each tuning, perturbed alone, moves the run, and the batch row is the Python loop's bits
    sc = days(6)
    steps = {"es_gain": 1.0, "es_min_step": 0.12, "es_step": 0.4, "es_period": 20.0, "q_scale": 600.0, "a": -0.3,
             "Kp": 3.0, "tau": 1.0}
    m = len(steps) + 1  # row 0 nominal, row i the i-th tuning perturbed
    table = {"controller": [NAME] * m, "seed": [2] * m, "noise": [0.01] * m}
    for i, (k, v) in enumerate(steps.items(), 1):
        table[k] = [v if j == i else config.get(f"{NAME}.{k}") for j in range(m)]
    res = simulate_batch(table, sc, record=True)
    nominal = simulate(sc, Slow(), noise=0.01, seed=2)
    np.testing.assert_array_equal(res.X[0], nominal.X)
    for i, (k, v) in enumerate(steps.items(), 1):
        tr = simulate(sc, Slow(**{k: v}), noise=0.01, seed=2)
        np.testing.assert_array_equal(res.X[i], tr.X, err_msg=k)
        np.testing.assert_array_equal(res.D[i], tr.D, err_msg=k)
        assert np.max(np.abs(tr.X / nominal.X - 1.0)) > 1e-3, k


def test_reset_and_seeds_make_it_deterministic():
    sc = days(3)
    a = simulate(sc, Slow(), noise=0.01, seed=11)
    c = Slow()
    b = simulate(sc, c, noise=0.01, seed=11)
    again = simulate(sc, c, noise=0.01, seed=11)  # simulate resets it: nothing is left of the last run
    other = simulate(sc, Slow(), noise=0.01, seed=12)
    np.testing.assert_array_equal(a.D, b.D)
    np.testing.assert_array_equal(a.D, again.D)
    assert not np.array_equal(a.D, other.D)
    s = [Sample(k * TS, 0.2 + 0.01 * math.sin(k), 0.2, q0=300.0) for k in range(500)]
    c = ExtremumSeekingController(es_period=2.4)
    first = [c.step(x) for x in s]
    c.reset()
    assert [c.step(x) for x in s] == first


# -- what it is for ----------------------------------------------------------------------------------------------

def test_it_improves_on_the_ip_at_the_paper_s_reference():
    # benchmarks/bench_extremum_seeking.py: over days 3-10 of daylight, 98.2 % of the periodic optimum per day
    # (min 97.6 % over 20 seeds) against the iP's 78.7 % at 0.175 kg m^-3: a ratio of 1.25. Here day 3 of a
    # 3-day run, net production = the trapezoid of the harvest + the biomass gained, 5 seeds each.
    n = 5
    sc = days(3)
    res = simulate_batch({"controller": [NAME] * n + ["model-free"] * n, "seed": np.tile(np.arange(n), 2),
                          "noise": np.full(2 * n, 0.01)}, sc, record=True)
    k = round(48.0 / TS)
    net = []
    for i in range(2 * n):
        tr = res.trajectory(i)
        net.append(run_metrics(tr, [(0.0, 48.0), (48.0, 72.0)]).phases[1].harvested + tr.X[-1] - tr.X[k])
    ratio = np.array(net[:n]) / np.array(net[n:])
    assert np.all(ratio > 1.2), ratio
    assert not np.any(res.metrics["washout"])
    assert np.all((res.D >= 0.0) & (res.D <= 0.5))


# -- no model ----------------------------------------------------------------------------------------------------

def test_the_model_free_contract_holds_the_module():
    cp = configparser.ConfigParser()
    cp.read(CONFIG, encoding="utf-8")
    contract = cp["importlinter:contract:model-free"]
    assert MODULE in contract["source_modules"].split()
    assert {"pbrlab.models", "pbrlab.setpoint"} <= set(contract["forbidden_modules"].split())


def test_a_model_import_breaks_the_contract(tmp_path):
    tree = copy_tree(tmp_path)
    line = inject(tree, "pbrlab/control/extremum_seeking.py", f"from ..models import TakacheModel  {MARK}")
    rc, out = lint(tree)
    name = contract_names()["model-free"]
    status, text = report(out)[name]
    assert rc != 0 and status == "BROKEN", out
    assert re.search(rf"{re.escape(MODULE)} -> pbrlab.models \((?:l\.\d+, )*l\.{line}\b", text), text


# -- the kind through the front ends -----------------------------------------------------------------------------

def test_the_registry_and_the_command_line_offer_it(tmp_path, capsys):
    from pbrlab import cli

    kind = get_kind(NAME)
    assert kind.cls is ExtremumSeekingController and kind.diagnostic[0] == "setpoint"
    c = kind.make(es_gain=0.3)
    assert isinstance(c, ExtremumSeekingController) and c.es_gain == 0.3 and c.Kp == 5.0
    assert cli.main(["simulate", "light-step", "--controller", NAME, "--es-gain", "0.3", "--out",
                     str(tmp_path / "out")]) == 0
    assert (tmp_path / "out").is_dir()
    capsys.readouterr()
    assert cli.main(["simulate", "light-step", "--controller", NAME, "--es-step", "2"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pbrlab: error:") and "es_step" in err and len(err.strip().splitlines()) == 1


def test_a_sweep_spec_runs_it(tmp_path):
    from pbrlab.sweep import parse_spec
    from pbrlab.sweep.runner import run_sweep

    spec = parse_spec({"sweep": {"name": "es", "scenario": "daylight", "Ts": 0.1, "seeds": 2, "chunk": 4},
                       "controller": [{"kind": NAME, "es_gain": [0.3, 0.6]}, {"kind": "model-free"}]})
    table = run_sweep(spec, tmp_path / "out", progress=False).table.to_pydict()
    rows = [i for i, c in enumerate(table["controller"]) if c == NAME]
    assert len(rows) == 4 and sorted({table["es_gain"][i] for i in rows}) == [0.3, 0.6]
    i = rows[0]
    ref = simulate_batch({"controller": [NAME], "es_gain": [table["es_gain"][i]], "seed": [table["seed"][i]]},
                         "daylight")
    assert table["IAE"][i] == ref.metrics["IAE"][0]


@pytest.mark.slow
def test_the_tuner_takes_it(tmp_path):
    import tomllib
    from pathlib import Path

    from pbrlab.tune.run import run_tune
    from pbrlab.tune.spec import parse_tune_spec

    data = tomllib.loads((Path(__file__).resolve().parents[2] / "examples" / "tune-small.toml").read_text())
    data["tune"].update(generations=2, popsize=4)
    data["design"] = [{"kind": NAME, "search": {"es_gain": [0.1, 1.0]}}]
    res = run_tune(parse_tune_spec(data), tmp_path / "t")
    assert 0.1 <= res.summary["designs"][0]["validation"][1]["params"]["es_gain"] <= 1.0 and res.runs > 0


def test_the_gym_env_runs_it_as_simulate_does():
    pytest.importorskip("gymnasium")
    from pbrlab.interop.gym import ControllerPolicy, EnvRanges, PBREnv

    env = PBREnv(ranges=EnvRanges.fixed("daylight", noise=0.01))
    policy = ControllerPolicy(ExtremumSeekingController())
    obs, info = env.reset(seed=0, options={"noise_seed": 4})
    X, trunc = [info["X"]], False
    while not trunc:
        obs, _, term, trunc, info = env.step(policy(obs, info))
        X.append(info["X"])
        assert not term
    tr = simulate(get_scenario("daylight"), ExtremumSeekingController(), seed=4)
    np.testing.assert_array_equal(np.array(X), tr.X)
