"""The OPC UA transport (pbrlab.live.opcua) and the node mapping (pbrlab.live.nodes), over loopback.

The server is tests/live/interop/tiny_reactor.py: asyncua with the virtual reactor's address space (the spec's
default mapping), its namespace at index 3 (not 2), publishing what each test tells it. Every wait is bounded in
wall time; every loop in count.
"""

from __future__ import annotations

import asyncio
import math
import time
from datetime import timedelta

import pytest

from pbrlab.live.nodes import DEFAULT_NODES, NAMES, REQUIRED, BrowsePath, NodeIdText, NodeMap, load_nodes
from pbrlab.live.opcua import OpcUaTransport
from pbrlab.live.transport import ConnectionLost, Reading, Transport, TransportError
from tests.live.interop.tiny_reactor import D_MAX, EPOCH, NS, TinyReactor, free_port

GOOD, UNCERTAIN, BAD = 0, 0x40000000, 0x80000000
BAD_OUT_OF_RANGE, BAD_TYPE_MISMATCH = 0x803C0000, 0x80740000
UNCERTAIN_LAST_USABLE = 0x40900000  # UncertainLastUsableValue
BAD_SENSOR_FAILURE = 0x808B0000  # BadSensorFailure


def run(coro, limit: float = 30.0):
    """Run one test body with a wall-time bound."""
    return asyncio.run(asyncio.wait_for(coro, limit))


async def _served(body, port: int | None = None):
    srv = await TinyReactor(port or free_port()).start()
    tr = OpcUaTransport(srv.endpoint, timeout=3.0)
    try:
        await tr.connect()
        return await body(srv, tr)
    finally:
        await tr.close()
        await srv.stop()


# -- node mapping -----------------------------------------------------------------------------------------------


def test_default_mapping_is_the_spec_address_space():
    assert set(DEFAULT_NODES.nodes) == set(NAMES)
    assert DEFAULT_NODES.namespace == NS
    assert DEFAULT_NODES.target("d_target") == BrowsePath(((NS, "Reactor"), (NS, "DilutionRate"), (NS, "TargetValue")))
    assert str(DEFAULT_NODES.target("biomass")) == f"Reactor/Biomass/SensorValue in {NS}"


def test_load_nodes_forms(tmp_path):
    p = tmp_path / "plc.toml"
    p.write_text('namespace = "urn:a"\n[nodes]\nbiomass = "Plant/urn:b#Tank/Level"\n'
                 'clock = ["http://x.org/ua/#Plant", "http://x.org/ua/#Clock"]\n'
                 'd_target = "nsu=http://x.org/ua/;s=FIC101.SP"\nlight = "ns=4;i=17"\n', encoding="utf-8")
    m = load_nodes(p)
    assert m.target("biomass") == BrowsePath((("urn:a", "Plant"), ("urn:b", "Tank"), ("urn:a", "Level")))
    assert m.target("clock") == BrowsePath((("http://x.org/ua/", "Plant"), ("http://x.org/ua/", "Clock")))
    assert m.target("d_target") == NodeIdText("nsu=http://x.org/ua/;s=FIC101.SP")
    assert m.target("light") == NodeIdText("ns=4;i=17")
    assert "mode" not in m and "light" in m


