"""A small asyncua server with the virtual reactor's address space (the default node mapping), for client tests.

It publishes what a test tells it (value, status code, SourceTimestamp = epoch + t h) and refuses a
``DilutionRate/TargetValue`` outside [0, D_MAX] with BadOutOfRange per item, the way the spec's virtual reactor
does; it has no plant. Loopback only. A dummy namespace is registered first, so that the reactor's namespace
index is not 2 (a client that hard-codes 2 fails against it).
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
from datetime import UTC, datetime, timedelta

from asyncua import Server, ua

NS = "urn:pbrlab:virtual-reactor"
D_MAX = 1.0
"""Upper bound of the TargetValue the server accepts [h^-1]."""
EPOCH = datetime(2026, 1, 1, tzinfo=UTC)

# logical name -> (browse path under Objects, variant type, initial value, writable)
LAYOUT = {
    "biomass": ("Reactor/Biomass/SensorValue", ua.VariantType.Double, 0.4, False),
    "light": ("Reactor/Light/SensorValue", ua.VariantType.Double, 100.0, False),
    "d_target": ("Reactor/DilutionRate/TargetValue", ua.VariantType.Double, 0.0, True),
    "d_current": ("Reactor/DilutionRate/CurrentValue", ua.VariantType.Double, 0.0, False),
    "reference": ("Reactor/Reference/TargetValue", ua.VariantType.Double, 0.4, True),
    "reference_rate": ("Reactor/Reference/Rate", ua.VariantType.Double, 0.0, False),
    "mode": ("Reactor/Mode", ua.VariantType.String, "auto", True),
    "clock": ("Reactor/Clock", ua.VariantType.Double, 0.0, False),
    "tick": ("Reactor/Tick", ua.VariantType.Int64, 0, False),
    "period": ("Reactor/SamplingPeriod", ua.VariantType.Double, 0.1, False),
    "finished": ("Reactor/Finished", ua.VariantType.Boolean, False, False),
    "light_back": ("Reactor/LightBack/SensorValue", ua.VariantType.Double, 10.0, False),
    "oxygen_rate": ("Reactor/OxygenRate/SensorValue", ua.VariantType.Double, 1e-4, False),
    "light_forecast": ("Reactor/Light/Forecast", ua.VariantType.Double, [0.0, 1.0, 100.0, 100.0], False),
}


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class TinyReactor:
    """Start with ``await TinyReactor(port).start()``; ``await stop()`` at the end."""

    def __init__(self, port: int, names: tuple[str, ...] | None = None) -> None:
        self.port = port
        self.names = tuple(LAYOUT) if names is None else names  # the nodes it has (an older server: fewer)
        self.endpoint = f"opc.tcp://127.0.0.1:{port}/"
        self.ids: dict[str, ua.NodeId] = {}
        self.written: list[tuple[str, ua.DataValue]] = []  # every accepted client write, as received
        self.server: Server | None = None

    async def start(self) -> TinyReactor:
        server = Server()
        await server.init()
        server.set_endpoint(self.endpoint)
        server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
        await server.register_namespace("urn:pbrlab:test:unrelated")
        idx = await server.register_namespace(NS)
        self.ns_index = idx
        folders: dict[str, object] = {"": server.nodes.objects}
        for name, (path, vtype, init, writable) in LAYOUT.items():
            if name not in self.names:
                continue
            *parents, leaf = path.split("/")
            parent = folders[""]
            for depth in range(len(parents)):
                key = "/".join(parents[: depth + 1])
                if key not in folders:
                    folders[key] = await parent.add_object(idx, parents[depth])
                parent = folders[key]
            var = await parent.add_variable(idx, leaf, ua.Variant(init, vtype))
            if writable:
                await var.set_writable()
            self.ids[name] = var.nodeid
        service = server.iserver.attribute_service
        original = service.write

        async def write(params: ua.WriteParameters, *args: object, **kw: object) -> list[ua.StatusCode]:
            results: list[ua.StatusCode | None] = []
            passed = []
            for wv in params.NodesToWrite:
                v = wv.Value.Value
                if (wv.NodeId == self.ids["d_target"] and v is not None and v.VariantType == ua.VariantType.Double
                        and not 0.0 <= v.Value <= D_MAX):
                    results.append(ua.StatusCode(ua.StatusCodes.BadOutOfRange))
                else:
                    results.append(None)
                    passed.append(wv)
            answers = iter(await original(ua.WriteParameters(NodesToWrite=passed), *args, **kw) if passed else [])
            out = []
            for wv, r in zip(params.NodesToWrite, results):
                if r is None:
                    r = next(answers)
                    if r.is_good() and wv.NodeId in self.ids.values():
                        self.written.append((self.name_of(wv.NodeId), wv.Value))
                out.append(r)
            return out

        service.write = write
        await server.start()
        self.server = server
        return self

    def name_of(self, nodeid: ua.NodeId) -> str:
        return next((n for n, i in self.ids.items() if i == nodeid), str(nodeid))

    async def publish(self, name: str, value: object, t: float, status: int = 0) -> None:
        """Set `name` to `value` with `status` and SourceTimestamp EPOCH + t h."""
        vtype = LAYOUT[name][1]
        variant = ua.Variant(value, vtype)  # a Bad status keeps its value: the client must not use it
        dv = ua.DataValue(variant, StatusCode=ua.StatusCode(status), SourceTimestamp=EPOCH + timedelta(hours=t),
                          ServerTimestamp=datetime.now(UTC))
        await self.server.write_attribute_value(self.ids[name], dv)

    async def stop(self) -> None:
        if self.server is not None:
            tick = self.server.iserver.time_task  # asyncua's 1 s server-time loop: do not wait out its sleep
            if tick is not None:
                tick.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await tick
                self.server.iserver.time_task = None
            await self.server.stop()
            self.server = None
