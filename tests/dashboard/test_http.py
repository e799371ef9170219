"""The dashboard's endpoints over plain HTTP (urllib against the served app): rows, stream, refusals of writes."""

from __future__ import annotations

import json
import re
import sqlite3
import urllib.error
import urllib.request
from contextlib import closing

import pytest

from pbrlab.dashboard import create_app, hash_password, read_password, start_dashboard, verify_password
from pbrlab.dashboard.app import STATIC
from pbrlab.live.historian import RunLog, SchemaError
from pbrlab.live.requests import history, pending

from .conftest import ENDPOINT, PASSWORD, N, alarms_of, tick


def get(url: str, headers: dict | None = None) -> tuple[int, dict, bytes]:
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}), timeout=10) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as exc:
        return exc.code, dict(exc.headers), exc.read()


def post(url: str, body: object, headers: dict | None = None) -> tuple[int, dict]:
    data = body if isinstance(body, bytes) else json.dumps(body).encode()
    req = urllib.request.Request(url + "api/request", data=data, method="POST",
                                 headers={"Content-Type": "application/json", **(headers or {})})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def test_rows_are_the_historians(dashboard, run):
    status, _, body = get(dashboard.url + "api/rows")
    assert status == 200
    data = json.loads(body)
    with RunLog(run.path) as log:
        ticks, alarms, audit = log.ticks(), log.alarms(), log.audit()
    assert [r["k"] for r in data["ticks"]] == list(range(N))
    for got, want in zip(data["ticks"], ticks):
        for name in ("t", "y", "y_ref", "q0", "D_asked", "D_applied", "D_written", "verdict", "mode", "response"):
            assert got[name] == getattr(want, name), name
        assert got["X"] is None  # not measured live
        assert got["diag"] == {"F_est": want.diag["F_est"]}
    assert [(a["k"], a["code"], a["message"]) for a in data["alarms"]] == [(a.k, a.code, a.message) for a in alarms]
    assert [(a["who"], a["action"], a["new"]) for a in data["audit"]] == [(a.who, a.action, a.new) for a in audit]
    assert data["cursor"] == f"{N - 1}:{len(alarms)}:{len(audit)}:-1:-1"
    # incremental: nothing new, then exactly the rows added
    assert json.loads(get(dashboard.url + "api/rows?after=" + data["cursor"])[2])["ticks"] == []
    run.record(tick(N), state=None, alarms=alarms_of(N) or alarms_of(3))
    new = json.loads(get(dashboard.url + "api/rows?after=" + data["cursor"])[2])
    assert [r["k"] for r in new["ticks"]] == [N] and len(new["alarms"]) == 1


def test_info_page_and_assets(dashboard):
    info = json.loads(get(dashboard.url + "api/info")[2])
    assert info["allow_writes"] is True and info["endpoint"] == ENDPOINT and info["endpoint_mismatch"] is False
    assert info["meta"]["scenario"] == "light-step" and "password" not in json.dumps(info).lower()
    status, headers, page = get(dashboard.url)
    assert status == 200 and "script-src 'self'" in headers["content-security-policy"]
    sources = re.findall(rb'(?:src|href)="([^"]+)"', page)
    assert sources and all(s.startswith(b"/static/") for s in sources)  # nothing from a CDN
    for s in sources:
        assert get(dashboard.url + s.decode().lstrip("/"))[0] == 200
    assert (STATIC / "uPlot.LICENSE").read_text().startswith("The MIT License")


