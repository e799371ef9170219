"""The ``[led]`` table of sweep and tune specs: the LED actuator's run columns, one rule for both readers."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

from pbrlab import config
from pbrlab.control import LightBounds
from pbrlab.jobs.fields import LED_COLUMNS
from pbrlab.sweep.spec import SpecError, parse_spec
from pbrlab.tune.objective import RunSet
from pbrlab.tune.spec import TuneSpecError, parse_tune_spec

ROOT = Path(__file__).resolve().parents[2]
SWEEP = {"sweep": {"name": "s", "scenario": "light-step", "seeds": 2}, "controller": [{"kind": "pi"}]}
TUNE = tomllib.loads((ROOT / "examples" / "tune-small.toml").read_text())


def _with_led(base: dict, led: object) -> dict:
    data = copy.deepcopy(base)
    data["led"] = led
    return data


def test_a_sweep_without_led_has_no_led_columns_and_its_canonical_form_is_unchanged():
    spec = parse_spec(SWEEP)
    assert "led" not in spec.to_dict()
    assert not any(c.startswith("q_led") for c in spec.rows(0, spec.n_runs))


def test_led_values_are_swept_and_become_the_engine_columns():
    spec = parse_spec(_with_led(SWEEP, {"q_max": [500.0, 800.0], "rate": 200.0}))
    assert spec.n_runs == 2 * parse_spec(SWEEP).n_runs and "q_led_max" in spec.axes and "q_led_rate" not in spec.axes
    rows = spec.rows(0, spec.n_runs)
    # row order: the led axis outside the seeds (the seed is innermost)
    np.testing.assert_array_equal(rows["q_led_max"], [500.0, 500.0, 800.0, 800.0])
    np.testing.assert_array_equal(rows["seed"], [0, 1, 0, 1])
    np.testing.assert_array_equal(rows["q_led_min"], np.full(4, config.get("light.q0_min")))
    np.testing.assert_array_equal(rows["q_led_rate"], np.full(4, 200.0))
    np.testing.assert_array_equal(rows["q_led_init"], rows["q_led_min"])  # q_init not given: the LED starts at q_min
    again = parse_spec(spec.to_dict())  # the canonical form (what a worker parses) rebuilds the same spec
    assert again.digest == spec.digest and again.rows(0, 4).keys() == rows.keys()
    assert spec.to_dict()["led"] == {"q_min": [config.get("light.q0_min")], "q_max": [500.0, 800.0],
                                     "rate": [200.0]}


def test_q_init_given_is_its_own_column():
    spec = parse_spec(_with_led(SWEEP, {"q_min": 0.0, "q_init": [0.0, 300.0]}))
    rows = spec.rows(0, spec.n_runs)
    np.testing.assert_array_equal(rows["q_led_init"], [0.0, 0.0, 300.0, 300.0])
    np.testing.assert_array_equal(rows["q_led_min"], np.zeros(4))


@pytest.mark.parametrize(("led", "words"), [
    ({"q_min": -1.0}, "q_min"),
    ({"q_min": 500.0, "q_max": 400.0}, "q_max"),
    ({"rate": 0.0}, "rate"),
    ({"q_init": 50.0}, "q_init"),  # below the default q_min
    ({"q_min": [100.0, 600.0], "q_max": 500.0}, "q_min = 600"),  # one combination of the lists is no LED
    ({"q_min": True}, "must be a number"),
    ({"q_max": "1000"}, "must be a number"),
    ({"q_max": float("inf")}, "must be finite"),
    ({"power": 1.0}, "unknown key 'power'"),
    ([1.0], "must be a table"),
])
def test_a_bad_led_field_fails_alike_in_a_sweep_and_a_tune(led, words):
    messages = []
    for parse, base, error in ((parse_spec, SWEEP, SpecError), (parse_tune_spec, TUNE, TuneSpecError)):
        with pytest.raises(error) as info:
            parse(_with_led(base, led))
        text = str(info.value)
        assert "\n" not in text and text.startswith("spec: [led]") and words in text, text
        messages.append(text)
    assert messages[0] == messages[1]


def test_the_rule_of_a_combination_is_light_bounds_own():
    with pytest.raises(ValueError) as own:
        LightBounds(q_min=600.0, q_max=500.0)
    with pytest.raises(SpecError) as spec:
        parse_spec(_with_led(SWEEP, {"q_min": [100.0, 600.0], "q_max": 500.0}))
    assert str(own.value) in str(spec.value)


def test_a_tune_crosses_every_candidate_run_with_the_led_combinations():
    plain = parse_tune_spec(TUNE)
    spec = parse_tune_spec(_with_led(TUNE, {"q_max": [400.0, 900.0]}))
    assert spec.runs_per_candidate() == 2 * plain.runs_per_candidate() and spec.digest != plain.digest
    assert "led" not in plain.to_dict() and parse_tune_spec(spec.to_dict()) == spec
    base, lit = RunSet(plain).table(), RunSet(spec).table()
    m = base["seed"].size
    assert lit["seed"].size == 2 * m
    for k, v in base.items():  # each run of the plain tune, once per LED combination (the LED innermost)
        np.testing.assert_array_equal(lit[k], np.repeat(v, 2))
    np.testing.assert_array_equal(lit["q_led_max"], np.tile([400.0, 900.0], m))
    np.testing.assert_array_equal(lit["q_led_init"], lit["q_led_min"])
    assert set(LED_COLUMNS.values()) <= set(lit)


@pytest.mark.parametrize("command", ["sweep", "tune"])
def test_a_bad_led_table_is_one_line_and_exit_2_from_the_cli(command, tmp_path, capsys):
    from pbrlab.cli import main

    text = (ROOT / "examples" / ("small.toml" if command == "sweep" else "tune-small.toml")).read_text()
    spec = tmp_path / "bad.toml"
    spec.write_text(text + "\n[led]\nq_min = 300.0\nq_max = 200.0\n")
    assert main([command, str(spec), "--out", str(tmp_path / "out")]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert captured.out == "" and len(lines) == 1 and lines[0].startswith("pbrlab: error: "), captured.err
    assert "[led]" in lines[0] and "q_max" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]  # nothing written
