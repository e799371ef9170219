"""The one vocabulary of spec fields: a field reads the same in a sweep spec and in a tune spec (rule, message,
default from pbrlab.config), and the store and runner are shared."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

from pbrlab import config
from pbrlab.sweep.spec import SpecError, parse_spec
from pbrlab.tune.spec import TuneSpecError, parse_tune_spec

ROOT = Path(__file__).resolve().parents[2]
SWEEP = {"sweep": {"name": "s", "scenario": "light-step", "seeds": 2}, "controller": [{"kind": "pi"}]}
TUNE = tomllib.loads((ROOT / "examples" / "tune-small.toml").read_text())


def _sweep(**fields) -> dict:
    data = copy.deepcopy(SWEEP)
    data["sweep"].update(fields)
    return data


def _tune(**fields) -> dict:
    data = copy.deepcopy(TUNE)
    data["tune"].update(fields)
    return data


def _message(parse, data, error) -> tuple[str, str]:
    """(WHERE, MESSAGE) of the one-line failure ``spec: WHERE: MESSAGE``."""
    with pytest.raises(error) as info:
        parse(data)
    text = str(info.value)
    assert "\n" not in text and text.startswith("spec: ["), text
    _, where, message = text.split(": ", 2)
    return where, message


@pytest.mark.parametrize(("key", "value"), [
    ("name", "x" * 201), ("name", "../up"), ("name", ""), ("scenario", "dark"), ("scenario", ["light-step"] * 2),
    ("Ts", True), ("Ts", "0.1"), ("Ts", -0.1), ("Ts", 0.3), ("Ts", float("nan")), ("seeds", 0), ("seeds", True),
    ("seeds", {"start": -1, "count": 2}), ("seeds", {"count": 10**5000}), ("seed", -1), ("D_max", 0.0),
    ("D_min", "0"),
])
def test_a_field_fails_alike_in_a_sweep_and_a_tune(key, value):
    # The two readers wrote each field apart, with other rules and words (names of at most 200 and 100
    # characters, "must be a number" and "must be a finite number"); one vocabulary reads both.
    (w_sweep, swept) = _message(parse_spec, _sweep(**{key: value}), SpecError)
    (w_tune, tuned) = _message(parse_tune_spec, _tune(**{key: value}), TuneSpecError)
    assert w_sweep.startswith("[sweep] ") and w_tune.startswith("[tune] ")
    assert w_sweep.removeprefix("[sweep]") == w_tune.removeprefix("[tune]") and key in w_sweep
    assert swept == tuned, (swept, tuned)


def test_a_long_name_is_one_rule():
    name = "n" * 150  # a tune refused names past 100 characters, a sweep past 200
    assert parse_spec(_sweep(name=name)).name == name
    assert parse_tune_spec(_tune(name=name)).name == name
    data = _tune()
    data["design"][0]["label"] = "d" * 150  # a design's label names the folder of its searches: the same rule
    assert parse_tune_spec(data).designs[0].label == "d" * 150


def test_defaults_come_from_the_table_of_defaults():
    # Ts, the D bounds and the noise a spec leaves out are pbrlab.config's, not a 0.1 typed in each reader
    data = _tune()
    for k in ("Ts", "noise"):
        data["tune"].pop(k, None)
    try:
        config.set_defaults(loop__Ts=0.05, loop__D_max=0.4, loop__noise=0.02)
        sweep = parse_spec(SWEEP)
        tune = parse_tune_spec(data)
    finally:
        config.reset_defaults()
    assert sweep.to_dict()["sweep"]["Ts"] == [0.05] and sweep.D_max == 0.4
    assert np.all(sweep.rows(0, sweep.n_runs)["noise"] == 0.01)  # a sweep's unswept noise: the default at import
    assert (tune.Ts, tune.bounds.D_max, tune.noise) == (0.05, 0.4, 0.02)
    assert parse_spec(SWEEP).to_dict()["sweep"]["Ts"] == [0.1] and parse_tune_spec(data).Ts == 0.1


def test_numpy_integers_are_integers_and_bools_are_not():
    # pbrlab.checks decides: a numpy integer is a count (the readers' own isinstance(v, int) refused it)
    assert parse_spec(_sweep(seeds=np.int64(3))).n_runs == 3
    assert len(parse_tune_spec(_tune(seeds=np.int64(3))).seeds) == 3
    for parse, data, error in ((parse_spec, _sweep(chunk=True), SpecError),
                               (parse_tune_spec, _tune(generations=True), TuneSpecError)):
        with pytest.raises(error, match=r"must be an integer .*got True$"):
            parse(data)


def test_both_stores_are_the_one_store():
    from pbrlab.jobs.store import Store
    from pbrlab.sweep.store import SweepStore
    from pbrlab.tune.store import TuneStore

    assert issubclass(SweepStore, Store) and issubclass(TuneStore, Store)
    assert SweepStore.lock_class is TuneStore.lock_class and SweepStore.open.__func__ is TuneStore.open.__func__
