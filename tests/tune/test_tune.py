"""The tuner: known minima of synthetic objectives, resume equals an uninterrupted run, held-out validation,
the washout constraint, the Pareto front against brute force, and refused folders."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from pbrlab.tune.objective import PENALTY, RunSet, evaluate, score
from pbrlab.tune.pareto import pareto_front
from pbrlab.tune.run import run_tune, tune_main
from pbrlab.tune.search import Generation, ResumeMismatch, cma_seed, minimize
from pbrlab.tune.spec import parse_tune_spec
from pbrlab.tune.store import TuneRefused

ROOT = Path(__file__).resolve().parents[2]
SMALL = tomllib.loads((ROOT / "examples" / "tune-small.toml").read_text())


def test_cma_finds_the_minimum_of_a_quadratic_in_the_unit_box():
    target = np.array([0.3, 0.7, 0.55])  # the minimum, by construction of f

    def f(U):
        return [float(np.sum((np.asarray(u) - target) ** 2)) for u in U], [{} for _ in U]

    res = minimize(f, [0.5, 0.5, 0.5], 0.3, generations=150, seed=cma_seed(1))
    assert np.max(np.abs(np.asarray(res.best_u) - target)) < 1e-4
    one = minimize(lambda U: ([(u[0] - 0.2) ** 2 for u in U], [{}] * len(U)), [0.5], 0.3, generations=100, seed=3)
    assert abs(one.best_u[0] - 0.2) < 1e-4  # a 1-D search (the PI's tau_c) works around cma's 1-D step cap


def _quadratic_evaluator(a_star: float, Kp_star: float, calls: list):
    """Stats whose IAE is 1 + (ln|a| - ln|a*|)^2 + (ln Kp - ln Kp*)^2: the minimum is (a*, Kp*) by construction."""

    def ev(design, candidates, runs):
        calls.append((runs.validation, runs.table()["seed"].copy()))
        out = []
        for c in candidates:
            a, Kp = c.get("a", -0.2), c.get("Kp", 5.0)
            iae = 1.0 + math.log(a / a_star) ** 2 + math.log(Kp / Kp_star) ** 2
            out.append({sc: {"IAE": iae, "TV": 10.0 / Kp, "P_net": 0.0, "washouts": 0, "runs": runs.size}
                        for sc in runs.spec.scenarios})
        return out

    return ev


def _spec(**tune):
    data = json.loads(json.dumps(SMALL))
    data["tune"].update(tune)
    data["design"] = data["design"][:1]
    return data


def test_the_tuner_finds_the_known_minimum_through_the_parameter_mapping(tmp_path):
    spec = parse_tune_spec(_spec(generations=60, popsize=8))
    calls: list = []
    res = run_tune(spec, tmp_path / "t", evaluator=_quadratic_evaluator(-0.35, 3.0, calls))
    best = res.summary["designs"][0]["validation"][1]["params"]
    assert best["a"] == pytest.approx(-0.35, rel=1e-3) and best["Kp"] == pytest.approx(3.0, rel=1e-3)
    assert best["tau"] == 1.5  # held fixed by the spec
    # the paper's IAE is 1 + ln(0.2/0.35)^2 + ln(5/3)^2; the best J is 1 / that
    paper = 1 + math.log(0.2 / 0.35) ** 2 + math.log(5 / 3) ** 2
    assert res.summary["designs"][0]["searches"][0]["best"]["J"] == pytest.approx(1 / paper, rel=1e-6)
    # the budget search (TV = 10/Kp <= 10 needs Kp >= 1) keeps the same optimum; the front is TV against J
    front = res.summary["designs"][0]["pareto"]
    assert all(b["TV"] < a["TV"] and b["J"] > a["J"] for a, b in zip(front[1:], front))


def test_validation_uses_only_seeds_and_draws_it_was_not_tuned_on(tmp_path):
    spec = parse_tune_spec(_spec())
    calls: list = []
    run_tune(spec, tmp_path / "t", evaluator=_quadratic_evaluator(-0.35, 3.0, calls))
    tuning = {int(s) for v, seeds in calls if not v for s in seeds}
    held = {int(s) for v, seeds in calls if v for s in seeds}
    assert tuning == set(spec.seeds) and held == set(spec.validation_seeds) and not tuning & held
    assert sum(v for v, _ in calls) == 1  # one validation call per design, after its searches
    t, v = RunSet(spec).table(), RunSet(spec, validation=True).table()
    assert not set(t["plant.K"]) & set(v["plant.K"])  # fresh plant draws from another stream


def _run(tmp_path, name, **kw):
    return run_tune(parse_tune_spec(_spec(generations=4)), tmp_path / name, **kw)


def test_resume_after_an_interruption_gives_the_uninterrupted_result(tmp_path):
    whole = _run(tmp_path, "whole")

    def stop(label, search, g):
        if search == 1 and g.index == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _run(tmp_path, "cut", on_generation=stop)
    cut = tmp_path / "cut"
    assert not (cut / "result").exists()  # nothing half-written: the outputs come only at the end
    assert sorted(p.name for p in (cut / "searches" / "model-free" / "search-01").iterdir()) == \
        ["gen-0000.json", "gen-0001.json"]
    with pytest.raises(TuneRefused, match="use --resume"):
        _run(tmp_path, "cut")
    again = _run(tmp_path, "cut", resume=True)
    assert again.resumed == 4 + 2 and again.runs < whole.runs
    assert again.summary == whole.summary
    assert (cut / "result" / "summary.json").read_text() == (tmp_path / "whole" / "result" / "summary.json").read_text()


def test_a_tampered_store_is_refused_not_mixed(tmp_path):
    _run(tmp_path, "t")
    path = tmp_path / "t" / "searches" / "model-free" / "search-00" / "gen-0001.json"
    d = json.loads(path.read_text())
    d["u"][0][0] = 0.123
    path.write_text(json.dumps(d))
    with pytest.raises(ResumeMismatch, match="stored generation 1"):
        _run(tmp_path, "t", resume=True)


def test_replay_checks_every_candidate():
    gens: list[Generation] = []
    f = lambda U: ([sum(x * x for x in u) for u in U], [{}] * len(U))  # noqa: E731
    minimize(f, [0.5, 0.5], 0.2, generations=3, seed=5, on_generation=gens.append)
    with pytest.raises(ResumeMismatch):
        minimize(f, [0.5, 0.5], 0.2, generations=3, seed=6, stored=gens)


def test_folders_refused_before_anything_is_written(tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    with pytest.raises(TuneRefused, match="holds no pbrlab tune"):
        _run(tmp_path, "mine")
    assert [p.name for p in (tmp_path / "mine").iterdir()] == ["notes.txt"]
    _run(tmp_path, "t")
    other = _spec(generations=4, seed=99)
    with pytest.raises(TuneRefused, match="of another spec"):
        run_tune(parse_tune_spec(other), tmp_path / "t", resume=True)


def test_a_tune_writing_its_manifest_is_reported_busy_not_foreign(tmp_path):
    # Two tunes started together: the second looked while the first, holding the lock, had only its
    # temporary manifest written, and was told the folder "holds no pbrlab tune". It is judged under the lock.
    from filelock import FileLock

    from pbrlab.io import TMP_PREFIX
    from pbrlab.tune.store import LOCK

    root = tmp_path / "t"
    root.mkdir()
    held = FileLock(str(root / LOCK), timeout=0)
    held.acquire()
    try:
        (root / f"{TMP_PREFIX}manifest.json").write_text("{")  # the first tune, mid-write
        with pytest.raises(TuneRefused, match="another pbrlab tune is writing"):
            _run(tmp_path, "t")
    finally:
        held.release()
    with pytest.raises(TuneRefused, match="holds no pbrlab tune"):  # no tune holds it: the leftover is foreign
        _run(tmp_path, "t")


def test_washout_makes_a_candidate_infeasible_on_the_real_engine():
    data = _spec()
    data["design"][0]["search"] = {"a": [0.05, 0.5]}  # a > 0: the iP pushes D the wrong way (README) and washes out
    spec = parse_tune_spec(data)
    d = spec.designs[0]
    stats = evaluate(d, [d.columns([0.5]), {}], RunSet(spec))
    assert stats[0]["light-step"]["washouts"] > 0 and stats[1]["light-step"]["washouts"] == 0
    s, J, ok = score(stats[0], stats[1], "IAE", None)
    assert not ok and s >= PENALTY
    s, J, ok = score(stats[1], stats[1], "IAE", budget=1.0)  # the paper's iP moves the pump far more than 1 h^-1
    assert not ok and s > PENALTY and J == 1.0


def test_pareto_front_against_brute_force():
    rng = np.random.default_rng(4)
    pts = [tuple(p) for p in rng.random((300, 2))] + [(0.5, 0.5), (0.5, 0.5), (math.nan, 0.0)]
    front = pareto_front(pts)
    brute = [i for i, (x, y) in enumerate(pts) if x == x and y == y and not any(
        (u <= x and v <= y and (u < x or v < y)) for u, v in pts if u == u)]
    dupes = [i for i in brute if pts[i] in [pts[j] for j in brute if j < i]]
    assert sorted(front) == sorted(set(brute) - set(dupes))


def test_tune_main_writes_the_result_folder(tmp_path):
    lines: list[str] = []
    spec = tmp_path / "s.toml"
    spec.write_text((ROOT / "examples" / "tune-small.toml").read_text())
    out = tune_main(spec, tmp_path / "o", say=lines.append)
    assert sorted(p.name for p in out.iterdir()) == [".pbrlab", "evaluations.csv", "pareto.csv", "summary.json",
                                                     "summary.md", "validation.csv"]
    assert "runs/s" in lines[-1]
    summary = json.loads((out / "summary.json").read_text())
    for d in summary["designs"]:
        assert d["validation"][0]["tuning"] == "paper" and d["validation"][0]["J"] == 1.0
        assert all(v["washouts"] == 0 for v in d["validation"])


KILL_SCRIPT = """
import json, sys
from pbrlab.tune.run import run_tune
from pbrlab.tune.spec import parse_tune_spec
run_tune(parse_tune_spec(json.loads(sys.argv[1])), sys.argv[2])
"""


def test_resume_after_kill_9_gives_the_uninterrupted_result(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    data = _spec(generations=20, popsize=8, seeds=8)
    data["design"][0].pop("pareto")
    spec = parse_tune_spec(data)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, json.dumps(spec.to_dict()), str(out)],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    gens = out / "searches" / "model-free" / "search-00"
    deadline = time.monotonic() + 60
    try:
        while not (gens / "gen-0002.json").exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.01)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    n = len(list(gens.glob("gen-*.json")))
    assert 3 <= n < 20, f"the kill came after {n} generations: {proc.stderr.read().decode()[-500:]}"
    again = run_tune(spec, out, resume=True)  # the lock died with its holder
    assert again.resumed == n
    whole = run_tune(spec, tmp_path / "whole")
    assert again.summary == whole.summary


def test_a_bad_spec_writes_nothing(tmp_path):
    from pbrlab.tune.spec import TuneSpecError

    bad = tmp_path / "bad.toml"
    bad.write_text((ROOT / "examples" / "tune-small.toml").read_text().replace('objective = "IAE"',
                                                                                'objective = "ISE"'))
    with pytest.raises(TuneSpecError, match="objective"):
        tune_main(bad, tmp_path / "o", say=lambda line: None)
    assert not (tmp_path / "o").exists()


def test_lost_productivity_is_zero_for_the_paper_and_signed(tmp_path):
    spec = parse_tune_spec(_spec(objective="lost_productivity", generations=2))
    res = run_tune(spec, tmp_path / "t")
    d = res.summary["designs"][0]
    assert d["validation"][0]["J"] == 0.0
    bests = [s["best"] for s in d["searches"] if s["best"] is not None]  # a 2-generation budget search may find none
    assert bests
    for b in bests:  # J = P_net(paper) - P_net(candidate) on the same runs [kg m^-3 h^-1]
        expected = np.mean([d["baseline"][sc]["P_net"] - b["stats"][sc]["P_net"] for sc in spec.scenarios])
        assert b["J"] == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_a_search_never_reports_worse_than_the_papers_tuning_inside_its_box(tmp_path):
    # the evaluator's minimum is the paper's tuning (a = -0.2 kg m^-3, Kp = 5 h^-1, TUNINGS): IAE / IAE_paper >= 1,
    # and = 1 there only; 3 generations of 4 never hit it, so the paper itself must be the reported best
    lines: list[str] = []
    res = run_tune(parse_tune_spec(_spec()), tmp_path / "t", evaluator=_quadratic_evaluator(-0.2, 5.0, []),
                   say=lines.append)
    d = res.summary["designs"][0]
    assert d["paper"] == {"a": -0.2, "Kp": 5.0}
    for s in d["searches"]:
        assert all(e["J"] > 1.0 for _, _, e in s["all"])  # every candidate CMA-ES evaluated is worse
        assert s["best"]["candidate"] == "paper" and s["best"]["J"] == 1.0
        assert s["best"]["params"] == {"tau": 1.5, "a": -0.2, "Kp": 5.0}
    assert [v["J_tuning"] for v in d["validation"][1:]] == [1.0, 1.0]
    assert all("the paper's tuning (J 1)" in line and "stop: " in line for line in lines)
    # outside the box the paper is no candidate: the search's own best is reported
    data = _spec()
    data["design"][0]["search"]["a"] = [-0.6, -0.3]
    res = run_tune(parse_tune_spec(data), tmp_path / "u", evaluator=_quadratic_evaluator(-0.2, 5.0, []))
    searches = res.summary["designs"][0]["searches"]
    assert all(s["best"]["candidate"] != "paper" and s["best"]["J"] > 1.0 for s in searches)
