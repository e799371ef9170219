"""Smoke tests of the benchmark scripts: tiny sizes, the accuracy of every method (never timing)."""

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from pbrlab import TakacheModel
from pbrlab.models import PlantParams

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def load(name: str):
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def bench_batch():
    return load("bench_batch")


def test_lean_rate_is_the_closed_form(bench_batch):
    # the lean baseline's scalar math transcription against the public numpy closed form, over the
    # whole domain: q0 = 0 and outside the fit range, the thin branch (delta L <= 1) and dense cultures
    X = np.array([0.0, 1e-9, 1e-3, 0.05, 0.0765, 0.0766, 0.2, 1.0, 5.0, 50.0, 1e3, 1e4])
    q0 = np.array([0.0, 1e-300, 1.0, 50.0, 100.0, 600.0, 1000.0, 1500.0, 1e4, 1e6])
    XX, QQ = (a.ravel() for a in np.meshgrid(X, q0))
    rng = np.random.default_rng(3)
    XX = np.concatenate([XX, rng.uniform(0.0, 5.0, 500)])
    QQ = np.concatenate([QQ, rng.uniform(0.0, 1500.0, 500)])
    rate = bench_batch.lean_rate(PlantParams())
    lean = np.array([rate(float(x), float(q)) for x, q in zip(XX, QQ)])
    ref = TakacheModel().growth_rate(XX, QQ)
    # the two differ by libm vs numpy rounding of exp/log (an ulp), amplified only where
    # photosynthesis and respiration cancel (r_X crosses 0): 4e-14 relative, 2e-16 absolute measured
    np.testing.assert_allclose(lean, ref, rtol=1e-13, atol=1e-15)
    assert np.all(lean[XX == 0.0] == 0.0)


def test_bench_batch_quick(bench_batch, capsys):
    out = bench_batch.main(["--quick", "--runs", "8", "--subset-lean", "2", "--subset", "1", "--subset-single", "2",
                            "--memory", "--memory-runs", "16", "--chunk", "8"])
    printed = capsys.readouterr().out
    assert "| method |" in printed and "lean: solve_ivp" in printed and "headline:" in printed
    # the engine is the single-run simulator's arithmetic (RK4 in ln X; 4e-16 measured)
    assert out["engine_vs_i"] < 1e-9
    # the lean loop is RK45 at rtol 1e-8 per interval: its own error bounds the deviation (5e-11 measured)
    assert out["engine_vs_lean"] < 1e-7
    assert out["single_vs_lean"] < 1e-7
    # (ii) is the same solver on the public rate, equal to the lean rate to rounding (3e-16 measured)
    assert out["ii_vs_lean"] < 1e-7
    if not math.isnan(out["control_vs_lean"]):  # python-control installed: the same RK45 again
        assert out["control_vs_lean"] < 1e-6
    assert out["X_engine"].shape == (2, 501) and out["X_lean"].shape == (2, 501) and out["X_i"].shape == (2, 501)
    assert out["X_ii"].shape == (1, 501)
    assert np.all(out["X_engine"][:, 0] == 0.17) and np.all(out["X_lean"][:, 0] == 0.17)
    methods = [r["method"] for r in out["rows"]]
    assert methods[:3] == ["engine, record=True", "engine, metrics only", "lean: solve_ivp RK45 loop, scalar math rate"]
    for r in out["rows"]:
        assert r["runs_per_s"] > 0 and math.isfinite(r["speedup"])
    assert out["headline"] == out["rows"][1]["speedup"]
    mem = out["memory"]
    assert mem["runs"] == 16 and mem["rss_peak_mib"] >= mem["rss_base_mib"] > 0 and math.isfinite(mem["mean_metric"])
    assert out["million"] is None


