"""Faults on demand for the virtual reactor: what its sensor, pump and network do wrong, and when.

Each fault has a ``start`` and a ``duration`` in h of simulated time and acts at the samples t_k with
start <= t_k < start + duration. They come from Python (the frozen dataclasses below) or from a
FAULTS.toml file (:func:`load_faults`)::

    [[fault]]
    kind = "spike"        # dropout | bad | uncertain | stuck | spike | drift | pump | delay | restart
    start = 10.0          # h of simulated time
    duration = 0.1        # h
    magnitude = 0.5       # kind-specific keys, see each class

What a client sees (the server applies them through :class:`FaultPlan`):

- ``dropout``: Biomass/SensorValue gets no update (value, status and timestamp stay those of the last one);
- ``bad``: published with a Bad status (default BadSensorFailure; a Good or Uncertain one is refused) and no
  value (asyncua stores null);
- ``uncertain``: published with its value and an Uncertain status (default UncertainSensorNotAccurate; a Good
  or Bad one is refused);
- ``stuck``: the value of the fault's first sample, repeated, with a Good status and fresh timestamps;
- ``spike``: y (1 + magnitude) at every sample of the window (one Ts long for a single spike);
- ``drift``: y + rate (t - start), rate in kg m^-3 h^-1;
- ``pump``: the pump applies ``D`` [h^-1] if given, else factor x the D asked (factor 0: no flow);
  DilutionRate/CurrentValue shows it;
- ``delay``: the value published at t_k is the measurement of t_k - lag, with that sample's SourceTimestamp;
- ``restart``: at ``start`` the server stops listening for ``wall`` seconds of wall time and comes back with the
  same address space and plant state (``duration`` is not used).

Faults compose in that order (delay, stuck, drift, spike, uncertain, bad, dropout).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, ClassVar, cast

from ..checks import choice, integer, real
from ..io import TomlSyntaxError, read_toml

BAD_SENSOR_FAILURE = 0x808C0000
"""OPC UA StatusCode BadSensorFailure."""
UNCERTAIN_NOT_ACCURATE = 0x40930000
"""OPC UA StatusCode UncertainSensorNotAccurate."""
_EPS = 1e-9


LIMITS = {"rate": 100.0, "magnitude": 100.0, "factor": 100.0, "D": 100.0, "wall": 3600.0, "lag": 1e4,
          "start": 1e9, "duration": 1e9}
"""Largest magnitude of a fault's values (rate kg m^-3 h^-1, magnitude and factor dimensionless, D h^-1, wall s,
lag, start and duration h): far past any plant, yet never an overflow (to inf in what the server publishes, or of
a buffer's length)."""
_UNITS = {"rate": "kg m^-3 h^-1", "D": "h^-1", "wall": "s", "lag": "h", "start": "h", "duration": "h"}
_SIGNED = ("rate", "magnitude")
_STRICT = ("lag", "wall")
_SEVERITY = {"bad": (2, "Bad (0x8... or 0xC...)"), "uncertain": (1, "Uncertain (0x4...)")}
"""The severity (``status >> 30``) a ``bad`` and an ``uncertain`` fault's status must have, and its wording."""


def _number(kind: str, name: str, value: Any) -> float:
    """A fault's number checked by :func:`pbrlab.checks.real` (ValueError, its message prefixed by the fault)."""
    high = LIMITS.get(name)
    try:
        return real(name, value, _UNITS.get(name, ""), low=-cast(float, high) if name in _SIGNED else 0.0,
                    low_open=name in _STRICT, high=high)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"fault {kind!r}: {exc}") from None


def _status(kind: str, value: Any) -> int:
    """An OPC UA StatusCode of the severity its fault kind publishes (ValueError otherwise)."""
    try:
        code = integer("status", value, low=0, high=2**32 - 1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"fault {kind!r}: {exc} (an OPC UA StatusCode)") from None
    want, words = _SEVERITY.get(kind, (None, ""))
    if want is not None and min(code >> 30, 2) != want:
        raise ValueError(f"fault {kind!r}: status must be an OPC UA StatusCode of severity {words}, got "
                         f"0x{code:08X} (severity {('Good', 'Uncertain', 'Bad', 'Bad')[code >> 30]})")
    return code