@pytest.mark.parametrize("text, words", [
    ('[nodes]\nbiomass = "A/B"\nd_target = "A/C"\nclock = "A/D"\n', ["nodes.biomass", "no namespace"]),
    ('namespace = "urn:a"\n[nodes]\nbiomass = "A"\nd_target = "A"\nclock = "A"\nwatts = "A"\n',
     ["nodes.watts", "unknown logical name", "biomass, d_target, clock, light"]),
    ('namespace = "urn:a"\n[nodes]\nbiomass = "A"\nclock = "A"\n', ["nodes.d_target", "required name missing"]),
    ('namespace = "urn:a"\n[nodes]\nbiomass = "A//B"\nd_target = "A"\nclock = "A"\n', ["nodes.biomass", "empty"]),
    ('namespace = "urn:a"\n[nodes]\nbiomass = "ns=x;i=1"\nd_target = "A"\nclock = "A"\n',
     ["nodes.biomass", "not a valid node id"]),
    ('namespace = "urn:a"\n[nodes]\nbiomass = "i=abc"\nd_target = "A"\nclock = "A"\n', ["nodes.biomass", "node id"]),
    ('namespace = "urn:a"\n[nodes]\nbiomass = 3\nd_target = "A"\nclock = "A"\n', ["nodes.biomass", "allowed"]),
    ('namespace = "urn:a"\n[nodes]\nbiomass = "urn:b#"\nd_target = "A"\nclock = "A"\n', ["empty name"]),
    ('namespace = ""\n[nodes]\nbiomass = "A"\nd_target = "A"\nclock = "A"\n', ["namespace", "non-empty"]),
    ('namespace = "urn:a"\nnodez = 1\n', ["unknown key 'nodez'", "namespace, nodes"]),
    ('namespace = "urn:a"\n', ["[nodes] table"]),
    ('[nodes\n', ["not valid TOML"]),
])
def test_load_nodes_errors_are_one_line(tmp_path, text, words):
    p = tmp_path / "bad.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(ValueError) as err:
        load_nodes(p)
    msg = str(err.value)
    assert "\n" not in msg and str(p) in msg
    for w in words:
        assert w in msg


def test_load_nodes_missing_file(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        load_nodes(tmp_path / "none.toml")


def test_required_names():
    assert REQUIRED == ("biomass", "d_target", "clock")
    with pytest.raises(ValueError, match="nodes.clock: required"):
        NodeMap("urn:a", {"biomass": "A", "d_target": "B"})


# -- construction -----------------------------------------------------------------------------------------------


def test_endpoint_checks_are_one_line():
    assert isinstance(OpcUaTransport("opc.tcp://127.0.0.1:4840"), Transport)
    with pytest.raises(ValueError) as err:
        OpcUaTransport("opc.tcp://plc.lab.example:4840")
    assert "not loopback" in str(err.value) and "insecure" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ValueError, match="carries a user name or password"):
        OpcUaTransport("opc.tcp://user:secret@10.0.0.5:4840")
    try:
        OpcUaTransport("opc.tcp://user:secret@10.0.0.5:4840")
    except ValueError as exc:
        assert "secret" not in str(exc)
    OpcUaTransport("opc.tcp://10.0.0.5:4840", insecure=True)  # told to accept the risk
    OpcUaTransport("opc.tcp://[::1]:4840")
    OpcUaTransport("opc.tcp://localhost:4840")
    for bad in ("http://127.0.0.1:4840", "opc.tcp://127.0.0.1", "opc.tcp://127.0.0.1:99999", "127.0.0.1:4840"):
        with pytest.raises(ValueError, match="endpoint"):
            OpcUaTransport(bad)
    for t in (0, -1, math.inf, math.nan, True):
        with pytest.raises(ValueError, match="timeout"):
            OpcUaTransport("opc.tcp://127.0.0.1:4840", timeout=t)


# -- against a server -------------------------------------------------------------------------------------------


def test_statuses_and_timestamps_come_through():
    async def body(srv, tr):
        await srv.publish("biomass", 0.52, 1.5)
        await srv.publish("light", 310.0, 1.5, status=UNCERTAIN_LAST_USABLE)
        await srv.publish("reference", 0.45, 1.5, status=BAD_SENSOR_FAILURE)  # a value sent with a Bad status
        await srv.publish("clock", 1.5, 1.5)
        await srv.publish("tick", 15, 1.5)
        got = await tr.read(["biomass", "light", "reference", "clock", "tick", "mode"])
        t15 = EPOCH + timedelta(hours=1.5)
        assert got["biomass"] == Reading(0.52, GOOD, t15, got["biomass"].server_time)
        assert got["biomass"].server_time is not None and got["biomass"].server_time.tzinfo is not None
        assert (got["light"].value, got["light"].status, got["light"].quality) == (310.0, UNCERTAIN_LAST_USABLE,
                                                                                   "uncertain")
        bad = got["reference"]
        assert math.isnan(bad.value) and bad.status == BAD_SENSOR_FAILURE and bad.quality == "bad"
        assert bad.source_time == t15
        assert got["tick"].value == 15.0 and got["clock"].source_time == t15
        assert got["mode"].value == "auto"
        assert await tr.read([]) == {}
        with pytest.raises(ValueError, match="'nope' is not mapped"):
            await tr.read(["nope"])
    run(_served(body))


