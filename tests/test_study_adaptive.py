"""The adaptive study (pbrlab.study.adaptive), its rendering (pbrlab.report.adaptive) and ``pbrlab study adaptive``."""

import csv
import dataclasses
import json

import numpy as np
import pytest

from pbrlab import get_scenario
from pbrlab.cli import main
from pbrlab.optimal import evaluate, hold, make_problem, solve
from pbrlab.reference import attainable_reference
from pbrlab.report.adaptive import CSV_COLUMNS, SMOKE, _pct, _spread, adaptive_main, write_csv
from pbrlab.study.adaptive import MODEL_ERRORS, NOT_AVAILABLE, AdaptiveSettings, adaptive_class, mpc_rows
from pbrlab.study.economic import MODELS

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


# --- settings and the command's refusals (fast) ------------------------------------------------------------------

@pytest.mark.parametrize("changes, words", [
    ({"seeds": 0}, "seeds"), ({"seeds": True}, "seeds"), ({"noise": 1.0}, "noise"), ({"horizon": -1.0}, "horizon"),
    ({"es_days": 4, "es_first": 5}, "es_first"), ({"es_days": 10**6}, "es_days"), ({"duration": 0.0}, "duration"),
])
def test_settings_refuse_bad_values_naming_them(changes, words):
    with pytest.raises((ValueError, TypeError), match=words):
        AdaptiveSettings(**changes)


def test_fast_settings_are_the_short_case():
    s = AdaptiveSettings.fast(3)
    assert (s.seeds, s.duration, s.es_days, s.es_first) == (3, 12.0, 4, 3)
    assert s.mpc.seeds == 3 and s.mpc.duration == 12.0 and s.mpc.horizon == s.horizon
    assert s.smoke and not AdaptiveSettings().smoke  # --fast judges no goal


def test_a_smoke_runs_csv_says_so_and_judges_no_goal(tmp_path):
    rows = [{"controller": "a", "goal": None}, {"controller": "b"}]
    write_csv(rows, tmp_path / "s.csv", smoke=True)
    write_csv([{"controller": "a", "goal": True}], tmp_path / "f.csv")
    smoke, full = (list(csv.DictReader(open(tmp_path / f))) for f in ("s.csv", "f.csv"))
    assert [r["run"] for r in smoke] == [SMOKE, SMOKE] and SMOKE.startswith("--fast smoke run")
    assert [r["goal"] for r in smoke] == ["not judged", ""] and (full[0]["run"], full[0]["goal"]) == ("full", "True")


@pytest.mark.parametrize("adaptive, plain, met", [([0.98, 0.99], [0.975, 0.985], True),  # >= 97 %, gains > 0
                                                   ([0.96, 0.96], [0.90, 0.90], False),  # below 97 %
                                                   ([0.99, 0.975], [0.97, 0.99], False),  # a seed 1.5 points below
                                                   ([0.98, 0.98], [0.981, 0.981], False)])  # mean gain -0.1 point
def test_the_adaptive_goal_of_issue_18_from_synthetic_runs(adaptive, plain, met):
    """Issue 18: >= 97 % of the optimum on average, mean gain over the MPC > -0.01 point, no seed more than
    1 point below it (the full study's rows; a --fast run sets them to None)."""
    figs = {"D_raw_outside": 0, "failures": 0, "retries": 0, "solves": 1, "solve_time_mean": 0.1,
            "solve_time_max": 0.1, "washouts": 0, "X_min": 0.2, "model": "m"}

    def study(shares):
        return {"rows": [figs], "runs": [{"model": "m", "seed": k, "net": v, "total_variation_D": 1.0,
                                          "estimates": {"mu0": 0.1}, "alarms": 0} for k, v in enumerate(shares)]}
    (row,) = mpc_rows("adaptive MPC", "adaptive MPC", "c", study(adaptive), 1.0, paired=study(plain))
    assert row["goal"] is met
    assert row["vs_mpc_min"] == pytest.approx(100 * min(a - b for a, b in zip(adaptive, plain, strict=True)))


