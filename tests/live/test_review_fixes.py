"""Fixes of the outside review of live operation (issue 9): each test failed before its fix.

Loopback only (port 0 or a free port), every wait bounded in wall time and every loop in count.
"""

from __future__ import annotations

import asyncio
import logging
import math
import socket
import subprocess
import sys
from datetime import timedelta
from pathlib import Path

import pytest

from pbrlab import ModelFreeController, get_scenario
from pbrlab.live import runtime as rt
from pbrlab.live.config import RuntimeConfig
from pbrlab.live.faults import Drift, Pump, load_faults
from pbrlab.live.historian import Historian, RunLog
from pbrlab.live.memory import BAD_OUT_OF_RANGE, EPOCH, MemoryPlant, MemoryTransport
from pbrlab.live.nodes import load_nodes
from pbrlab.live.opcua import OpcUaTransport
from pbrlab.live.runtime import OperatorAction, run
from pbrlab.live.server import ServerConfig, VirtualReactor
from pbrlab.live.transport import ConnectionLost, Reading, TransportError

LOCAL = "opc.tcp://127.0.0.1:0"


def go(coro, limit: float = 30.0):
    return asyncio.run(asyncio.wait_for(coro, limit))


def plant(**kw) -> MemoryPlant:
    return MemoryPlant(get_scenario("light-step"), seed=0, **kw)


# -- 1. a clock that moves is not a clock that stood still --------------------------------------------------------


class SubSampleClock:
    """A clock that moves by Ts/4 every 0.15 s of wall time (a PLC that updates it between samples)."""

    nodes = frozenset({"clock", "biomass", "d_target"})

    def __init__(self) -> None:
        self.n = 0

    async def wait_update(self, name, after, timeout):
        await asyncio.sleep(min(timeout, 0.15))
        self.n += 1
        st = EPOCH + timedelta(hours=0.025 * self.n)
        return Reading(0.025 * self.n, 0, st, st)


def test_a_clock_that_moves_restarts_the_wait():
    """Tick 1 (0.1 h) is 4 updates (0.6 s) away, wait_timeout 0.4 s: every update restarts the wait."""
    async def body():
        L = rt._Loop(SubSampleClock(), ModelFreeController(), None, RuntimeConfig(wait_timeout=0.4),
                     logging.getLogger("test"), None)
        return await L.wait_clock(0.1)
    r = go(body(), 10.0)
    assert r is not None and r.value == pytest.approx(0.1)


def test_stood_still_limit_follows_real_time():
    """Default: 3 Ts of real time before the clock moved (3 * 0.1 h * 3600 s/h = 1080 s), then 3 Ts at its pace."""
    L = rt._Loop(SubSampleClock(), ModelFreeController(), None, RuntimeConfig(), logging.getLogger("test"), None)
    assert L.still_limit() == pytest.approx(1080.0)
    L.pace = 3600.0  # speed 1: 3600 s of wall time per h of the clock
    assert L.still_limit() == pytest.approx(1080.0)
    L.pace = 1.0     # speed 3600: the 30 s floor
    assert L.still_limit() == 30.0
    L2 = rt._Loop(SubSampleClock(), ModelFreeController(), None, RuntimeConfig(wait_timeout=0.25),
                  logging.getLogger("test"), None)
    L2.pace = 4.0    # 0.4 s per 0.1 h sample: 3 samples = 1.2 s > 0.25 s
    assert L2.still_limit() == pytest.approx(1.2)


# -- 2. a plant run that restarted is not spliced in ---------------------------------------------------------------


class Restarting(MemoryTransport):
    """After ``at`` commands the link drops and the plant behind it is a new one (kill -9 of the server)."""

    def __init__(self, first: MemoryPlant, second: MemoryPlant, at: int) -> None:
        super().__init__(first)
        self.second, self.at = second, at

    async def write(self, name, value, source_time=None):
        code = await super().write(name, value, source_time)
        if name == "d_target" and len(self.writes) == self.at:
            self.plant, self.up = self.second, False
        return code


@pytest.mark.parametrize("epoch_shift", [0.0, 7.0], ids=["clock-back", "new-epoch"])
def test_a_server_restarted_from_scratch_stops_the_run(tmp_path, epoch_shift):
    second = plant(epoch=EPOCH + timedelta(hours=epoch_shift))
    for _ in range(40 if epoch_shift else 0):  # new-epoch: the fresh run's clock is past ours, its epoch is not
        second.advance()
    tr = Restarting(plant(), second, at=5)
    with Historian(tmp_path / "run.sqlite") as h:
        with pytest.raises(ValueError, match="new plant run"):
            go(run(tr, ModelFreeController(), h, RuntimeConfig(backoff=0.001), ticks=20))
        assert [r.k for r in h.ticks()] == [0, 1, 2, 3, 4]
        assert [a.code for a in h.alarms()].count("plant-reset") == 1