@dataclass(frozen=True)
class Fault:
    """A fault acting over [start, start + duration) of simulated time.

    Parameters
    ----------
    start : float
        Start [h of simulated time], >= 0.
    duration : float
        Length of the window [h], >= 0 (0: the fault never acts).
    """

    start: float
    duration: float = 0.0
    kind: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "status":
                _status(self.kind, v)
            elif not (f.name == "D" and v is None):
                _number(self.kind, f.name, v)

    def active(self, t: float) -> bool:
        """Whether the fault acts at simulated time ``t``.

        Parameters
        ----------
        t : float
            Simulated time [h].

        Returns
        -------
        bool
            True when start <= t < start + duration (to within 1e-9 h).
        """
        return self.start - _EPS <= t < self.start + self.duration - _EPS


@dataclass(frozen=True)
class Dropout(Fault):
    """No update of the biomass measurement (value, status and timestamp stay those of the last one).

    Parameters
    ----------
    start : float
        Start [h of simulated time], >= 0.
    duration : float
        Length of the window [h], >= 0 (0: the fault never acts).
    """

    kind: ClassVar[str] = "dropout"


@dataclass(frozen=True)
class BadStatus(Fault):
    """The biomass measurement has a Bad status and no value.

    Parameters
    ----------
    start : float
        Start [h of simulated time], >= 0.
    duration : float
        Length of the window [h], >= 0 (0: the fault never acts).
    status : int
        OPC UA StatusCode published [-], a Bad one (severity ``status >> 30`` of 2 or 3; default
        :data:`BAD_SENSOR_FAILURE`).
    """

    status: int = BAD_SENSOR_FAILURE
    kind: ClassVar[str] = "bad"


@dataclass(frozen=True)
class Uncertain(Fault):
    """The biomass measurement keeps its value but has an Uncertain status.

    Parameters
    ----------
    start : float
        Start [h of simulated time], >= 0.
    duration : float
        Length of the window [h], >= 0 (0: the fault never acts).
    status : int
        OPC UA StatusCode published [-], an Uncertain one (severity ``status >> 30`` of 1; default
        :data:`UNCERTAIN_NOT_ACCURATE`).
    """

    status: int = UNCERTAIN_NOT_ACCURATE
    kind: ClassVar[str] = "uncertain"


@dataclass(frozen=True)
class Stuck(Fault):
    """The biomass measurement repeats its value of the first sample of the window (Good status, fresh timestamps).

    Parameters
    ----------
    start : float
        Start [h of simulated time], >= 0.
    duration : float
        Length of the window [h], >= 0 (0: the fault never acts).
    """

    kind: ClassVar[str] = "stuck"


@dataclass(frozen=True)
class Spike(Fault):
    """The biomass measurement times 1 + ``magnitude`` at every sample of the window.

    Parameters
    ----------
    start : float
        Start [h of simulated time], >= 0.
    duration : float
        Length of the window [h], >= 0 (0: the fault never acts).
    magnitude : float
        Relative jump, a fraction of y (dimensionless, any finite value; default 0.5).
    """

    magnitude: float = 0.5
    kind: ClassVar[str] = "spike"


@dataclass(frozen=True)
class Drift(Fault):
    """The biomass measurement plus ``rate`` (t - start).

    Parameters
    ----------
    start : float
        Start [h of simulated time], >= 0.
    duration : float
        Length of the window [h], >= 0 (0: the fault never acts).
    rate : float
        Drift rate [kg m^-3 h^-1], any finite value (default 0.01).
    """

    rate: float = 0.01
    kind: ClassVar[str] = "drift"


@dataclass(frozen=True)
class Pump(Fault):
    """The pump applies ``D`` if given, else ``factor`` x the D asked; DilutionRate/CurrentValue shows it.

    Parameters
    ----------
    start : float
        Start [h of simulated time], >= 0.
    duration : float
        Length of the window [h], >= 0 (0: the fault never acts).
    factor : float
        Multiplier of the D asked (dimensionless, >= 0; default 0: no flow).
    D : float, optional
        Dilution rate the pump applies instead [h^-1], >= 0 (clipped to the bounds by the plant); None (the
        default): ``factor`` x the D asked.
    """

    factor: float = 0.0
    D: float | None = None
    kind: ClassVar[str] = "pump"


