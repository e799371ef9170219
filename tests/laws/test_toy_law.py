"""A controller kind added from the test folder (tests/laws/toy_law.py) and one registry line runs through
simulate, simulate_batch, a sweep spec, the tuner, the Gymnasium env, python-control and the CLI's parser,
with nothing in pbrlab/ changed."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from pbrlab import config, get_scenario, registry, simulate
from pbrlab.batch import simulate_batch
from pbrlab.control import Sample, check_controller
from pbrlab.loop import dispatch_source

from . import toy_law
from .toy_law import NAME, ProportionalController

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module", autouse=True)
def toy():
    registry.register(toy_law.LAW)  # the one registry line
    yield toy_law.LAW
    registry.unregister(NAME)


class Slow(ProportionalController):
    """The same law stepped from Python (a subclass is not packed): the reference for the compiled loop."""


def test_the_registry_views_show_the_law():
    assert NAME in registry.KINDS and registry.get_kind(NAME).tunings == ("kc", "D0")
    assert registry.TUNINGS["kc"].unit == "m^3 kg^-1 h^-1" and registry.unit("D0") == "h^-1"
    assert config.get(f"{NAME}.kc") == 2.0
    assert f"toy_step as _step{registry.code(NAME)}" in dispatch_source()[0]
    with pytest.raises(ValueError, match="already registered"):
        registry.register(toy_law.Law(**{**vars(toy_law.LAW), "params": toy_law.LAW.params}))
    with pytest.raises(TypeError, match="kc"):
        ProportionalController(kc=True)


def test_compiled_equals_the_python_loop_and_the_batch_row():
    sc = get_scenario("light-step")
    tr = simulate(sc, ProportionalController(kc=3.0), seed=5)
    slow = simulate(sc, Slow(kc=3.0), seed=5)  # the Python loop of a user's controller, same compiled step
    np.testing.assert_array_equal(tr.X, slow.X)
    np.testing.assert_array_equal(tr.D, slow.D)
    res = simulate_batch({"controller": [NAME, "pi", NAME], "kc": [3.0, 3.0, 1.0], "seed": [5, 5, 5]}, sc,
                         record=True)
    np.testing.assert_array_equal(res.X[0], tr.X)  # a batch of one, bit for bit
    assert not np.array_equal(res.X[2], tr.X)  # the gain matters
    assert res.settings(0) == tr.settings.to_dict() and res.settings(0)["controller"] == {"kind": NAME, "kc": 3.0,
                                                                                          "D0": 0.05}
    # the law tracks: a proportional loop leaves an offset, but keeps the culture from washout
    assert not res.metrics["washout"][0] and abs(tr.X[-1] - 0.17) < 0.05
    check_controller(ProportionalController())


def test_a_sweep_spec_runs_the_law(tmp_path):
    from pbrlab.sweep import parse_spec
    from pbrlab.sweep.runner import run_sweep

    spec = parse_spec({"sweep": {"name": "toy", "scenario": "light-step", "Ts": 0.1, "seeds": 2, "chunk": 4},
                       "controller": [{"kind": NAME, "kc": [1.0, 3.0]}, {"kind": "pi"}]})
    table = run_sweep(spec, tmp_path / "out", progress=False).table.to_pydict()
    rows = [i for i, c in enumerate(table["controller"]) if c == NAME]
    assert len(rows) == 4 and sorted({table["kc"][i] for i in rows}) == [1.0, 3.0]
    i = rows[0]
    ref = simulate_batch({"controller": [NAME], "kc": [table["kc"][i]], "seed": [table["seed"][i]]})
    assert table["IAE"][i] == ref.metrics["IAE"][0]


def test_worker_processes_register_the_law_too(tmp_path):
    # review: with workers > 1 the spawned workers knew only the built-in laws ("must be one of ...")
    from pbrlab.sweep import parse_spec
    from pbrlab.sweep.runner import run_sweep

    spec = parse_spec({"sweep": {"name": "toy", "scenario": "light-step", "Ts": 0.1, "seeds": 2, "chunk": 2},
                       "controller": [{"kind": NAME, "kc": [1.0, 3.0]}, {"kind": "pi"}]})
    one = run_sweep(spec, tmp_path / "one", progress=False).table.to_pydict()
    two = run_sweep(spec, tmp_path / "two", workers=2, progress=False).table.to_pydict()
    assert two.keys() == one.keys()
    for k in one:  # the same runs, bit for bit (nan where a figure has none)
        np.testing.assert_array_equal(np.asarray(two[k]), np.asarray(one[k]), err_msg=k)


def test_a_law_workers_cannot_import_is_refused_by_name():
    import dataclasses

    law = dataclasses.replace(toy_law.LAW, name="toy-local")  # held by no module: a worker cannot import it
    registry.register(law)
    try:
        with pytest.raises(ValueError, match="'toy-local' cannot be imported by worker processes"):
            registry.plugins()
    finally:
        registry.unregister("toy-local")


def test_the_tuner_tunes_the_law(tmp_path):
    from pbrlab.tune.run import run_tune
    from pbrlab.tune.spec import parse_tune_spec

    data = tomllib.loads((ROOT / "examples" / "tune-small.toml").read_text())
    data["tune"].update(generations=2, popsize=4)
    data["design"] = [{"kind": NAME, "D0": 0.05, "search": {"kc": [0.5, 8.0]}}]
    res = run_tune(parse_tune_spec(data), tmp_path / "t")
    best = res.summary["designs"][0]["validation"][1]["params"]
    assert 0.5 <= best["kc"] <= 8.0 and best["D0"] == 0.05
    assert res.runs > 0
    json.dumps(res.summary)  # the summary is JSON


def test_the_gym_env_runs_the_law_as_simulate_does():
    pytest.importorskip("gymnasium")
    from pbrlab.interop.gym import ControllerPolicy, EnvRanges, PBREnv

    env = PBREnv(ranges=EnvRanges.fixed("light-step", noise=0.01))
    policy = ControllerPolicy(ProportionalController())
    obs, info = env.reset(seed=0, options={"noise_seed": 4})
    X, trunc = [info["X"]], False
    while not trunc:
        obs, _, term, trunc, info = env.step(policy(obs, info))
        X.append(info["X"])
        assert not term
    tr = simulate(get_scenario("light-step"), ProportionalController(), seed=4)
    np.testing.assert_array_equal(np.array(X), tr.X)
    # one record of what produced the run, from the env as from simulate
    assert env.run_settings(policy.controller) == tr.settings
    assert env.run_settings()["controller"] == {"kind": "policy"}


def test_lti_closes_the_loop_of_the_law():
    pytest.importorskip("control")
    from pbrlab.interop import lti

    lp = lti.law_loop(NAME, 600.0, 0.38)
    # the equilibrium of the proportional loop, mu(X) = D0 + kc (X - y_ref): the steady state's D is the law's
    assert lp.D == pytest.approx(0.05 + 2.0 * (lp.X - 0.38), rel=1e-12) and lp.X != 0.38
    assert lp.margins()["stable"] and float(lp.controller.num[0][0][0]) == 2.0


def test_the_cli_offers_the_law(capsys):
    from pbrlab import cli

    with pytest.raises(SystemExit):
        cli.main(["simulate", "--help"])
    out = capsys.readouterr().out
    assert NAME in out and "--kc" in out


def test_a_bad_sample_holds_the_last_D():
    c = ProportionalController()
    d = c.step(Sample(0.0, 0.4, 0.38))
    assert c.step(Sample(0.1, math.nan, 0.38)) == d
