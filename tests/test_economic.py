"""The economic study (pbrlab.study.economic) on a short case, and its rendering (pbrlab.report.economic)."""

import dataclasses
import json

import numpy as np
import pytest

from pbrlab import get_scenario
from pbrlab.optimal import Comparison, make_problem, solve
from pbrlab.report.economic import economic_document, economic_main, optimum_figure, pareto_figure, share_figure
from pbrlab.study.economic import MODELS, EconomicStudy, MPCSettings, mpc_study, read_tune

SETTINGS = MPCSettings(seeds=2, Ts=0.25, horizon=12.0, every=4, n_sub=5, duration=12.0)


@pytest.fixture(scope="module")
def short():
    """The MPC study on the first 12 h of daylight, 2 seeds, and the optimum of that case."""
    sc = dataclasses.replace(get_scenario("daylight"), duration=12.0)
    opt = solve(make_problem(sc, "net", Ts=SETTINGS.Ts))
    return opt, mpc_study(SETTINGS, opt.value)


def test_mpc_study_keeps_bounds_and_never_beats_the_optimum(short):
    opt, mpc = short
    assert [r["model"] for r in mpc["rows"]] == list(MODELS)
    for r in mpc["rows"]:
        assert r["runs"] == 2 and r["D_raw_outside"] == 0 and r["washouts"] == 0
        # no policy on this grid beats the dynamic optimum of the same plant (IPOPT's tolerance aside)
        assert r["share_max"] <= 1 + 1e-7
        assert r["solve_time_max"] >= r["solve_time_mean"] > 0
    plant = mpc["rows"][0]
    assert plant["share_mean"] > 0.97  # the right model under 1 % noise stays close to the optimum
    assert mpc["trajectories"]["plant"]["t"][-1] == 12.0


def test_mpc_study_spread_lowest_X_and_raw_moves(short):
    """sd over seeds with ddof = 1 (a sample sd); lowest X over t > 0 (X0 is the scenario's, no result);
    D_raw (the solver's move before the clip) outside the bounds, counted per run and summed per model."""
    opt, mpc = short
    for r in mpc["rows"]:
        mine = [x for x in mpc["runs"] if x["model"] == r["model"]]
        assert r["share_sd"] == pytest.approx(np.std([x["net"] / opt.value for x in mine], ddof=1), rel=1e-12)
        assert r["D_raw_outside"] == sum(x["D_raw_outside"] for x in mine)
        tr = mpc["trajectories"][r["model"]]
        raw = np.array(tr["D_raw"])
        assert mine[0]["D_raw_outside"] == int(np.sum((raw < 0.0) | (raw > 0.5)))
        assert mine[0]["X_min"] == min(tr["X"][1:]) and mine[0]["X_min"] != tr["X"][0]


def _tune_folder(tmp_path):
    d = tmp_path / "result"
    d.mkdir()
    summary = {"name": "t", "objective": "IAE", "scenarios": ["light-step"],
               "designs": [{"label": "pi", "kind": "pi", "paper": {"tau_c": 1.0},
                            "validation": [{"tuning": "paper", "J": 1.0, "TV": 4.0, "washouts": 0},
                                           {"tuning": "no budget", "params": {"tau_c": 0.5}, "J": 0.8, "TV": 6.0,
                                            "washouts": 0, "survived": 0.9}]}]}
    (d / "summary.json").write_text(json.dumps(summary))
    (d / "pareto.csv").write_text("design,TV,J,IAE,tau_c\npi,6.0,0.8,0.01,0.5\npi,3.0,1.1,0.02,2.0\n")
    return tmp_path


def test_read_tune_reads_a_finished_tune_and_refuses_anything_else(tmp_path):
    t = read_tune(_tune_folder(tmp_path))  # the store above result/ is accepted too
    assert t["pareto"] == {"pi": [(3.0, 1.1), (6.0, 0.8)]}
    assert t["designs"][0]["validation"][1]["params"] == {"tau_c": 0.5}
    with pytest.raises(ValueError, match="holds no summary.json"):
        read_tune(tmp_path / "result" / "nothing")


def test_the_report_renders_every_part(short, tmp_path):
    opt, mpc = short
    net = {"bound": opt.value * 1.1, "optimum": opt.value, "greedy": opt.value * 0.95}
    comp = Comparison(scenario="daylight/v1", optima={"net": opt, "periodic": opt}, checks={},
                      agreement={"net": 1e-9}, replay_error={"net": 1e-12}, net=net, best_constant_X=0.3,
                      structure={"hours": {"D_min": 6.0, "D_max": 1.0, "arc": 5.0}, "arcs": [], "arc_gap": (0.0, 0.0)})
    greedy = {"t": opt.t, "X": opt.X, "D": opt.D, "X_star": opt.X}
    st = EconomicStudy(comparison=comp, greedy=greedy, mpc=mpc, settings=SETTINGS,
                       tune=read_tune(_tune_folder(tmp_path)))
    for fig in (optimum_figure(st), share_figure(st), pareto_figure(st.tune)):
        assert fig.axes
    md = economic_document(st, {"optimum": "o.png", "shares": "s.png", "pareto": "p.png"}).markdown()
    assert "| simplified mu0=0.07 |" in md and "| pi | no budget | tau_c=0.5 |" in md and "(p.png)" in md


@pytest.mark.parametrize("kw, match", [({"seeds": 0}, "seeds must be an integer >= 1"),
                                       ({"tune": "no/such/tune"}, "does not exist")])
def test_economic_main_refuses_bad_settings_before_any_work(tmp_path, kw, match):
    with pytest.raises(ValueError, match=match):
        economic_main(tmp_path / "out", say=lambda s: None, **kw)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("default", [False, True])
def test_a_bad_tune_spec_is_refused_before_any_work(tmp_path, monkeypatch, default):
    """A spec that does not load (given, or the default examples/tune.toml) is one line before the optimum."""
    import pbrlab.study.economic as eco

    def computed(*a, **kw):
        raise AssertionError("the study started computing")

    monkeypatch.setattr(eco, "compare", computed)
    monkeypatch.setattr(eco, "mpc_study", computed)
    bad = tmp_path / "bad.toml"
    bad.write_text('[tune]\nname = "x"\nscenario = "nope"\n')
    if default:
        monkeypatch.setattr(eco, "DEFAULT_TUNE_SPEC", bad)
    with pytest.raises(ValueError, match="bad.toml"):
        economic_main(tmp_path / "out", say=lambda s: None, tune=None if default else bad)
    assert not (tmp_path / "out").exists()
    with pytest.raises(ValueError, match="holds no summary.json"):
        economic_main(tmp_path / "out", say=lambda s: None, tune=tmp_path)
    assert not (tmp_path / "out").exists()


def test_economic_main_refuses_a_folder_that_is_not_an_output(tmp_path):
    (tmp_path / "keep.txt").write_text("mine")
    with pytest.raises(ValueError, match="not empty and is not a pbrlab"):
        economic_main(tmp_path, say=lambda s: None)
    assert (tmp_path / "keep.txt").read_text() == "mine"
