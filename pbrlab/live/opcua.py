"""OPC UA transport of the live runtime (asyncua client).

:class:`OpcUaTransport` implements :class:`pbrlab.live.transport.Transport` over an asyncua
:class:`~asyncua.Client`:

- at :meth:`~OpcUaTransport.connect` it looks the namespace of the mapping up by URI and resolves every mapped
  node in one request (a missing one is a :class:`~pbrlab.live.transport.TransportError` naming it and its path);
- :meth:`~OpcUaTransport.read` reads all the names asked in one round trip and keeps each status code: a Bad
  value is reported with value nan, never as good;
- :meth:`~OpcUaTransport.write` sends a number as an explicit Double (a Float node gets a Float) with the given
  SourceTimestamp and returns the server's status code for the item (BadOutOfRange is an answer, not an error);
- :meth:`~OpcUaTransport.wait_update` listens on a subscription whose trigger is StatusValueTimestamp, so that a
  stuck value or a persistent Bad status with a new timestamp is still heard;
- while the link is down every call raises :class:`~pbrlab.live.transport.ConnectionLost`; calling
  :meth:`~OpcUaTransport.connect` again opens a new session and re-creates the subscriptions.

asyncua's own reconnect is not used: the runtime decides when to retry (with its backoff) and records the ticks
missed meanwhile.
"""

from __future__ import annotations

import asyncio
import contextlib
import inspect
import itertools
import logging
import math
from collections.abc import Collection, Sequence
from datetime import UTC, datetime
from typing import Any
from urllib.parse import urlsplit

from asyncua import Client, ua
from asyncua.client.ua_client import UaClientState

from pbrlab.live.nodes import DEFAULT_NODES, NAMES, OPTIONAL, WRITABLE, BrowsePath, NodeMap
from pbrlab.live.transport import ConnectionLost, Reading, TransportError, is_loopback

__all__ = ["OpcUaTransport", "is_loopback"]

_log = logging.getLogger("pbrlab.live.opcua")

_OBJECTS = ua.NodeId(ua.ObjectIds.ObjectsFolder)
_HIERARCHICAL = ua.NodeId(ua.ObjectIds.HierarchicalReferences)
_FLOAT = ua.NodeId(ua.ObjectIds.Float)
_S = ua.StatusCodes
_LINK_CODES = frozenset({
    _S.BadConnectionClosed, _S.BadSecureChannelClosed, _S.BadSecureChannelIdInvalid, _S.BadSessionClosed,
    _S.BadSessionIdInvalid, _S.BadServerNotConnected, _S.BadNotConnected, _S.BadShutdown, _S.BadCommunicationError,
    _S.BadNoCommunication, _S.BadTimeout, _S.BadRequestTimeout, _S.BadServerHalted,
})
_PUBLISH_MS = 10.0
_NUMERIC = {getattr(ua.ObjectIds, n): n for n in ("SByte", "Byte", "Int16", "UInt16", "Int32", "UInt32", "Int64",
                                                  "UInt64", "Float", "Double", "Duration", "Number", "Integer",
                                                  "UInteger", "Decimal")}
"""DataTypes (namespace 0) that a numeric node may have."""
_NUMBER_NAMES = tuple(n for n in NAMES if n not in ("mode", "finished"))
_WRITTEN = WRITABLE
_CURRENT_WRITE = 0x02


def _utc(t: datetime | None) -> datetime | None:
    if t is None:
        return None
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


def _status_text(code: int) -> str:
    try:
        return ua.StatusCode(code).name
    except Exception:  # an unknown code: asyncua has no name for it
        return f"0x{code:08X}"


def _reading(dv: ua.DataValue) -> Reading:
    status = int(dv.StatusCode.value) if dv.StatusCode is not None else 0
    raw = dv.Value.Value if dv.Value is not None else None
    if status >> 30 >= 2 or raw is None:
        value: float | str | tuple[float, ...] = math.nan
    elif isinstance(raw, str):
        value = raw
    elif isinstance(raw, list | tuple):  # an array node (light_forecast): its numbers, checked by the reader
        try:
            value = tuple(float(v) for v in raw)
        except (TypeError, ValueError):
            value = math.nan
    else:
        try:
            value = float(raw)
        except (TypeError, ValueError):
            value = math.nan
    return Reading(value, status, _utc(dv.SourceTimestamp), _utc(dv.ServerTimestamp))