def test_stream_sends_the_rows_then_the_new_ones(dashboard, run):
    with urllib.request.urlopen(dashboard.url + "api/stream", timeout=10) as s:
        assert s.headers["content-type"].startswith("text/event-stream")

        def event() -> tuple[str, dict]:
            lines = []
            for _ in range(100):  # bounded: one event is a few lines
                line = s.readline().decode().rstrip("\n")
                if line == "" and any(x.startswith("data:") for x in lines):
                    break
                lines.append(line)
            ident = next(x[4:] for x in lines if x.startswith("id: "))
            return ident, json.loads(next(x[6:] for x in lines if x.startswith("data: ")))

        ident, first = event()
        assert len(first["ticks"]) == N and ident == first["cursor"]
        run.record(tick(N), state=None)
        ident, second = event()
        assert [r["k"] for r in second["ticks"]] == [N] and ident.startswith(f"{N}:")
    # a browser that reconnects gives its last event id and gets only what came after it
    run.record(tick(N + 1), state=None)
    with urllib.request.urlopen(urllib.request.Request(dashboard.url + "api/stream",
                                                       headers={"Last-Event-ID": ident}), timeout=10) as s:
        data = next(json.loads(x[6:]) for x in (s.readline().decode() for _ in range(20)) if x.startswith("data: "))
    assert [r["k"] for r in data["ticks"]] == [N + 1]


def test_writes_need_the_password(dashboard, run):
    good = {"who": "ann", "action": "reference", "value": 0.4}
    assert post(dashboard.url, good) == (401, {"error": "wrong or missing password"})
    assert post(dashboard.url, {**good, "password": PASSWORD + "x"})[0] == 401
    assert post(dashboard.url, {**good, "password": PASSWORD[:-1]})[0] == 401
    assert post(dashboard.url, {**good, "password": PASSWORD}, {"Origin": "http://evil.example"})[0] == 403
    assert post(dashboard.url, b"who=ann", {"Content-Type": "application/x-www-form-urlencoded"})[0] == 415
    status, body = post(dashboard.url, {**good, "value": -1, "password": PASSWORD})
    assert status == 400 and body["error"].startswith("reference = -1 is not allowed")
    assert history(run.path) == []  # nothing inserted by any refused write
    status, body = post(dashboard.url, {**good, "password": PASSWORD})
    assert (status, body) == (201, {"id": 1, "who": "ann", "action": "reference", "value": 0.4})
    status, body = post(dashboard.url, {"who": "bob", "action": "mode", "value": "manual", "password": PASSWORD})
    assert status == 201
    assert [(r.who, r.action, r.value) for r in pending(run.path)] == [
        ("ann", "reference", 0.4), ("bob", "mode", "manual")]


def test_read_only_by_default(readonly_dashboard, run):
    assert json.loads(get(readonly_dashboard.url + "api/info")[2])["allow_writes"] is False
    status, body = post(readonly_dashboard.url, {"who": "ann", "action": "mode", "value": "manual", "password": "x"})
    assert status == 403 and "read-only" in body["error"]
    with closing(sqlite3.connect(run.path)) as conn:  # no requests table was even created
        assert conn.execute("SELECT 1 FROM sqlite_master WHERE name = 'requests'").fetchone() is None


def test_only_loopback_hosts(readonly_dashboard):
    assert get(readonly_dashboard.url + "api/info", {"Host": "attacker.example:80"})[0] == 403
    assert get(readonly_dashboard.url + "api/info", {"Host": "localhost"})[0] == 200


def test_refusals_at_start(run, tmp_path, password_hash):
    with pytest.raises(ValueError, match="loopback only"):
        start_dashboard(run.path, host="0.0.0.0")
    with pytest.raises(ValueError, match="writes need a password"):
        create_app(run.path, allow_writes=True)
    with pytest.raises(ValueError, match="password_hash is not a hash"):
        create_app(run.path, allow_writes=True, password_hash="plain text")
    with pytest.raises(ValueError, match="without a user name or password"):
        create_app(run.path, endpoint="opc.tcp://user:pw@127.0.0.1:4840")
    with pytest.raises(ValueError, match="does not exist"):
        create_app(tmp_path / "missing.sqlite")
    (tmp_path / "x.sqlite").write_bytes(b"not sqlite at all" * 10)
    with pytest.raises(SchemaError):
        create_app(tmp_path / "x.sqlite")
    with start_dashboard(run.path, endpoint="opc.tcp://10.0.0.9:4840") as other:  # not the run's reactor: flagged
        assert json.loads(get(other.url + "api/info")[2])["endpoint_mismatch"] is True


