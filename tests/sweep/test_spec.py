"""Sweep specs: parsing, row decoding, chunks, digests and one-line errors."""

from __future__ import annotations

import copy
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbrlab.sweep.spec import SpecError, engine_columns, load_spec, parse_spec

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def base() -> dict:
    """A small valid spec: 2 controllers x 3 mu0 x 2 seeds = 12 runs."""
    return {"sweep": {"name": "t", "scenario": "light-step", "Ts": 0.1, "seeds": 2, "chunk": 5},
            "grid": {"model.mu0": [0.07, 0.14, 0.21]},
            "controller": [{"kind": "model-based"}, {"kind": "pi", "tau_c": 2.0}]}


def rich() -> dict:
    """Two scenarios, two Ts, gridded tunings, a random table and a seed list."""
    return {"sweep": {"name": "rich", "scenario": ["light-step", "daylight"], "Ts": [0.1, 0.5], "seeds": [3, 7],
                      "chunk": 7, "seed": 11},
            "grid": {"noise": {"linspace": [0.0, 0.02, 3]}, "plant.K": {"geomspace": [80.0, 160.0, 2]}},
            "random": {"samples": 2, "plant.K_R": {"loguniform": [3.0, 12.0]}, "X0": {"uniform": [0.1, 0.3]}},
            "controller": [{"kind": "model-based", "lam": [0.5, 2.0]}, {"kind": "model-free", "tau": [1.0, 1.5]},
                           {"kind": "pi"}]}