def test_resume_against_a_fresh_server_is_refused(tmp_path):
    db = tmp_path / "run.sqlite"
    with Historian(db) as h:
        go(run(MemoryTransport(plant()), ModelFreeController(), h, RuntimeConfig(), ticks=20))
    with Historian(db, resume=True) as h:
        with pytest.raises(ValueError, match="before the historian's last tick"):
            go(run(MemoryTransport(plant()), ModelFreeController(), h, RuntimeConfig(), ticks=5, resume=True))
        assert h.last()[0].k == 19


# -- 3. one runtime per historian ----------------------------------------------------------------------------------


def test_a_second_writer_is_refused_readers_are_not(tmp_path):
    db = tmp_path / "two.sqlite"
    h = Historian(db)
    try:
        with pytest.raises(ValueError, match=r"in use by another runtime \(pid \d+\)"):
            Historian(db, resume=True)
        with RunLog(db) as log:  # the export and the dashboard read it meanwhile
            assert log.last() is None
        assert db.exists()
    finally:
        h.close()
    with Historian(db, resume=True):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["two.sqlite"]


def test_a_second_writer_in_another_process_is_refused(tmp_path):
    db = tmp_path / "two.sqlite"
    code = ("import sys\nfrom pbrlab.live.historian import Historian\n"
            "try:\n    Historian(sys.argv[1], resume=True)\nexcept ValueError as e:\n    print(e); sys.exit(3)\n")
    with Historian(db):
        p = subprocess.run([sys.executable, "-c", code, str(db)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 3 and "in use by another runtime" in p.stdout


# -- 4, 5, 9. the transport refuses what cannot work ---------------------------------------------------------------


def mapping(tmp_path: Path, **nodes: str) -> Path:
    base = {"biomass": "Reactor/Biomass/SensorValue", "d_target": "Reactor/DilutionRate/TargetValue",
            "clock": "Reactor/Clock"}
    base.update(nodes)
    p = tmp_path / "nodes.toml"
    p.write_text('namespace = "urn:pbrlab:virtual-reactor"\n[nodes]\n'
                 + "".join(f'{k} = "{v}"\n' for k, v in base.items()), encoding="utf-8")
    return p


@pytest.mark.parametrize("nodes, words", [
    ({"clock": "i=2258"}, ["clock", "UtcTime", "not a number"]),
    ({"clock": "Reactor/Mode"}, ["clock", "String", "not a number"]),
    ({"biomass": "Reactor/Mode"}, ["biomass", "String"]),
    ({"mode": "Reactor/Clock"}, ["mode", "Double", "not a String"]),
    ({"d_target": "Reactor/DilutionRate/CurrentValue"}, ["may not write", "d_target"]),
], ids=["clock-datetime", "clock-string", "biomass-string", "mode-double", "d_target-read-only"])
def test_mapped_nodes_of_the_wrong_type_or_access_are_refused(tmp_path, nodes, words):
    async def body():
        async with VirtualReactor(ServerConfig(endpoint=LOCAL, lockstep=True)) as r:
            tr = OpcUaTransport(r.endpoint, load_nodes(mapping(tmp_path, **nodes)), timeout=3.0)
            try:
                with pytest.raises(TransportError) as err:
                    await tr.connect()
            finally:
                await tr.close()
            return str(err.value)
    msg = go(body())
    assert all(w in msg for w in words) and "\n" not in msg, msg


def test_the_default_mapping_still_connects():
    async def body():
        async with VirtualReactor(ServerConfig(endpoint=LOCAL, lockstep=True)) as r:
            tr = OpcUaTransport(r.endpoint, timeout=3.0)
            await tr.connect()
            await tr.close()
    go(body())


def test_credentials_in_the_url_are_refused():
    with pytest.raises(ValueError, match="--user") as err:
        OpcUaTransport("opc.tcp://operator:hunter2@127.0.0.1:4840")
    assert "hunter2" not in str(err.value)


# -- 6, 8. the CLI: a run that did nothing, an existing certificate folder ----------------------------------------


def test_a_run_of_no_tick_exits_2_and_leaves_no_db(tmp_path, monkeypatch, capsys):
    from pbrlab.cli import main

    async def nothing(transport, controller, historian, config, **kw):
        return rt.RunSummary(0, 0, None, None, 1, 0, "no", "clock-stopped", {}, controller)

    monkeypatch.setattr(rt, "run", nothing)
    db = tmp_path / "run.sqlite"
    assert main(["control", "--endpoint", "opc.tcp://127.0.0.1:1", "--db", str(db)]) == 2
    assert "no tick ran" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_certs_refuse_an_existing_folder_unless_forced(tmp_path, monkeypatch, capsys):
    from pbrlab.cli import main

    monkeypatch.delenv("PBRLAB_OPCUA_PASSWORD", raising=False)
    lab = tmp_path / "lab"
    assert main(["live", "certs", "--out", str(lab)]) == 0
    key = sorted(lab.rglob("*"))
    before = {p: p.read_bytes() for p in key if p.is_file()}
    assert main(["live", "certs", "--out", str(lab)]) == 2
    assert "exists" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in key if p.is_file()} == before
    assert main(["live", "certs", "--out", str(lab), "--force"]) == 0
    assert {p: p.read_bytes() for p in sorted(lab.rglob("*")) if p.is_file()} != before


# -- 7. asyncua's tracebacks stay out of the CLI's stderr ----------------------------------------------------------


def test_serve_plant_on_a_busy_port_is_one_line():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = subprocess.run([sys.executable, "-m", "pbrlab", "serve-plant", "--endpoint", f"opc.tcp://127.0.0.1:{port}"],
                           capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert p.stderr.strip().splitlines()[-1].startswith("pbrlab: error: cannot serve")


def test_cli_logging_silences_asyncua_errors():
    from pbrlab.cli_live import _log_to_stderr

    _log_to_stderr()
    assert not logging.getLogger("asyncua.client.client").isEnabledFor(logging.ERROR)  # "Publish iteration crashed"
    assert logging.getLogger("pbrlab.live").isEnabledFor(logging.WARNING)


def test_export_endpoint_keeps_ipv6_brackets():
    from pbrlab.cli_live import _without_credentials

    assert _without_credentials("opc.tcp://u:p@[::1]:4840/x") == "opc.tcp://[::1]:4840/x"


# -- 10. no stale command after a long reconnect -------------------------------------------------------------------


class LongOutage(MemoryTransport):
    """The link drops on the d_target write of tick 3 and comes back two samples later."""

    async def write(self, name, value, source_time=None):
        if name == "d_target" and self.plant.k == 3 and not getattr(self, "_done", False):
            self._done = True
            self.plant.advance()
            self.plant.advance()
            self.up = False
            raise ConnectionLost("test: link lost during the write")
        return await super().write(name, value, source_time)


def test_a_command_gone_stale_in_an_outage_is_not_sent(tmp_path):
    tr = LongOutage(plant())
    with Historian(tmp_path / "run.sqlite") as h:
        s = go(run(tr, ModelFreeController(), h, RuntimeConfig(backoff=0.001), ticks=8))
        rows = h.ticks()
    assert tr.plant.late == 0  # nothing reached the plant for a sample already gone
    by_k = {r.k: r for r in rows}
    assert [k for k, r in by_k.items() if r.verdict == "missed"] == [3, 4]
    assert by_k[3].reason == "connection lost"
    assert s.ticks == 8 and s.missed == 2 and s.reconnects == 1
    assert [r.k for r in rows] == list(range(rows[-1].k + 1))


# -- 12. a refused mode or reference write changes nothing --------------------------------------------------------


class RefusesOperator(MemoryTransport):
    async def write(self, name, value, source_time=None):
        if name in ("mode", "reference"):
            self._check()
            return BAD_OUT_OF_RANGE
        return await super().write(name, value, source_time)


def test_a_refused_operator_write_leaves_mode_and_reference(tmp_path):
    async def body(h):
        q: asyncio.Queue = asyncio.Queue()
        q.put_nowait(OperatorAction("mode", "manual", "alice"))
        q.put_nowait(OperatorAction("reference", 0.5, "alice"))
        return await run(RefusesOperator(plant()), ModelFreeController(), h, RuntimeConfig(), ticks=5, operator=q)
    with Historian(tmp_path / "run.sqlite") as h:
        go(body(h))
        rows, audit = h.ticks(), h.audit()
    assert {r.mode for r in rows} == {"auto"} and all(math.isfinite(r.D_written) for r in rows)
    assert {r.y_ref for r in rows} == {rows[0].y_ref} and rows[0].y_ref != 0.5
    ops = [(a.action, a.new) for a in audit if a.who == "alice"]
    assert ops == [("mode", "refused 0x803C0000 (manual)"), ("reference", "refused 0x803C0000 (0.5)")]


# -- minor: one outage, reconnect_tries attempts in all; faults bounded; files named -------------------------------


class FlappingLink(MemoryTransport):
    """Every connect succeeds, every read after the start fails: a link that never holds."""

    async def read(self, names):
        if self.connects > 1:
            self.up = False
            raise ConnectionLost("test: link flaps")
        return await super().read(names)

    async def wait_update(self, name, after, timeout):
        self.up = False
        raise ConnectionLost("test: link flaps")


def test_an_outage_gets_reconnect_tries_attempts_in_all(tmp_path):
    tr = FlappingLink(plant())
    with Historian(tmp_path / "run.sqlite") as h:
        with pytest.raises(TransportError, match="3"):
            go(run(tr, ModelFreeController(), h, RuntimeConfig(reconnect_tries=3, backoff=0.001), ticks=3))
    assert tr.connects - 1 <= 3


def test_fault_values_are_bounded_and_files_named(tmp_path):
    with pytest.raises(ValueError, match="rate"):
        Drift(start=0.0, duration=1.0, rate=1e308)
    with pytest.raises(ValueError, match="D"):
        Pump(start=0.0, duration=1.0, D=1e9)
    p = tmp_path / "FAULTS.toml"
    p.write_bytes(b'[[fault]]\nkind = "drift"\n# \xff\xfe\n')
    with pytest.raises(ValueError, match="FAULTS.toml") as err:
        load_faults(p)
    assert "UTF-8" in str(err.value)
