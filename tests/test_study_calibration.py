"""The calibration study (pbrlab.study.calibration) on a short case, its rendering and ``pbrlab study calibration``."""

import json
import math

import numpy as np
import pytest

from pbrlab.cli import main
from pbrlab.fit.data import read_experiment
from pbrlab.fit.predict import predictor, to_fit
from pbrlab.models import SimplifiedParams
from pbrlab.report.calibration import calibration_main
from pbrlab.study.calibration import FITTED, CalibrationSettings, fit_identifiable, run_calibration
from pbrlab.study.economic import MODELS, MPCSettings

SHORT = CalibrationSettings(params=("mu0", "mu_r"), hours=20.0, Ts=0.25, starts=1,
                            mpc=MPCSettings(seeds=1, Ts=0.25, horizon=12.0, every=4, n_sub=5, duration=12.0))
"""A 20 h design (80 samples) and the MPC on the first 12 h of daylight, one seed (about 15 s)."""


@pytest.fixture(scope="module")
def short():
    return run_calibration(SHORT)


@pytest.mark.slow
def test_the_fitted_model_is_the_best_explanation_of_the_designed_data(short):
    """The fit's parameters are those of its model, and its prediction is the simplified model's at them."""
    st = short
    res = st.fit
    assert res.model == "simplified" and set(res.names) | set(st.dropped) == {"mu0", "mu_r"}
    assert st.model.params == res.params
    for k in res.names:
        assert res.values[k] == getattr(st.model.params, k)
    ex = st.experiment
    assert ex.X is not None and ex.X.min() > 0.01  # the Table 1 plant did not wash out under the design
    np.testing.assert_array_equal(ex.D, st.design.D)
    # the fitted curve is the predictor's at the fitted values and the fitted X0
    f = predictor("simplified", res.names, SimplifiedParams(), ex.Ts, ex.n)
    lnX = np.array(f(to_fit("simplified", res.names, [res.values[k] for k in res.names]), math.log(res.X0[0]),
                     ex.D, ex.q0)).ravel()
    np.testing.assert_allclose(res.predicted[0], np.exp(lnX), rtol=1e-9)
    # Table 1's plant grows faster than Table 2's mu0 = 0.14 in this light: the fit moves mu0 off the start
    assert res.values["mu0"] != pytest.approx(0.14, rel=1e-3)


@pytest.mark.slow
def test_the_mpc_runs_every_model_on_the_same_case(short):
    st = short
    labels = [r["model"] for r in st.mpc["rows"]]
    assert labels == [FITTED, *MODELS]
    for r in st.mpc["rows"]:
        assert r["runs"] == 1 and r["washouts"] == 0
        assert 0.0 < r["share_mean"] <= 1 + 1e-7  # no policy beats the dynamic optimum of the same plant
    assert st.share(FITTED) == st.mpc["rows"][0]["share_mean"]
    assert st.optimum_net > 0


def test_a_parameter_on_its_bound_is_kept_there_not_dropped(tmp_path):
    """mu_r on a closed-loop light-step run of the Table 1 plant sits on its default lower bound (the data want
    less respiration): the study keeps it there and says the fit is conditional on it. Before, such a parameter
    was called "not identifiable", dropped and reset to Table 2's 0.013, ten times farther from the data."""
    assert main(["simulate", "light-step", "--out", str(tmp_path / "s")]) == 0
    lines = []
    res, dropped = fit_identifiable(read_experiment(tmp_path / "s" / "trajectory.csv"), ("mu0", "mu_r"), starts=1,
                                    seed=0, say=lines.append)
    assert dropped == () and res.names == ("mu0", "mu_r") and res.at_bound == {"mu_r": "lower"}
    assert res.params.mu_r == pytest.approx(res.bounds["mu_r"][0], rel=1e-6) and res.params.mu_r < 0.013
    assert lines == [f"kept on its bound: {res.note}"] and "mu_r at its lower bound" in res.note
    with pytest.raises(TypeError, match="experiment"):
        fit_identifiable("run.csv", ("mu0",), starts=1, seed=0)


def test_settings_are_checked():
    with pytest.raises(ValueError, match="mu0"):
        CalibrationSettings(params=("mu_r",))
    with pytest.raises(ValueError, match="K"):
        CalibrationSettings(params=("mu0", "K"))
    with pytest.raises(TypeError, match="mpc"):
        CalibrationSettings(mpc={"seeds": 1})
    with pytest.raises(ValueError, match="hours"):
        CalibrationSettings(hours=-1.0)


@pytest.mark.slow
def test_calibration_main_writes_the_page(tmp_path, short, monkeypatch):
    """calibration_main asks run_calibration for the study of its settings, then draws and writes it. The study is
    the module's, computed once: run_calibration(SHORT) is deterministic, and the module's fixture made that call."""
    asked = []

    def the_same_study(settings, *, workers=1, say=None):
        asked.append((settings, workers))
        return short

    monkeypatch.setattr("pbrlab.study.calibration.run_calibration", the_same_study)
    out = calibration_main(tmp_path / "cal", say=lambda m: None, settings=SHORT)
    assert asked == [(SHORT, 1)]
    for name in ("calibration.md", "calibration.html", "calibration.json", "figures/design.png", "figures/fit.png",
                 "figures/shares.png"):
        assert (out / name).is_file(), name
    data = json.loads((out / "calibration.json").read_text())
    assert [r["model"] for r in data["mpc"]] == [FITTED, *MODELS]
    assert "simplified, fitted" in (out / "calibration.md").read_text()


@pytest.mark.parametrize("argv, words", [
    (["--seeds", "0"], "--seeds"),
    (["--workers", "0"], "--workers"),
    (["--out", ""], "--out"),
])
def test_cli_refuses_bad_values_in_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    argv = list(argv) + ([] if "--out" in argv else ["--out", "c"])
    assert main(["study", "calibration", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pbrlab: error:") and words in err and "\n" not in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("study", ["economic", "calibration"])
@pytest.mark.parametrize("argv, words", [
    (["--seeds", "100000000"], "--seeds must be an integer from 1 to 10000, got 100000000"),
    (["--workers", "100000"], "--workers must be an integer from 1 to 4096, got 100000"),
])
def test_both_studies_bound_seeds_and_workers_by_one_rule(tmp_path, capsys, monkeypatch, study, argv, words):
    monkeypatch.chdir(tmp_path)
    assert main(["study", study, *argv, "--out", "c"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"pbrlab: error: {words}"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("exc", [ValueError("seeds must be an integer >= 1, got 0"),
                                 RuntimeError("no start of the fit converged")])
def test_cli_reports_a_failed_calibration_in_one_line(tmp_path, capsys, monkeypatch, exc):
    def fails(*args, **kwargs):
        raise exc

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("pbrlab.report.calibration.calibration_main", fails)
    assert main(["study", "calibration", "--out", "c"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"pbrlab: error: study calibration: {exc}"