def test_passwords(tmp_path):
    h = hash_password(PASSWORD)
    assert PASSWORD not in h and h != hash_password(PASSWORD)  # salted
    assert verify_password(PASSWORD, h) and not verify_password(PASSWORD + " ", h) and not verify_password(None, h)
    with pytest.raises(ValueError, match="at least 8"):
        hash_password("short")
    assert read_password(environ={"PBRLAB_DASHBOARD_PASSWORD": PASSWORD}) == PASSWORD
    f = tmp_path / "pw"
    f.write_text(PASSWORD + "\n")
    assert read_password(f, environ={}) == PASSWORD
    with pytest.raises(ValueError, match=r"set \$PBRLAB_DASHBOARD_PASSWORD or give --password-file"):
        read_password(environ={})
    with pytest.raises(ValueError, match="cannot read the password file"):
        read_password(tmp_path / "none", environ={})


@pytest.mark.parametrize("after", ["99999999999999999999:-1:-1:-1:-1", f"{2**63}:0:0:0:0", f"0:0:0:0:{2**64}",
                                   "-99999999999999999999:-1:-1:-1:-1"])
def test_a_cursor_out_of_range_reads_as_fresh(dashboard, after):
    # sqlite integers are 64-bit: a part outside [-1, 2**63) is malformed, the page gets the latest windows
    status, _, body = get(dashboard.url + "api/rows?after=" + after)
    assert status == 200 and [r["k"] for r in json.loads(body)["ticks"]] == list(range(N))
    with urllib.request.urlopen(urllib.request.Request(dashboard.url + "api/stream",
                                                       headers={"Last-Event-ID": after}), timeout=10) as s:
        data = next(json.loads(x[6:]) for x in (s.readline().decode() for _ in range(20)) if x.startswith("data: "))
    assert [r["k"] for r in data["ticks"]] == list(range(N))
    top = json.loads(get(dashboard.url + f"api/rows?after={2**63 - 1}:-1:-1:-1:-1")[2])  # the largest, in range
    assert top["ticks"] == [] and top["cursor"].startswith(f"{2**63 - 1}:")


@pytest.mark.parametrize("body", [b"[" * 100_000 + b"]" * 100_000,
                                  b'{"who": ' + b"[" * 100_000 + b"]" * 100_000 + b"}"])
def test_deeply_nested_json_is_a_bad_request(dashboard, run, body):
    status, reply = post(dashboard.url, body)
    assert status == 400 and reply["error"].startswith("the request must be a JSON object")
    assert history(run.path) == []


def test_a_reference_given_as_a_string_or_a_bool_is_refused(dashboard, run):
    """Issue 16, item 7: ``"value": "0.2"`` is a 400 (before: read as 0.2 and inserted); nothing is inserted."""
    for value in ("0.2", True, None, [0.2]):
        status, body = post(dashboard.url, {"who": "ann", "action": "reference", "value": value,
                                            "password": PASSWORD})
        assert status == 400 and "JSON number" in body["error"], (value, body)
    assert history(run.path) == []
    assert post(dashboard.url, {"who": "ann", "action": "reference", "value": 0.2, "password": PASSWORD})[0] == 201
    # "auto": back to the runtime's own reference (pbrlab.live.runtime.OperatorAction)
    assert post(dashboard.url, {"who": "ann", "action": "reference", "value": "auto", "password": PASSWORD})[0] == 201
    assert [(r.action, r.value) for r in pending(run.path)] == [("reference", 0.2), ("reference", "auto")]