def assert_same_rows(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for k in a:
        assert a[k].dtype == b[k].dtype, k
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


# --- examples ------------------------------------------------------------------------------------

def test_robustness_example() -> None:
    spec = load_spec(EXAMPLES / "robustness.toml")
    assert spec.name == "robustness"
    assert spec.n_runs == 3 * 21 * 11 * 100
    assert spec.chunk_size == 4096
    assert spec.axes == ["model.mu0", "noise"]
    last = spec.rows(spec.n_runs - 1, spec.n_runs)
    assert last["controller"][0] == "pi" and last["seed"][0] == 99
    assert last["model.mu0"][0] == pytest.approx(0.25) and last["noise"][0] == pytest.approx(0.05)


def test_small_example() -> None:
    spec = load_spec(EXAMPLES / "small.toml")
    assert spec.n_runs == 3 * 3 * 2 * 2
    assert spec.chunk_size == 8
    assert len(spec.chunks()) == 5
    rows = spec.rows(0, spec.n_runs)
    assert set(rows["label"]) == {"model-based", "model-free", "pi"}
    assert sorted(set(rows["model.mu0"])) == [0.07, 0.14, 0.21]


# --- rows ----------------------------------------------------------------------------------------

def test_rows_columns_and_types() -> None:
    spec = parse_spec(rich())
    rows = spec.rows(0, 10)
    assert list(rows) == ["run", "scenario", "Ts", "label", "controller", "seed", "noise", "lam", "a", "Kp", "tau",
                          "tau_c", "plant.K", "plant.K_R", "X0"]
    assert rows["run"].dtype == np.int64 and rows["seed"].dtype == np.int64
    assert rows["scenario"].dtype.kind == "U" and rows["label"].dtype.kind == "U"
    assert all(v.shape == (10,) for v in rows.values())
    eng = engine_columns(rows)
    assert set(rows) - set(eng) == {"run", "scenario", "Ts", "label"}
    # columns absent from the sweep: only the kinds that appear have tunings, noise has its default
    simple = parse_spec(base()).rows(0, 12)
    assert "tau" not in simple and "a" not in simple and "plant.K" not in simple
    np.testing.assert_array_equal(simple["noise"], 0.01)
    np.testing.assert_array_equal(simple["tau_c"][simple["controller"] == "model-based"], 1.0)
    np.testing.assert_array_equal(simple["tau_c"][simple["controller"] == "pi"], 2.0)


@pytest.mark.parametrize("bounds", [(0, 0), (0, 1), (5, 17), (100, 287), (287, 288), (0, 288)])
def test_rows_slice_equals_full(bounds: tuple[int, int]) -> None:
    spec = parse_spec(rich())
    assert spec.n_runs == 2 * 2 * (2 + 2 + 1) * 3 * 2 * 2 * 2
    full = spec.rows(0, spec.n_runs)
    part = spec.rows(*bounds)
    assert_same_rows(part, {k: v[slice(*bounds)] for k, v in full.items()})


def test_rows_order() -> None:
    spec = parse_spec(rich())
    assert spec.n_runs == 2 * 2 * (2 + 2 + 1) * 3 * 2 * 2 * 2
    rows = spec.rows(0, spec.n_runs)
    sizes = [2, 2, 5, 3, 2, 2, 2]  # scenario, Ts, controller combination, noise, plant.K, sample, seed
    digits = np.array(list(itertools.product(*map(range, sizes))))
    np.testing.assert_array_equal(rows["scenario"], np.array(["light-step", "daylight"])[digits[:, 0]])
    np.testing.assert_array_equal(rows["Ts"], np.array([0.1, 0.5])[digits[:, 1]])
    combos = [("model-based", 0.5, 1.5), ("model-based", 2.0, 1.5), ("model-free", 1.0, 1.0),
              ("model-free", 1.0, 1.5), ("pi", 1.0, 1.5)]
    assert [(c, lam, tau) for c, lam, tau in zip(rows["controller"], rows["lam"], rows["tau"])] \
        == [combos[i] for i in digits[:, 2]]
    np.testing.assert_allclose(rows["noise"], np.array([0.0, 0.01, 0.02])[digits[:, 3]])
    np.testing.assert_allclose(rows["plant.K"], np.array([80.0, 160.0])[digits[:, 4]])
    np.testing.assert_array_equal(rows["seed"], np.array([3, 7])[digits[:, 6]])
    k_r = rows["plant.K_R"]
    assert len(set(k_r)) == 2 and np.all((k_r >= 3.0) & (k_r <= 12.0))
    assert len({(a, b) for a, b in zip(k_r, rows["X0"])}) == 2  # one (K_R, X0) pair per sample
    assert rows["label"][0] == "model-based lam=0.5" and rows["label"][-1] == "pi"


def test_rows_rejects_bad_bounds() -> None:
    spec = parse_spec(base())
    for bounds in [(-1, 2), (3, 2), (0, 13)]:
        with pytest.raises(ValueError, match="start <= stop"):
            spec.rows(*bounds)


def test_large_sweep_decodes_a_slice() -> None:
    data = base()
    data["sweep"]["seeds"] = {"start": 10, "count": 10**6}
    data["sweep"]["chunk"] = 4096
    data["grid"]["noise"] = {"linspace": [0.0, 0.1, 5]}
    spec = parse_spec(data)
    assert spec.n_runs == 2 * 3 * 5 * 10**6
    rows = spec.rows(spec.n_runs - 4096, spec.n_runs)
    assert rows["run"][-1] == spec.n_runs - 1 and rows["seed"][-1] == 10 + 10**6 - 1
    assert rows["controller"][-1] == "pi" and rows["noise"][-1] == 0.1 and rows["model.mu0"][-1] == 0.21
    assert len(spec.chunks()) == -(-spec.n_runs // 4096)


def test_labels_of_repeated_kinds_and_grids() -> None:
    data = base()
    data["controller"] = [{"kind": "model-free", "Kp": [2.0, 5.0]}, {"kind": "model-free", "a": -0.5},
                          {"kind": "pi", "label": "slow PI", "tau_c": [2.0, 4.0]}]
    labels = list(dict.fromkeys(parse_spec(data).rows(0, 30)["label"]))
    assert labels == ["model-free Kp=2", "model-free Kp=5", "model-free a=-0.5", "slow PI"]


# --- chunks --------------------------------------------------------------------------------------

@pytest.mark.parametrize("make", [base, rich])
def test_chunks_cover_and_are_homogeneous(make) -> None:
    spec = parse_spec(make())
    chunks = spec.chunks()
    assert [c.index for c in chunks] == list(range(len(chunks)))
    assert chunks[0].start == 0 and chunks[-1].stop == spec.n_runs
    assert all(a.stop == b.start for a, b in zip(chunks, chunks[1:]))
    for c in chunks:
        assert 0 < c.stop - c.start <= spec.chunk_size
        rows = spec.rows(c.start, c.stop)
        assert set(rows["scenario"]) == {c.scenario} and set(rows["Ts"]) == {c.Ts}


# --- digest and canonical form -------------------------------------------------------------------

def test_deterministic_and_digest_tracks_values() -> None:
    a, b = parse_spec(rich()), parse_spec(rich())
    assert a.digest == b.digest and a == b
    assert_same_rows(a.rows(0, a.n_runs), b.rows(0, b.n_runs))
    for path, value in [(("grid", "plant.K"), [80.0, 150.0]), (("sweep", "seed"), 12), (("sweep", "Ts"), [0.1, 0.25]),
                        (("random", "samples"), 3)]:
        data = rich()
        data[path[0]][path[1]] = value
        other = parse_spec(data)
        assert other.digest != a.digest, path
    data = rich()
    data["sweep"]["seed"] = 12
    assert not np.array_equal(parse_spec(data).rows(0, 96)["plant.K_R"], a.rows(0, 96)["plant.K_R"])


@pytest.mark.parametrize("make", [base, rich])
def test_to_dict_round_trip(make) -> None:
    spec = parse_spec(make())
    d = spec.to_dict()
    assert json.loads(json.dumps(d)) == d
    again = parse_spec(d)
    assert again.digest == spec.digest and again.n_runs == spec.n_runs
    assert_same_rows(again.rows(0, spec.n_runs), spec.rows(0, spec.n_runs))
    d["sweep"]["name"] = "mutated"  # to_dict is a copy
    assert spec.to_dict()["sweep"]["name"] == make()["sweep"]["name"]


def test_equivalent_forms_give_one_digest() -> None:
    a = base()
    b = copy.deepcopy(a)
    b["grid"]["model.mu0"] = {"linspace": [0.07, 0.21, 3]}
    b["sweep"]["seeds"] = [0, 1]
    a["grid"]["model.mu0"] = np.linspace(0.07, 0.21, 3).tolist()
    assert parse_spec(a).digest == parse_spec(b).digest


def test_load_spec_name_defaults_to_stem(tmp_path: Path) -> None:
    text = (EXAMPLES / "small.toml").read_text(encoding="utf-8").replace('name = "small"\n', "")
    path = tmp_path / "my-sweep.toml"
    path.write_text(text, encoding="utf-8")
    assert load_spec(path).name == "my-sweep"


# --- errors --------------------------------------------------------------------------------------

def _set(data: dict, path: tuple, value) -> dict:
    target = data
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return data


ERRORS = [
    (("extra",), 1, r"^spec: top level: unknown key 'extra'; allowed keys: sweep, grid, random, led, controller"),
    (("sweep", "Tss"), 0.1, r"\[sweep\]: unknown key 'Tss'; allowed keys: name, scenario, Ts"),
    (("grid", "plant.KK"), 1.0, r'\[grid\] "plant.KK": unknown key; allowed keys: noise, X0, plant.<field> \(L, b'),
    (("grid", "lam"), 1.0, r"\[grid\] lam: lam is a tuning of model-based controllers"),
    (("controller", 0, "tau_c"), 1.0, r"#1: unknown key 'tau_c' for kind 'model-based'; tau_c is a tuning of pi"),
    (("sweep", "Ts"), "0.1", r"\[sweep\] Ts: must be a number, got '0.1'"),
    (("sweep", "chunk"), True, r"\[sweep\] chunk: must be an integer >= 1, got True"),
    (("grid", "noise"), [0.0, True], r"\[grid\] noise: must be a number, got True"),
    (("grid", "noise"), {"linspace": [0.0, 0.1, 0]}, r"linspace needs an integer n in \[1, 10000\], got n = 0"),
    (("grid", "noise"), {"linspace": [0.0, 0.1, 2.5]}, r"linspace needs an integer n .*got n = 2.5"),
    (("grid", "model.mu0"), {"linspace": [0.25, 0.05, 21]},
     r'^spec: \[grid\] "model.mu0": linspace needs lo <= hi, got \[0.25, 0.05\]$'),
    (("grid", "noise"), {"geomspace": [0.0, 0.1, 3]}, r"geomspace needs lo > 0, got \[0.0, 0.1\]"),
    (("grid", "noise"), {"logspace": [0.0, 0.1, 3]}, r"must be \{linspace = \[lo, hi, n\]\} or \{geomspace"),
    (("grid", "noise"), [0.0, 0.0], r"values must be distinct, 0.0 appears twice"),
    (("random",), {"samples": 2, "plant.K": {"uniform": [140.0, 100.0]}}, r"uniform needs lo < hi, got \[140.0, 100.0"),
    (("random",), {"samples": 2, "plant.K": {"loguniform": [0.0, 10.0]}}, r"loguniform needs lo > 0"),
    (("random",), {"samples": 0, "plant.K": {"uniform": [100.0, 140.0]}}, r"\[random\] samples: must be an integer"),
    (("random",), {"plant.K": {"uniform": [100.0, 140.0]}}, r"\[random\]: samples is required"),
    (("random",), {"samples": 2, "model.mu0": {"uniform": [0.1, 0.2]}}, r'"model.mu0": is a \[grid\] axis too'),
    (("random",), {"samples": 2, "plant.b": {"uniform": [0.5, 1.5]}},
     r'\[random\] "plant.b": 1.5 is not allowed: PlantParams.b must be finite and >= 0 and <= 1'),
    (("sweep", "seeds"), 0, r"\[sweep\] seeds: must be an integer >= 1, got 0"),
    (("sweep", "seeds"), {"start": 0, "count": 0}, r"\[sweep\] seeds count: must be an integer >= 1, got 0"),
    (("sweep", "seeds"), [1, -2], r"\[sweep\] seeds: must be an integer >= 0, got -2"),
    (("sweep", "chunk"), 0, r"\[sweep\] chunk: must be an integer >= 1, got 0"),
    (("grid", "plant.b"), [0.5, 2.0], r'\[grid\] "plant.b": 2.0 is not allowed: PlantParams.b must be finite'),
    (("grid", "model.alpha_hat"), 0.0, r'"model.alpha_hat": 0.0 is not allowed: SimplifiedParams.alpha_hat'),
    (("grid", "noise"), [-0.01, 0.0], r"\[grid\] noise: noise must be a fraction of X in \[0, 1\), got -0.01"),
    (("grid", "X0"), [0.0, 0.2], r"\[grid\] X0: X0 must lie in \(0, 10000\] kg m\^-3, got 0.0"),
    (("grid", "X0"), [2e4], r"\[grid\] X0: X0 must lie in \(0, 10000\] kg m\^-3, got 20000.0"),
    (("grid", "noise"), {"linspace": [0.0, 0.1, 10**8]}, r"linspace needs an integer n in \[1, 10000\]"),
    (("controller", 0, "kind"), ["pi"],
     r"#1 kind: must be one of 'model-based', 'model-free', 'pi', 'extremum-seeking', 'growth-rate', 'backlight', "
     r"'backlight-led', got \['pi'\]"),
    (("sweep", "name"), "../../etc", r"\[sweep\] name: must be at most 200 letters, digits"),
    (("sweep", "name"), "x" * 201, r"\[sweep\] name: must be at most 200 letters, .*got 'xxx"),
    (("sweep", "Ts"), -0.1, r"\[sweep\] Ts: must be > 0 h, got -0.1"),
    (("sweep", "Ts"), 0.3, r"Ts = 0.3 h does not fit scenario 'light-step': the horizon 50 h must be a whole number"),
    (("sweep", "Ts"), 50 / 3, r"a step of the scenario at t = 30 h is not a sampling instant"),
    (("sweep", "scenario"), "dark", r"\[sweep\] scenario: unknown scenario 'dark'; allowed: light-step"),
    (("sweep", "scenario"), KeyError, r"\[sweep\]: scenario is required"),
    (("sweep", "D_max"), 0.0, r"\[sweep\] D_min/D_max: D bounds reversed"),
    (("controller",), [], r"at least one \[\[controller\]\] entry is required"),
    (("controller",), {"kind": "pi"}, r"at least one \[\[controller\]\] entry is required"),
    (("controller", 0, "kind"), "mpc",
     r"#1 kind: must be one of 'model-based', 'model-free', 'pi', 'extremum-seeking', 'growth-rate', 'backlight', "
     r"'backlight-led', got 'mpc'"),
    (("controller", 0, "lam"), 0.0, r"#1 lam: lam must be finite and > 0 h\^-1, got 0.0"),
    (("controller", 1, "tau_c"), [1.0, -1.0], r"#2 tau_c: tau_c must be finite and > 0 h, got -1.0"),
    (("controller", 1, "label"), "model-based", r"#2 label: 'model-based' is also the label of entry #1"),
    (("sweep", "seeds"), 10**8, r"spec: sweep: 600000000 runs .* = 1 x 1 x 2 x 3 x 1 x 1 x 100000000\); at most"),
]


@pytest.mark.parametrize(("path", "value", "match"), ERRORS,
                         ids=[f"{i}-{'.'.join(map(str, p))}" for i, (p, _, _) in enumerate(ERRORS)])
def test_errors_are_one_line(path: tuple, value, match: str) -> None:
    data = _set(base(), path, value)
    with pytest.raises(SpecError, match=match) as info:
        parse_spec(data)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(("entry", "match"), [
    ({"kind": "model-free", "tau": 0.15}, r"#3 tau: tau must be a whole number >= 2 of sampling periods Ts = 0.1 h"),
    ({"kind": "model-free", "tau": 0.1}, r"whole number >= 2 .* got tau = 0.1 h"),
    ({"kind": "model-free", "a": 0.0}, r"#3 a: a must be finite and nonzero kg m\^-3, got 0.0"),
    ({"kind": "model-free", "Kp": -5.0}, r"#3 Kp: Kp must be finite and > 0 h\^-1, got -5.0"),
    ({"kind": "model-free", "Kp": "5"}, r"#3 Kp: must be a number, got '5'"),
])
def test_model_free_tuning_errors(entry: dict, match: str) -> None:
    data = base()
    data["controller"].append(entry)
    with pytest.raises(SpecError, match=match) as info:
        parse_spec(data)
    assert "\n" not in str(info.value)


def test_tau_must_fit_every_Ts() -> None:
    data = base()
    data["sweep"]["Ts"] = [0.1, 0.5]
    data["controller"].append({"kind": "model-free", "tau": 1.5})  # 15 x 0.1 but 3 x 0.5: fine
    assert parse_spec(data).n_runs == 2 * 3 * 3 * 2
    data["controller"][-1]["tau"] = 1.2  # 12 x 0.1, 2.4 x 0.5
    with pytest.raises(SpecError, match=r"sampling periods Ts = 0.5 h, got tau = 1.2 h"):
        parse_spec(data)


def test_joint_parameter_check() -> None:
    data = base()
    data["grid"]["plant.q0_fit_min"] = [100.0, 500.0]
    data["grid"]["plant.q0_fit_max"] = [400.0, 1000.0]  # every value fine alone, min 500 > max 400 together
    with pytest.raises(SpecError, match=r"\[grid\]/\[random\]: the combination plant.q0_fit_min = 500.0, "
                                        r"plant.q0_fit_max = 400.0 is not allowed"):
        parse_spec(data)


def test_file_errors(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match=r"missing.toml: cannot read the sweep spec") as info:
        load_spec(tmp_path / "missing.toml")
    assert "\n" not in str(info.value)
    bad = tmp_path / "bad.toml"
    bad.write_text('[sweep]\nscenario = "light-step"\nTs = \n', encoding="utf-8")
    with pytest.raises(SpecError, match=r"bad.toml: invalid TOML: .*line 3") as info:
        load_spec(bad)
    assert "\n" not in str(info.value)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text('[sweep]\nscenario = "light-step"\n[grid]\nplant.KK = 1.0\n', encoding="utf-8")
    with pytest.raises(SpecError, match=r'unknown.toml: \[grid\] "plant.KK": unknown key'):
        load_spec(unknown)


# --- decoding is a bijection ---------------------------------------------------------------------

_values = st.lists(st.integers(0, 50), min_size=1, max_size=3, unique=True).map(lambda v: [x / 100 for x in v])


@settings(max_examples=40, deadline=None)
@given(grid=st.dictionaries(st.sampled_from(["noise", "X0", "plant.K", "model.mu0"]), _values, max_size=3),
       n_seeds=st.integers(1, 3), samples=st.integers(0, 2), lams=st.integers(1, 3), kps=st.integers(1, 2),
       Ts=st.sampled_from([[0.1], [0.1, 0.5]]))
def test_every_combination_exactly_once(grid: dict, n_seeds: int, samples: int, lams: int, kps: int,
                                        Ts: list[float]) -> None:
    grid = {a: [v + 0.01 for v in vals] if a != "noise" else vals for a, vals in grid.items()}  # X0, K > 0
    data = {"sweep": {"scenario": "light-step", "Ts": Ts, "seeds": n_seeds, "chunk": 3}, "grid": grid,
            "controller": [{"kind": "model-based", "lam": [1.0 + i for i in range(lams)]},
                           {"kind": "model-free", "Kp": [5.0 + i for i in range(kps)]}, {"kind": "pi"}]}
    if samples:
        data["random"] = {"samples": samples, "plant.K_R": {"uniform": [3.0, 12.0]}}
    spec = parse_spec(data)
    combos = len(Ts) * (lams + kps + 1) * int(np.prod([len(v) for v in grid.values()])) * max(samples, 1) * n_seeds
    assert spec.n_runs == combos
    rows = spec.rows(0, spec.n_runs)
    keys = ["Ts", "label", "lam", "Kp", "seed", *grid]
    got = list(zip(*(rows[k].tolist() for k in keys)))
    ctrl = [(f"model-based lam={1 + i:g}" if lams > 1 else "model-based", 1.0 + i, 5.0) for i in range(lams)]
    ctrl += [(f"model-free Kp={5 + i:g}" if kps > 1 else "model-free", 1.0, 5.0 + i) for i in range(kps)]
    ctrl += [("pi", 1.0, 5.0)]
    expected = [(ts, *c, seed, *g) for ts in Ts for c in ctrl for g in itertools.product(*grid.values())
                for _ in range(max(samples, 1)) for seed in range(n_seeds)]
    assert got == expected  # every combination, in row order
    if samples:  # and each random sample once per combination
        assert len(set(zip(*(rows[k].tolist() for k in [*keys, "plant.K_R"])))) == spec.n_runs
        assert len(set(rows["plant.K_R"].tolist())) == samples
    stitched = {k: np.concatenate([spec.rows(c.start, c.stop)[k] for c in spec.chunks()]) for k in rows}
    assert_same_rows(stitched, rows)


def test_tau_follows_the_window_rule_of_the_controller_and_engine() -> None:
    # One rule: tau / Ts at most pbrlab.control.model_free.MAX_WINDOW samples (the batch engine's limit too).
    from pbrlab.control.model_free import MAX_WINDOW

    data = base()
    data["sweep"]["Ts"] = 0.01
    data["controller"].append({"kind": "model-free", "tau": MAX_WINDOW * 0.01})
    assert parse_spec(data).n_runs == 18
    data["controller"][-1]["tau"] = (MAX_WINDOW + 1) * 0.01
    with pytest.raises(SpecError, match=rf"#3 tau: tau / Ts = .* samples; the window may hold at most {MAX_WINDOW}$"):
        parse_spec(data)


# --- the registry's rules; examples unchanged -----------------------------------------------------

def test_examples_keep_their_digests_and_rows() -> None:
    # Reference: digests and a SHA-256 of every row column (name, dtype, bytes) computed by pbrlab at commit
    # fbf2313, whose spec checks kept their own tables of kinds, tunings and defaults. Reading them from
    # pbrlab.registry must leave every existing spec, its stores and its rows as they were.
    import hashlib

    pinned = {"robustness": ("ab373f31f490d201476549d7630f9528e5534c1da2f39665424393e933ec89bc",
                             "a885fcc21b24d14941e835553c16ce6004ee41ab525c310ef6f22fa72baf0814"),
              "small": ("d80e239168833b2965eee6cd087632e223bcc56be239458e722120d0c099cc13",
                        "0d8cd8738ff118e6ab42ca77b91ee6a4c30ecd77d47895e7cb836658ff8c6ed1")}
    for name, (digest, rows_sha) in pinned.items():
        spec = load_spec(EXAMPLES / f"{name}.toml")
        h = hashlib.sha256()
        for k, v in spec.rows(0, spec.n_runs).items():
            h.update(k.encode())
            h.update(str(v.dtype).encode())
            h.update(np.ascontiguousarray(v).tobytes())
        assert (spec.digest, h.hexdigest()) == (digest, rows_sha), name


def test_kinds_tunings_and_defaults_come_from_the_registry() -> None:
    from pbrlab.registry import KINDS, TUNINGS

    data = base()
    data["controller"] = [{"kind": k} for k in KINDS]
    spec = parse_spec(data)
    rows = spec.rows(0, spec.n_runs)
    for name, t in TUNINGS.items():  # every kind is present: every tuning column, at its registry default
        np.testing.assert_array_equal(rows[name], t.default, err_msg=name)
    data["controller"] = [{"kind": "mpc"}]
    with pytest.raises(SpecError, match="must be one of " + ", ".join(f"'{k}'" for k in KINDS)):
        parse_spec(data)
    for kind in KINDS.values():
        for name in kind.tunings:
            with pytest.raises(ValueError) as rule:
                TUNINGS[name].check(0.0)
            data["controller"] = [{"kind": kind.name, name: 0.0}]
            with pytest.raises(SpecError) as info:
                parse_spec(data)
            assert str(info.value).endswith(f"#1 {name}: {rule.value}"), (name, str(info.value))
            assert TUNINGS[name].unit in str(info.value)


@pytest.mark.parametrize("table", ["grid", "random"])
def test_noise_obeys_the_registry_rule(table: str) -> None:
    from pbrlab.registry import check_noise

    with pytest.raises(ValueError) as rule:
        check_noise(1.0)
    data = base()
    if table == "grid":
        data["grid"]["noise"] = [0.5, 1.0]  # simulate refuses a noise of 1: so must a sweep
    else:
        data["random"] = {"samples": 2, "noise": {"uniform": [0.5, 1.0]}}
    with pytest.raises(SpecError) as info:
        parse_spec(data)
    assert str(info.value).endswith(f"noise: {rule.value}")
    data["grid"]["noise"] = [0.0, 0.99]
    data.pop("random", None)
    assert parse_spec(data).n_runs == 24


@pytest.mark.parametrize(("key", "value"), [
    ("seeds", [2**63]), ("seeds", [0, 5, 2**63]), ("seeds", {"start": 2**63 - 2, "count": 3}),
    ("seeds", {"start": 2**63, "count": 1}), ("seed", 2**63),
])
def test_seeds_obey_the_registry_rule(key: str, value) -> None:
    from pbrlab.registry import check_seed

    with pytest.raises(ValueError) as rule:
        check_seed(2**63)
    data = base()
    data["sweep"][key] = value
    with pytest.raises(SpecError) as info:
        parse_spec(data)
    assert str(info.value) == f"spec: [sweep] {key}: {rule.value}"  # each case's first bad seed is 2**63
    data["sweep"][key] = [2**63 - 1] if key == "seeds" else 2**63 - 1  # the largest seed is fine
    assert parse_spec(data).n_runs == 6 * (1 if key == "seeds" else 2)


# --- sizes by arithmetic, short messages -----------------------------------------------------------

_HUGE = """\
import json, sys, time
from pbrlab.sweep.spec import SpecError, parse_spec

for expr in json.loads(sys.argv[2]):
    data = json.loads(sys.argv[1])
    data["sweep"]["seeds"] = eval(expr)  # a Python literal of the test, such as 10**12
    t = time.perf_counter()
    try:
        parse_spec(data)
        print(json.dumps(["accepted", 0.0]))
    except SpecError as exc:
        print(json.dumps([str(exc), time.perf_counter() - t]))
"""

_TOO_MANY = "at most 100000000"
_TOO_LARGE = "seed must be an integer in [0, 2**63 - 1], got "
_HUGE_CASES = [("10**9", _TOO_MANY), ("10**12", _TOO_MANY), ("2**63", _TOO_MANY), ("10**30", _TOO_LARGE),
               ("{'start': 0, 'count': 2**63}", _TOO_MANY), ("{'start': 10, 'count': 10**18}", _TOO_MANY),
               ("10**5000", _TOO_LARGE + "<an integer of about 5000 digits>"),
               ("[10**5000]", _TOO_LARGE + "<an integer of about 5000 digits>"),
               ("-(10**5000)", "must be an integer >= 1, got -<an integer of about 5000 digits>")]


def test_huge_seed_counts_are_refused_at_once() -> None:
    # Before, a max() over range(seeds) took 24 s for 10^9 seeds and hung for 10^12 (or for ever): run in a
    # child process with a deadline, so that a regression fails instead of hanging the suite.
    import subprocess
    import sys

    exprs = [e for e, _ in _HUGE_CASES]
    proc = subprocess.run([sys.executable, "-c", _HUGE, json.dumps(base()), json.dumps(exprs)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    results = [json.loads(line) for line in proc.stdout.splitlines()]
    assert len(results) == len(_HUGE_CASES)
    for (expr, words), (message, seconds) in zip(_HUGE_CASES, results):
        assert message.startswith("spec: ") and words in message, (expr, message)
        # a hang guard, not a measurement: counting 10^9 seeds one by one took 24 s (and 10^12 for ever)
        assert seconds < 10 and len(message) < 300, (expr, seconds, message)


def test_chunk_files_are_bounded() -> None:
    data = base()
    data["sweep"]["seeds"] = 10**6
    data["sweep"]["chunk"] = 1
    with pytest.raises(SpecError, match=r"\[sweep\] chunk: chunk = 1 cuts the 6000000 runs into 6000000 chunk files; "
                                        r"at most 100000 \(raise chunk\)"):
        parse_spec(data)
    data["sweep"]["chunk"] = 60
    assert len(parse_spec(data).chunks()) == 100_000


def test_deeply_nested_values_give_a_short_line() -> None:
    deep: list = [0.1]
    for _ in range(5000):
        deep = [deep]
    data = base()
    data["sweep"]["Ts"] = deep
    with pytest.raises(SpecError, match=r"^spec: \[sweep\] Ts: must be a number, got \[\[\[\[\.\.\.\]\]\]\]$"):
        parse_spec(data)


@pytest.mark.parametrize(("text", "words"), ids=["arrays", "tables", "integer"], argvalues=[
    ("x = " + "[" * 500 + "]" * 500 + "\n", "invalid TOML: values nested too deeply"),
    ("x = " + "{a = " * 500 + "1" + "}" * 500 + "\n", "invalid TOML: values nested too deeply"),
    ("x = " + "1" * 4301 + "\n", "invalid TOML: an integer of more than 4300 digits"),
])
def test_toml_beyond_python_limits_is_one_line(tmp_path: Path, capsys, text: str, words: str) -> None:
    from pbrlab.cli import main

    path = tmp_path / "odd.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(SpecError, match=f"^{path}: {words}$"):
        load_spec(path)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err == f"pbrlab: error: {path}: {words}\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["odd.toml"]


def test_empty_and_folder_paths_are_refused(tmp_path: Path, monkeypatch, capsys) -> None:
    from pbrlab.cli import main

    with pytest.raises(SpecError, match="^the sweep spec path is empty; name a TOML file"):
        load_spec("")
    with pytest.raises(SpecError, match=f"^{tmp_path}: is a directory; name the sweep spec's TOML file$"):
        load_spec(tmp_path)
    with pytest.raises(SpecError, match="^/dev/null: is not a regular file; name the sweep spec's TOML file$"):
        load_spec("/dev/null")
    monkeypatch.chdir(tmp_path)
    for arg, words in [("", "the sweep spec path is empty"), (".", ".: is a directory")]:
        assert main(["sweep", arg]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"pbrlab: error: {words}") and err.count("\n") == 1, err
    assert list(tmp_path.iterdir()) == []


def test_no_private_name_is_imported_across_packages() -> None:
    # shared/DESIGN.md: what another package needs is public. The sweep once imported
    # simulate._sampling_grid and models._state.X_MAX.
    import ast

    root = Path(__file__).resolve().parents[2] / "pbrlab"
    for path in [*sorted((root / "sweep").glob("*.py")), root / "io.py"]:
        package = ["pbrlab", *path.parent.relative_to(root).parts]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.ImportFrom) or not (node.level or (node.module or "").startswith("pbrlab")):
                continue
            base_parts = package[:len(package) - node.level + 1] if node.level else []
            module = [*base_parts, *(node.module or "").split(".")] if node.module else base_parts
            if module[:len(package)] == package and len(module) <= len(package) + 1:
                continue  # its own package (a private sibling module is fine)
            names = [*module[1:], *(a.name for a in node.names if not a.name.endswith("__"))]  # __version__ is public
            assert not any(n.startswith("_") for n in names), f"{path.name}: from {'.'.join(module)} import ..."


# --- the nominal plant of a model file -------------------------------------------------------------

def test_a_bad_field_of_the_nominal_plant_is_named_once(tmp_path: Path) -> None:
    spec = tmp_path / "c.toml"
    spec.write_text('[sweep]\nscenario = "light-step"\nplant = {K = true}\n[[controller]]\nkind = "pi"\n',
                    encoding="utf-8")
    with pytest.raises(SpecError) as info:
        load_spec(spec)
    assert str(info.value) == f"{spec}: [sweep] plant.K: must be a number, got True"


def test_an_empty_plant_path_says_what_is_allowed() -> None:
    d = base()
    d["sweep"]["plant"] = ""
    with pytest.raises(SpecError) as info:
        parse_spec(d, source="c.toml")
    assert str(info.value) == ("c.toml: [sweep] plant: must be the path of a 'takache' model file or a table of "
                               "PlantParams fields, got an empty string")


def test_the_manifest_records_the_model_files_path_and_sha256(tmp_path: Path) -> None:
    import hashlib

    from pbrlab.sweep.store import manifest_of

    model = tmp_path / "model-k130.toml"
    model.write_bytes((EXAMPLES / "model-k130.toml").read_bytes())
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nscenario = "light-step"\nplant = "model-k130.toml"\n[[controller]]\nkind = "pi"\n',
                    encoding="utf-8")
    m = json.loads(json.dumps(manifest_of(load_spec(spec))))
    assert m["plant_file"]["path"] == str(model)
    assert m["plant_file"]["sha256"] == hashlib.sha256(model.read_bytes()).hexdigest()
    assert m["plant_file"]["changed"]["K"] == 156.0 and "model_file" not in m
