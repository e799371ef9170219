"""Interoperability with OPC UA code no one in pbrlab wrote.

(i) pbrlab's client (OpcUaTransport, and the runtime with a built-in controller) drives a plant served by
    node-opcua 2.160.0 (plant_server.js) through a node mapping that is not the default one (nodes.toml).
(ii) generic clients, asyncua's command-line tools ``uals``/``uaread``/``uawrite``, browse the virtual reactor
    (pbrlab.live.server) and read and write its nodes.

node and the npm package are installed by CI (``npm ci`` in tests/live/interop): if either is missing these
tests FAIL, saying so, rather than skip. Every subprocess and every wait is bounded in wall time.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import re
import shutil
import sys
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from pbrlab.control import PIController
from pbrlab.live import runtime, server
from pbrlab.live.historian import Historian
from pbrlab.live.nodes import load_nodes
from pbrlab.live.opcua import OpcUaTransport
from tests.live.interop.tiny_reactor import free_port

HERE = Path(__file__).resolve().parent
NODE_OPCUA_VERSION = "2.160.0"
BAD_OUT_OF_RANGE, BAD_TYPE_MISMATCH = 0x803C0000, 0x80740000
# plant_server.js: dX/dt = mu_max (1 - X / X_max) X - D X, stepped exactly every H h of its own clock
MU_MAX, X_MAX, D_MAX, H, Q0 = 0.08, 2.0, 0.5, 0.1, 450.0
EPOCH = datetime(2026, 1, 1, tzinfo=UTC)


def advance(X: float, D: float, h: float) -> float:
    """Exact solution of the logistic-with-washout plant over h [h] at constant D (the formula of plant_server.js)."""
    r = MU_MAX - D
    if r == 0:
        return X / (1 + MU_MAX / X_MAX * X * h)
    K = X_MAX * r / MU_MAX
    return K * X / (X + (K - X) * math.exp(-r * h))


def run(coro, limit: float = 60.0):
    return asyncio.run(asyncio.wait_for(coro, limit))


def _node_or_fail() -> str:
    node = shutil.which("node")
    if node is None:
        pytest.fail("node is not installed: .ci/run must install Node.js 20 (apt-get install nodejs npm) for the "
                    "node-opcua interoperability tests")
    meta = HERE / "node_modules" / "node-opcua" / "package.json"
    if not meta.is_file():
        pytest.fail("node-opcua is not installed in tests/live/interop/node_modules: .ci/run must run "
                    "`npm ci --prefix tests/live/interop`")
    version = json.loads(meta.read_text(encoding="utf-8"))["version"]
    if version != NODE_OPCUA_VERSION:
        pytest.fail(f"node-opcua {version} installed, the tests pin {NODE_OPCUA_VERSION}: run npm ci")
    return node


@contextlib.asynccontextmanager
async def node_plant(step_ms: int = 40):
    """plant_server.js on a free loopback port, one step of H h every `step_ms` ms; yields its endpoint."""
    node = _node_or_fail()
    port = free_port()
    proc = await asyncio.create_subprocess_exec(node, str(HERE / "plant_server.js"), str(port), str(step_ms), cwd=HERE,
                                                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    try:
        line = b""
        for _ in range(50):  # the first lines it prints: READY, or it died
            line = await asyncio.wait_for(proc.stdout.readline(), 30.0)
            if not line or line.startswith(b"READY"):
                break
        if not line.startswith(b"READY"):
            err = (await asyncio.wait_for(proc.stderr.read(), 5.0)).decode(errors="replace")
            pytest.fail(f"plant_server.js did not start: {err.strip()[-500:]}")
        yield f"opc.tcp://127.0.0.1:{port}/plant"
    finally:
        if proc.returncode is None:
            proc.terminate()
            try:
                await asyncio.wait_for(proc.wait(), 10.0)
            except TimeoutError:
                proc.kill()
                await proc.wait()


# -- (i) a node-opcua plant, a non-default mapping --------------------------------------------------------------


def test_transport_reads_and_writes_a_node_opcua_plant_through_a_mapping():
    nodes = load_nodes(HERE / "nodes.toml")
    assert nodes.namespace == "urn:example:bioplant" and "reference" not in nodes

    async def body():
        async with node_plant() as endpoint:
            tr = OpcUaTransport(endpoint, nodes, timeout=5.0)
            await tr.connect()
            try:
                names = ["biomass", "clock", "d_current", "light", "tick"]
                r = await tr.read(names)
                assert all(r[n].quality == "good" for n in names)
                assert r["light"].value == Q0
                # the plant's own timestamps: SourceTimestamp = EPOCH + t h (JavaScript Dates: 1 ms)
                assert abs(r["clock"].source_time - (EPOCH + timedelta(hours=r["clock"].value))) <= timedelta(
                    milliseconds=1)
                assert r["tick"].value == round(r["clock"].value / H)
                assert await tr.write("d_target", D_MAX + 0.1) == BAD_OUT_OF_RANGE  # node-opcua's own answer
                assert await tr.write("d_target", "fast") == BAD_TYPE_MISMATCH
                D = 0.3
                assert await tr.write("d_target", D, source_time=r["clock"].source_time) == 0
                after = r["clock"].source_time
                pairs = []
                prev = None
                for _ in range(200):  # until two consecutive samples both taken with D applied
                    u = await tr.wait_update("clock", after, timeout=5.0)
                    assert u is not None, "the plant's clock stopped"
                    s = await tr.read(["biomass", "clock", "d_current"])  # one sample: node-opcua steps atomically
                    after = s["clock"].source_time  # the read may be a step newer than the notification
                    if s["d_current"].value == D:
                        if prev is not None:
                            pairs.append((prev, s))
                        prev = s
                    if len(pairs) >= 3:
                        break
                assert len(pairs) >= 3
                for a, b in pairs:
                    n = round((b["clock"].value - a["clock"].value) / H)
                    assert n >= 1
                    X = a["biomass"].value
                    for _ in range(n):
                        X = advance(X, D, H)
                    assert b["biomass"].value == pytest.approx(X, rel=1e-12)
                    assert b["biomass"].value < a["biomass"].value  # D > mu_max: the culture washes out
            finally:
                await tr.close()
    run(body())


def test_runtime_drives_a_node_opcua_plant_with_a_builtin_controller(tmp_path):
    y_ref = 0.3  # below X0 = 0.5: the controller must wash out, then hold D* = mu_max (1 - y_ref / X_max)
    D_star = MU_MAX * (1 - y_ref / X_MAX)

    async def body():
        async with node_plant(step_ms=100) as endpoint:
            tr = OpcUaTransport(endpoint, load_nodes(HERE / "nodes.toml"), timeout=5.0)
            hist = Historian(tmp_path / "run.sqlite", meta={"test": "interop"})
            try:
                cfg = runtime.RuntimeConfig(Ts=H, reference=y_ref, wait_timeout=5.0)
                summary = await runtime.run(tr, PIController(Ts=H), hist, cfg, ticks=100)
                rows = hist.ticks()
            finally:
                hist.close()
        return summary, rows

    summary, rows = run(body(), limit=120.0)
    ran = [r for r in rows if r.verdict != "missed"]
    assert summary.ticks == 100 == len(ran) and summary.missed == len(rows) - len(ran)
    ks = [r.k for r in rows]
    assert ks == list(range(ks[0], ks[0] + len(ks)))  # each tick once; a tick the runtime missed is a row too
    assert all(r.verdict == "good" for r in ran), {r.verdict for r in ran}
    rows = ran
    assert all(0.0 <= r.D_written <= 0.5 for r in rows)
    assert max(r.D_written for r in rows[:20]) > MU_MAX  # it washed the culture out
    tail = rows[-20:]
    assert all(abs(r.y - y_ref) < 0.02 for r in tail), [r.y for r in tail]
    assert abs(sum(r.D_applied for r in tail) / len(tail) - D_star) < 0.01


# -- (ii) generic clients browse, read and write the virtual reactor ---------------------------------------------


async def _tool(name: str, *args: str, timeout: float = 60.0) -> str:
    exe = Path(sys.executable).with_name(name)
    if not exe.is_file():
        pytest.fail(f"{name} is not in the venv's bin ({exe.parent}); it comes with asyncua")
    proc = await asyncio.create_subprocess_exec(str(exe), *args, stdout=asyncio.subprocess.PIPE,
                                                stderr=asyncio.subprocess.STDOUT)
    try:
        out, _ = await asyncio.wait_for(proc.communicate(), timeout)
    except TimeoutError:
        proc.kill()
        await proc.wait()
        pytest.fail(f"{name} {' '.join(args)} took more than {timeout} s")
    return out.decode(errors="replace")


def test_generic_client_browses_reads_and_writes_the_virtual_reactor():
    async def body():
        cfg = server.ServerConfig(endpoint="opc.tcp://127.0.0.1:0", lockstep=True, deadline=60.0, watchdog=None)
        async with server.VirtualReactor(cfg) as reactor:
            ep = reactor.endpoint
            listing = await _tool("uals", "-u", ep, "-n", "i=85", "-l", "-d", "4")
            for name in ("Reactor", "Biomass", "SensorValue", "DilutionRate", "TargetValue", "CurrentValue",
                         "Reference", "Rate", "Mode", "Clock", "Tick", "SamplingPeriod", "Finished"):
                assert re.search(rf"\d+:{name}\b", listing), f"uals did not list {name}"
            ns_line = await _tool("uaread", "-u", ep, "-n", "i=2255")
            uris = re.findall(r"'([^']*)'", ns_line)
            assert server.NAMESPACE in uris, ns_line
            ns = uris.index(server.NAMESPACE)
            path = lambda *names: ",".join(f"{ns}:{n}" for n in ("Reactor", *names))  # noqa: E731

            tr = OpcUaTransport(ep, timeout=5.0)  # pbrlab's own client, for the cross-check
            await tr.connect()
            try:
                ours = await tr.read(["biomass", "clock", "period"])
                y = float((await _tool("uaread", "-u", ep, "-n", "i=85", "-p", path("Biomass", "SensorValue"))
                           ).strip().splitlines()[-1])
                assert y == ours["biomass"].value  # same sample: lockstep waits for a command
                Ts = float((await _tool("uaread", "-u", ep, "-n", "i=85", "-p", path("SamplingPeriod"))
                            ).strip().splitlines()[-1])
                assert Ts == ours["period"].value == cfg.Ts

                out = await _tool("uawrite", "-u", ep, "-n", "i=85", "-p", path("Mode"), "-t", "string", "manual")
                assert "Bad" not in out, out
                assert (await tr.read(["mode"]))["mode"].value == "manual"
                out = await _tool("uawrite", "-u", ep, "-n", "i=85", "-p", path("DilutionRate", "TargetValue"),
                                  "-t", "double", "0.2")
                assert "Bad" not in out, out
                assert (await tr.read(["d_target"]))["d_target"].value == 0.2
                out = await _tool("uawrite", "-u", ep, "-n", "i=85", "-p", path("DilutionRate", "TargetValue"),
                                  "-t", "double", "7.5")
                assert "BadOutOfRange" in out, out
                assert (await tr.read(["d_target"]))["d_target"].value == 0.2  # refused: unchanged
                out = await _tool("uawrite", "-u", ep, "-n", "i=85", "-p", path("Clock"), "-t", "double", "3")
                assert "Bad" in out, out  # read-only
            finally:
                await tr.close()
    run(body(), limit=180.0)


def test_node_opcua_client_browses_reads_and_writes_the_virtual_reactor():
    node = _node_or_fail()

    async def body():
        cfg = server.ServerConfig(endpoint="opc.tcp://127.0.0.1:0", lockstep=True, deadline=60.0, watchdog=None)
        async with server.VirtualReactor(cfg) as reactor:
            tr = OpcUaTransport(reactor.endpoint, timeout=5.0)
            await tr.connect()
            try:
                ours = (await tr.read(["biomass"]))["biomass"]
                proc = await asyncio.create_subprocess_exec(
                    node, str(HERE / "generic_client.js"), reactor.endpoint, server.NAMESPACE, cwd=HERE,
                    stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
                try:
                    out, err = await asyncio.wait_for(proc.communicate(), 60.0)
                except TimeoutError:
                    proc.kill()
                    await proc.wait()
                    pytest.fail("generic_client.js took more than 60 s")
                assert proc.returncode == 0, err.decode(errors="replace")[-800:]
                lines = [x for x in out.decode(errors="replace").splitlines() if x.startswith("RESULT ")]
                assert len(lines) == 1, out.decode(errors="replace")[-800:]
                got = json.loads(lines[0][len("RESULT "):])
                assert got["ns"] >= 2
                for name in ("Biomass/SensorValue", "Light/SensorValue", "DilutionRate/TargetValue",
                             "DilutionRate/CurrentValue", "Reference/TargetValue", "Reference/Rate", "Mode", "Clock",
                             "Tick", "SamplingPeriod"):
                    assert name in got["names"], name
                assert got["biomass"]["value"] == ours.value and got["biomass"]["status"] == 0
                src = datetime.fromisoformat(got["biomass"]["source"].replace("Z", "+00:00"))
                assert abs(src - reactor.stamp(0)) <= timedelta(milliseconds=1)  # JavaScript Dates: 1 ms
                assert got["write_ok"] == 0 and got["write_mode"] == 0
                assert got["write_range"] == BAD_OUT_OF_RANGE and got["write_type"] == BAD_TYPE_MISMATCH
                assert got["target_after"] == 0.2
                now = await tr.read(["d_target", "mode"])
                assert now["d_target"].value == 0.2 and now["mode"].value == "manual"
            finally:
                await tr.close()
    run(body(), limit=120.0)