def _safe_url(endpoint: str) -> str:
    """The endpoint without user name or password (for messages)."""
    parts = urlsplit(endpoint)
    host = parts.netloc.rpartition("@")[2]
    return parts._replace(netloc=host).geturl()


class _Handler:
    """Subscription callbacks: the newest DataValue of each node, and a wake-up for the waiters."""

    def __init__(self, owner: OpcUaTransport) -> None:
        self._owner = owner

    def datachange_notification(self, node: Any, val: Any, data: Any) -> None:
        self._owner._heard(node.nodeid, data.monitored_item.Value)

    def status_change_notification(self, status: Any) -> None:
        self._owner._lost(f"subscription status {status}")

    def event_notification(self, event: Any) -> None:  # events are not used here
        pass


class OpcUaTransport:
    """A :class:`~pbrlab.live.transport.Transport` to an OPC UA server.

    Parameters
    ----------
    endpoint : str
        ``opc.tcp://host:port[/path]``.
    nodes : NodeMap
        Where each logical name lives (default: the virtual reactor's address space).
    security : object or None
        Security settings (certificates, policy, user name and password), applied to the asyncua client by
        :func:`pbrlab.live.security.configure_client` before connecting; None for an anonymous, unsecured session.
    timeout : float
        Time allowed for connecting and for each request [s of wall time].
    insecure : bool
        Allow a non-loopback endpoint without security.
    optional : collection of str or None
        Mapped names the server may lack: one missing at the first :meth:`connect` is left out of :attr:`nodes`
        (logged), not fatal. None: the :data:`~pbrlab.live.nodes.OPTIONAL` names when `nodes` is
        :data:`~pbrlab.live.nodes.DEFAULT_NODES` (an older virtual reactor lacks the newer sensors), none for a
        mapping the user wrote (a node mapped explicitly and missing is an error).

    Raises
    ------
    ValueError
        A malformed endpoint or timeout, or a non-loopback endpoint without security and without `insecure`.
    """

    def __init__(self, endpoint: str, nodes: NodeMap = DEFAULT_NODES, *, security: Any = None,
                 timeout: float = 5.0, insecure: bool = False, optional: Collection[str] | None = None) -> None:
        parts = urlsplit(endpoint) if isinstance(endpoint, str) else None
        if parts is None or parts.scheme != "opc.tcp" or not parts.hostname:
            raise ValueError(f"endpoint {endpoint!r} is not an OPC UA endpoint; allowed: opc.tcp://host:port")
        try:
            port = parts.port
        except ValueError:
            port = -1
        if parts.username is not None or parts.password is not None:
            raise ValueError(f"endpoint {_safe_url(endpoint)!r} carries a user name or password; give --user and "
                             "$PBRLAB_OPCUA_PASSWORD (security settings), not the URL")
        if port is None or not 0 < port < 65536:
            raise ValueError(f"endpoint {_safe_url(endpoint)!r} has no valid port; allowed: opc.tcp://host:1..65535")
        if isinstance(timeout, bool) or not isinstance(timeout, int | float) or not 0 < timeout < math.inf:
            raise ValueError(f"timeout = {timeout!r} is not allowed; allowed: a finite number of seconds > 0")
        if not isinstance(nodes, NodeMap):
            raise ValueError(f"nodes = {nodes!r} is not a NodeMap; allowed: pbrlab.live.nodes.load_nodes(...)")
        if optional is None:
            optional = OPTIONAL if nodes is DEFAULT_NODES else ()
        if isinstance(optional, str) or not isinstance(optional, Collection) \
                or any(n not in OPTIONAL for n in optional):
            raise ValueError(f"optional = {optional!r} is not allowed; allowed: a collection of names of "
                             f"pbrlab.live.nodes.OPTIONAL ({', '.join(OPTIONAL)})")
        if security is None and not insecure and not is_loopback(parts.hostname):
            raise ValueError(f"endpoint {_safe_url(endpoint)} is not loopback and no security is configured; "
                             "allowed: configure security, or insecure=True (--insecure) to accept the risk")
        self.endpoint = endpoint
        self.nodes = nodes
        self._optional = frozenset(optional)
        self.security = security
        self.timeout = float(timeout)
        self._where = _safe_url(endpoint)
        self._client: Client | None = None
        self._up = False
        self._ids: dict[str, ua.NodeId] = {}
        self._float: set[str] = set()
        self._watched: list[str] = []
        self._sub: Any = None
        self._latest: dict[str, ua.DataValue] = {}
        self._events: dict[str, asyncio.Event] = {}
        self._names_of: dict[ua.NodeId, list[str]] = {}
        self._heard_count: dict[str, int] = {}
        self._handles = itertools.count(1)  # client handles of monitored items: only this object makes them

    def __repr__(self) -> str:
        return f"OpcUaTransport({self._where!r})"

    # -- link ------------------------------------------------------------------------------------------------

    async def connect(self) -> None:
        """Open a session, resolve every mapped node and re-create the subscriptions.

        Raises
        ------
        TransportError
            The endpoint is unreachable within `timeout`, the server refuses the session (credentials,
            certificate), the namespace URI is not on the server, or a mapped node is missing (all missing
            ones are named with their paths).
        """
        await self._drop()
        client = Client(self.endpoint, timeout=self.timeout)
        if self.security is not None:
            from pbrlab.live.security import configure_client

            try:
                done = configure_client(client, self.security)
                if inspect.isawaitable(done):
                    await done
            except Exception as exc:  # unreadable certificate or key, wrong kind of settings
                raise TransportError(f"cannot apply the security settings for {self._where}: "
                                     f"{self._reason(exc)}") from None
        try:
            await asyncio.wait_for(client.connect(), self.timeout)
        except Exception as exc:  # every way a connect fails becomes one line
            client.disconnect_socket()
            raise TransportError(f"cannot connect to {self._where}: {self._reason(exc)}") from None
        self._client, self._up = client, True
        try:
            await self._resolve(client)
            await self._subscribe(list(self._watched))
        except TransportError:
            await self._drop()
            raise
        except Exception as exc:
            await self._drop()
            if isinstance(exc, OSError | ConnectionError) or self._is_link_error(exc):
                raise ConnectionLost(f"link to {self._where} lost while connecting: {self._reason(exc)}") from None
            raise TransportError(f"{self._where}: {self._reason(exc)}") from None

    async def close(self) -> None:
        """Close the session; idempotent. The names waited on are kept: a later :meth:`connect` subscribes again."""
        await self._drop()

    async def _drop(self) -> None:
        client, self._client, self._up, self._sub = self._client, None, False, None
        self._latest.clear()
        for event in self._events.values():
            event.set()
        if client is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(client.disconnect(), min(self.timeout, 2.0))
            client.disconnect_socket()

    def _lost(self, why: str) -> None:
        if self._up:
            _log.info("link to %s lost: %s", self._where, why)
        self._up = False
        for event in self._events.values():
            event.set()

    def _live(self) -> Client:
        client = self._client
        if client is None or not self._up or client.state is not UaClientState.CONNECTED:
            self._lost("client not connected")
            raise ConnectionLost(f"link to {self._where} is down; call connect() again")
        return client

    @staticmethod
    def _is_link_error(exc: BaseException) -> bool:
        return isinstance(exc, ua.UaStatusCodeError) and exc.code in _LINK_CODES

    @staticmethod
    def _reason(exc: BaseException) -> str:
        if isinstance(exc, TimeoutError):
            return "no answer in time"
        if isinstance(exc, ua.UaStatusCodeError):
            return _status_text(exc.code)
        text = " ".join(str(exc).split()) or type(exc).__name__
        if text.startswith("No matching endpoints"):
            return f"the server offers no endpoint for this client's security ({text[:160]})"
        return text[:200]

    async def _request(self, what: str, op: Any) -> Any:
        client = self._live()
        try:
            return await asyncio.wait_for(op(client), self.timeout)
        except (OSError, ConnectionError) as exc:  # TimeoutError is an OSError
            self._lost(self._reason(exc))
            raise ConnectionLost(f"link to {self._where} lost during {what}: {self._reason(exc)}") from None
        except ua.UaStatusCodeError as exc:
            if self._is_link_error(exc):
                self._lost(self._reason(exc))
                raise ConnectionLost(f"link to {self._where} lost during {what}: {self._reason(exc)}") from None
            raise TransportError(f"{self._where}: {what} refused: {self._reason(exc)}") from None
        except ua.UaError as exc:  # a malformed answer, a certificate mismatch
            raise TransportError(f"{self._where}: {what} failed: {self._reason(exc)}") from None

    # -- nodes -----------------------------------------------------------------------------------------------

    async def _resolve(self, client: Client) -> None:
        uris = list(await client.get_namespace_array())
        targets = {name: self.nodes.target(name) for name in self.nodes.nodes}
        needed = {uri for t in targets.values() if isinstance(t, BrowsePath) for uri, _ in t.segments}
        absent = sorted(u for u in needed if u not in uris)
        if absent:
            raise TransportError(f"{self._where}: namespace {absent[0]!r} is not on the server "
                                 f"(it has: {', '.join(uris)})")
        paths = [(n, t) for n, t in targets.items() if isinstance(t, BrowsePath)]
        ids: dict[str, ua.NodeId] = {}
        missing: list[str] = []
        absent_names: list[str] = []  # names of the entries of `missing`, in order
        if paths:
            bpaths = []
            for _, bp in paths:
                elements = [ua.RelativePathElement(ReferenceTypeId=_HIERARCHICAL, IsInverse=False, IncludeSubtypes=True,
                                                   TargetName=ua.QualifiedName(name, uris.index(uri)))
                            for uri, name in bp.segments]
                bpaths.append(ua.BrowsePath(StartingNode=_OBJECTS, RelativePath=ua.RelativePath(Elements=elements)))
            results = await client.uaclient.translate_browsepaths_to_nodeids(bpaths)
            for (name, bp), res in zip(paths, results):
                if res.StatusCode.is_good() and res.Targets:
                    tid = res.Targets[0].TargetId
                    ids[name] = ua.NodeId(tid.Identifier, tid.NamespaceIndex, tid.NodeIdType)
                else:
                    missing.append(f"{name} ({bp})")
                    absent_names.append(name)
        for name, t in targets.items():
            if isinstance(t, BrowsePath):
                continue
            nid = ua.NodeId.from_string(t.text)
            uri = getattr(nid, "NamespaceUri", None)
            if uri:
                if uri not in uris:
                    missing.append(f"{name} ({t}: namespace not on the server)")
                    absent_names.append(name)
                    continue
                nid = ua.NodeId(nid.Identifier, uris.index(uri), nid.NodeIdType)
            ids[name] = ua.NodeId(nid.Identifier, nid.NamespaceIndex, nid.NodeIdType)
        checked = [n for n in targets if n in ids]
        kinds = await client.uaclient.read_attributes([ids[n] for n in checked], ua.AttributeIds.DataType)
        for name, dv in zip(checked, kinds):
            if dv.StatusCode is not None and not dv.StatusCode.is_good():
                missing.append(f"{name} ({targets[name]}: {_status_text(dv.StatusCode.value)})")
                absent_names.append(name)
                ids.pop(name)
        dropped = {n for n in absent_names if n in self._optional}
        if dropped:
            _log.warning("%s lacks optional node(s) %s: left out, not read", self._where,
                         ", ".join(m for n, m in zip(absent_names, missing) if n in dropped))
            missing = [m for n, m in zip(absent_names, missing) if n not in dropped]
            self.nodes = NodeMap(self.nodes.namespace, {n: v for n, v in self.nodes.nodes.items() if n not in dropped})
            targets = {n: t for n, t in targets.items() if n not in dropped}
        if missing:
            raise TransportError(f"{self._where}: mapped node(s) not on the server: {', '.join(missing)}")
        types = {n: dv.Value.Value for n, dv in zip(checked, kinds) if n in ids}
        await self._check_types(client, ids, types, targets)
        self._optional = frozenset()  # the runtime reads what this connect found: from now on each is required
        self._ids = ids
        self._float = {n for n, t in types.items() if t == _FLOAT}
        self._names_of = {}
        for name, nid in ids.items():
            self._names_of.setdefault(nid, []).append(name)

    async def _check_types(self, client: Client, ids: dict[str, ua.NodeId], types: dict[str, Any],
                           targets: dict[str, Any]) -> None:
        """Refuse a mapped node of the wrong DataType, or a node the runtime writes that this session cannot."""
        wrong = []
        for name, t in types.items():
            nid: Any = t if isinstance(t, ua.NodeId) else None
            builtin = nid is not None and nid.NamespaceIndex == 0 and isinstance(nid.Identifier, int)
            if name == "mode":
                if not (builtin and nid.Identifier == ua.ObjectIds.String):
                    wrong.append(f"mode ({targets[name]}) is a {await self._type_name(client, nid)}, not a String")
            elif name == "finished" and not (builtin and nid.Identifier == ua.ObjectIds.Boolean):
                wrong.append(f"finished ({targets[name]}) is a {await self._type_name(client, nid)}, not a Boolean")
            elif name in _NUMBER_NAMES and not (builtin and nid.Identifier in _NUMERIC):
                hint = " (the clock must be a Double: h since the run's start)" if name == "clock" else ""
                wrong.append(f"{name} ({targets[name]}) is a {await self._type_name(client, nid)}, not a number{hint}")
        if wrong:
            raise TransportError(f"{self._where}: mapped node(s) of the wrong type: {'; '.join(wrong)}")
        written = [n for n in _WRITTEN if n in ids]
        levels = await client.uaclient.read_attributes([ids[n] for n in written], ua.AttributeIds.UserAccessLevel)
        ro = [f"{n} ({targets[n]})" for n, dv in zip(written, levels)
              if dv.StatusCode is not None and dv.StatusCode.is_good() and isinstance(dv.Value.Value, int)
              and not dv.Value.Value & _CURRENT_WRITE]
        if ro:
            raise TransportError(f"{self._where}: mapped node(s) this session may not write: {', '.join(ro)}; "
                                 "the runtime writes them (map writable nodes, or log in as a user who may write)")

    @staticmethod
    async def _type_name(client: Client, nid: ua.NodeId | None) -> str:
        if nid is None:
            return "node without a DataType"
        try:
            return (await client.get_node(nid).read_browse_name()).Name
        except Exception:  # noqa: BLE001 - a name is only for the message
            return nid.to_string()

    def _id(self, name: str) -> ua.NodeId:
        if name not in self.nodes:
            raise ValueError(f"node name {name!r} is not mapped; mapped: {', '.join(self.nodes.nodes)}")
        self._live()
        return self._ids[name]

    # -- read / write ----------------------------------------------------------------------------------------

    async def read(self, names: Sequence[str]) -> dict[str, Reading]:
        """Read the current values, in one request.

        Parameters
        ----------
        names : sequence of str
            Mapped logical names (ValueError for another).

        Returns
        -------
        dict of str to Reading
            Each with its status and timestamps; a Bad one has value nan.
        """
        names = list(names)
        ids = [self._id(n) for n in names]
        if not ids:
            return {}
        dvs = await self._request("read", lambda c: c.uaclient.read_attributes(ids, ua.AttributeIds.Value))
        return {n: _reading(dv) for n, dv in zip(names, dvs)}

    async def write(self, name: str, value: float | str, source_time: datetime | None = None) -> int:
        """Write one value.

        Parameters
        ----------
        name : str
            A mapped logical name.
        value : float or str
            The value in the node's unit [h^-1 for ``d_target``, kg m^-3 for ``reference``]: a number goes as a
            Double (a Float if the node is Float), a str as a String.
        source_time : datetime or None
            SourceTimestamp of the write (aware; sent in UTC); None sends none.

        Returns
        -------
        int
            The item's status code (0 = accepted); a refused value (BadOutOfRange, BadTypeMismatch, ...) is
            returned, not raised. A request the server refuses as a whole (BadUserAccessDenied for an anonymous
            session) raises TransportError.
        """
        nid = self._id(name)
        if isinstance(value, str):
            variant = ua.Variant(value, ua.VariantType.String)
        elif isinstance(value, int | float) and not isinstance(value, bool):
            kind = ua.VariantType.Float if name in self._float else ua.VariantType.Double
            variant = ua.Variant(float(value), kind)
        else:
            raise ValueError(f"value {value!r} for {name} is not allowed; allowed: a number or a str")
        if source_time is not None and (not isinstance(source_time, datetime) or source_time.tzinfo is None):
            raise ValueError(f"source_time = {source_time!r} is not allowed; allowed: an aware datetime (UTC)")
        dv = ua.DataValue(variant, SourceTimestamp=_utc(source_time))
        codes = await self._request(f"write of {name}",
                                    lambda c: c.uaclient.write_attributes([nid], [dv], ua.AttributeIds.Value))
        return int(codes[0].value)

    # -- subscriptions ---------------------------------------------------------------------------------------

    def _heard(self, nodeid: ua.NodeId, dv: ua.DataValue) -> None:
        for name in self._names_of.get(nodeid, ()):
            self._latest[name] = dv
            self._heard_count[name] = self._heard_count.get(name, 0) + 1
            event = self._events.get(name)
            if event is not None:
                event.set()

    async def _subscribe(self, names: list[str]) -> None:
        if not names:
            return
        client = self._live()
        if self._sub is None:
            self._sub = await client.create_subscription(_PUBLISH_MS, _Handler(self))
        requests = []
        for name in names:
            trigger = ua.DataChangeFilter(Trigger=ua.DataChangeTrigger.StatusValueTimestamp)
            params = ua.MonitoringParameters(ClientHandle=next(self._handles), SamplingInterval=0.0, QueueSize=1,
                                             DiscardOldest=True, Filter=trigger)
            requests.append(ua.MonitoredItemCreateRequest(
                ItemToMonitor=ua.ReadValueId(NodeId=self._ids[name], AttributeId=ua.AttributeIds.Value),
                MonitoringMode=ua.MonitoringMode.Reporting, RequestedParameters=params))
        results = await self._sub.create_monitored_items(requests)
        bad = [f"{n} ({_status_text(r.value)})" for n, r in zip(names, results) if isinstance(r, ua.StatusCode)]
        if bad:
            raise TransportError(f"{self._where}: cannot subscribe to {', '.join(bad)}")

    async def wait_update(self, name: str, after: datetime | None, timeout: float) -> Reading | None:
        """Wait for a reading stamped later than `after`.

        Parameters
        ----------
        name : str
            A mapped logical name (subscribed at the first call; StatusValueTimestamp trigger).
        after : datetime or None
            Only a reading whose SourceTimestamp (else ServerTimestamp) is later counts; None: the first one heard.
        timeout : float
            Longest wait [s of wall time], >= 0.

        Returns
        -------
        Reading or None
            The newest such reading, or None after `timeout`. Raises
            :class:`~pbrlab.live.transport.ConnectionLost` if the link goes down while waiting.
        """
        if not isinstance(timeout, int | float) or isinstance(timeout, bool) or not timeout >= 0:
            raise ValueError(f"timeout = {timeout!r} is not allowed; allowed: seconds >= 0")
        self._id(name)
        after = _utc(after)
        event = self._events.setdefault(name, asyncio.Event())
        if name not in self._watched:
            await self._request(f"subscription to {name}", lambda c: self._subscribe([name]))
            self._watched.append(name)  # from now on, connect() subscribes to it again
        loop = asyncio.get_running_loop()
        seen = self._heard_count.get(name, 0)
        deadline = loop.time() + float(timeout)
        for _ in range(1_000_000):  # bounded: each pass waits for a notification or the deadline
            self._live()
            dv = self._latest.get(name)
            if dv is not None:
                r = _reading(dv)
                stamp = r.source_time or r.server_time
                if after is None or (stamp > after if stamp is not None else self._heard_count[name] > seen):
                    return r
            left = deadline - loop.time()
            if left <= 0:
                return None
            event.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(event.wait(), min(left, 0.5))
        return None
