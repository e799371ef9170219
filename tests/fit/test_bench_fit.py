"""Smoke test of benchmarks/bench_fit.py: its experiment and its coverage figures (never timing)."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binomtest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


@pytest.fixture(scope="module")
def bench_fit():
    spec = importlib.util.spec_from_file_location("bench_fit", BENCH / "bench_fit.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["bench_fit"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_experiment_is_the_issues(bench_fit):
    """50 h at Ts = 0.1 h, D stepping every 5 h, the daylight light, 1 % noise; truth K x1.3, Phi x0.8, J_resp x1.2."""
    e = bench_fit.experiment(500, 4)
    assert e.n == 500 and e.Ts == 0.1 and np.count_nonzero(np.diff(e.D)) == 9
    assert 0.005 < np.std(e.y / e.X - 1.0) < 0.015
    t, b = bench_fit.TRUE, bench_fit.BASE
    assert (t.K / b.K, t.Phi / b.Phi, t.J_resp / b.J_resp) == pytest.approx((1.3, 0.8, 1.2))


@pytest.mark.parametrize(("hits", "total"), [(19, 20), (0, 20), (20, 20), (180, 200)])
def test_share_interval_is_clopper_pearson(bench_fit, hits, total):
    s, lo, hi = bench_fit.share(hits, total)
    ci = binomtest(hits, total).proportion_ci(confidence_level=0.95, method="exact")
    assert s == hits / total and (lo, hi) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_cover_one_counts_the_truth(bench_fit):
    """K alone fitted to data of the plant whose Phi and J_resp also differ from Table 1 (held at Table 1 in the
    fit): the profile closes, but on a K far below the true 156 (about 100, se 1.4), so the interval misses it.
    cover_one must say so (False, not None: the interval exists), as the interval compared by hand here shows."""
    from pbrlab.fit import estimate

    out = bench_fit.cover_one((120, 1, ("K",)))
    assert out["seed"] == 1 and out["covers"] == {"K": False}
    r = estimate.fit(bench_fit.experiment(120, 1), "takache", ("K",))
    lo, hi = r.intervals["K"]
    assert hi < bench_fit.TRUE.K  # the truth above the interval: what False says
