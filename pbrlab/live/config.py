"""Settings of the live runtime: the quality gate, the safety layer and the loop (frozen, checked up front).

:class:`RuntimeConfig` holds a :class:`GateConfig` and a :class:`SafetyConfig`; :func:`load_runtime_config`
reads them from a TOML file (``pbrlab control --runtime RUNTIME.toml``). Every bad value is one ValueError
line naming it and what is allowed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .. import checks
from ..control import Bounds, LightBounds
from ..io import TomlSyntaxError, read_toml
from ..metrics import WASHOUT_X
from ..models import X_MAX
from .references import ReferenceSpec, day_ticks, parse_reference

__all__ = ["GateConfig", "RuntimeConfig", "SafetyConfig", "load_runtime_config"]


def _checked(rule: Callable[..., Any], name: str, value: Any, *args: Any, **kw: Any) -> Any:
    """``rule(name, value, *args, **kw)`` of :mod:`pbrlab.checks`, a wrong type refused as a ValueError too.

    A setting comes from a TOML file, a dashboard request or Python: every bad value is one ValueError line
    (the module's contract, which ``pbrlab control`` and the request bridge rely on).
    """
    try:
        return rule(name, value, *args, **kw)
    except TypeError as exc:
        raise ValueError(str(exc)) from None


def _num(where: str, value: object, *, lo: float | None = None, lo_open: bool = False, unit: str = "",
         none: bool = False) -> float | None:
    """``value`` as a finite float >= lo (> lo with ``lo_open``) [unit]; None passes with ``none``."""
    if value is None and none:
        return None
    return _checked(checks.real, where, value, unit, low=lo, low_open=lo_open)


def _int(where: str, value: object, lo: int, *, zero: bool = False) -> int:
    """``value`` as an integer >= lo (bounded above by :data:`pbrlab.checks.SIZE_MAX`); 0 (off) too with ``zero``."""
    if not zero:
        return _checked(checks.integer, where, value, low=lo)
    v = _checked(checks.integer, where, value, high=None)
    if v == 0:
        return 0
    if v < lo:
        raise ValueError(f"{where} must be an integer >= {lo} or 0 (off), got {checks.show(value)}")
    return _checked(checks.integer, where, v, low=lo)


@dataclass(frozen=True)
class GateConfig:
    """Settings of the quality gate (:mod:`pbrlab.live.gate`).

    Parameters
    ----------
    stale_after : float or None
        Largest age of a sample's source timestamp [h], > 0; None: 2 Ts.
    stuck_n : int
        Identical values in a row that make a stuck sensor [count] (0 = off, else >= 2). On by default: 3
        fresh samples equal bit for bit are taken for a frozen sensor (a noisy measurement never repeats
        exactly); a plant whose measurement is noise-free and may stand still should set 0.
    hampel_window : int
        Values of the Hampel window [count] (0 = off, else >= 3).
    hampel_k : float
        Hampel threshold in robust standard deviations (dimensionless), > 0.
    y_range : tuple of float
        Plausible biomass (lo, hi) [kg m^-3], 0 <= lo < hi.
    accept_uncertain : bool
        Let an Uncertain status through to the other checks (default: reject it as ``bad-status``).
    hold_max : float
        Longest hold of D after the last tick that controlled [h], >= 0.
    safe_D : float
        D after the hold [h^-1], >= 0 (clipped to the safety bounds).
    """

    stale_after: float | None = None
    stuck_n: int = 3
    hampel_window: int = 0
    hampel_k: float = 3.0
    y_range: tuple[float, float] = (0.0, X_MAX)
    accept_uncertain: bool = False
    hold_max: float = 1.0
    safe_D: float = 0.0

    def __post_init__(self) -> None:
        _num("gate.stale_after", self.stale_after, lo=0.0, lo_open=True, unit="h", none=True)
        _int("gate.stuck_n", self.stuck_n, 2, zero=True)
        _int("gate.hampel_window", self.hampel_window, 3, zero=True)
        _num("gate.hampel_k", self.hampel_k, lo=0.0, lo_open=True)
        r, rule = self.y_range, "[lo, hi] kg m^-3 with 0 <= lo < hi"
        if not (isinstance(r, tuple | list) and len(r) == 2):
            raise ValueError(f"gate.y_range must be {rule}, got {checks.show(r)}")
        lo = _checked(checks.real, "gate.y_range lo", r[0], "kg m^-3", low=0.0)
        hi = _checked(checks.real, "gate.y_range hi", r[1], "kg m^-3", low=0.0, finite=False)
        if not lo < hi:
            raise ValueError(f"gate.y_range must be {rule}, got {checks.show(r)}")
        object.__setattr__(self, "y_range", (float(lo), float(hi)))
        _checked(checks.flag, "gate.accept_uncertain", self.accept_uncertain)
        _num("gate.hold_max", self.hold_max, lo=0.0, unit="h")
        _num("gate.safe_D", self.safe_D, lo=0.0, unit="h^-1")


@dataclass(frozen=True)
class SafetyConfig:
    """Settings of the safety layer (:mod:`pbrlab.live.safety`).

    Parameters
    ----------
    bounds : Bounds
        Bounds on the D written [h^-1] (default 0..0.5, simulate's actuator).
    max_rate : float or None
        Largest rate of change of D [h^-1 per h], > 0; None: off.
    washout_X : float or None
        Washout guard: below this good biomass [kg m^-3] D <= washout_D; None: off. Default
        :data:`pbrlab.metrics.WASHOUT_X` (0.01), the level the metrics call washout.
    washout_D : float
        Largest D while the guard is on [h^-1], >= 0.
    pump_tol : float
        Tolerance between D written and D reported [h^-1], >= 0.
    pump_ticks : int
        Consecutive disagreeing ticks that raise a pump-failure alarm [count], >= 1.
    led : LightBounds or None
        The LED, the second actuator (:class:`pbrlab.control.LightBounds`: range q_min..q_max [µmol m^-2 s^-1],
        rate limit [µmol m^-2 s^-1 h^-1], q_init, its light before the first readback); the runtime writes the
        ``light_target`` node. None (the default): no LED (nothing is written to the LED, as before). In RUNTIME.toml:
        ``led = true`` and, optionally, ``q_led_min``, ``q_led_max``, ``q_led_rate``, ``q_led_init`` (defaults:
        :mod:`pbrlab.config` ``light.q0_min``, ``light.q0_max``, ``light.q0_rate``; q_init: q_led_min).
    """

    bounds: Bounds = field(default_factory=Bounds)
    max_rate: float | None = None
    washout_X: float | None = WASHOUT_X
    washout_D: float = 0.0
    pump_tol: float = 1e-6
    pump_ticks: int = 3
    led: LightBounds | None = None

    def __post_init__(self) -> None:
        _checked(checks.instance, "safety.bounds", self.bounds, Bounds, "a pbrlab.control.Bounds")
        _num("safety.max_rate", self.max_rate, lo=0.0, lo_open=True, unit="h^-1 per h", none=True)
        _num("safety.washout_X", self.washout_X, lo=0.0, lo_open=True, unit="kg m^-3", none=True)
        _num("safety.washout_D", self.washout_D, lo=0.0, unit="h^-1")
        _num("safety.pump_tol", self.pump_tol, lo=0.0, unit="h^-1")
        _int("safety.pump_ticks", self.pump_ticks, 1)
        if self.led is not None:
            _checked(checks.instance, "safety.led", self.led, LightBounds, "a pbrlab.control.LightBounds or None")


LED_KEYS = {"q_led_min": "q_min", "q_led_max": "q_max", "q_led_rate": "rate", "q_led_init": "q_init"}
"""The ``[safety]`` keys of the LED in RUNTIME.toml and the :class:`~pbrlab.control.LightBounds` field of each."""


def _led(table: dict[str, Any]) -> LightBounds | None:
    """The LED of a ``[safety]`` table (its ``led`` flag and ``q_led_*`` keys popped), checked; None: no LED."""
    on = _checked(checks.flag, "safety.led", table.pop("led", False))
    given = {k: table.pop(k) for k in LED_KEYS if k in table}
    if given and not on:
        raise ValueError(f"safety.{next(iter(given))} is an LED setting: it needs safety.led = true")
    if not on:
        return None
    fields = {f: given.get(k) for k, f in LED_KEYS.items()}
    names = {f: f"safety.{k}" for k, f in LED_KEYS.items()}
    try:  # LightBounds' one check, naming the keys; a wrong type is a ValueError here too
        LightBounds.check(*(fields[f] for f in LightBounds.FIELDS), names=tuple(names[f] for f in LightBounds.FIELDS))
    except TypeError as exc:
        raise ValueError(str(exc)) from None
    return LightBounds(**fields)


@dataclass(frozen=True)
class RuntimeConfig:
    """Settings of :func:`run`.

    Parameters
    ----------
    Ts : float
        Sampling period [h], > 0 (the server's, when it publishes one, must agree).
    gate : GateConfig
        Quality gate.
    safety : SafetyConfig
        Safety layer.
    resume_window : float
        Largest age of a checkpoint that a resume restores [h], >= 0 (server's clock).
    reference : float, ReferenceSpec or None
        A number: y_ref [kg m^-3] when the transport maps no reference node (or it reads Bad). A
        :class:`~pbrlab.live.references.ReferenceSpec` (``[reference]`` in RUNTIME.toml): a constant (a fallback
        behind the node, like a number), a schedule, ``optimal`` X*(q0), ``attainable`` or ``mpc``, which the
        runtime computes itself: they ignore the plant's reference node (an operator's reference wins over
        them). None: the node is required.
    wait_timeout : float or None
        How long the clock may go without an update before the run stops as ``clock-stopped`` [s of wall time],
        > 0. Every newer clock reading restarts the wait, and once the clock has moved the limit is at least
        3 Ts at the pace the clock was seen to move (so a slow plant is never taken for a stopped one); before
        that, it is this value. None (the default): 30 s, and 3 Ts of wall time at real time (3 Ts 3600 s)
        before the clock was seen to move.
    reconnect_tries : int
        Reconnect attempts per outage before :func:`run` gives up (TransportError) [count], >= 1.
    backoff : float
        First reconnect delay [s], > 0; doubled at each try up to ``backoff_max`` [s].
    backoff_max : float
        Longest reconnect delay [s], >= backoff.
    who : str
        Audit name of changes seen on the transport (it cannot tell who made them).
    """

    Ts: float = 0.1
    gate: GateConfig = field(default_factory=GateConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    resume_window: float = 1.0
    reference: float | ReferenceSpec | None = None
    wait_timeout: float | None = None
    reconnect_tries: int = 8
    backoff: float = 0.5
    backoff_max: float = 30.0
    who: str = "opcua"

    def __post_init__(self) -> None:
        _num("Ts", self.Ts, lo=0.0, lo_open=True, unit="h")
        for name, cls in (("gate", GateConfig), ("safety", SafetyConfig)):
            _checked(checks.instance, name, getattr(self, name), cls, f"a {cls.__name__}")
        _num("resume_window", self.resume_window, lo=0.0, unit="h")
        if not isinstance(self.reference, ReferenceSpec):
            _num("reference", self.reference, lo=0.0, lo_open=True, unit="kg m^-3", none=True)
        elif self.reference.kind in ("attainable", "mpc"):
            day_ticks(self.reference.clear_sky.period, self.Ts)
        if isinstance(self.reference, ReferenceSpec) and self.reference.kind == "mpc":
            n = round(self.reference.horizon / self.Ts)
            if n < 1 or abs(n * self.Ts - self.reference.horizon) > 1e-9 * self.reference.horizon:
                raise ValueError(f"reference.horizon must be a whole number of Ts = {self.Ts:g} h, got "
                                 f"{self.reference.horizon:g} h")
        _num("wait_timeout", self.wait_timeout, lo=0.0, lo_open=True, unit="s", none=True)
        _int("reconnect_tries", self.reconnect_tries, 1)
        _num("backoff", self.backoff, lo=0.0, lo_open=True, unit="s")
        _num("backoff_max", self.backoff_max, lo=self.backoff, unit="s")
        if not isinstance(self.who, str) or not self.who.strip():
            raise ValueError(f"who must be a non-empty name, got {checks.show(self.who)}")

    @property
    def stale_after(self) -> float:
        """The gate's stale limit [h] (2 Ts unless set)."""
        return 2.0 * self.Ts if self.gate.stale_after is None else float(self.gate.stale_after)


def load_runtime_config(path: str | Path) -> RuntimeConfig:
    """Read a :class:`RuntimeConfig` from a TOML file.

    Top-level keys are those of RuntimeConfig; ``[gate]`` those of GateConfig; ``[safety]`` those of
    SafetyConfig with ``D_min`` / ``D_max`` [h^-1] for its bounds; ``reference`` a number [kg m^-3] or a
    ``[reference]`` table with a ``kind`` (:func:`pbrlab.live.references.parse_reference`; a relative ``model``
    path is read from the file's folder). A missing key takes its default.

    Parameters
    ----------
    path : str or Path
        The TOML file.

    Raises
    ------
    ValueError
        An unreadable file, malformed TOML, an unknown key or a bad value (one line naming it).
    """
    p = Path(path)
    try:
        data = read_toml(p, "runtime config")
    except TomlSyntaxError as exc:
        raise ValueError(f"{p}: not valid TOML ({exc.detail})") from None
    try:
        return _from_mapping(data, p.parent)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None


def _from_mapping(data: Mapping[str, Any], base: Path | None = None) -> RuntimeConfig:
    def pick(table: Mapping[str, Any], cls: type, where: str, extra: tuple[str, ...] = ()) -> dict[str, Any]:
        if not isinstance(table, Mapping):
            raise ValueError(f"{where} must be a table, got {table!r}")
        allowed = {f.name for f in fields(cls)} | set(extra)
        unknown = sorted(set(table) - allowed)
        if unknown:
            raise ValueError(f"{where + '.' if where else ''}{unknown[0]}: unknown key; allowed: "
                             f"{', '.join(sorted(allowed))}")
        return dict(table)

    top = pick(data, RuntimeConfig, "")
    if isinstance(top.get("reference"), Mapping):
        top["reference"] = parse_reference(dict(top["reference"]), base)
    gate = GateConfig(**pick(top.pop("gate", {}), GateConfig, "gate"))
    sk = pick(top.pop("safety", {}), SafetyConfig, "safety", ("D_min", "D_max", *LED_KEYS))
    if "bounds" in sk:
        raise ValueError("safety.bounds: give D_min and D_max [h^-1] instead")
    sk["led"] = _led(sk)
    lim = {k: sk.pop(k) for k in ("D_min", "D_max") if k in sk}
    bounds = Bounds(**lim)
    try:
        return RuntimeConfig(gate=gate, safety=SafetyConfig(bounds=bounds, **sk), **top)
    except TypeError as exc:  # a table where a value belongs
        raise ValueError(str(exc)) from None
