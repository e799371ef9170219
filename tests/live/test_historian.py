"""The historian: one transaction per tick, duplicates refused, WAL + FULL sync, schema checks, kill -9, no secrets."""

from __future__ import annotations

import math
import pickle
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest

from pbrlab.live.historian import (
    APPLICATION_ID,
    SCHEMA_VERSION,
    Alarm,
    Audit,
    DuplicateTickError,
    Historian,
    RunLog,
    SchemaError,
    TickRecord,
    utc_now,
)


def tick(k: int, **kw) -> TickRecord:
    base = dict(k=k, t=0.1 * k, wall=utc_now(), y=0.3 + 1e-3 * k, y_status=0, y_source=None, q0=600.0, y_ref=0.38,
                y_ref_dot=0.0, verdict="good", D_asked=0.05, D_applied=0.05, D_written=0.05, mode="auto",
                response="control", diag={"F_est": -0.01 * k})
    return TickRecord(**{**base, **kw})


def counts(path: Path) -> dict[str, int]:
    with closing(sqlite3.connect(path)) as conn:
        return {t: conn.execute(f"SELECT count(*) FROM {t}").fetchone()[0]
                for t in ("ticks", "checkpoints", "alarms", "audit")}


@pytest.fixture
def hist(tmp_path):
    h = Historian(tmp_path / "run.sqlite", resume=False, meta={"controller": "model-free", "Ts": 0.1})
    yield h
    h.close()


def test_round_trip_and_last(hist):
    a = Alarm(k=0, t=0.0, wall=utc_now(), code="hold", severity=600, message="holding D")
    u = Audit(k=1, t=0.1, wall=utc_now(), who="operator", action="reference", old=0.38, new=0.4)
    hist.record(tick(np.int64(0), t=np.float64(0.0)), state=b"s0", alarms=[a])  # numpy numbers are stored as numbers
    hist.record(tick(1, diag={"F_est": math.nan}, y=math.nan, y_status=0x80000000, verdict="bad-status",
                     response="hold"), state=b"s1", audit=[u])
    got = hist.ticks()
    assert got[0] == tick(0, wall=got[0].wall)
    assert math.isnan(got[1].y) and math.isnan(got[1].diag["F_est"]) and got[1].y_status == 0x80000000
    assert hist.alarms() == [a] and hist.audit() == [u]  # float old/new keep their type
    last, state = hist.last()
    assert (last.k, state) == (1, b"s1")
    assert hist.meta["controller"] == "model-free" and hist.meta["Ts"] == 0.1 and "pbrlab_version" in hist.meta


def test_only_the_latest_checkpoints_are_kept(tmp_path):
    with Historian(tmp_path / "a.sqlite", meta={}, keep_checkpoints=2) as h:
        for k in range(5):
            h.record(tick(k), state=pickle.dumps(k))
        h.record(tick(5), state=None)  # no checkpoint: the earlier ones stay
        assert h.checkpoints() == {3: pickle.dumps(3), 4: pickle.dumps(4)}
        assert h.last()[1] is None
        rec, state = h.checkpoint()
        assert rec.k == 4 and pickle.loads(state) == 4


def test_missed_ticks_are_rows_without_a_sample(hist):
    hist.record(tick(0), state=b"s0")
    hist.record_missed([1, 2, 3], [0.1, 0.2, 0.3], "runtime down")
    rows = hist.ticks()
    assert [r.k for r in rows] == [0, 1, 2, 3] and [r.verdict for r in rows[1:]] == ["missed"] * 3
    assert all(math.isnan(r.y) and math.isnan(r.D_written) and r.reason == "runtime down" for r in rows[1:])
    assert hist.last()[0].k == 3 and hist.checkpoint()[0].k == 0


def test_duplicate_k_is_refused_and_nothing_of_it_stored(hist):
    hist.record(tick(0), state=b"s0")
    before = counts(hist.path)
    with pytest.raises(DuplicateTickError, match=r"tick k=0 is already in"):
        hist.record(tick(0, y=9.0), state=b"other", alarms=[Alarm(0, 0.0, utc_now(), "x", 500, "m")])
    assert counts(hist.path) == before and hist.ticks()[0].y == tick(0).y and hist.last()[1] == b"s0"
    with pytest.raises(DuplicateTickError, match="k=2 "):  # a k repeated inside one outage: none of it is stored
        hist.record_missed([1, 2, 2], [0.1, 0.2, 0.2], "down")
    assert counts(hist.path) == before


@pytest.mark.parametrize("bad", ["checkpoint", "alarm", "audit"])
def test_a_failure_mid_transaction_leaves_no_partial_tick(hist, bad):
    hist.record(tick(0), state=b"s0", alarms=[Alarm(0, 0.0, utc_now(), "ok", 100, "first")])
    before = counts(hist.path)
    state = "not bytes" if bad == "checkpoint" else b"s1"  # fails the checkpoint's CHECK after the tick row went in
    alarms = [Alarm(1, 0.1, utc_now(), "ok", 100, "a"), Alarm(1, 0.1, utc_now(), "bad", 5000 if bad == "alarm" else 1,
                                                               "severity out of 1..1000")]
    audit = [Audit(1, 0.1, utc_now(), "op", "mode", "auto", ["manual"] if bad == "audit" else "manual")]
    with pytest.raises(ValueError, match=r"tick k=1 not recorded \(nothing of it was stored\)") as exc:
        hist.record(tick(1), state=state, alarms=alarms, audit=audit)
    assert "\n" not in str(exc.value)
    assert counts(hist.path) == before  # no tick 1; the checkpoint of tick 0 (pruned in the transaction) is back
    assert hist.last() == (hist.ticks()[0], b"s0")
    hist.record(tick(1), state=b"s1")  # the file goes on
    assert [r.k for r in hist.ticks()] == [0, 1]