def test_writes_return_the_per_item_status():
    async def body(srv, tr):
        t = EPOCH + timedelta(hours=2.0)
        assert await tr.write("d_target", 0.25, source_time=t) == GOOD
        name, dv = srv.written[-1]
        assert name == "d_target" and dv.Value.VariantType.name == "Double" and dv.Value.Value == 0.25
        assert dv.SourceTimestamp == t  # the sample's time travels with the command
        assert await tr.write("d_target", 0) == GOOD  # a Python int goes as a Double (asyncua would send Int64)
        assert srv.written[-1][1].Value.VariantType.name == "Double" and srv.written[-1][1].SourceTimestamp is None
        assert await tr.write("d_target", D_MAX + 0.5, source_time=t) == BAD_OUT_OF_RANGE
        assert await tr.write("d_target", "fast") == BAD_TYPE_MISMATCH
        assert (await tr.read(["d_target"]))["d_target"].value == 0.0  # refused writes changed nothing
        assert await tr.write("mode", "manual") == GOOD
        assert (await tr.read(["mode"]))["mode"].value == "manual"
        assert await tr.write("clock", 3.0) != GOOD  # read-only: refused by the server, not raised
        with pytest.raises(ValueError, match="aware"):
            await tr.write("d_target", 0.1, source_time=t.replace(tzinfo=None))
        with pytest.raises(ValueError, match="not allowed"):
            await tr.write("d_target", True)
    run(_served(body))


def test_wait_update_hears_a_stuck_value_and_a_persistent_bad_status():
    async def body(srv, tr):
        await srv.publish("biomass", 0.40, 0.0)
        first = await tr.wait_update("biomass", None, timeout=3.0)
        assert first is not None and first.value == 0.40
        last = first.source_time
        for k in range(1, 4):  # the same value, new timestamps: a stuck sensor
            await srv.publish("biomass", 0.40, 0.1 * k)
            r = await tr.wait_update("biomass", last, timeout=3.0)
            assert r is not None and r.value == 0.40 and r.source_time == EPOCH + timedelta(hours=0.1 * k)
            last = r.source_time
        for k in range(4, 7):  # a Bad status that persists, new timestamps
            await srv.publish("biomass", 0.40, 0.1 * k, status=BAD_SENSOR_FAILURE)
            r = await tr.wait_update("biomass", last, timeout=3.0)
            assert r is not None and r.status == BAD_SENSOR_FAILURE and math.isnan(r.value)
            last = r.source_time
        t0 = time.monotonic()
        assert await tr.wait_update("biomass", last, timeout=0.3) is None  # nothing new: None after the timeout
        assert 0.3 <= time.monotonic() - t0 < 2.0
        assert (await tr.wait_update("biomass", EPOCH, timeout=0.3)).source_time == last  # the newest one
    run(_served(body))


def test_missing_nodes_are_named_with_their_paths():
    async def body(srv, _):
        nodes = NodeMap(NS, {"biomass": "Reactor/Biomass/Nope", "d_target": "Reactor/DilutionRate/TargetValue",
                             "clock": f"nsu={NS};i=999999", "light": "Reactor/Light/SensorValue"})
        tr = OpcUaTransport(srv.endpoint, nodes, timeout=3.0)
        with pytest.raises(TransportError) as err:
            await tr.connect()
        msg = str(err.value)
        assert "\n" not in msg and "biomass (Reactor/Biomass/Nope" in msg and f"clock (nsu={NS};i=999999" in msg
        assert "d_target" not in msg and "light" not in msg
        with pytest.raises(ConnectionLost):
            await tr.read(["biomass"])
        other = NodeMap("urn:not-here", {"biomass": "A", "d_target": "B", "clock": "C"})
        with pytest.raises(TransportError, match="namespace 'urn:not-here' is not on the server"):
            await OpcUaTransport(srv.endpoint, other, timeout=3.0).connect()
    run(_served(body))


