"""The studies past the paper: the shipped robustness spec and the followed-setpoint study."""

from pathlib import Path

import numpy as np

from pbrlab.study.beyond import followed_setpoint_study, robustness_spec
from pbrlab.sweep.spec import load_spec

ROOT = Path(__file__).resolve().parents[1]


def test_the_example_spec_is_the_reproduced_study():
    # examples/robustness.toml is what `pbrlab reproduce` runs: same normalized spec, same rows.
    example = load_spec(ROOT / "examples" / "robustness.toml")
    study = robustness_spec()
    assert example.digest == study.digest and example.n_runs == 21 * 11 * 100 * 3
    rows_a, rows_b = example.rows(1000, 1100), study.rows(1000, 1100)
    for k in rows_a:
        np.testing.assert_array_equal(rows_a[k], rows_b[k])


def test_followed_study_accounts_for_every_run():
    f = followed_setpoint_study(seeds=2)
    assert [(r["scenario"], r["controller"]) for r in f.rows] == [
        (s, k) for s in ("daylight", "daylight-followed") for k in ("model-based", "model-free", "pi")]
    for r in f.rows:
        assert r["runs"] == 2 and r["washout"] == 0
        t, X, D = f.trajectories[r["scenario"], r["controller"]]
        assert t.shape == X.shape == D.shape == (501,)
    # gain_pct is the relative difference of the two rows it names
    by = {(r["scenario"], r["controller"]): r for r in f.rows}
    a, b = by["daylight", "pi"]["net"], by["daylight-followed", "pi"]["net"]
    assert f.gain_pct("pi", "net") == 100 * (b - a) / a