def test_wal_and_full_sync(hist):
    hist.record(tick(0), state=b"s0")
    with closing(sqlite3.connect(hist.path)) as other:
        assert other.execute("PRAGMA journal_mode").fetchone()[0] == "wal"  # persistent, in the file
        assert other.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        assert other.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
    assert hist._conn.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL


@pytest.mark.parametrize("key", ["password", "opc_Password", "secret", "api-token", "private_key"])
def test_secrets_are_refused_in_meta(tmp_path, key):
    path = tmp_path / "run.sqlite"
    with pytest.raises(ValueError, match="looks like a secret"):
        Historian(path, meta={"endpoint": "opc.tcp://127.0.0.1:4840", key: "hunter2"})
    with pytest.raises(ValueError, match="looks like a secret"):
        Historian(path, meta={"security": {"user": "lab", key: "hunter2"}})
    with pytest.raises(ValueError, match="URL with a password"):
        Historian(path, meta={"endpoint": "opc.tcp://lab:hunter2@10.0.0.5:4840"})
    assert list(tmp_path.iterdir()) == []  # refused before the file was made


def test_an_existing_file_is_refused_without_resume_and_kept(tmp_path, hist):
    hist.record(tick(0), state=b"s0")
    hist.close()
    data = hist.path.read_bytes()
    with pytest.raises(ValueError, match="already exists; resume it"):
        Historian(hist.path, meta={})
    assert hist.path.read_bytes() == data
    with pytest.raises(ValueError, match="does not exist"):
        Historian(tmp_path / "no" / "run.sqlite", meta={})
    with Historian(hist.path, resume=True, meta={"controller": "pi", "Ts": 0.1}) as h:
        assert h.last()[0].k == 0 and h.meta["controller"] == "pi"
        assert [(a.action, a.old, a.new) for a in h.audit()] == [("setting:controller", '"model-free"', '"pi"')]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.sqlite"]  # no temporary left beside it


def other_files(tmp_path: Path) -> dict[str, Path]:
    text = tmp_path / "notes.sqlite"
    text.write_text("t,y\n0,0.3\n")
    foreign = tmp_path / "foreign.sqlite"
    with closing(sqlite3.connect(foreign)) as conn:
        conn.execute("CREATE TABLE ticks (k INTEGER)")
        conn.commit()
    newer = tmp_path / "newer.sqlite"
    Historian(newer, meta={}).close()
    with closing(sqlite3.connect(newer)) as conn:
        conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    return {"not an SQLite database": text, "another application": foreign,
            f"schema version {SCHEMA_VERSION + 1}; this pbrlab reads versions 1 to {SCHEMA_VERSION}": newer}


@pytest.mark.parametrize("opener", ["resume", "read"])
def test_other_files_get_one_schema_line_and_are_untouched(tmp_path, opener):
    for why, path in other_files(tmp_path).items():
        data = path.read_bytes()
        with pytest.raises(SchemaError, match=why) as exc:
            Historian(path, resume=True, meta={}) if opener == "resume" else RunLog(path)
        assert "\n" not in str(exc.value) and str(path) in str(exc.value)
        assert path.read_bytes() == data
        assert not Path(f"{path}-wal").exists()


CHILD = textwrap.dedent("""
    import pickle, sys
    from pbrlab.live.historian import Alarm, Historian, TickRecord, utc_now
    h = Historian(sys.argv[1], resume=True, meta={"controller": "model-free"}, keep_checkpoints=10**9)
    last = h.last()
    start = 0 if last is None else last[0].k + 1
    for k in range(start, start + 100_000):
        alarms = [Alarm(k, 0.1 * k, utc_now(), "every-7", 300, "k %% 7 == 0")] if k % 7 == 0 else []
        h.record(TickRecord(k=k, t=0.1 * k, wall=utc_now(), y=0.3, diag={"F_est": float(k)}),
                 state=pickle.dumps({"k": k, "pad": bytes(4000)}), alarms=alarms)
        print(k, flush=True)
""")


def test_kill_9_mid_stream_loses_no_committed_tick(tmp_path):
    path = tmp_path / "run.sqlite"
    for target in (3, 40, 150):  # three kills at different moments, each run resuming the last
        proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True)
        seen, deadline = -1, time.monotonic() + 60
        try:
            while seen < target and time.monotonic() < deadline:
                line = proc.stdout.readline()
                if not line:
                    break
                seen = int(line)
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=30)
            proc.stdout.close()
        assert seen >= target, f"writer stopped at {seen}"
        with RunLog(path) as log:
            ks = [r.k for r in log.ticks()]
            n = len(ks)
            assert ks == list(range(n)) and n >= seen + 1  # contiguous, every printed (committed) tick there
            cps = log.checkpoints()
            assert sorted(cps) == ks and all(pickle.loads(cps[k])["k"] == k for k in ks)
            assert [a.k for a in log.alarms()] == [k for k in ks if k % 7 == 0]
            assert all(r.diag == {"F_est": float(r.k)} for r in log.ticks())


def test_the_historian_modules_import_no_private_name_of_each_other():
    """Review 4 (craft): writer.py imported records' ``_before``, ``_check_meta`` (and more); they are public now."""
    import ast
    from pathlib import Path

    import pbrlab.live.historian as h

    bad = []
    for path in Path(h.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level:
                bad += [f"{path.name}: {a.name}" for a in node.names if a.name.startswith("_")]
    assert bad == []