def test_rows_and_stream_say_whether_a_runtime_writes(tmp_path):
    """``running``: True while a Historian holds the file (its lock names a live pid), False once it closed or
    when its lock names a process that is gone (a killed runtime); the stream sends an update when it changes."""
    import os

    from .conftest import make_run

    h = make_run(tmp_path / "run.sqlite", 3)
    with start_dashboard(h.path, poll=0.05) as dash:
        assert json.loads(get(dash.url + "api/rows")[2])["running"] is True
        with urllib.request.urlopen(dash.url + "api/stream", timeout=10) as s:
            datas = []
            for _ in range(200):  # bounded: two events of a few lines each
                line = s.readline().decode()
                if line.startswith("data: "):
                    datas.append(json.loads(line[6:]))
                    if len(datas) == 1:
                        h.close()
                    else:
                        break
        assert [d["running"] for d in datas] == [True, False] and datas[1]["ticks"] == []
        assert json.loads(get(dash.url + "api/rows")[2])["running"] is False
        dead = os.fork()
        if dead == 0:
            os._exit(0)
        os.waitpid(dead, 0)
        (tmp_path / "run.sqlite.lock").write_text(str(dead))  # what a runtime killed with -9 leaves
        assert json.loads(get(dash.url + "api/rows")[2])["running"] is False
        (tmp_path / "run.sqlite.lock").write_text(str(os.getpid()))
        assert json.loads(get(dash.url + "api/rows")[2])["running"] is True


def _in_thread(fn, timeout: float = 20.0):
    """fn() in a daemon thread with a hang guard: (result or exception) once done; the test fails on a hang."""
    import threading

    box: list = []
    th = threading.Thread(target=lambda: box.append(_call(fn)), daemon=True)
    th.start()
    th.join(timeout)
    assert box, f"hung for {timeout} s"
    return box[0]


def _call(fn):
    try:
        return fn()
    except Exception as exc:  # noqa: BLE001 - the test inspects it
        return exc


def test_a_password_file_must_be_a_regular_file_read_bounded(tmp_path, capsys):
    """Issue 16, item 14: /dev/zero and a FIFO hung ``dashboard --allow-writes --password-file``; now refused."""
    import os

    from pbrlab.cli import main

    from .conftest import make_run

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path in ("/dev/zero", fifo, tmp_path):
        got = _in_thread(lambda path=path: read_password(path))
        assert isinstance(got, ValueError) and "not a regular file" in str(got), got
    long = tmp_path / "long"
    long.write_bytes(b"x" * 10**6)          # one line of a megabyte: refused, not read whole
    got = _in_thread(lambda: read_password(long))
    assert isinstance(got, ValueError) and "longer than" in str(got)
    good = tmp_path / "pw"
    good.write_text(PASSWORD + "\nsecond line\n")
    assert read_password(good) == PASSWORD
    h = make_run(tmp_path / "run.sqlite", 2)
    h.close()
    code = _in_thread(lambda: main(["dashboard", str(h.path), "--allow-writes", "--password-file", str(fifo)]))
    assert code == 2
    err = capsys.readouterr().err
    assert "not a regular file" in err and err.count("\n") == 1, err


def test_dashboard_refuses_a_historian_with_a_renamed_column_or_a_corrupted_page(tmp_path, capsys):
    """Issue 16, items 13 and 15: a renamed column was served (and failed in every stream later); a corrupted page
    gave sqlite3.DatabaseError. Now one line naming the damage, exit status 2."""
    from pbrlab.cli import main

    from .conftest import make_run

    h = make_run(tmp_path / "renamed.sqlite", 3)
    h.close()
    with closing(sqlite3.connect(h.path)) as conn:
        conn.execute("ALTER TABLE ticks RENAME COLUMN y TO y_measured")
        conn.commit()
    with pytest.raises(SchemaError, match=r"table ticks has lost column\(s\) y"):
        create_app(h.path)
    assert main(["dashboard", str(h.path)]) == 2
    err = capsys.readouterr().err
    assert "damaged pbrlab historian: table ticks has lost column(s) y" in err and err.count("\n") == 1, err

    h = make_run(tmp_path / "corrupt.sqlite", 400)
    h.close()
    with closing(sqlite3.connect(h.path)) as conn:
        page = conn.execute("PRAGMA page_size").fetchone()[0]
        n = conn.execute("PRAGMA page_count").fetchone()[0]
    assert n > 4
    with open(h.path, "r+b") as f:     # a page in the middle of the ticks' tree (not the header, page 1)
        f.seek(page * (n // 2))
        f.write(b"\xa5" * page)
    assert main(["dashboard", str(h.path)]) == 2
    err = capsys.readouterr().err
    assert "pbrlab: error: " in err and "damaged pbrlab historian" in err and err.count("\n") == 1, err
