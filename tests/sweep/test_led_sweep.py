"""A sweep and a tune of a two-input law (the test folder's toy-led) across LED settings: the ``[led]`` table's
columns reach the engine, and the rows are the same in this process, in worker processes and on Dask."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from pbrlab import registry
from pbrlab.batch import simulate_batch
from pbrlab.sweep import parse_spec
from pbrlab.sweep.runner import run_sweep

from ..laws import toy_led_law
from ..laws.toy_led_law import NAME

ROOT = Path(__file__).resolve().parents[2]
SPEC = {"sweep": {"name": "led", "scenario": "led", "Ts": 0.1, "seeds": 2, "chunk": 3},
        "led": {"q_max": [150.0, 800.0], "rate": 300.0},
        "controller": [{"kind": NAME, "kq": [2.0, 6.0]}, {"kind": "pi"}]}


@pytest.fixture(scope="module", autouse=True)
def toy():
    registry.register(toy_led_law.LAW)
    yield toy_led_law.LAW
    registry.unregister(NAME)


def _same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:  # bit for bit (nan where a figure has none)
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)


def test_a_sweep_runs_a_two_input_law_across_led_settings(tmp_path):
    spec = parse_spec(SPEC)
    table = run_sweep(spec, tmp_path / "one", progress=False).table.to_pydict()
    assert spec.n_runs == 2 * 3 * 2 and len(table["run"]) == 12
    for i in (0, 5, 11):  # each row is its own batch run of the engine, on the LED columns of its row
        cols = {k: [table[k][i]] for k in ("controller", "kq", "seed", "q_led_min", "q_led_max", "q_led_rate",
                                           "q_led_init")}
        ref = simulate_batch(cols, "led", 0.1)
        assert table["IAE"][i] == ref.metrics["IAE"][0] and table["X_final"][i] == ref.metrics["X_final"][0]
    toy_rows = [i for i, c in enumerate(table["controller"]) if c == NAME]
    by_top = {q: [table["X_final"][i] for i in toy_rows if table["q_led_max"][i] == q] for q in (150.0, 800.0)}
    assert by_top[150.0] != by_top[800.0]  # the LED's range reaches the engine


@pytest.mark.parametrize("mode", ["workers", "dask"])
def test_the_rows_are_the_same_in_workers_and_on_dask(mode, tmp_path):
    spec = parse_spec(SPEC)
    one = run_sweep(spec, tmp_path / "one", progress=False).table.to_pydict()
    if mode == "workers":
        other = run_sweep(spec, tmp_path / "two", workers=2, progress=False).table.to_pydict()
    else:
        distributed = pytest.importorskip("dask.distributed")
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                      silence_logs=50) as cluster:
            other = run_sweep(spec, tmp_path / "dask", dask_address=cluster.scheduler_address,
                              progress=False).table.to_pydict()
    _same(one, other)


def test_the_tuner_tunes_a_two_input_law_with_an_led(tmp_path):
    from pbrlab.tune.run import run_tune
    from pbrlab.tune.spec import parse_tune_spec

    data = tomllib.loads((ROOT / "examples" / "tune-small.toml").read_text())
    data["tune"].update(generations=2, popsize=4, scenario="led", objective="lost_productivity")
    data["led"] = {"q_max": 800.0, "q_init": 300.0}
    data["design"] = [{"kind": NAME, "Dc": 0.05, "search": {"kq": [0.5, 8.0]}}]
    spec = parse_tune_spec(data)
    res = run_tune(spec, tmp_path / "t")
    best = res.summary["designs"][0]["validation"][1]["params"]
    assert 0.5 <= best["kq"] <= 8.0 and best["Dc"] == 0.05
    assert res.runs > 0 and spec.to_dict()["led"]["q_max"] == [800.0]


def test_the_example_led_sweep_parses_with_its_led_axis():
    from pbrlab.sweep.spec import load_spec

    spec = load_spec(ROOT / "examples" / "led.toml")
    assert spec.n_runs == 2 * 4 * 2 and spec.axes == ["q_led_init"]
    rows = spec.rows(0, spec.n_runs)
    assert sorted(set(rows["q_led_init"])) == [200.0, 400.0, 600.0, 800.0] and set(rows["q_led_max"]) == {1000.0}
