"""The D-optimal experiment (pbrlab.fit.design) and ``pbrlab design``."""

import csv
import dataclasses
import math

import numpy as np
import pytest

from pbrlab import config
from pbrlab.cli import main
from pbrlab.control import Bounds
from pbrlab.fit.design import Design, design, half_widths, simulate_design
from pbrlab.fit.predict import predictor, sensitivities, to_fit
from pbrlab.fit.synthetic import simulated_experiment
from pbrlab.fit.uncertainty import fisher_information
from pbrlab.models import SimplifiedModel, SimplifiedParams

SMALL = dict(Ts=0.5, segments=4, starts=2, seed=1)
"""A 10 h design of the simplified model: 20 intervals, 4 segments (about 2 s)."""


@pytest.fixture(scope="module")
def small() -> Design:
    return design("simplified", ["mu0", "mu_r"], 10.0, **SMALL)


def test_design_keeps_the_bounds_and_the_washout_constraint(small):
    d = small
    assert d.D.shape == (20,) and d.q0.shape == (20,) and d.t.shape == (21,) and d.segments == 4
    assert np.all(d.D >= config.get("loop.D_min")) and np.all(d.D <= config.get("loop.D_max"))
    assert len(np.unique(d.D)) <= 4  # piecewise constant over 4 segments of 5 intervals
    assert np.all(np.diff(d.D.reshape(4, 5), axis=1) == 0)
    # the simulator's plant under the designed D (no noise): the X the design predicted, never below X_min
    ex = simulate_design(d, noise=0.0)
    np.testing.assert_allclose(ex.X, d.X, rtol=1e-10)
    assert ex.X.min() >= d.X_min * (1 - 1e-6)


def test_design_is_no_worse_than_its_first_start_the_reference_run(small):
    """The first start is the reference run's D averaged per segment; IPOPT only climbs from there, and the
    reference itself (not piecewise constant) is scored by the same Fisher information."""
    d = small
    assert d.logdet == max(v for v, _ in d.starts)
    assert d.logdet >= d.logdet_ref - 1e-6
    assert all(s == "Solve_Succeeded" or s == "Solved_To_Acceptable_Level" for _, s in d.starts)
    assert len(d.starts) == 2


def test_half_widths_are_those_of_a_finite_difference_jacobian_of_the_simulator(small):
    """Reference: d ln X / d(ln mu0, ln mu_r, ln X0) by central differences of the simulator's plant
    (pbrlab.simulate's RK4, not the CasADi predictor), through the same Fisher information."""
    d = small
    base, h = SimplifiedParams(), 1e-5

    def lnX(mu0, mu_r, X0):
        p = dataclasses.replace(base, mu0=mu0, mu_r=mu_r)
        return np.log(simulated_experiment(d.D, d.q0, X0, plant=SimplifiedModel(p), Ts=d.Ts, noise=0.0).X)

    x = np.array([base.mu0, base.mu_r, d.X0])
    cols = []
    for i in range(3):
        up, dn = x.copy(), x.copy()
        up[i] *= math.exp(h)
        dn[i] *= math.exp(-h)
        cols.append((lnX(*up) - lnX(*dn)) / (2 * h))
    F = fisher_information(np.column_stack(cols), d.sigma)
    ref = half_widths("simplified", d.names, d.values, F)
    for k in d.names:
        assert d.half_width[k] == pytest.approx(ref[k], rel=1e-5)


def test_logdet_is_that_of_the_fisher_information_of_the_designed_sequence(small):
    d = small
    f = predictor("simplified", d.names, SimplifiedParams(), d.Ts, d.D.size)
    _, J = sensitivities(f, to_fit("simplified", d.names, [0.14, 0.013]), math.log(d.X0), d.D, d.q0)
    assert d.logdet == pytest.approx(np.linalg.slogdet(fisher_information(J, d.sigma))[1], rel=1e-12)
    assert d.ratio == pytest.approx(max(d.half_width_ref[k] / d.values[k] for k in d.names)
                                    / max(d.half_width[k] / d.values[k] for k in d.names))


def test_fisher_information_is_the_quadratic_form_the_design_optimizes():
    """The NLP writes F = J^T M J with M = fisher_information(I, sigma): true of the one formula for any J."""
    J = np.random.default_rng(3).normal(size=(30, 4))
    M = fisher_information(np.eye(30), 0.02)
    np.testing.assert_allclose(J.T @ M @ J, fisher_information(J, 0.02), rtol=1e-12)


def test_design_is_deterministic_for_a_seed(small):
    again = design("simplified", ["mu0", "mu_r"], 10.0, **SMALL)
    np.testing.assert_array_equal(again.D, small.D)


def test_pump_bounds_are_kept():
    d = design("simplified", ["mu0"], 5.0, Ts=0.5, segments=2, starts=1, D_bounds=Bounds(0.02, 0.08))
    assert d.D.min() >= 0.02 and d.D.max() <= 0.08
    assert d.D_ref.min() >= 0.02 and d.D_ref.max() <= 0.08