@dataclass(frozen=True)
class Delay(Fault):
    """The biomass published at t_k is the measurement of t_k - ``lag``, with that sample's SourceTimestamp.

    Parameters
    ----------
    start : float
        Start [h of simulated time], >= 0.
    duration : float
        Length of the window [h], >= 0 (0: the fault never acts).
    lag : float
        Delay [h], > 0 and at most 1e4 h (default 0.3); rounded to a whole number of sampling periods, of which
        it must make at least one (:class:`FaultPlan` refuses a lag of Ts / 2 or less).
    """

    lag: float = 0.3
    kind: ClassVar[str] = "delay"


@dataclass(frozen=True)
class Restart(Fault):
    """The server stops listening at ``start`` for ``wall`` seconds, then comes back with the same state.

    Parameters
    ----------
    start : float
        When the server stops listening [h of simulated time], >= 0.
    duration : float
        Not used [h], >= 0.
    wall : float
        How long the server does not listen [s of wall time], > 0 (default 1).
    """

    wall: float = 1.0
    kind: ClassVar[str] = "restart"

    def active(self, t: float) -> bool:
        """Whether the restart has happened by simulated time ``t`` (it only starts: from ``start`` on).

        Parameters
        ----------
        t : float
            Simulated time [h].

        Returns
        -------
        bool
            True when t >= start (to within 1e-9 h).
        """
        return self.start - _EPS <= t


FAULT_KINDS: dict[str, type[Fault]] = {c.kind: c for c in (Dropout, BadStatus, Uncertain, Stuck, Spike, Drift,
                                                             Pump, Delay, Restart)}
"""The fault classes by the ``kind`` of FAULTS.toml."""


def faults_from_dict(data: dict[str, Any], source: str = "faults") -> tuple[Fault, ...]:
    """Faults from a parsed FAULTS.toml table.

    Parameters
    ----------
    data : dict
        ``{"fault": [{"kind": ..., "start": ..., "duration": ..., ...}, ...]}``; each kind one of
        :data:`FAULT_KINDS`, with the fields of its class as keys.
    source : str
        Name of where ``data`` came from, at the start of an error message.

    Returns
    -------
    tuple of Fault
        The faults, in the order of the table.

    Raises
    ------
    ValueError
        One line naming the bad fault (its number), key or value.
    """
    extra = set(data) - {"fault"}
    if extra:
        raise ValueError(f"{source}: unknown key {sorted(extra)[0]!r}; allowed: [[fault]] tables")
    items = data.get("fault", [])
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise ValueError(f"{source}: 'fault' must be an array of tables ([[fault]])")
    out = []
    for n, item in enumerate(items, 1):
        try:
            kind = choice("kind", item.get("kind"), FAULT_KINDS)
        except (TypeError, ValueError) as e:  # a list or a table is not a kind (nor hashable)
            raise ValueError(f"{source}: fault {n}: {e}") from None
        cls = FAULT_KINDS[kind]
        allowed = [f.name for f in fields(cls)]
        for key in item:
            if key != "kind" and key not in allowed:
                raise ValueError(f"{source}: fault {n} ({kind}): unknown key {key!r}; allowed: {', '.join(allowed)}")
        if "start" not in item:
            raise ValueError(f"{source}: fault {n} ({kind}): 'start' (h of simulated time) is required")
        try:
            out.append(cls(**{k: v for k, v in item.items() if k != "kind"}))
        except ValueError as e:
            raise ValueError(f"{source}: fault {n}: {e}") from None
    return tuple(out)


def load_faults(path: str | Path) -> tuple[Fault, ...]:
    """The faults of a FAULTS.toml file (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The FAULTS.toml file.

    Returns
    -------
    tuple of Fault
        The faults, in the order of the file.

    Raises
    ------
    ValueError
        One line for a missing, unreadable or malformed file, or a bad fault.
    """
    p = Path(path)
    try:
        data = read_toml(p, "faults file")
    except TomlSyntaxError as e:
        raise ValueError(f"{p.name}: not valid TOML: {e.detail}") from None
    return faults_from_dict(data, p.name)


@dataclass(frozen=True)
class SensorOut:
    """What the biomass sensor publishes at one sample.

    Parameters
    ----------
    value : float or None
        The biomass value [kg m^-3]; None: no value (a Bad status).
    status : int
        OPC UA StatusCode [-] (0: Good).
    k_source : int
        Index of the sample whose measurement and SourceTimestamp are published (a count; below k under a
        :class:`Delay`).
    """

    value: float | None
    status: int
    k_source: int