def test_bench_rate_quick(capsys):
    bench = load("bench_rate")
    out = bench.main(["--pairs", "2000", "--repeat", "3", "--quad-pairs", "20", "--dense-pairs", "5"])
    head = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("headline:"))
    assert out["goal_met"] == (out["headline"] >= bench.GOAL)
    assert head.endswith("met)" if out["goal_met"] else "MISSED)")
    rows = {r["method"]: r for r in out["rows"]}
    cf, gl = rows["growth_rate (public, closed form)"], rows["lean GL-64"]
    # against quad at epsrel 1e-13: the closed form is exact up to rounding (1e-14 measured on 300 pairs);
    # GL-64 carries its truncation error (8e-12 measured on 300 pairs, X <= 5 kg m^-3)
    assert cf["err"] < 1e-12 and cf["err_dense"] < 1e-12
    assert gl["err"] < 1e-10
    # the lean GL-64 and the public GL-64 path are one quadrature rule: the same error to rounding
    assert rows["GL-64 via mean_oxygen_rate_quadrature"]["err"] == pytest.approx(gl["err"], rel=1e-3)
    assert out["headline"] == cf["vs_gl"] > 0 and gl["vs_gl"] == 1.0


def test_bench_rate_refuses_fewer_than_three_rounds(capsys):
    with pytest.raises(SystemExit) as exc:
        load("bench_rate").main(["--pairs", "2000", "--repeat", "2"])
    assert exc.value.code == 2 and "--repeat must be >= 3" in capsys.readouterr().err


def test_bench_adaptive_refuses_a_bad_model_in_one_line(capsys):
    bench = load("bench_adaptive")
    for spec in ("simplified:abc", "foo:1", "simplified:-1"):
        with pytest.raises(SystemExit) as exc:
            bench.make_model(spec)
        err = capsys.readouterr().err
        assert exc.value.code == 2 and err.startswith("bench_adaptive: error: ") and err.count("\n") == 1


def test_lean_gl64_is_the_public_rule():
    bench = load("bench_rate")
    m = TakacheModel()
    rng = np.random.default_rng(5)
    X, q0 = rng.uniform(0.01, 5.0, 300), rng.uniform(0.0, 1500.0, 300)
    p = m.params
    conv = p.M_x / p.nu_O2X * 3600.0
    ref = m.mean_oxygen_rate_quadrature(X, q0, "gauss", 64) * conv * X  # eqs. (3)-(5) at the same 64 nodes
    # chunks of 7 pairs: the chunk edges must not matter; rounding only (the products are summed in another order)
    np.testing.assert_allclose(bench.gl64_growth_rate(X, q0, p, chunk=7), ref, rtol=1e-11, atol=1e-16)


def test_bench_versions_refuses_a_tree_that_is_not_pbrlab(tmp_path, capsys):
    bench = load("bench_versions")
    with pytest.raises(SystemExit) as exc:
        bench.main(["--base", str(tmp_path)])
    assert exc.value.code == 2
    assert "not a pbrlab source tree" in capsys.readouterr().err


def test_bench_versions_same_tree(capsys):
    # the current tree against itself: every answer identical, every figure measured for both
    bench = load("bench_versions")
    out = bench.main(["--base", str(BENCH.parent), "--rounds", "1", "--pairs", "2000", "--runs", "8"])
    assert out["same"] == {"simulate": 0.0, "rate": 0.0, "batch": 0.0}
    for key in ("import_s", "simulate_first_s", "simulate_repeat_s", "rate_evals_per_s", "batch_runs_per_s",
                "batch_peak_rss_mib"):
        s = out["summary"][key]
        assert s["median"]["base"] > 0 and s["median"]["current"] > 0 and math.isfinite(s["ratio"])
    assert "| figure | base | current |" in capsys.readouterr().out


def test_bench_versions_refuses_a_base_that_is_neither_a_folder_nor_a_commit(tmp_path, capsys):
    bench = load("bench_versions")
    with pytest.raises(SystemExit) as exc:
        bench.main(["--base", "no-such-revision-of-pbrlab"])
    assert exc.value.code == 2
    assert "neither a folder nor a commit" in capsys.readouterr().err


def test_bench_memory_quick():
    # one child of 30 runs in calls of 10: the figures of a measurement, every run's IAE finite
    bench = load("bench_memory")
    r = bench.measure(30, 10)
    assert r["runs"] == 30 and r["chunk"] == 10 and r["finite_iae"] == 30
    assert r["maxrss_mib"] >= r["maxrss_after_warmup_mib"] > 0 and r["cpu_s"] > 0
