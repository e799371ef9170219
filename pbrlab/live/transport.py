"""The transport interface of the live runtime: how it reads and writes a plant, whatever the protocol.

The runtime (:mod:`pbrlab.live.runtime`) knows the plant only through an object that satisfies
:class:`Transport`: OPC UA today (:class:`pbrlab.live.opcua.OpcUaTransport`), MQTT or Modbus later. Nodes are
named by their logical names (``"biomass"``, ``"d_target"``, ``"clock"``, ...; see :mod:`pbrlab.live.nodes`); what
a name means on the wire is the transport's business.

A value comes with its quality, as OPC UA has it: a status code whose two top bits are the severity
(0 good, 1 uncertain, 2 or 3 bad) and the time the source took it. A Bad value is never reported as a good
one: its ``value`` is nan.

Examples
--------
>>> from datetime import datetime, timezone
>>> r = Reading(0.41, 0x40000000, datetime(2026, 1, 1, tzinfo=timezone.utc), None)
>>> r.quality
'uncertain'
>>> Reading(float("nan"), 0x80000000, None, None).quality
'bad'
"""

from __future__ import annotations

import ipaddress
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Protocol, runtime_checkable

__all__ = ["Reading", "TransportError", "ConnectionLost", "Transport", "is_loopback", "severity"]


def severity(status: int) -> int:
    """Severity of an OPC UA status code.

    Parameters
    ----------
    status : int
        StatusCode value [count: a 32-bit code] (0 is Good).

    Returns
    -------
    int
        ``status >> 30``: 0 good, 1 uncertain, 2 or 3 bad.

    Examples
    --------
    >>> severity(0), severity(0x408F0000), severity(0x803C0000)
    (0, 1, 2)
    """
    return (int(status) & 0xFFFFFFFF) >> 30


@dataclass(frozen=True)
class Reading:
    """One value of one node, with its quality and its timestamps.

    Parameters
    ----------
    value : float, str or tuple of float
        The value in the node's unit [kg m^-3 for biomass, h^-1 for a dilution rate, h for the clock, ...];
        nan when there is no value (a Bad status, no update); a str for a String node (``mode``); a tuple of
        floats for an array node (``light_forecast``).
    status : int
        OPC UA StatusCode value [count: a 32-bit code] (0 = Good); ``status >> 30`` is the severity.
    source_time : datetime or None
        When the source took the value (UTC, timezone-aware); None when the source gave none.
    server_time : datetime or None
        When the server last handled the value (UTC, timezone-aware); None when it gave none.
    """

    value: float | str | tuple[float, ...]
    status: int
    source_time: datetime | None
    server_time: datetime | None

    @property
    def quality(self) -> str:
        """``"good"``, ``"uncertain"`` or ``"bad"``, from the severity of :attr:`status`."""
        return ("good", "uncertain", "bad", "bad")[severity(self.status)]


class TransportError(Exception):
    """The plant cannot be reached or does not answer as mapped (one clear line).

    Raised for an unreachable endpoint, a mapped node the server does not have, refused credentials or
    certificates. The message never holds a password.
    """


class ConnectionLost(TransportError):
    """The link to the plant is down; raised by every call until :meth:`Transport.connect` succeeds again."""


@runtime_checkable
class Transport(Protocol):
    """What the live runtime needs from a plant connection.

    Every method is a coroutine. Names are logical node names (:data:`pbrlab.live.nodes.NAMES`). A call made
    while the link is down raises :class:`ConnectionLost`; the caller reconnects by calling :meth:`connect`
    again, which also re-creates the subscriptions that :meth:`wait_update` had made.
    """

    async def connect(self) -> None:
        """Open the link and resolve every mapped node.

        Raises
        ------
        TransportError
            The endpoint is unreachable within the transport's timeout, the credentials are refused, or a mapped
            node is missing (the message names it and where it was looked for).
        """
        ...

    async def close(self) -> None:
        """Close the link; idempotent, never raises for a link that is already down."""
        ...

    async def read(self, names: Sequence[str]) -> dict[str, Reading]:
        """Read the current value of each name, in one round trip.

        Parameters
        ----------
        names : sequence of str
            Logical names, each mapped.

        Returns
        -------
        dict of str to Reading
            One reading per name, Bad ones included (value nan, status kept).
        """
        ...

    async def write(self, name: str, value: float | str, source_time: datetime | None = None) -> int:
        """Write one value.

        Parameters
        ----------
        name : str
            Logical name of a writable node (``d_target`` in h^-1, ``reference`` in kg m^-3, ``mode``).
        value : float or str
            The value in the node's unit [h^-1 for ``d_target``, kg m^-3 for ``reference``]; a float is sent as a
            Double, a str (``mode``) as a String.
        source_time : datetime or None
            SourceTimestamp of the write (UTC, aware): the runtime gives that of the sample it answers.

        Returns
        -------
        int
            The server's status code for this item (0 = accepted; e.g. BadOutOfRange ``0x803C0000`` when
            refused). A refused value is not an exception.
        """
        ...

    async def wait_update(self, name: str, after: datetime | None, timeout: float) -> Reading | None:
        """Wait for a reading of `name` whose source time is later than `after`.

        Parameters
        ----------
        name : str
            Logical name (the runtime waits on ``clock``).
        after : datetime or None
            Only a reading stamped later than this counts; None takes the first one heard.
        timeout : float
            Longest wait [s of wall time].

        Returns
        -------
        Reading or None
            The newest such reading (a stuck value or a persistent Bad status with a new timestamp counts), or
            None if none came within `timeout`.
        """
        ...


def is_loopback(host: str) -> bool:
    """Whether a host of an endpoint URL is this machine's loopback (no name is looked up).

    Parameters
    ----------
    host : str
        A host name or an address (``[::1]`` brackets allowed).

    Returns
    -------
    bool

    Examples
    --------
    >>> is_loopback("127.0.0.1"), is_loopback("::1"), is_loopback("localhost"), is_loopback("plc.lab")
    (True, True, True, False)
    """
    if host.lower() in ("localhost", "localhost.localdomain"):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False
