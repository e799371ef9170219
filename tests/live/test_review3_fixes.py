"""Fixes of the third outside review (live parts): each test failed before its fix."""

from __future__ import annotations

import asyncio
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