def test_unreachable_endpoint_is_one_line_within_the_timeout():
    async def body():
        port = free_port()  # nothing listens there
        t0 = time.monotonic()
        with pytest.raises(TransportError) as err:
            await OpcUaTransport(f"opc.tcp://127.0.0.1:{port}", timeout=1.0).connect()
        assert time.monotonic() - t0 < 3.0
        msg = str(err.value)
        assert msg.startswith(f"cannot connect to opc.tcp://127.0.0.1:{port}") and "\n" not in msg
        assert err.value.__cause__ is None and err.value.__suppress_context__

        async def silent(reader, writer):  # accepts TCP, never answers OPC UA: the connect timeout must bound it
            await reader.read(1 << 16)
            await asyncio.sleep(30)

        mute = await asyncio.start_server(silent, "127.0.0.1", 0)
        mport = mute.sockets[0].getsockname()[1]
        try:
            t0 = time.monotonic()
            with pytest.raises(TransportError, match="no answer in time"):
                await OpcUaTransport(f"opc.tcp://127.0.0.1:{mport}", timeout=1.0).connect()
            assert time.monotonic() - t0 < 3.0
        finally:
            mute.close()
    run(body())


def test_reconnect_after_the_server_restarts():
    async def body():
        port = free_port()
        srv = await TinyReactor(port).start()
        tr = OpcUaTransport(srv.endpoint, timeout=2.0)
        try:
            await tr.connect()
            await srv.publish("clock", 1.0, 1.0)
            r = await tr.wait_update("clock", None, timeout=3.0)
            assert r is not None and r.value == 1.0
            waiting = asyncio.create_task(tr.wait_update("clock", r.source_time, timeout=20.0))
            await asyncio.sleep(0.2)
            await srv.stop()
            t0 = time.monotonic()
            with pytest.raises(ConnectionLost):  # a waiter is told, not left to time out
                await asyncio.wait_for(waiting, 10.0)
            assert time.monotonic() - t0 < 5.0
            with pytest.raises(ConnectionLost):
                await tr.read(["clock"])
            with pytest.raises(ConnectionLost):
                await tr.write("d_target", 0.1)
            with pytest.raises(TransportError, match="cannot connect"):  # still down
                await tr.connect()
            srv = await TinyReactor(port).start()
            await srv.publish("clock", 2.0, 2.0)
            await tr.connect()
            assert (await tr.read(["clock"]))["clock"].value == 2.0
            assert await tr.write("d_target", 0.1) == GOOD
            await srv.publish("clock", 2.1, 2.1)  # heard through the subscription that connect() re-created
            r = await tr.wait_update("clock", EPOCH + timedelta(hours=2.0), timeout=3.0)
            assert r is not None and r.value == 2.1
        finally:
            await tr.close()
            await srv.stop()
        await tr.close()  # idempotent
    run(body(), limit=60.0)


def test_default_mapping_against_the_virtual_reactor_in_lockstep():
    """The spec's default mapping resolves on helper V's server; a lockstep step; a restart of its listener."""
    from pbrlab.live.server import ServerConfig, VirtualReactor

    async def body():
        cfg = ServerConfig(endpoint="opc.tcp://127.0.0.1:0", lockstep=True, deadline=60.0, watchdog=None)
        async with VirtualReactor(cfg) as reactor:
            tr = OpcUaTransport(reactor.endpoint, timeout=3.0)
            await tr.connect()
            try:
                c0 = await tr.wait_update("clock", None, timeout=5.0)
                assert c0.value == 0.0 and c0.source_time == reactor.stamp(0)
                s = await tr.read(NAMES)
                assert all(r.quality == "good" for n, r in s.items()  # the forecast and the LED: not served
                           if n not in ("light_forecast", "light_target", "light_applied")), {
                    n: r.status for n, r in s.items()}
                assert s["light_forecast"].quality == "bad"  # not published without ServerConfig.forecast
                assert s["biomass"].source_time == reactor.stamp(0) and s["tick"].value == 0.0
                assert s["period"].value == cfg.Ts and s["mode"].value == "auto"
                assert await tr.write("d_target", 9.0, source_time=c0.source_time) == BAD_OUT_OF_RANGE
                assert await tr.write("d_target", 0.2, source_time=c0.source_time) == GOOD
                c1 = await tr.wait_update("clock", c0.source_time, timeout=10.0)  # the plant advanced one Ts
                assert c1 is not None and c1.value == pytest.approx(cfg.Ts, rel=1e-12)
                assert c1.source_time == reactor.stamp(1)
                assert (await tr.read(["d_current"]))["d_current"].value == 0.2

                restart = asyncio.create_task(reactor.restart(1.0))
                lost = False
                for _ in range(100):  # bounded: 100 x 50 ms
                    try:
                        await tr.read(["clock"])
                    except ConnectionLost:
                        lost = True
                        break
                    await asyncio.sleep(0.05)
                assert lost
                for _ in range(40):  # the runtime's reconnect, in small: bounded tries
                    try:
                        await tr.connect()
                        break
                    except TransportError:
                        await asyncio.sleep(0.25)
                await restart
                assert (await tr.read(["clock"]))["clock"].value == pytest.approx(cfg.Ts, rel=1e-12)
                assert await tr.write("d_target", 0.1, source_time=c1.source_time) == GOOD
                c2 = await tr.wait_update("clock", c1.source_time, timeout=10.0)
                assert c2 is not None and c2.source_time == reactor.stamp(2)
            finally:
                await tr.close()
    run(body(), limit=60.0)


