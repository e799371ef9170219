"""`export`: the trajectory.csv columns of `simulate --out`, the tables beside it, atomic output, one-line refusals."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sqlite3
import subprocess
import sys
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest

from pbrlab import get_scenario, run_metrics
from pbrlab.cli import main
from pbrlab.live.export import export, read_trajectory
from pbrlab.live.historian import SCHEMA_VERSION, Alarm, Audit, Historian, SchemaError, TickRecord, utc_now

N = 40
Ts = 0.1


def header(path: Path) -> list[str]:
    with open(path, newline="") as fh:
        return next(csv.reader(fh))


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> dict[str, Path]:
    """The output folders of actual `pbrlab simulate --out` runs, by controller (the command's own main, in this
    process: tests/test_startup.py runs `python -m pbrlab simulate` in a fresh interpreter)."""
    base = tmp_path_factory.mktemp("sim")
    out = {}
    for controller in ("model-free", "pi"):
        out[controller] = base / controller
        assert main(["simulate", "light-step", "--controller", controller, "--out", str(out[controller])]) == 0
    return out


def make_run(path: Path, *, f_est: bool, missed: tuple[int, ...] = ()) -> Historian:
    """A historian of N ticks: y = 0.3 + 0.01 sin(k), y_ref 0.32, D applied steps; ``missed`` ticks as an outage."""
    h = Historian(path, meta={"controller": "model-free" if f_est else "pi", "scenario": "light-step/v1", "Ts": Ts,
                              "endpoint": "opc.tcp://127.0.0.1:4840", "D_min": 0.0, "D_max": 0.5})
    h.add_events(audit=[Audit(None, math.nan, utc_now(), "pbrlab", "start")])
    for k in range(N):
        if k in missed:
            if k == missed[0]:
                h.record_missed(list(missed), [Ts * j for j in missed], "runtime down")
            continue
        alarms = [Alarm(k, Ts * k, utc_now(), "hold", 600, "holding D")] if k == 5 else []
        audit = [Audit(k, Ts * k, utc_now(), "operator", "reference", 0.3, 0.32)] if k == 10 else []
        h.record(TickRecord(k=k, t=Ts * k, wall=utc_now(), y=0.3 + 0.01 * math.sin(k), y_status=0, q0=600.0,
                            y_ref=0.32, y_ref_dot=0.0, D_asked=0.05 + 0.001 * k, D_applied=0.05 + 0.01 * (k // 10),
                            D_written=0.2 if k == 25 else 0.05 + 0.01 * (k // 10),  # tick 25: its write refused
                            diag={"F_est": -0.01 * k} if f_est else {}),
                 state=b"state-%d" % k, alarms=alarms, audit=audit)
    return h


@pytest.mark.parametrize("controller", ["model-free", "pi"])
def test_trajectory_columns_are_those_simulate_writes(tmp_path, simulated, controller):
    with make_run(tmp_path / "run.sqlite", f_est=controller == "model-free") as h:
        out = export(h.path, tmp_path / "out")
    assert header(out / "trajectory.csv") == header(simulated[controller] / "trajectory.csv")
    got = rows(out / "trajectory.csv")
    assert len(got) == N and all(r["X"] == "" for r in got)  # X is not measured live
    assert float(got[7]["y"]) == 0.3 + 0.01 * math.sin(7) and float(got[25]["D"]) == 0.05 + 0.01 * 2  # D = D_applied
    if controller == "model-free":
        assert float(got[3]["F_est"]) == -0.01 * 3


def test_tables_beside_the_trajectory(tmp_path):
    with make_run(tmp_path / "run.sqlite", f_est=True, missed=(20, 21, 22)) as h:
        out = export(h.path, tmp_path / "out")
        with closing(sqlite3.connect(h.path)) as conn:
            columns = [r[1] for r in conn.execute("PRAGMA table_info(ticks)")]
    assert sorted(p.name for p in out.iterdir()) == [".pbrlab", "alarms.csv", "audit.csv", "settings.json",
                                                      "ticks.csv", "trajectory.csv"]
    ticks = rows(out / "ticks.csv")
    assert header(out / "ticks.csv") == columns and [int(r["k"]) for r in ticks] == list(range(N))
    assert [r["verdict"] for r in ticks[19:24]] == ["good", "missed", "missed", "missed", "good"]
    assert ticks[21]["reason"] == "runtime down" and ticks[21]["y"] == "" and json.loads(ticks[3]["diag"]) == {
        "F_est": -0.01 * 3}
    traj = rows(out / "trajectory.csv")  # the outage shows: t and nothing else
    assert [float(r["t"]) for r in traj] == [Ts * k for k in range(N)]
    assert all(v == "" for c, v in traj[21].items() if c != "t")
    assert [(r["k"], r["code"], r["severity"]) for r in rows(out / "alarms.csv")] == [("5", "hold", "600")]
    assert [(r["k"], r["action"], r["old"], r["new"]) for r in rows(out / "audit.csv")] == [
        ("", "start", "", ""), ("10", "reference", "0.3", "0.32")]
    settings = json.loads((out / "settings.json").read_text())
    assert settings["schema_version"] == SCHEMA_VERSION and settings["settings"]["Ts"] == Ts
    assert settings["settings"]["endpoint"] == "opc.tcp://127.0.0.1:4840"


def test_an_offline_tool_reads_the_export(tmp_path, simulated):
    # the reader first, on simulate's own output: run_metrics of what it reads back = simulate's metrics.json
    sim = read_trajectory(simulated["model-free"])
    sc = get_scenario("light-step")
    expected = json.loads((simulated["model-free"] / "metrics.json").read_text())["metrics"]
    assert run_metrics(sim, sc.phases()).IAE == expected["IAE"] and sim.F_est is not None
    with make_run(tmp_path / "run.sqlite", f_est=True) as h:
        tr = read_trajectory(export(h.path, tmp_path / "out"))
    assert tr.settings["controller"]["kind"] == "model-free" and tr.scenario == "light-step/v1"
    phases = [(0.0, tr.t[-1])]
    m = run_metrics(tr, phases)
    assert m.total_variation_D == pytest.approx(np.abs(np.diff(tr.D)).sum(), rel=1e-12)  # sum |D_k+1 - D_k|
    assert math.isnan(m.IAE)  # on X, which a live run does not have
    on_y = run_metrics(dataclasses.replace(tr, X=tr.y), phases)  # on the measurement instead
    e = np.abs(tr.y - tr.y_ref)
    assert on_y.IAE == pytest.approx(float(np.sum((e[1:] + e[:-1]) / 2 * np.diff(tr.t))), rel=1e-12)  # trapezoid


def test_export_replaces_an_earlier_export_and_reads_a_run_being_written(tmp_path):
    h = make_run(tmp_path / "run.sqlite", f_est=False)
    out = export(h.path, tmp_path / "out")
    h.record(TickRecord(k=N, t=Ts * N, wall=utc_now(), y=0.3, D_written=0.1), state=b"s")  # the writer goes on
    export(h.path, out)
    h.close()
    assert len(rows(out / "trajectory.csv")) == N + 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "run.sqlite"]  # no -wal/-shm or partial left


def test_bad_input_is_one_line_and_nothing_is_written(tmp_path):
    with make_run(tmp_path / "run.sqlite", f_est=False):
        pass
    (tmp_path / "a-file").write_text("x")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("mine")
    (tmp_path / "notes.txt").write_text("not a database\n")
    before = sorted(p.name for p in tmp_path.iterdir())
    cases = [("run.sqlite", "a-file", ValueError, "exists and is not a directory"),
             ("run.sqlite", "full", ValueError, "is not empty and is not a pbrlab output"),
             ("run.sqlite", "no/such/dir", ValueError, "does not exist"),
             ("missing.sqlite", "out", ValueError, "no historian at"),
             ("notes.txt", "out", SchemaError, "is not a pbrlab historian: not an SQLite database")]
    for db, out, kind, why in cases:
        with pytest.raises(kind, match=why) as exc:
            export(tmp_path / db, tmp_path / out)
        assert "\n" not in str(exc.value)
        assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert (tmp_path / "full" / "keep.txt").read_text() == "mine"


# -- issue 16, item 13: a damaged historian is refused on one line, and nothing is written into it ------------------


def _damage(path: Path, how: str) -> None:
    if how == "corrupted page":
        size = path.stat().st_size
        page = 4096
        assert size >= 3 * page, size  # the ticks table spans pages past the first
        with open(path, "r+b") as fh:
            fh.seek(2 * page)
            fh.write(b"\xa5" * page)
        return
    sql = {"lost column": "ALTER TABLE ticks DROP COLUMN y_source",
           "renamed column": "ALTER TABLE ticks RENAME COLUMN y TO biomass",
           "gained column": "ALTER TABLE ticks ADD COLUMN z REAL"}[how]
    with closing(sqlite3.connect(path)) as conn:
        conn.execute(sql)
        conn.commit()
        conn.execute("PRAGMA journal_mode = DELETE")


DAMAGE = ("lost column", "renamed column", "gained column", "corrupted page")


@pytest.fixture
def damaged(tmp_path, request):
    path = tmp_path / "run.sqlite"
    h = make_run(path, f_est=True)
    for k in range(N, 400):  # enough rows for several pages
        h.record(TickRecord(k=k, t=Ts * k, wall=utc_now(), y=0.3, y_status=0, D_applied=0.1), state=None)
    h.close()
    _damage(path, request.param)
    return path, request.param


@pytest.mark.parametrize("damaged", DAMAGE, indirect=True)
def test_a_damaged_historian_is_refused_by_export_and_by_resume_untouched(damaged, tmp_path):
    path, how = damaged
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    with pytest.raises(SchemaError, match="damaged pbrlab historian") as e:
        export(path, tmp_path / "out")
    assert "\n" not in str(e.value)
    with pytest.raises(SchemaError, match="damaged pbrlab historian"):
        Historian(path, resume=True, meta={"controller": "other"})  # a changed setting would add an audit row
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("damaged", DAMAGE[:1] + DAMAGE[3:], indirect=True)
def test_log_export_and_control_resume_of_a_damaged_historian_exit_2(damaged, tmp_path):
    path, how = damaged
    before = path.read_bytes()
    for args in (["log", "export", str(path), "--out", str(tmp_path / "out")],
                 ["control", "--endpoint", "opc.tcp://127.0.0.1:1", "--db", str(path), "--resume"]):
        p = subprocess.run([sys.executable, "-m", "pbrlab", *args], capture_output=True, text=True, timeout=120,
                           stdin=subprocess.DEVNULL)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and "damaged pbrlab historian" in lines[0], p.stderr
    assert path.read_bytes() == before
