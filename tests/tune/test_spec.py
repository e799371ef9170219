"""Tune specs: the examples parse, a spec survives its canonical form, every mistake is one ValueError line."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import pytest

from pbrlab.tune.spec import Param, TuneSpecError, load_tune_spec, parse_tune_spec

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "examples" / "tune-small.toml"
BIG = ROOT / "examples" / "tune.toml"


def small() -> dict:
    return tomllib.loads(SMALL.read_text())


def test_examples_parse_and_the_big_one_has_enough_runs():
    spec = load_tune_spec(BIG)
    assert set(spec.scenarios) == {"light-step", "daylight"}
    assert {d.kind for d in spec.designs} == {"model-free", "pi"}
    for d in spec.designs:  # at least 10^4 tuning runs per design (issue 10, "Done when")
        runs = len(d.budgets()) * spec.generations * spec.popsize * spec.runs_per_candidate()
        assert runs >= 10_000, (d.label, runs)
    assert load_tune_spec(SMALL).name == "small"


def test_canonical_form_rebuilds_the_same_spec():
    spec = load_tune_spec(BIG)
    again = parse_tune_spec(spec.to_dict())
    assert again.digest == spec.digest and again == spec
    changed = copy.deepcopy(spec.to_dict())
    changed["tune"]["seed"] += 1
    assert parse_tune_spec(changed).digest != spec.digest


def test_param_maps_the_unit_box_onto_a_log_scale_and_rounds_tau():
    p = Param("Kp", 1.0, 100.0)
    assert p.value(0.0) == pytest.approx(1.0) and p.value(1.0) == pytest.approx(100.0)
    assert p.value(0.5) == pytest.approx(10.0)  # geometric middle
    a = Param("a", -0.8, -0.05)
    assert a.value(0.0) == pytest.approx(-0.05) and a.value(1.0) == pytest.approx(-0.8)
    assert a.coordinate(-0.2) == pytest.approx(math.log(0.2 / 0.05) / math.log(0.8 / 0.05))
    tau = Param("tau", 0.5, 4.0, step=0.1)
    for u in (0.0, 0.123, 0.5, 0.77, 1.0):
        steps = tau.value(u) / 0.1
        assert abs(steps - round(steps)) < 1e-9 and 0.5 - 1e-12 <= tau.value(u) <= 4.0 + 1e-12


def _set(d: dict, path: str, value) -> dict:
    keys = path.split("/")
    node = d
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    if value is _DEL:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return d


_DEL = object()
BAD = {
    "unknown tune key": ("tune/generation", 3, "unknown key 'generation'"),
    "objective": ("tune/objective", "ISE", "[tune] objective: must be one of 'IAE', 'lost_productivity', got 'ISE'"),
    "overlapping validation seeds": ("tune/validation_seeds", {"start": 1, "count": 4}, "overlap the tuning seeds"),
    "scenario": ("tune/scenario", "night", "[tune] scenario: unknown scenario 'night'; allowed: light-step"),
    "noise": ("tune/noise", 1.5, "noise must be a fraction of X"),
    "popsize": ("tune/popsize", 1, "[tune] popsize: must be an integer in [2, 10000], got 1"),
    "sigma0": ("tune/sigma0", 0.0, "[tune] sigma0: must lie in (0, 0.5]"),
    "Ts": ("tune/Ts", 0.07, "does not fit scenario"),
    "draws field": ("draws/plant.Kx", {"uniform": [1.0, 2.0]}, 'unknown key; allowed: samples'),
    "draws range": ("draws/plant.K", {"uniform": [130.0, 110.0]}, "uniform needs lo < hi"),
    "draws physics": ("draws/plant.K", {"uniform": [-10.0, 110.0]}, "PlantParams.K must be finite and > 0"),
    "no design": ("design", [], "at least one [[design]] entry is required"),
    "kind": ("design/0/kind", "lqr", "kind: must be one of"),
    "a kind that regulates mu": ("design/1/kind", "growth-rate", "kind: 'growth-rate' regulates mu, not X"),
    "search name": ("design/0/search/lam", [0.5, 2.0], "cannot be searched for kind 'model-free'"),
    "box across zero": ("design/0/search/a", [-0.5, 0.5], "needs lo < hi of one sign"),
    "fixed and searched": ("design/0/search/tau", [1.0, 2.0], "tau is also fixed in the entry"),
    "zero in box": ("design/1/search", {"tau_c": [0.0, 1.0]}, "search tau_c: needs lo < hi of one sign"),
    "negative tau_c": ("design/1/search", {"tau_c": [-1.0, -0.5]}, "search tau_c: tau_c must be"),
    "budget": ("design/0/pareto", [10.0, -1.0], "budgets must be > 0 h^-1"),
    "label twice": ("design/1/label", "model-free", "is the label of another design"),
    "pareto twice, int and float": ("design/0/pareto", [10, 10.0], "at most 100 distinct budgets"),
    "pareto twice, float and float": ("design/0/pareto", [6.0, 6.0], "at most 100 distinct budgets"),
    "tau beyond the horizon": ("design/0/tau", 60.0, "allowed 2 to 500 (the 50 h horizon of light-step)"),
}


@pytest.mark.parametrize("name", BAD)
def test_a_bad_spec_is_one_line_naming_the_key(name):
    path, value, words = BAD[name]
    data = _set(small(), path, value)
    with pytest.raises(TuneSpecError) as info:
        parse_tune_spec(data, source="bad.toml")
    text = str(info.value)
    assert "\n" not in text and text.startswith("bad.toml: ") and words in text, text


def test_tau_box_without_a_multiple_of_Ts_and_bad_files(tmp_path):
    data = _set(small(), "design/0/search", {"tau": [0.51, 0.59]})
    _set(data, "design/0/tau", _DEL)
    with pytest.raises(TuneSpecError, match="holds no whole multiple of Ts"):
        parse_tune_spec(data)
    data = _set(small(), "design/0/search", {"tau": [1.0, 80.0]})  # a window longer than the 50 h light step
    _set(data, "design/0/tau", _DEL)
    with pytest.raises(TuneSpecError, match=r"search tau: tau = 80.0 h .*allowed 2 to 500 \(the 50 h horizon"):
        parse_tune_spec(data)
    bad = tmp_path / "bad.toml"
    bad.write_text("[tune\n")
    with pytest.raises(TuneSpecError, match="invalid TOML"):
        load_tune_spec(bad)
    with pytest.raises(TuneSpecError, match="not a readable TOML file"):
        load_tune_spec(tmp_path)


def test_a_huge_integer_is_named_in_one_line_not_spelled_out():
    # the tune spec's own message helper spelled the value with repr(): past 4300 digits Python refuses, and
    # the user got a bare ValueError about int conversion; the shared io.show names it as sweeps do
    spec = tomllib.loads(SMALL.read_text())
    spec["tune"]["seeds"] = 10**5000
    with pytest.raises(TuneSpecError, match=r"^spec: \[tune\] seeds: .*got <an integer of about 5000 digits>$"):
        parse_tune_spec(spec)


def test_a_kind_that_regulates_mu_is_tuned_on_lost_productivity_only():
    data = _set(small(), "design/1/kind", "growth-rate")
    _set(data, "design/1/search", {"K_mu": [1.0, 8.0]})
    with pytest.raises(TuneSpecError, match="use objective = 'lost_productivity'"):
        parse_tune_spec(data)
    spec = parse_tune_spec(_set(data, "tune/objective", "lost_productivity"))
    assert spec.designs[1].kind == "growth-rate" and spec.designs[1].params[0].name == "K_mu"
