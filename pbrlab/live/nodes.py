"""Node mapping: which node of a server each logical name of the live runtime is.

A mapping names a namespace URI (its index is looked up on the server, never assumed) and, for each logical
name, either a browse path under the Objects folder or a node id::

    namespace = "urn:pbrlab:virtual-reactor"   # optional: for path segments without their own URI
    [nodes]
    biomass = "Reactor/Biomass/SensorValue"    # segments in `namespace`, or "URI#Name" each
    clock = ["http://example.org/plant#Plant", "http://example.org/plant#Clock"]   # a URI holding '/'
    d_target = "nsu=urn:example:plc;s=FIC101.SP"   # a node id: ns=<index>; or nsu=<URI>; then i=, s=, g= or b=

Required names: :data:`REQUIRED`; optional: :data:`OPTIONAL` (the runtime falls back when one is not mapped).

Examples
--------
>>> DEFAULT_NODES.namespace
'urn:pbrlab:virtual-reactor'
>>> DEFAULT_NODES.target("biomass")
BrowsePath(segments=(('urn:pbrlab:virtual-reactor', 'Reactor'), ('urn:pbrlab:virtual-reactor', 'Biomass'), \
('urn:pbrlab:virtual-reactor', 'SensorValue')))
>>> NodeMap(None, {"biomass": "nsu=urn:x;i=5", "d_target": "ns=3;s=D", "clock": "i=2258"}).target("clock")
NodeIdText(text='i=2258')
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

from ..io import TomlSyntaxError, read_toml

__all__ = ["REQUIRED", "OPTIONAL", "NAMES", "SENSORS", "NodeMap", "BrowsePath", "NodeIdText", "DEFAULT_NODES",
           "load_nodes"]

REQUIRED: tuple[str, ...] = ("biomass", "d_target", "clock")
"""Logical names every mapping must give."""
OPTIONAL: tuple[str, ...] = ("light", "d_current", "reference", "reference_rate", "mode", "tick", "period",
                              "finished", "light_back", "oxygen_rate", "light_forecast", "light_target",
                              "light_applied")
"""Logical names a mapping may give. ``finished`` is a Boolean node: False while the plant runs, True once it
reached its horizon (no sample will follow the one published); a PLC without one simply does not map it.
``light_back`` (G(L) behind the culture [µmol m^-2 s^-1]) and ``oxygen_rate`` (<J_O2> X [mol m^-3 s^-1]) are
measurements a reactor may have: not mapped, the controller's Sample says None. ``light_forecast`` is a Double
array, N times [h, the plant's clock] then N lights [µmol m^-2 s^-1] (:func:`pbrlab.live.forecast.check_forecast`),
read only by a reference with ``forecast = "node"``. ``light_target`` (writable Double [µmol m^-2 s^-1]) is the
LED light the runtime asks for and ``light_applied`` (Double [µmol m^-2 s^-1]) the LED light the reactor reports it
applied over the last interval (its readback, like ``d_current`` for the pump); ``light`` stays the incident light
(ambient + LED). Both are used only by a runtime with an LED (``[safety] led = true``)."""
SENSORS: tuple[str, ...] = ("light_back", "oxygen_rate")
"""The logical names of the extra measurements (the fields of :class:`pbrlab.control.Sample` they fill): those of
:data:`pbrlab.sensors.SENSORS`, written again here because the runtime's side may not import pbrlab.sensors (it
imports the plant's model, pbrlab.core: see ``.importlinter``); a test keeps the two equal."""
NAMES: tuple[str, ...] = REQUIRED + OPTIONAL
"""Every logical name, required first."""

VIRTUAL_REACTOR_URI = "urn:pbrlab:virtual-reactor"
"""Namespace URI of the virtual reactor's nodes (:mod:`pbrlab.live.server`)."""
PATHS: dict[str, tuple[str, ...]] = {
    "biomass": ("Biomass", "SensorValue"), "light": ("Light", "SensorValue"),
    "d_target": ("DilutionRate", "TargetValue"), "d_current": ("DilutionRate", "CurrentValue"),
    "reference": ("Reference", "TargetValue"), "reference_rate": ("Reference", "Rate"), "mode": ("Mode",),
    "clock": ("Clock",), "tick": ("Tick",), "period": ("SamplingPeriod",), "finished": ("Finished",),
    "light_back": ("LightBack", "SensorValue"), "oxygen_rate": ("OxygenRate", "SensorValue"),
    "light_forecast": ("Light", "Forecast"), "light_target": ("Light", "Target"),
    "light_applied": ("Light", "Applied")}
"""Browse path under Objects/Reactor of each logical name in the virtual reactor (the server builds them in this
order)."""
WRITABLE: tuple[str, ...] = ("d_target", "mode", "reference", "light_target")
"""Logical names a client may write (the others are read-only)."""

_NODE_ID = re.compile(
    r"(?:ns=\d+;|nsu=[^;]+;)?"
    r"(?:i=\d+|s=.+|g=[0-9A-Fa-f]{8}-[0-9A-Fa-f]{4}-[0-9A-Fa-f]{4}-[0-9A-Fa-f]{4}-[0-9A-Fa-f]{12}|b=[A-Za-z0-9+/=]+)",
    re.DOTALL,
)
_NODE_ID_START = re.compile(r"(ns|nsu|i|s|g|b)=")
_FORMS = "a browse path 'A/B/C' (segments 'Name' or 'URI#Name'), a list of segments, or a node id 'ns=<n>;i=<n>'"


@dataclass(frozen=True)
class BrowsePath:
    """A browse path under the Objects folder.

    Parameters
    ----------
    segments : tuple of (str, str)
        ``(namespace URI, browse name)`` of each segment, from the child of Objects down.
    """

    segments: tuple[tuple[str, str], ...]

    def __str__(self) -> str:
        uris = {uri for uri, _ in self.segments}
        if len(uris) == 1:
            return "/".join(name for _, name in self.segments) + f" in {next(iter(uris))}"
        return "/".join(f"{uri}#{name}" for uri, name in self.segments)


@dataclass(frozen=True)
class NodeIdText:
    """A node id in the OPC UA string form.

    Parameters
    ----------
    text : str
        ``ns=2;i=1007``, ``nsu=urn:x;s=Tank.Level`` (namespace by URI), ``i=2258``, ...
    """

    text: str

    def __str__(self) -> str:
        return self.text


def _parse(name: str, raw: object, namespace: str | None) -> BrowsePath | NodeIdText:
    where = f"nodes.{name}"
    if isinstance(raw, str):
        text = raw.strip()
        if _NODE_ID_START.match(text):
            if not _NODE_ID.fullmatch(text):
                raise ValueError(f"{where} = {raw!r} is not a valid node id; allowed: {_FORMS}")
            return NodeIdText(text)
        parts: list[object] = [*text.split("/")]
    elif isinstance(raw, list | tuple) and raw:
        parts = list(raw)
    else:
        raise ValueError(f"{where} = {raw!r} is not a node reference; allowed: {_FORMS}")
    segments = []
    for part in parts:
        if not isinstance(part, str) or not part.strip():
            raise ValueError(f"{where} = {raw!r} has an empty or non-text segment; allowed: {_FORMS} "
                             "(a URI holding '/' needs the list form)")
        uri, sep, browse = part.strip().rpartition("#")
        if not sep:
            uri, browse = namespace or "", part.strip()
        if not browse or not uri:
            what = "no namespace (set namespace = \"URI\" or write 'URI#Name')" if not uri else "an empty name"
            raise ValueError(f"{where} = {raw!r}: segment {part!r} has {what}; allowed: {_FORMS}")
        segments.append((uri, browse))
    return BrowsePath(tuple(segments))


@dataclass(frozen=True)
class NodeMap:
    """Where each logical name lives on the server.

    Parameters
    ----------
    namespace : str or None
        Namespace URI of path segments that do not name their own (``"URI#Name"``); its index is looked up on the
        server by URI.
    nodes : mapping of str to str or sequence of str
        Logical name (:data:`NAMES`) to a browse path under Objects (``"Reactor/Biomass/SensorValue"`` or a list
        of segments) or a node id string. Must give every name of :data:`REQUIRED`.

    Raises
    ------
    ValueError
        An unknown or missing required name, or a malformed path or node id (one line naming the key).
    """

    namespace: str | None
    nodes: Mapping[str, str | tuple[str, ...]]
    _targets: Mapping[str, BrowsePath | NodeIdText] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.namespace is not None and (not isinstance(self.namespace, str) or not self.namespace.strip()):
            raise ValueError(f"namespace = {self.namespace!r} is not a namespace URI; allowed: a non-empty string")
        if not isinstance(self.nodes, Mapping):
            raise ValueError(f"nodes = {self.nodes!r} is not a table; allowed: logical name = path or node id")
        unknown = [n for n in self.nodes if n not in NAMES]
        if unknown:
            raise ValueError(f"nodes.{unknown[0]}: unknown logical name; allowed: {', '.join(NAMES)}")
        missing = [n for n in REQUIRED if n not in self.nodes]
        if missing:
            raise ValueError(f"nodes.{missing[0]}: required name missing (required: {', '.join(REQUIRED)})")
        frozen = {n: tuple(v) if isinstance(v, list | tuple) else v for n, v in self.nodes.items()}
        targets = {n: _parse(n, v, self.namespace) for n, v in frozen.items()}
        object.__setattr__(self, "nodes", MappingProxyType(frozen))
        object.__setattr__(self, "_targets", MappingProxyType(targets))

    def target(self, name: str) -> BrowsePath | NodeIdText:
        """The parsed reference of a logical name.

        Parameters
        ----------
        name : str
            A mapped logical name (KeyError if it is not mapped).

        Returns
        -------
        BrowsePath or NodeIdText
        """
        return self._targets[name]

    def __contains__(self, name: object) -> bool:
        return name in self._targets


DEFAULT_NODES = NodeMap(VIRTUAL_REACTOR_URI, {name: "/".join(("Reactor", *PATHS[name])) for name in NAMES})
"""The address space of the virtual reactor (:mod:`pbrlab.live.server`)."""


def load_nodes(path: str | Path) -> NodeMap:
    """Read a node mapping from a TOML file.

    Parameters
    ----------
    path : str or Path
        TOML file with an optional top-level ``namespace`` (URI) and a ``[nodes]`` table.

    Returns
    -------
    NodeMap

    Raises
    ------
    ValueError
        The file cannot be read or is not TOML, a top-level key other than ``namespace``/``nodes``, an unknown or
        missing required logical name, a malformed path or node id (one line naming the key and what is allowed).
    """
    path = Path(path)
    try:
        data = read_toml(path, "node mapping")
    except TomlSyntaxError as exc:
        raise ValueError(f"node mapping {path}: not valid TOML ({exc.detail})") from None
    extra = [k for k in data if k not in ("namespace", "nodes")]
    if extra:
        raise ValueError(f"node mapping {path}: unknown key {extra[0]!r}; allowed: namespace, nodes")
    if "nodes" not in data or not isinstance(data["nodes"], dict):
        raise ValueError(f"node mapping {path}: needs a [nodes] table (logical name = path or node id)")
    try:
        return NodeMap(data.get("namespace"), data["nodes"])
    except ValueError as exc:
        raise ValueError(f"node mapping {path}: {exc}") from None
