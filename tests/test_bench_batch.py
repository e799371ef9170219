"""Smoke test of benchmarks/bench_batch.py: tiny sizes, correctness of every method (not timing)."""

import importlib.util
import math
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_batch.py"


def load_bench():
    spec = importlib.util.spec_from_file_location("bench_batch", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_bench_batch_quick(capsys):
    bench = load_bench()
    out = bench.main(["--quick", "--runs", "8", "--subset", "1", "--subset-single", "2", "--memory",
                      "--memory-runs", "16", "--chunk", "8"])
    printed = capsys.readouterr().out
    assert "| method |" in printed and "(ii) solve_ivp" in printed
    # the engine is the single-run simulator's arithmetic, and close to RK45 at rtol 1e-8
    assert out["engine_vs_i"] < 1e-9
    # (ii) is RK45 at rtol 1e-8 per interval: its own error bounds the deviation (5e-11 measured)
    assert out["engine_vs_ii"] < 1e-7
    assert out["single_vs_ii"] < 1e-7
    if not math.isnan(out["control_vs_ii"]):  # python-control installed: same RK45 as (ii)
        assert out["control_vs_ii"] < 1e-6
    assert out["X_engine"].shape == (2, 501) and out["X_ii"].shape == (1, 501) and out["X_i"].shape == (2, 501)
    assert np.all(out["X_engine"][:, 0] == 0.17)
    methods = [r["method"] for r in out["rows"]]
    assert any(m.startswith("engine") for m in methods) and any(m.startswith("(ii)") for m in methods)
    for r in out["rows"]:
        assert r["runs_per_s"] > 0 and math.isfinite(r["speedup"])
    mem = out["memory"]
    assert mem["runs"] == 16 and mem["rss_peak_mib"] >= mem["rss_base_mib"] > 0 and math.isfinite(mem["mean_metric"])
    assert out["million"] is None
