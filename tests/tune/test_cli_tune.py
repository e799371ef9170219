"""``pbrlab tune``: the default output folder, and a tune that spreads its candidates over workers."""

from __future__ import annotations

import json
from pathlib import Path

from pbrlab.cli import main

ROOT = Path(__file__).resolve().parents[2]

TINY = """\
[tune]
name = "tiny"
scenario = "light-step"
seeds = 1
validation_seeds = { start = 100, count = 1 }
generations = 1
popsize = 2
seed = 3

[[design]]
kind = "pi"
[design.search]
tau_c = [0.5, 2.0]
"""


def test_the_default_folder_is_made_when_results_does_not_exist(tmp_path, monkeypatch, capsys):
    # issue 16 item 15: with no results/ yet, `pbrlab tune SPEC` failed ("is not a directory"); sweep makes it
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["tune", str(spec)]) == 0, capsys.readouterr().err
    summary = json.loads((work / "results" / "tune-tiny" / "result" / "summary.json").read_text())
    assert summary["name"] == "tiny" and [d["label"] for d in summary["designs"]] == ["pi"]


SPREAD = """\
[tune]
name = "spread"
scenario = "light-step"
seeds = 2
validation_seeds = { start = 100, count = 1 }
generations = 2
popsize = 5
seed = 11

[draws]
samples = 2
validation_samples = 1
"plant.K" = { uniform = [110.0, 130.0] }

[[design]]
kind = "model-free"
tau = 1.5
[design.search]
a = [-0.6, -0.05]
Kp = [1.0, 20.0]

[[design]]
kind = "pi"
[design.search]
tau_c = [0.3, 4.0]
"""


def _stored(out: Path) -> dict[str, str]:
    """Every generation file of a store and the summary, by path: what a run leaves to be compared."""
    files = {str(p.relative_to(out)): p.read_text() for p in sorted((out / "searches").rglob("gen-*.json"))}
    return files | {"summary.json": (out / "result" / "summary.json").read_text()}


def test_workers_spread_the_candidates_and_give_the_in_process_tune(tmp_path, capsys):
    from pbrlab.tune.run import run_tune
    from pbrlab.tune.spec import load_tune_spec

    spec = tmp_path / "spread.toml"
    spec.write_text(SPREAD)
    here = run_tune(load_tune_spec(spec), tmp_path / "here")
    assert main(["tune", str(spec), "--out", str(tmp_path / "two"), "--workers", "2"]) == 0, capsys.readouterr().err
    one, two = _stored(tmp_path / "here"), _stored(tmp_path / "two")
    assert len(one) == 2 + 2 + 1  # model-free: 1 search x 2 generations; pi: 1 x 2; the summary
    assert one == two
    assert [d["validation"] for d in json.loads(two["summary.json"])["designs"]] == \
        [d["validation"] for d in here.summary["designs"]]
    # 5 candidates over 2 workers: a generation's stats are those of one batch of all of them
    gen = json.loads(one["searches/model-free/search-00/gen-0000.json"])
    assert len(gen["u"]) == 5 and len({json.dumps(i["stats"]) for i in gen["info"]}) == 5


def test_dask_spreads_the_candidates_and_gives_the_in_process_tune(tmp_path):
    import pytest

    distributed = pytest.importorskip("dask.distributed")
    import tomllib

    from pbrlab.tune.run import run_tune
    from pbrlab.tune.spec import parse_tune_spec

    spec = parse_tune_spec(tomllib.loads(SPREAD) | {"design": tomllib.loads(SPREAD)["design"][1:]})
    here = run_tune(spec, tmp_path / "here")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None,
                                  silence_logs=40) as cluster:
        there = run_tune(spec, tmp_path / "dask", dask_address=cluster.scheduler_address)
    assert _stored(tmp_path / "dask") == _stored(tmp_path / "here") and there.summary == here.summary


def test_spreading_refuses_what_it_cannot_do(tmp_path, capsys):
    import tomllib

    import pytest

    from pbrlab.tune.run import run_tune
    from pbrlab.tune.spec import parse_tune_spec
    from pbrlab.tune.store import TuneRefused

    spec = parse_tune_spec(tomllib.loads(TINY))
    with pytest.raises(ValueError, match="a custom evaluator runs in this process only"):
        run_tune(spec, tmp_path / "a", workers=2, evaluator=lambda d, c, r: [])
    with pytest.raises(TypeError, match="workers must be an integer >= 1"):
        run_tune(spec, tmp_path / "a", workers=True)
    with pytest.raises(TuneRefused, match="cannot connect to the Dask scheduler at 'tcp://127.0.0.1:9'"):
        run_tune(spec, tmp_path / "a", dask_address="tcp://127.0.0.1:9")
    assert not (tmp_path / "a").exists()  # refused before anything was written
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    for argv, words in ((["--workers", "0"], "--workers must be an integer from 1 to 4096, got 0"),
                        (["--workers", "5000"], "--workers must be an integer from 1 to 4096, got 5000"),  # a traceback
                        (["--workers", "2", "--dask", "tcp://127.0.0.1:9"], "--dask and --workers > 1 exclude")):
        assert main(["tune", str(path), "--out", str(tmp_path / "b"), *argv]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"pbrlab: error: {words}") and err.count("\n") == 1, err
    assert not (tmp_path / "b").exists()
