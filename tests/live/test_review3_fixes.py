"""Fixes of the third outside review (live parts): each test failed before its fix."""

from __future__ import annotations

import asyncio
import dataclasses
import logging

import pytest

from pbrlab.live.nodes import DEFAULT_NODES, NodeMap
from pbrlab.live.opcua import OpcUaTransport
from pbrlab.live.transport import TransportError
from tests.live.interop.tiny_reactor import LAYOUT, NS, TinyReactor, free_port

NEW = ("light_back", "oxygen_rate", "light_forecast", "finished")
"""Nodes an older virtual reactor does not have."""


def run(coro, limit: float = 30.0):
    """Run one test body with a wall-time bound."""
    return asyncio.run(asyncio.wait_for(coro, limit))


# -- finding 7: the default map against a server without the optional nodes ---------------------------------


def test_default_map_leaves_out_the_optional_nodes_an_older_server_lacks(caplog):
    async def body():
        srv = await TinyReactor(free_port(), tuple(n for n in LAYOUT if n not in NEW)).start()
        tr = OpcUaTransport(srv.endpoint, timeout=3.0)
        try:
            with caplog.at_level(logging.WARNING, logger="pbrlab.live.opcua"):
                await tr.connect()
            assert DEFAULT_NODES is not tr.nodes and all(n in DEFAULT_NODES for n in NEW)
            assert not any(n in tr.nodes for n in NEW)
            assert all(n in tr.nodes for n in LAYOUT if n not in NEW)
            assert all(n in caplog.text for n in NEW) and "optional" in caplog.text
            got = await tr.read(["biomass", "clock"])
            assert got["biomass"].value == LAYOUT["biomass"][2]
            with pytest.raises(ValueError, match="not mapped"):
                await tr.read(["light_back"])
            await tr.close()
            await tr.connect()  # a reconnect resolves what the first connect found
            assert not any(n in tr.nodes for n in NEW)
        finally:
            await tr.close()
            await srv.stop()
    run(body())


def test_a_node_mapped_explicitly_and_missing_stays_fatal():
    async def body():
        srv = await TinyReactor(free_port(), tuple(n for n in LAYOUT if n not in NEW)).start()
        try:
            explicit = NodeMap(NS, {n: LAYOUT[n][0] for n in ("biomass", "d_target", "clock", "light_back")})
            with pytest.raises(TransportError, match="light_back"):
                await OpcUaTransport(srv.endpoint, explicit, timeout=3.0).connect()
            full = NodeMap(DEFAULT_NODES.namespace, dict(DEFAULT_NODES.nodes))  # equal to the default, not it
            with pytest.raises(TransportError, match="oxygen_rate"):
                await OpcUaTransport(srv.endpoint, full, timeout=3.0).connect()
            with pytest.raises(TransportError, match="light_back"):
                await OpcUaTransport(srv.endpoint, optional=()).connect()
        finally:
            await srv.stop()
    run(body())


def test_optional_argument_is_checked():
    for bad in ("light_back", ("biomass",), 3):
        with pytest.raises(ValueError, match="optional"):
            OpcUaTransport("opc.tcp://127.0.0.1:4840", optional=bad)


# -- finding 4: a repeated extra-sensor sample is no-update ------------------------------------------------


def test_a_repeated_sensor_sample_is_not_used_again():
    from pbrlab.live.gate import gate_sensors

    streak: dict[str, bool] = {}
    last: dict[str, tuple[float, float]] = {}
    seen = []
    for k in range(3):  # the same source time (0.0 h) read at three ticks: only the first is a sample
        out, notes = gate_sensors({"oxygen_rate": (2e-4, 0, 0.0)}, 0.1 * k, 0.2, streak, last)
        seen.append(out["oxygen_rate"])
        assert [n.code for n in notes] == ([] if k != 1 else ["oxygen_rate-bad"])
    assert seen[0] == 2e-4 and all(v != v for v in seen[1:])
    out, notes = gate_sensors({"oxygen_rate": (2.1e-4, 0, 0.3)}, 0.3, 0.2, streak, last)  # a newer one
    assert out["oxygen_rate"] == 2.1e-4 and not notes
    # no source time (nan): the same value again is a frozen sensor; a different one is a new sample
    values = [gate_sensors({"light_back": (v, 0, float("nan"))}, 1.0 + k, 0.2, streak, last)[0]["light_back"]
              for k, v in enumerate((5.0, 5.0, 5.0, 6.0))]
    assert values[0] == 5.0 and values[3] == 6.0 and all(v != v for v in values[1:3])
    # without the memory (last=None) the old behaviour: nothing to compare with
    assert gate_sensors({"oxygen_rate": (2e-4, 0, 0.0)}, 0.1, 0.2, {})[0]["oxygen_rate"] == 2e-4


def test_decide_does_not_feed_a_repeated_oxygen_reading():
    from tests.live.test_tick import rd, state, tick

    s = state()
    for k in range(3):  # a fresh biomass sample each tick, the oxygen reading stamped at 0 h each time
        tick(s, dataclasses.replace(rd(k), oxygen_rate=(2e-4, 0, 0.0)))
    got = [x.oxygen_rate for x in s.controller.samples]
    assert got[0] == 2e-4 and len(got) == 3 and all(v != v for v in got[1:])