class FaultPlan:
    """The faults of one run applied sample by sample (the server's side; see the module docstring).

    Parameters
    ----------
    faults : sequence of Fault
        The run's faults (:mod:`pbrlab.live.faults`), acting at the samples inside their windows.
    Ts : float
        Sampling period [h].
    """

    def __init__(self, faults: tuple[Fault, ...] | list[Fault], Ts: float) -> None:
        self.faults = tuple(faults)
        self.Ts = Ts = real("Ts", Ts, "h", low=0.0, low_open=True)
        self._lag = {i: round(f.lag / Ts) for i, f in enumerate(self.faults) if isinstance(f, Delay)}  # [samples]
        short = [(i, f) for i, f in enumerate(self.faults) if isinstance(f, Delay) and self._lag[i] < 1]
        if short:
            i, f = short[0]
            raise ValueError(f"fault {i + 1} ('delay'): lag = {f.lag:g} h rounds to 0 samples of Ts = {Ts:g} h "
                             f"(no delay); allowed: a lag > Ts / 2 = {Ts / 2:g} h (it is rounded to whole samples)")
        self._hist: deque[tuple[int, float]] = deque(maxlen=max(self._lag.values(), default=0) + 1)
        self._stuck: dict[int, float] = {}
        self._active: set[int] = set()

    def sensor(self, k: int, t: float, y: float) -> SensorOut | None:
        """What the sensor publishes at sample ``k``; call once per sample, in order.

        Parameters
        ----------
        k : int
            Sample index (a count, >= 0).
        t : float
            Simulated time of the sample [h].
        y : float
            Measured biomass, noise included [kg m^-3].

        Returns
        -------
        SensorOut or None
            What to publish; None under a :class:`Dropout` (no update).
        """
        self._hist.append((k, y))
        act = [(i, f) for i, f in enumerate(self.faults) if f.active(t)]
        value: float | None = y
        ks, status = k, 0
        for i, f in act:
            if isinstance(f, Delay):
                ks, value = self._hist[max(0, len(self._hist) - 1 - self._lag[i])]
        for i, f in act:
            if isinstance(f, Stuck):
                value = self._stuck.setdefault(i, cast(float, value))  # a number until a BadStatus, below
        for i in list(self._stuck):
            if not self.faults[i].active(t):
                del self._stuck[i]
        for _, f in act:
            if isinstance(f, Drift):
                value = cast(float, value) + f.rate * (t - f.start)
        for _, f in act:
            if isinstance(f, Spike):
                value = cast(float, value) * (1.0 + f.magnitude)
        for _, f in act:
            if isinstance(f, Uncertain):
                status = f.status
        for _, f in act:
            if isinstance(f, BadStatus):
                value, status = None, f.status
        if any(isinstance(f, Dropout) for _, f in act):
            return None
        return SensorOut(value, status, ks)

    def pump(self, t: float, D: float) -> float:
        """The dilution rate the pump applies over the interval starting at ``t`` when ``D`` is asked.

        Parameters
        ----------
        t : float
            Simulated time at the start of the interval [h].
        D : float
            Dilution rate asked [h^-1].

        Returns
        -------
        float
            Dilution rate applied [h^-1] (``D`` unless a :class:`Pump` fault acts).
        """
        for f in self.faults:
            if isinstance(f, Pump) and f.active(t):
                D = f.D if f.D is not None else f.factor * D
        return D

    def transitions(self, t: float) -> list[tuple[Fault, str]]:
        """Faults that start or end at the sample at ``t``; call once per sample, in order.

        Parameters
        ----------
        t : float
            Simulated time of the sample [h].

        Returns
        -------
        list of (Fault, str)
            Each fault whose state changed, in the plan's order, with ``"start"`` or ``"end"``;
            a :class:`Restart` only starts.
        """
        out = []
        for i, f in enumerate(self.faults):
            now = f.active(t)
            if now and i not in self._active:
                self._active.add(i)
                out.append((f, "start"))
            elif not now and i in self._active:
                self._active.discard(i)
                out.append((f, "end"))
        return out


__all__ = ["BAD_SENSOR_FAILURE", "FAULT_KINDS", "UNCERTAIN_NOT_ACCURATE", "BadStatus", "Delay", "Drift", "Dropout",
           "Fault", "FaultPlan", "Pump", "Restart", "SensorOut", "Spike", "Stuck", "Uncertain", "faults_from_dict",
           "load_faults"]
