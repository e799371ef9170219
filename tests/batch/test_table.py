"""The run table of simulate_batch: every refusal before any run, and columns that are the batch's own."""

import numpy as np
import pytest

from pbrlab import loop
from pbrlab.batch import engine, simulate_batch


@pytest.mark.parametrize("column,bad,match", [
    ("tau", 0.25, "tau must be a whole number"),              # the iP's pack_columns
    ("es_min_step", 1.0, "es_min_step must be at most es_step"),  # extremum seeking's
])
def test_a_law_refusal_in_the_last_block_comes_before_any_run(monkeypatch, column, bad, match):
    # blocks of 4 runs: the bad value sits in the last row of the third block; no kernel call may come first
    monkeypatch.setattr(engine, "PACK_BLOCK", 4)
    calls = []
    real = loop.run_loops
    monkeypatch.setattr(loop, "run_loops", lambda *a, **k: calls.append(1) or real(*a, **k))
    kind = "model-free" if column == "tau" else "extremum-seeking"
    N = 11
    values = np.full(N, engine.RUN_COLUMNS[column], dtype=float)
    values[-1] = bad
    with pytest.raises(ValueError, match=match):
        simulate_batch({"controller": [kind] * N, column: values}, chunk=2)
    assert calls == []


def test_columns_are_copies_of_the_input():
    names = np.array(["pi", "model-free", "pi"])
    quad = np.array(["simpson", "trapezoid", "simpson"])
    tau_c = np.array([1.0, 2.0, 3.0])
    res = simulate_batch({"controller": names, "quadrature": quad, "tau_c": tau_c})
    before = res.settings(1)
    names[:] = "model-based"
    quad[:] = "simpson"
    tau_c[:] = 9.0
    assert list(res.columns["controller"]) == ["pi", "model-free", "pi"]
    assert list(res.columns["quadrature"]) == ["simpson", "trapezoid", "simpson"]
    assert list(res.columns["tau_c"]) == [1.0, 2.0, 3.0]
    assert res.settings(1) == before


def test_defaulted_columns_are_read_only_views_as_documented():
    res = simulate_batch({"controller": ["pi", "pi"]})
    assert not res.columns["noise"].flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        res.columns["noise"][0] = 0.1
    own = np.array(res.columns["noise"])  # the documented way to a writeable copy
    own[0] = 0.1
    assert res.columns["noise"][0] == engine.RUN_COLUMNS["noise"]
