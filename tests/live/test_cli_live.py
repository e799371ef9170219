"""The live commands as a user runs them: ``pbrlab serve-plant``, ``pbrlab control``, ``pbrlab live certs`` as
subprocesses over loopback (port 0 or a free port), with the historian polled read-only (RunLog).

Every subprocess has a wall-time limit, every poll loop a count and a deadline; a test kills what it started.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import pickle
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pbrlab.control import Sample
from pbrlab.live.historian import Historian, RunLog
from pbrlab.live.opcua import OpcUaTransport
from pbrlab.live.security import lab_client_security, make_certificate
from pbrlab.live.server import ServerConfig, VirtualReactor
from pbrlab.live.transport import TransportError

PBRLAB = [sys.executable, "-m", "pbrlab"]
PW_ENV = "PBRLAB_OPCUA_PASSWORD"
PASSWORD = "Zq7-hunter2-pbrlab-8Xw"  # distinctive, to search the files for


def env(password: str | None = None) -> dict[str, str]:
    e = {k: v for k, v in os.environ.items() if k != PW_ENV}
    if password is not None:
        e[PW_ENV] = password
    return e


def pbrlab(*args: str, password: str | None = None, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([*PBRLAB, *args], capture_output=True, text=True, env=env(password), timeout=timeout,
                          stdin=subprocess.DEVNULL)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def refusal(p: subprocess.CompletedProcess) -> str:
    """Status 2, one ``pbrlab: error:`` line, no traceback."""
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    lines = [x for x in p.stderr.splitlines() if x.startswith("pbrlab: error: ")]
    assert len(lines) == 1, p.stderr
    return lines[0]


def error_line(p: subprocess.CompletedProcess) -> str:
    """The one line a refusal prints, with status 2 (asserted)."""
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and lines[0].startswith("pbrlab: error: "), p.stderr
    return lines[0]


@contextlib.contextmanager
def serve_plant(*args: str, log: Path):
    """``pbrlab serve-plant`` on 127.0.0.1 port 0; yields its endpoint; stopped (SIGINT, then kill) on exit."""
    with open(log, "w") as err:
        p = subprocess.Popen([*PBRLAB, "serve-plant", "--endpoint", "opc.tcp://127.0.0.1:0", *args], text=True,
                             stdout=subprocess.PIPE, stderr=err, env=env(), stdin=subprocess.DEVNULL)
        try:
            line = p.stdout.readline()  # "pbrlab virtual reactor at opc.tcp://127.0.0.1:PORT" (or EOF on failure)
            assert line.startswith("pbrlab virtual reactor at "), (line, log.read_text())
            yield line.split()[-1]
        finally:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
            p.stdout.close()


def ran(db: Path) -> int:
    """Ticks run so far (missed rows not counted), read-only; 0 before the file exists."""
    if not db.exists():
        return 0
    with RunLog(db) as log:
        return sum(r.verdict != "missed" for r in log.ticks())


def capture(reactor: VirtualReactor) -> dict[int, float]:
    """The D the reactor's pump applied over [t_k, t_k+1], per k (its stepper's advance wrapped, this instance)."""
    st, applied = reactor.stepper, {}
    advance = st.advance

    def spy(D):
        k = st.k
        applied[k] = float(advance(D))
        return applied[k]

    st.advance = spy
    return applied


# -- 3. kill -9 of the runtime at three moments, then --resume --------------------------------------------------


def test_kill9_three_times_then_resume(tmp_path):
    """kill -9 of ``pbrlab control`` after ~20, ~60 and ~120 ticks in all, each followed by ``--resume``.

    The lockstep server (in this process) advances at its 0.5 s deadline while no runtime answers, so each
    outage is a run of missed ticks ("runtime down"); with a deadline longer than the outage the plant would
    wait and none would be missed. From each resume on, D is that of the checkpoint read just before it,
    stepped offline on the samples recorded after it (u_prev = the D the pump applied over the last interval,
    what the runtime reads on DilutionRate/CurrentValue).
    """
    db, rt = tmp_path / "run.sqlite", tmp_path / "runtime.toml"
    rt.write_text("resume_window = 50.0\nwait_timeout = 10.0\n")
    kills, last_ticks = (20, 60, 120), 30
    checkpoints: list[tuple[int, object]] = []

    async def body():
        async with VirtualReactor(ServerConfig(endpoint="opc.tcp://127.0.0.1:0", lockstep=True, deadline=0.5,
                                               seed=5)) as reactor:
            plant = capture(reactor)
            base = [*PBRLAB, "control", "--endpoint", reactor.endpoint, "--controller", "model-free", "--db", str(db),
                    "--runtime", str(rt)]
            for i, at in enumerate((*kills, None)):
                done_before = ran(db)  # no runtime runs now: reading is safe
                if i:
                    with RunLog(db) as log:
                        rec, blob = log.checkpoint()
                        assert rec.k == max(r.k for r in log.ticks() if r.verdict != "missed")
                    checkpoints.append((rec.k, pickle.loads(blob)))
                args = [*base, *(["--resume"] if i else []), *(["--ticks", str(last_ticks)] if at is None else [])]
                p = await asyncio.create_subprocess_exec(*args, stdin=asyncio.subprocess.DEVNULL,
                                                         stdout=asyncio.subprocess.DEVNULL,
                                                         stderr=asyncio.subprocess.PIPE, env=env())
                if at is None:
                    _, err = await asyncio.wait_for(p.communicate(), 300)  # a hang guard
                    assert p.returncode == 0, err.decode()
                    break
                # the moment is told by the plant's ticks that a command answered (not those its deadline passed
                # while the runtime started, slower on a loaded machine): a reader of the historian while it is
                # written can hide its commits (see test_a_reader_polling_the_historian_...)
                answered0 = reactor.k - reactor.missed
                for _ in range(15000):  # 20 ms polls, 300 s at most: a hang guard
                    if reactor.k - reactor.missed - answered0 >= at - done_before or p.returncode is not None:
                        break
                    await asyncio.sleep(0.02)
                assert p.returncode is None, (await p.stderr.read()).decode()
                p.kill()  # SIGKILL: no handler runs
                await asyncio.wait_for(p.wait(), 10)
                assert p.returncode == -signal.SIGKILL
            return plant

    plant = asyncio.run(asyncio.wait_for(body(), 900))  # a hang guard: the run takes about a minute
    with RunLog(db) as log:
        rows, audit = log.ticks(), log.audit()
    ks = [r.k for r in rows]
    assert ks == list(range(ks[0], ks[-1] + 1))  # every k once, a tick or missed: none twice, none skipped silently
    done = [r for r in rows if r.verdict != "missed"]
    assert len(done) >= kills[-1] - 15 + last_ticks  # ~: the plant's ticks while a runtime starts are missed ones
    resumes = [a for a in audit if a.action == "resume"]
    assert len(resumes) == 3 and all(a.new.startswith("restored checkpoint") for a in resumes)
    by_k = {r.k: r for r in rows}
    for j, (k_ck, ctl) in enumerate(checkpoints):
        nxt = checkpoints[j + 1][0] if j + 1 < len(checkpoints) else ks[-1]
        gap = [by_k[k] for k in range(k_ck + 1, nxt + 1) if by_k[k].verdict == "missed"]
        after = [by_k[k] for k in range(k_ck + 1, nxt + 1) if by_k[k].verdict != "missed"]
        assert gap and gap[0].k == k_ck + 1 and {r.reason for r in gap} == {"runtime down"}
        assert [r.k for r in gap] == list(range(k_ck + 1, after[0].k))  # the outage, then the resumed ticks
        for r in after:
            u_prev = plant[r.k - 1]
            D = ctl.step(Sample(r.t, r.y, r.y_ref, r.y_ref_dot, r.q0, u_prev))
            assert abs(D - r.D_asked) <= 1e-12, (j, r.k, D, r.D_asked)
            assert abs(ctl.F_est - r.diag["F_est"]) <= 1e-12 or (ctl.F_est != ctl.F_est and r.diag["F_est"]
                                                                  != r.diag["F_est"])
            assert r.D_written == min(max(D, 0.0), 0.5)


def test_a_reader_polling_the_historian_sees_the_committed_ticks(tmp_path):
    """RunLog (a dashboard, an export) polling while ``pbrlab control`` writes must not unlink its WAL.

    Bug: historian._open_checked reads the file's header with open()/close(); in the runtime's process
    (requests.forward opens the historian every 0.5 s) that close drops every POSIX lock the process holds on
    the db, its SQLite SHARED lock included; the next reader elsewhere that closes thinks it is the last
    connection, checkpoints and deletes -wal and -shm, and the runtime goes on committing into an unlinked WAL:
    readers no longer see its ticks, and a kill -9 loses those since the last auto-checkpoint.
    """
    db = tmp_path / "run.sqlite"

    async def body() -> tuple[int, int, bool]:
        async with VirtualReactor(ServerConfig(endpoint="opc.tcp://127.0.0.1:0", lockstep=True, deadline=5.0)) as r:
            p = await asyncio.create_subprocess_exec(*PBRLAB, "control", "--endpoint", r.endpoint, "--db", str(db),
                                                     "--ticks", "400", stdin=asyncio.subprocess.DEVNULL,
                                                     stdout=asyncio.subprocess.DEVNULL,
                                                     stderr=asyncio.subprocess.DEVNULL, env=env())
            try:
                for _ in range(1500):  # 20 ms polls, 30 s at most
                    ran(db)  # a reader, like a dashboard, polling
                    if r.k >= 150 or p.returncode is not None:
                        break
                    await asyncio.sleep(0.02)
                await asyncio.sleep(0.2)
                return r.k, ran(db), Path(f"{db}-wal").exists()
            finally:
                if p.returncode is None:
                    p.kill()
                await p.wait()

    k, seen, wal = asyncio.run(asyncio.wait_for(body(), 60))
    assert k >= 150 and wal and seen >= k - 20, (k, seen, wal)


# -- 4. security end to end --------------------------------------------------------------------------------------


def test_security_end_to_end(tmp_path):
    lab = tmp_path / "lab"
    p = pbrlab("live", "certs", "--out", str(lab), "--user", "alice", password=PASSWORD)
    assert p.returncode == 0, p.stderr
    # a client whose certificate the server does not trust: the lab's files with a new client pair
    other = tmp_path / "other"
    (other / "client").mkdir(parents=True)
    (other / "server-cert.der").write_bytes((lab / "server-cert.der").read_bytes())
    cert, key = make_certificate(other / "client", "client", application_uri="urn:pbrlab:live:client", client=True)
    os.replace(cert, other / "client-cert.der")
    assert Path(key) == other / "client" / "client-key.pem"
    db = tmp_path / "run.sqlite"
    # a long lockstep deadline: the plant waits for each command, so a runtime slowed by a loaded machine is
    # never late (with 0.5 s, one tick of 40 was once refused as late in CI: BadInvalidTimestamp)
    with serve_plant("--lockstep", "--deadline", "60", "--security", str(lab), log=tmp_path / "server.log") as ep:
        base = ["control", "--endpoint", ep, "--controller", "pi", "--security", str(lab)]
        # a wrong password: one line, status 2, nothing written
        bad = pbrlab(*base, "--user", "alice", "--db", str(tmp_path / "bad.sqlite"), "--ticks", "5",
                     password="not-" + PASSWORD)
        assert "BadUserAccessDenied" in refusal(bad)
        assert not list(tmp_path.glob("bad.sqlite*"))
        # an untrusted client certificate
        untrusted = pbrlab("control", "--endpoint", ep, "--controller", "pi", "--security", str(other), "--user",
                           "alice", "--db", str(tmp_path / "untrusted.sqlite"), "--ticks", "5", password=PASSWORD)
        refusal(untrusted)
        assert not list(tmp_path.glob("untrusted.sqlite*"))

        # anonymous (trusted certificate, no user): may read, may not write
        async def anonymous() -> tuple[int, float]:
            t = OpcUaTransport(ep, security=lab_client_security(lab))
            await t.connect()
            try:
                try:
                    code = await t.write("d_target", 0.25)
                except TransportError as exc:
                    code = -1 if "UserAccessDenied" in str(exc) else -2
                return code, (await t.read(["d_target"]))["d_target"].value
            finally:
                await t.close()

        code, d = asyncio.run(asyncio.wait_for(anonymous(), 30))
        assert code in (0x801F0000, -1) and d != 0.25  # BadUserAccessDenied; the value is not taken
        # the right user and password: the runtime runs and writes
        with open(tmp_path / "control.err", "w") as err:
            ctl = subprocess.Popen([*PBRLAB, *base, "--user", "alice", "--db", str(db), "--ticks", "40"], env=env(
                PASSWORD), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err)
            try:
                during = b""
                for _ in range(1500):  # 40 ms polls, 60 s at most
                    if ran(db) >= 10 or ctl.poll() is not None:
                        break
                    time.sleep(0.04)
                for f in tmp_path.glob("run.sqlite*"):  # db, -wal and -shm while the runtime writes
                    during += f.read_bytes()
                assert ctl.wait(60) == 0
            finally:
                if ctl.poll() is None:
                    ctl.kill()
                    ctl.wait(5)
    with RunLog(db) as log:
        rows, alarms = log.ticks(), log.alarms()
        meta = log.meta
    assert len(rows) == 40 and {r.verdict for r in rows} == {"good"} and not [a for a in alarms
                                                                            if a.code == "write-refused"]
    assert meta["security"] == "on"
    secret = PASSWORD.encode()
    after = b"".join(f.read_bytes() for f in tmp_path.glob("run.sqlite*"))
    assert len(during) > 0
    for where, data in (("db while running", during), ("db after", after),
                        ("control stderr", (tmp_path / "control.err").read_bytes()),
                        ("server log", (tmp_path / "server.log").read_bytes()),
                        ("refusals", (bad.stderr + untrusted.stderr).encode()),
                        ("lab folder", b"".join(f.read_bytes() for f in lab.rglob("*") if f.is_file()))):
        assert secret not in data and secret.hex().encode() not in data, where


# -- 5. bad input: one line, status 2, nothing half-written ------------------------------------------------------


@pytest.fixture(scope="module")
def plain_server(tmp_path_factory):
    log = tmp_path_factory.mktemp("server") / "server.log"
    with serve_plant("--lockstep", "--deadline", "0.5", "--linger", "3600", log=log) as ep:
        yield ep


MISSING_NODES = """namespace = "urn:pbrlab:virtual-reactor"
[nodes]
biomass = "Reactor/Biomass/NoSuchValue"
d_target = "Reactor/DilutionRate/TargetValue"
clock = "Reactor/Clock"
light = "ns=2;i=99999"
"""

@pytest.mark.parametrize("case", ["unreachable", "missing-nodes",
                                  "unknown-controller", "non-loopback"])
def test_control_refuses_bad_input_in_one_line(tmp_path, plain_server, case):
    db = tmp_path / "run.sqlite"
    args = {"unreachable": ["--endpoint", f"opc.tcp://127.0.0.1:{free_port()}"],
            "missing-nodes": ["--endpoint", plain_server, "--config", str(tmp_path / "nodes.toml")],
            "unknown-controller": ["--endpoint", plain_server, "--controller", "bang-bang"],
            "non-loopback": ["--endpoint", "opc.tcp://192.0.2.1:4840"]}[case]  # TEST-NET-1: refused, never dialled
    (tmp_path / "nodes.toml").write_text(MISSING_NODES)
    line = error_line(pbrlab("control", *args, "--db", str(db), "--ticks", "5"))
    expect = {"unreachable": "cannot connect", "missing-nodes": "biomass", "unknown-controller": "bang-bang",
              "non-loopback": "--insecure"}[case]
    assert expect in line
    assert not list(tmp_path.glob("run.sqlite*"))  # refused before the first tick: no db left behind


NO_LED_NODES = """namespace = "urn:pbrlab:virtual-reactor"
[nodes]
biomass = "Reactor/Biomass/SensorValue"
d_target = "Reactor/DilutionRate/TargetValue"
clock = "Reactor/Clock"
reference = "Reactor/Reference/TargetValue"
"""


@pytest.mark.parametrize("case", ["led-key-without-led", "led-without-node"])
def test_control_refuses_a_bad_led_setup_in_one_line(tmp_path, plain_server, case):
    """Issue 19 item 3: an LED key without ``led = true``, or an LED run whose mapping has no light_target: one line,
    status 2, no historian left."""
    db, rt, nodes = tmp_path / "run.sqlite", tmp_path / "runtime.toml", tmp_path / "nodes.toml"
    rt.write_text("[safety]\nq_led_max = 900.0\n" if case == "led-key-without-led" else "[safety]\nled = true\n")
    nodes.write_text(NO_LED_NODES)
    line = error_line(pbrlab("control", "--endpoint", plain_server, "--runtime", str(rt), "--config", str(nodes),
                             "--db", str(db), "--ticks", "5"))
    assert ("needs safety.led = true" if case == "led-key-without-led" else "maps no light_target") in line
    assert not list(tmp_path.glob("run.sqlite*"))


def test_missing_nodes_are_all_named(tmp_path, plain_server):
    """Status 2 and the error line names every missing node (and nothing else on stderr but that line)."""
    (tmp_path / "nodes.toml").write_text(MISSING_NODES)
    p = pbrlab("control", "--endpoint", plain_server, "--config", str(tmp_path / "nodes.toml"), "--db",
               str(tmp_path / "run.sqlite"), "--ticks", "5")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    line = [x for x in p.stderr.splitlines() if x.startswith("pbrlab: error: ")]
    assert len(line) == 1 and "biomass (Reactor/Biomass/NoSuchValue" in line[0] and "light (ns=2;i=99999" in line[0]
    assert not list(tmp_path.glob("run.sqlite*"))


def test_control_refuses_a_database_of_another_schema(tmp_path, plain_server):
    other = tmp_path / "other.sqlite"
    with contextlib.closing(sqlite3.connect(other)) as c:
        c.execute("CREATE TABLE samples (t REAL)")
        c.commit()
    old = tmp_path / "old.sqlite"  # a pbrlab historian of another schema version
    Historian(old, meta={}).close()
    with contextlib.closing(sqlite3.connect(old)) as c:
        c.execute("PRAGMA user_version = 99")
    for f, expect in ((other, "not a pbrlab historian"), (old, "schema version 99")):
        before = f.read_bytes()
        for resume in (["--resume"], []):
            line = error_line(pbrlab("control", "--endpoint", plain_server, "--db", str(f), "--ticks", "3", *resume))
            assert (expect if resume else "already exists") in line
            assert f.read_bytes() == before and not list(tmp_path.glob(f"{f.name}-*"))


@pytest.mark.parametrize("text, expect", [('[[fault]]\nkind = "spike"\nstart = -1\n', "start must be"),
                                          ('[[fault]]\nkind = "meteor"\nstart = 1\n', "'meteor'"),
                                          ('[[fault\nkind =', "not valid TOML")])
def test_serve_plant_refuses_a_malformed_faults_file(tmp_path, text, expect):
    (tmp_path / "FAULTS.toml").write_text(text)
    p = pbrlab("serve-plant", "--endpoint", f"opc.tcp://127.0.0.1:{free_port()}", "--lockstep", "--faults",
               str(tmp_path / "FAULTS.toml"), timeout=30)
    assert expect in error_line(p) and p.stdout == ""  # never listened


# -- issue 16, item 17: a failed command leaves every file as it found it ------------------------------------------


def test_resume_with_nothing_to_resume_refuses_and_leaves_no_file(tmp_path):
    db = tmp_path / "new.sqlite"
    line = error_line(pbrlab("control", "--endpoint", f"opc.tcp://127.0.0.1:{free_port()}", "--db", str(db),
                             "--resume"))
    assert "nothing to resume" in line
    assert list(tmp_path.iterdir()) == []


def test_an_empty_db_file_is_left_as_found_when_the_connect_fails(tmp_path):
    db = tmp_path / "empty.sqlite"
    db.touch(mode=0o640)
    db.chmod(0o640)
    p = pbrlab("control", "--endpoint", f"opc.tcp://127.0.0.1:{free_port()}", "--db", str(db))
    assert p.returncode == 2, p.stderr
    assert sorted(x.name for x in tmp_path.iterdir()) == ["empty.sqlite"]
    assert db.stat().st_size == 0 and db.stat().st_mode & 0o777 == 0o640


def test_a_failed_resume_with_changed_settings_leaves_the_db_as_found(tmp_path):
    """Issue 17 leftover: the settings a resume changes are audited only once the reactor answered, so a resume
    whose connect fails (nothing listens on the port) leaves the historian byte for byte as it was."""
    from pbrlab.live.historian import TickRecord, utc_now

    db = tmp_path / "run.sqlite"
    with Historian(db, meta={"controller": "pi", "Ts": "0.1", "endpoint": "opc.tcp://127.0.0.1:4840"}) as h:
        h.record(TickRecord(k=0, t=0.0, wall=utc_now(), y=0.3, y_status=0, y_source=None, q0=600.0, y_ref=0.38,
                            y_ref_dot=0.0, verdict="good", D_asked=0.05, D_applied=0.05, D_written=0.05, mode="auto",
                            response="control", diag={}), state=None)
    before = db.read_bytes()
    port = free_port()  # model-free at another endpoint: settings that differ from the file's
    line = error_line(pbrlab("control", "--endpoint", f"opc.tcp://127.0.0.1:{port}", "--controller", "model-free",
                             "--db", str(db), "--resume"))
    assert "cannot connect" in line
    assert db.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["run.sqlite"]  # no -wal, -shm or lock left beside it
    with RunLog(db) as log:
        assert log.audit() == [] and log.meta["controller"] == "pi"


@pytest.mark.parametrize("command", ["simulate", "control"])
def test_a_tunings_help_gives_its_unit_once(command):
    """Issue 16, item 10: ``--a`` read "... (kg m^-3 h^-1 of dy/dt per h^-1 of D) [kg m^-3]". Each tuning's help is
    what it does, then its unit in brackets and its default, the unit stated nowhere else."""
    import re

    from pbrlab.registry import TUNINGS

    p = pbrlab(command, "--help")
    assert p.returncode == 0, p.stderr
    text = " ".join(p.stdout.split())  # argparse wraps at the terminal's width
    for name, t in TUNINGS.items():
        start = text.index(f"{t.flag} {name.upper()} ")
        entry = text[start:text.index(" --", start + len(t.flag) + 1)]
        tail = f" [{t.unit}] (default {t.default:g})"
        assert entry.endswith(tail), entry
        assert not re.search(r"\^-|\[|\bkg\b|µmol", entry[:-len(tail)]), entry
    a = text[text.index("--a A "):]
    assert a.startswith("--a A model-free and extremum-seeking: input gain a of the iP's ultra-local model "
                        "dy/dt = F + a D [kg m^-3]")  # the two kinds whose law has the iP's tunings
