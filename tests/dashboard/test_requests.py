"""`pbrlab.live.requests`: operator requests in the historian's file, beside a runtime that writes it."""

from __future__ import annotations

import sqlite3
import threading
from contextlib import closing

import pytest

from pbrlab.live.export import export
from pbrlab.live.historian import RunLog, SchemaError
from pbrlab.live.requests import check_request, history, mark_done, pending, submit

from .conftest import N, tick


def test_submit_pending_mark_done(run):
    assert pending(run.path) == []  # no table yet: nothing, and nothing created
    with closing(sqlite3.connect(run.path)) as conn:
        assert conn.execute("SELECT 1 FROM sqlite_master WHERE name = 'requests'").fetchone() is None
    a = submit(run.path, " ann ", "mode", "manual")
    b = submit(run.path, "bob", "reference", "0.45")
    assert (a, b) == (1, 2)
    got = pending(run.path)
    assert [(r.id, r.who, r.action, r.value, r.result) for r in got] == [
        (1, "ann", "mode", "manual", None), (2, "bob", "reference", 0.45, None)]
    assert got[0].wall.endswith("+00:00")
    assert mark_done(run.path, [a], "applied at k=3") == 1
    assert mark_done(run.path, [a], "applied again") == 0  # a closed request stays as it was
    assert [r.id for r in pending(run.path)] == [b]
    with closing(sqlite3.connect(run.path, isolation_level=None)) as conn:  # the runtime's own connection
        conn.execute("BEGIN IMMEDIATE")
        assert mark_done(conn, [b, 99], "refused: out of range") == 1
        conn.execute("COMMIT")
    assert pending(run.path) == []
    assert [(r.id, r.result) for r in history(run.path)] == [(1, "applied at k=3"), (2, "refused: out of range")]
    assert [r.id for r in history(run.path, after=1)] == [2]


def test_the_historian_reads_and_exports_as_before(run, tmp_path):
    submit(run.path, "ann", "mode", "auto")
    run.record(tick(N), state=b"x")  # the runtime goes on writing
    with RunLog(run.path) as log:
        assert [t.k for t in log.ticks()] == list(range(N + 1))
    assert (export(run.path, tmp_path / "out") / "ticks.csv").exists()


@pytest.mark.parametrize(("who", "action", "value", "message"), [
    ("", "mode", "auto", "who = ''"),
    ("x" * 65, "mode", "auto", "who = "),
    ("ann", "manual-D", 0.1, "action = 'manual-D'"),
    ("ann", "mode", "off", "mode = 'off'"),
    ("ann", "reference", 0.0, "reference = 0.0"),
    ("ann", "reference", "nan", "reference = 'nan'"),
    ("ann", "reference", 11.0, "reference = 11.0"),
    ("ann", "reference", True, "reference = True"),
])
def test_a_bad_request_is_refused_and_nothing_is_inserted(run, who, action, value, message):
    with pytest.raises(ValueError, match="^" + message.replace("(", r"\(")) as exc:
        submit(run.path, who, action, value)
    assert "\n" not in str(exc.value) and "allowed" in str(exc.value)
    assert history(run.path) == []


def test_not_a_historian(tmp_path):
    other = tmp_path / "other.sqlite"
    with closing(sqlite3.connect(other)) as conn:
        conn.execute("CREATE TABLE t (x)")
    with pytest.raises(SchemaError, match="not a pbrlab historian"):
        submit(other, "ann", "mode", "auto")
    with pytest.raises(ValueError, match="does not exist"):
        pending(tmp_path / "missing.sqlite")
    assert check_request("ann", "reference", 1) == ("ann", "reference", 1.0)


def test_submit_waits_for_the_runtimes_transaction(run):
    """A request made while the runtime holds its write transaction is stored once that transaction ends."""
    with closing(sqlite3.connect(run.path, isolation_level=None)) as conn:
        conn.execute("BEGIN IMMEDIATE")
        done = threading.Event()
        ids = []
        worker = threading.Thread(target=lambda: (ids.append(submit(run.path, "ann", "mode", "manual")), done.set()))
        worker.start()
        assert not done.wait(0.3)  # blocked by the open write transaction (busy timeout, not an error)
        conn.execute("COMMIT")
        worker.join(10)
    assert ids == [1] and [r.value for r in pending(run.path)] == ["manual"]