@pytest.mark.parametrize("kw, exc, words", [
    (dict(params=["mu0", "nope"]), ValueError, "nope"),
    (dict(params=["mu0", "mu0"]), ValueError, "twice"),
    (dict(params=[]), ValueError, "at least one"),
    (dict(model="monod"), ValueError, "monod"),
    (dict(hours=10.2), ValueError, "whole number"),
    (dict(hours=True), TypeError, "hours"),
    (dict(hours=math.nan), ValueError, "hours"),
    (dict(X_min=0.2), ValueError, "X_min"),
    (dict(X_min=0.0), ValueError, "X_min"),
    (dict(segments=21), ValueError, "segments"),
    (dict(segments=2.0), TypeError, "segments"),
    (dict(starts=0), ValueError, "starts"),
    (dict(sigma=0.0), ValueError, "sigma"),
    (dict(base=SimplifiedModel()), TypeError, "base"),
    (dict(light="daylight"), TypeError, "light"),
    (dict(light=lambda t: -1.0 + 0 * t), ValueError, "light"),
    (dict(D_bounds=(0.0, 0.5)), TypeError, "D_bounds"),
    (dict(progress="say"), TypeError, "progress"),
])
def test_bad_arguments_are_one_line_naming_them(kw, exc, words):
    args = dict(model="simplified", params=["mu0"], hours=10.0, Ts=0.5, segments=4, starts=1)
    args.update(kw)
    with pytest.raises(exc, match=words) as info:
        design(args.pop("model"), args.pop("params"), args.pop("hours"), **args)
    assert "\n" not in str(info.value)


@pytest.mark.slow
def test_designed_experiment_narrows_the_widest_interval_at_least_twice():
    """Issue 17, item 7: K, Phi, J_resp of Table 1, 50 h at Ts 0.1 h, against the constant-reference run
    of the same length (a prediction from the Fisher information at 1 % noise)."""
    d = design("takache", ["K", "Phi", "J_resp"], 50.0, starts=2)
    assert d.ratio >= 2.0
    assert all(d.half_width[k] < d.half_width_ref[k] for k in d.names)
    assert d.X.min() >= d.X_min * (1 - 1e-6)


def test_cli_design_writes_the_sequence_and_prints_the_table(tmp_path, capsys, small):
    out = tmp_path / "d"
    rc = main(["design", "--model", "simplified", "--params", "mu0,mu_r", "--hours", "10", "--Ts", "0.5",
               "--segments", "4", "--starts", "2", "--seed", "1", "--out", str(out), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "mu0" in text and "mu_r" in text and "narrower" in text
    with open(out / "design.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["t", "D", "q0"] and len(rows) == 21
    d = small  # design("simplified", ["mu0", "mu_r"], 10.0, **SMALL), the command's settings, made once per module
    np.testing.assert_array_equal([float(r["D"]) for r in rows[:-1]], d.D)
    np.testing.assert_array_equal([float(r["t"]) for r in rows], d.t)
    assert (out / "reference.csv").is_file() and (out / "summary.json").is_file()


@pytest.mark.parametrize("argv, words", [
    (["--params", "K,Foo", "--hours", "10"], "Foo"),
    (["--params", "K", "--hours", "10.05"], "whole number"),
    (["--params", "K", "--hours", "nan"], "--hours"),
    (["--params", "K", "--hours", "ten"], "ten"),
    (["--params", "K", "--hours", "10", "--model", "monod"], "monod"),
    (["--params", "mu0", "--hours", "10", "--model", "simplified", "--X-min", "1"], "X_min"),
    (["--params", "K", "--hours", "10", "--out", ""], "--out"),
])
def test_cli_design_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    argv = list(argv) + ([] if "--out" in argv else ["--out", "d"])
    assert main(["design", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pbrlab: error:") and words in err and "\n" not in err
    assert list(tmp_path.iterdir()) == []


def test_z95_is_derived_from_the_profiles_chi2():
    from scipy.stats import norm

    from pbrlab.fit.design import Z95
    from pbrlab.fit.uncertainty import THRESHOLD

    assert Z95 == math.sqrt(2.0 * THRESHOLD)  # one source: chi2(1, 0.95) = Z95**2
    assert Z95 == pytest.approx(norm.ppf(0.975), rel=1e-13)  # the standard normal's 97.5 % quantile


def test_design_and_fit_share_one_rule_for_starts_and_seed():
    from pbrlab.fit.estimate import MAX_STARTS, check_starts

    args = dict(Ts=0.5, segments=4)
    with pytest.raises(ValueError) as fit_rule:
        check_starts(MAX_STARTS + 1)
    with pytest.raises(ValueError) as design_rule:
        design("simplified", ["mu0"], 10.0, starts=MAX_STARTS + 1, **args)
    assert str(design_rule.value) == str(fit_rule.value) and str(MAX_STARTS) in str(fit_rule.value)
    with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 2\*\*63 - 1\]"):
        design("simplified", ["mu0"], 10.0, starts=1, seed=2**63, **args)


def test_cli_design_and_fit_refuse_starts_in_the_same_words(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["design", "--params", "K", "--hours", "10", "--starts", "1001", "--out", "d"]) == 2
    design_err = capsys.readouterr().err.strip()
    (tmp_path / "x.csv").write_text("t,X,D,q0\n0,1,0.01,100\n", encoding="utf-8")
    assert main(["fit", "x.csv", "--params", "K", "--starts", "1001"]) == 2
    fit_err = capsys.readouterr().err.strip()
    assert "--starts" in design_err and design_err.partition("error: ")[2] == fit_err.partition("error: ")[2]
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("argv, words", [
    (["--hours", "1e9"], "is 10000000000 samples of Ts = 0.1 h; at most 1000000 samples, i.e. hours <= 100000"),
    (["--hours", "10", "--out", "."], "is the current directory or holds it"),  # io's check_output_dir
])
def test_cli_design_says_what_a_limit_counts(tmp_path, capsys, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    argv = list(argv) + ([] if "--out" in argv else ["--out", "d"])
    assert main(["design", "--params", "K", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pbrlab: error:") and words in err and "\n" not in err, err
    assert list(tmp_path.iterdir()) == []