def test_one_run_has_no_spread():
    assert _spread(91.234, 0.0, 1) == "91.23 (n = 1)" and _spread(91.234, 0.5, 2) == "91.23 ± 0.50"
    assert _pct({"share_mean": 0.5, "share_sd": 0.0, "runs": 1}) == "50.00 (n = 1)"


def test_model_errors_are_the_three_simplified_models_and_takache_off_by_30_percent():
    from pbrlab import TakacheModel

    labels = list(MODEL_ERRORS)
    assert labels[:3] == [k for k in MODELS if k.startswith("simplified")]  # the economic study's labels
    t1 = TakacheModel().params
    for label, f in zip(labels[3:], (1.3, 0.7)):
        p = MODEL_ERRORS[label].params
        assert p.K == pytest.approx(f * t1.K, rel=1e-15) and p.Phi == pytest.approx(f * t1.Phi, rel=1e-15)
        assert {k: v for k, v in vars(p).items() if k not in ("K", "Phi")} == \
            {k: v for k, v in vars(t1).items() if k not in ("K", "Phi")}


@pytest.mark.parametrize("argv, words", [
    (["--seeds", "0"], "--seeds must be an integer from 1 to 10000, got 0"),
    (["--seeds", "100000000"], "--seeds must be an integer from 1 to 10000, got 100000000"),
    (["--workers", "100000"], "--workers must be an integer from 1 to 4096, got 100000"),
])
def test_cli_bounds_seeds_and_workers_by_the_studies_rule(tmp_path, capsys, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    assert main(["study", "adaptive", *argv, "--out", "c"]) == 2
    assert capsys.readouterr().err.strip() == f"pbrlab: error: {words}"
    assert list(tmp_path.iterdir()) == []


def test_cli_refuses_a_folder_that_is_not_an_output_before_any_work(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "notes.txt").write_text("mine")

    def never(*args, **kwargs):
        raise AssertionError("the study ran")

    monkeypatch.setattr("pbrlab.report.adaptive.run_adaptive", never)
    assert main(["study", "adaptive", "--fast", "--out", "c"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "pbrlab: error: output directory 'c' is not empty and is not a pbrlab output; choose another --out"
    assert [p.name for p in (tmp_path / "c").iterdir()] == ["notes.txt"]


def test_a_failed_study_leaves_nothing_on_disk(tmp_path, capsys, monkeypatch):
    def fails(*args, **kwargs):
        raise ValueError("no periodic orbit")

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("pbrlab.report.adaptive.run_adaptive", fails)
    assert main(["study", "adaptive", "--fast", "--out", "c"]) == 2
    assert capsys.readouterr().err.strip() == "pbrlab: error: study adaptive: no periodic orbit"
    assert list(tmp_path.iterdir()) == []


def test_without_casadi_the_command_names_the_extra(tmp_path):
    from tests.test_cli_extras import run_without

    out = run_without(("casadi",), ["study", "adaptive", "--fast", "--out", "o"], tmp_path)
    assert out["rc"] == 2 and out["err"].strip().endswith("pip install 'pbrlab[optimal]'"), out
    assert len(out["err"].strip().splitlines()) == 1 and list(tmp_path.iterdir()) == []


def test_the_reproduce_report_links_the_study():
    import inspect

    from pbrlab.report import reproduce

    assert "`pbrlab study adaptive --out results/adaptive`" in inspect.getsource(reproduce.build_report)


# --- the fast study, end to end (slow) ---------------------------------------------------------------------------

SEEDS = 2


@pytest.fixture(scope="module")
def fast(tmp_path_factory):
    """``pbrlab study adaptive --fast --seeds 2`` into a folder: its JSON, CSV, page and the folder."""
    out = tmp_path_factory.mktemp("adaptive") / "out"
    assert main(["study", "adaptive", "--fast", "--seeds", str(SEEDS), "--out", str(out)]) == 0
    return (json.loads((out / "adaptive.json").read_text()), list(csv.DictReader(open(out / "adaptive.csv"))),
            (out / "adaptive.md").read_text(), out)


@pytest.mark.slow
def test_fast_study_writes_its_folder_and_one_row_per_controller(fast):
    data, table, page, out = fast
    for rel in ("adaptive.md", "adaptive.html", "adaptive.json", "adaptive.csv", "figures/shares.png",
                "figures/trajectories.png"):
        assert (out / rel).is_file(), rel
    rows = data["rows"]
    names = [r["controller"] for r in rows]
    assert names[:3] == ["model-based, mu0=0.07", "model-based, mu0=0.14", "model-based, mu0=0.21"]
    assert {"iP, attainable reference", "greedy follower of X*(q0(t)) (no noise)", "MPC, plant"} <= set(names)
    assert [f"MPC, {k}" for k in MODEL_ERRORS] == [n for n in names if n.startswith("MPC, ") and n != "MPC, plant"]
    assert names[-2:] == ["model-free optimizer (extremum seeking)", "iP, paper's reference 0.175"]
    assert [r["controller"] for r in table] == names and list(table[0]) == list(CSV_COLUMNS)
    for r in rows:  # every controller in the page's share table and its pump-movement table
        assert page.count(f"| {r['controller']} | {r['case']} |") == 2
    if data["adaptive"] != "ran":
        assert data["adaptive"] == NOT_AVAILABLE and "not available" in page


@pytest.mark.slow
def test_no_policy_beats_the_optimum_of_its_case(fast):
    """The dynamic optimum bounds every policy's net production on its own grid (IPOPT's tolerance aside); the
    periodic optimum per day bounds each day of a run once the start is forgotten, not a day that spends biomass
    grown before it, so only the dynamic rows are held to it."""
    data = fast[0]
    for r in data["rows"]:
        assert r["runs"] == (1 if "no noise" in r["controller"] else SEEDS)
        assert r["washouts"] == 0 and r["X_min"] > 0.1
        if r["optimum"] == "dynamic":
            assert r["share_max"] <= 1 + 1e-7, r["controller"]
    opt = next(r for r in data["rows"] if r["controller"] == "dynamic optimum (no noise)")
    assert opt["share_mean"] == 1.0


@pytest.mark.slow
def test_spread_is_the_sample_sd_of_the_mpc_runs(fast):
    data = fast[0]
    for r in (r for r in data["rows"] if r["group"] in ("economic MPC", "adaptive MPC")):
        kind = "mpc" if r["group"] == "economic MPC" else "adaptive"
        mine = [x for x in data["runs"][kind] if x["model"] == r["model"]]
        share = np.array([x["net"] / data["optimum_net"] for x in mine])
        assert r["share_sd"] == pytest.approx(np.std(share, ddof=1), rel=1e-12)
        assert r["TV_mean"] == pytest.approx(np.mean([x["total_variation_D"] for x in mine]), rel=1e-12)


@pytest.mark.slow
def test_greedy_row_against_its_own_policy_and_the_tv_formula(fast):
    """The greedy follower's share is its D's net production (the RK4 quadrature) over the optimum's, from the
    optimum solved here again; its pump movement sum |D_k+1 - D_k| of that D (metrics' definition)."""
    data = fast[0]
    sc = dataclasses.replace(get_scenario("daylight"), duration=12.0)
    pr = make_problem(sc, "net")
    opt = solve(pr)
    assert data["optimum_net"] == pytest.approx(opt.net, rel=1e-9)
    ref = attainable_reference(sc)
    X, H = evaluate(pr, ref.D)
    row = next(r for r in data["rows"] if r["controller"].startswith("greedy"))
    assert row["share_mean"] == pytest.approx((H + X[-1] - X[0]) / opt.net, rel=1e-9)
    assert row["TV_mean"] == pytest.approx(np.sum(np.abs(np.diff(ref.D))), rel=1e-12, abs=1e-15)


@pytest.mark.slow
def test_the_optimizer_beats_the_paper_reference_and_the_ip_holds_it(fast):
    """On the optimizer's days, the iP at 0.175 kg m^-3 under 1 % noise produces about what holding X = 0.175
    exactly does (``pbrlab.optimal.hold``, perfect knowledge), and the optimizer more."""
    data = fast[0]
    s = data["settings"]
    base = get_scenario("daylight")
    per_day = solve(make_problem(base, "periodic")).per_day
    assert data["periodic_per_day"] == pytest.approx(per_day, rel=1e-9)
    ends = [make_problem(dataclasses.replace(base, duration=24.0 * d), "net") for d in (s["es_first"] - 1,
                                                                                         s["es_days"])]
    D = hold(ends[1], 0.175)
    net = [float(H + X[-1] - X[0]) for X, H in (evaluate(p, D[:p.n]) for p in ends)]
    held = (net[1] - net[0]) / ((s["es_days"] - s["es_first"] + 1) * per_day)
    by = {r["controller"]: r for r in data["rows"] if r["optimum"] == "periodic"}
    assert by["iP, paper's reference 0.175"]["share_mean"] == pytest.approx(held, abs=0.01)
    assert by["model-free optimizer (extremum seeking)"]["share_min"] > by["iP, paper's reference 0.175"]["share_max"]
    assert len(data["es_daily"]["model-free optimizer (extremum seeking)"]) == s["es_days"]
    es = by["model-free optimizer (extremum seeking)"]
    assert es["goal"] is None and data["run"] == SMOKE  # a --fast run judges no goal


@pytest.mark.slow
@pytest.mark.skipif(adaptive_class() is None, reason=NOT_AVAILABLE)
def test_adaptive_rows_pair_with_the_mpc_and_draw_the_estimates(fast):
    data, _, page, out = fast
    assert data["adaptive"] == "ran" and (out / "figures" / "estimates.png").is_file()
    rows = {r["controller"]: r for r in data["rows"]}
    for label in MODEL_ERRORS:
        r, base = rows[f"adaptive MPC, {label}"], rows[f"MPC, {label}"]
        mine = {x["seed"]: x["net"] for x in data["runs"]["adaptive"] if x["model"] == label}
        theirs = {x["seed"]: x["net"] for x in data["runs"]["mpc"] if x["model"] == label}
        gain = [100 * (mine[k] - theirs[k]) / data["optimum_net"] for k in range(SEEDS)]
        assert r["vs_mpc_mean"] == pytest.approx(np.mean(gain), rel=1e-9, abs=1e-12)
        assert r["vs_mpc_min"] == pytest.approx(min(gain), rel=1e-9, abs=1e-12)
        assert set(r["estimates"]) == ({"mu0", "mu_r"} if label.startswith("simplified") else {"K", "Phi"})
        assert r["alarms"] == sum(x["alarms"] for x in data["runs"]["adaptive"] if x["model"] == label)
        assert base["runs"] == r["runs"] == SEEDS and r["D_raw_outside"] == 0
        # issue 18: >= 97 %, never below the MPC on average, no seed more than 1 point below it
        # (a mean gain within a hundredth of a point of 0 is a tie: the solvers' tolerance)
        assert r["goal"] is None  # a --fast smoke run: not judged (here and the optimizer's: + 1 below)
    assert page.count("not judged (--fast)") == len(MODEL_ERRORS) + 1 and "smoke run: its goals are not judged" in page
    assert "The adaptive MPC against the MPC of the same wrong model" in page and NOT_AVAILABLE not in page


@pytest.mark.slow
def test_without_the_adaptive_mpc_its_rows_say_so(tmp_path, monkeypatch):
    monkeypatch.setattr("pbrlab.study.adaptive.adaptive_class", lambda: None)
    monkeypatch.setattr(AdaptiveSettings, "fast", classmethod(lambda cls, seeds=1: cls(
        seeds=seeds, duration=2.0, horizon=1.0, every=10, es_days=1, es_first=1, smoke=True)))
    out = adaptive_main(tmp_path / "o", say=lambda m: None, seeds=1, fast=True)
    data = json.loads((out / "adaptive.json").read_text())
    assert data["adaptive"] == NOT_AVAILABLE and data["runs"]["adaptive"] is None
    assert not any(r["group"] == "adaptive MPC" for r in data["rows"])
    page = (out / "adaptive.md").read_text()
    assert NOT_AVAILABLE in page and not (out / "figures" / "estimates.png").exists()
    assert "(n = 1)" in page and " ± 0.00" not in page  # one seed: no spread
    assert data["run"] == SMOKE and "smoke run: its goals are not judged" in page