def test_security_through_the_transport(tmp_path):
    """Basic256Sha256 SignAndEncrypt with helper V's security module: the right credentials write; refusals are one
    line of TransportError that never shows the password; an anonymous session reads, and its write is refused."""
    from pbrlab.live.security import ClientSecurity, SecurityConfig, make_certificate, write_users
    from pbrlab.live.server import ServerConfig, VirtualReactor

    trusted = tmp_path / "trusted"
    trusted.mkdir()
    scert, skey = make_certificate(tmp_path, "server", application_uri="urn:pbrlab:virtual-reactor:server")
    ccert, ckey = make_certificate(tmp_path, "client", application_uri="urn:pbrlab:live:client", client=True)
    ucert, ukey = make_certificate(tmp_path, "stranger", application_uri="urn:pbrlab:live:stranger", client=True)
    (trusted / ccert.name).write_bytes(ccert.read_bytes())  # the server trusts "client", not "stranger"
    users = write_users(tmp_path / "users.toml", {"operator": "s3cret-Pw"})
    sec = SecurityConfig(scert, skey, trusted, users)

    async def body():
        cfg = ServerConfig(endpoint="opc.tcp://127.0.0.1:0", lockstep=True, deadline=60.0, watchdog=None,
                           security=sec)
        async with VirtualReactor(cfg) as reactor:
            ep = reactor.endpoint
            good = OpcUaTransport(ep, security=ClientSecurity(ccert, ckey, scert, "operator", "s3cret-Pw"))
            await good.connect()
            try:
                assert await good.write("d_target", 0.2) == GOOD
                assert (await good.read(["d_target"]))["d_target"].value == 0.2
            finally:
                await good.close()
            anonymous = OpcUaTransport(ep, security=ClientSecurity(ccert, ckey, scert))
            await anonymous.connect()
            try:
                assert (await anonymous.read(["clock"]))["clock"].quality == "good"
                with pytest.raises(TransportError, match="write of d_target refused: BadUserAccessDenied"):
                    await anonymous.write("d_target", 0.3)  # the server refuses the whole request: no per-item code
            finally:
                await anonymous.close()
            refused = [ClientSecurity(ccert, ckey, scert, "operator", "wrong-Pw"),
                       ClientSecurity(ucert, ukey, scert, "operator", "s3cret-Pw"), None]
            for s in refused:
                with pytest.raises(TransportError) as err:
                    await OpcUaTransport(ep, security=s, timeout=3.0).connect()
                msg = str(err.value)
                assert "\n" not in msg and "s3cret" not in msg and "wrong-Pw" not in msg and msg.startswith("cannot")
            with pytest.raises(TransportError, match="cannot apply the security settings"):
                await OpcUaTransport(ep, security=ClientSecurity(tmp_path / "none.der", ckey)).connect()
    run(body(), limit=60.0)
