"""The records of a historian (a tick, an alarm, an audit row), their row form in SQLite, and the checks of its
settings and of the readings that correct an earlier row.

Part of :mod:`pbrlab.live.historian` (the schema is in :mod:`.schema`, the writer in :mod:`.writer`).
"""

from __future__ import annotations

import json
import math
import operator
import re
import sqlite3
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from datetime import UTC, datetime
from typing import Any, TypeVar

VERDICTS = ("good", "bad-status", "stale", "stuck", "outlier", "range", "no-update")
"""Gate verdicts that :meth:`Historian.record` accepts (missed ticks: :meth:`Historian.record_missed`)."""
MODES = ("auto", "manual")


def utc_now() -> str:
    """The wall time now, UTC, ISO 8601 (the ``wall`` of a row)."""
    return datetime.now(UTC).isoformat()


@dataclass(frozen=True)
class TickRecord:
    """One tick of the runtime as stored in the historian.

    Attributes
    ----------
    k : int
        Sample index, t = k Ts [count].
    t : float
        Simulated (server) time of the sample [h].
    wall : str
        Wall time of the tick, UTC ISO 8601.
    y : float
        Measured biomass, nan when there is none [kg m^-3].
    y_status : int or None
        OPC UA status code of ``y`` (0 good) [-].
    y_source : str or None
        Source timestamp of ``y``, ISO 8601.
    q0 : float
        Incident light [µmol m^-2 s^-1].
    y_ref : float
        Reference [kg m^-3].
    y_ref_dot : float
        Its time derivative [kg m^-3 h^-1].
    verdict : str
        The quality gate's verdict, one of :data:`VERDICTS` (``"missed"`` for a missed tick).
    D_asked : float
        Dilution rate the controller asked [h^-1].
    D_applied : float
        Dilution rate the pump reported [h^-1].
    D_written : float
        Dilution rate written for [t_k, t_k+1), after the safety layer [h^-1].
    mode : str or None
        ``"auto"`` or ``"manual"`` (None for a missed tick).
    response : str or None
        ``"control"``, ``"hold"``, ``"safe"`` or ``"manual"`` (None for a missed tick).
    diag : dict of str to float
        Controller diagnostics, e.g. ``{"F_est": ...}`` [kg m^-3 h^-1].
    reason : str or None
        Why a tick was missed (None otherwise).
    light_back : float
        The back light G(L) of the tick's Sample [µmol m^-2 s^-1]; nan (NULL in the file) when the sensor is not
        mapped or this reading was rejected (Bad, Uncertain, not finite, stale).
    oxygen_rate : float
        The oxygen production rate <J_O2> X of the tick's Sample [mol m^-3 s^-1]; nan as ``light_back``.
    q_led_asked : float
        The LED light the controller asked for [t_k, t_k+1) [µmol m^-2 s^-1] (nan: a run without an LED, a
        controller that returned a plain D, or one that was not stepped).
    q_led_applied : float
        The LED light in force over [t_k, t_k+1) [µmol m^-2 s^-1], after the safety layer: the one written and
        accepted, else the one before (a refused write); nan in a run without an LED.
    """

    k: int
    t: float
    wall: str
    y: float = math.nan
    y_status: int | None = None
    y_source: str | None = None
    q0: float = math.nan
    y_ref: float = math.nan
    y_ref_dot: float = math.nan
    verdict: str = "good"
    D_asked: float = math.nan
    D_applied: float = math.nan
    D_written: float = math.nan
    mode: str | None = "auto"
    response: str | None = "control"
    diag: Mapping[str, float] = field(default_factory=dict)
    reason: str | None = None
    light_back: float = math.nan
    oxygen_rate: float = math.nan
    q_led_asked: float = math.nan
    q_led_applied: float = math.nan


@dataclass(frozen=True)
class Alarm:
    """An alarm raised at a tick (or outside any, ``k`` None).

    Attributes
    ----------
    k : int or None
        Tick index [count].
    t : float
        Time [h] (nan when not tied to a sample).
    wall : str
        Wall time, UTC ISO 8601.
    code : str
        Short code, e.g. ``"hold"``, ``"pump-failure"``.
    severity : int
        OPC UA severity, 1..1000 [-].
    message : str
        One line for the operator.
    """

    k: int | None
    t: float
    wall: str
    code: str
    severity: int
    message: str


@dataclass(frozen=True)
class Audit:
    """An operator's (or the runtime's) action.

    Attributes
    ----------
    k : int or None
        Tick index at which it took effect [count].
    t : float
        Time [h] (nan when not tied to a sample).
    wall : str
        Wall time, UTC ISO 8601.
    who : str
        User name, or ``"pbrlab"`` for the runtime itself.
    action : str
        ``"mode"``, ``"reference"``, ``"manual-D"``, ``"start"``, ``"resume"``, ``"setting"``, ...
    old : str, float, int or None
        Value before, in the unit of what changed (y_ref [kg m^-3], D [h^-1]; mode: a string).
    new : str, float, int or None
        Value after, in the same unit [as old]; ``"refused ..."`` when the change was refused.
    request : int or None
        The id of the operator request (:mod:`pbrlab.live.requests`) this row answers [count]: the transaction
        that stores the row also closes that request (:func:`close_requests`), so a request is closed with its
        audit row or not at all. Not a column of ``audit``; None when read back.
    """

    k: int | None
    t: float
    wall: str
    who: str
    action: str
    old: str | float | int | None = None
    new: str | float | int | None = None
    request: int | None = None

    @property
    def result(self) -> str:
        """What the answered request's row says: ``"applied at k=K"`` or ``"refused at k=K: ..."``."""
        new = "" if self.new is None else str(self.new)
        at = f"at k={self.k}" if self.k is not None else "at start-up"
        return f"refused {at}: {new[len('refused '):]}" if new.startswith("refused") else f"applied {at}"



REQUEST_MAX = 2**63 - 1
"""Largest operator request id (an SQLite INTEGER PRIMARY KEY) [count]."""


def check_request_id(i: object) -> int:
    """Return ``i`` if it is an operator request id (an int in [1, :data:`REQUEST_MAX`]), else ValueError.

    Parameters
    ----------
    i : object
        The id to check [count].
    """
    if isinstance(i, bool) or not isinstance(i, int) or not 1 <= i <= REQUEST_MAX:
        raise ValueError(f"request = {i!r} is not allowed; allowed: None or a request id, an integer in "
                         f"[1, {REQUEST_MAX}]")
    return i


_T = TypeVar("_T")


def sql_null(x: _T | None) -> _T | None:
    """``x`` as SQLite stores it: None for None or a nan float, ``x`` otherwise.

    Parameters
    ----------
    x : object or None
        A value of a row.
    """
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else x


def sql_nan(x: float | None) -> float:
    """A stored number as a float, nan for NULL (None); the inverse of :func:`sql_null`.

    Parameters
    ----------
    x : float or None
        A value of a row.
    """
    return math.nan if x is None else float(x)



def tick_of_row(row: sqlite3.Row | Mapping[str, Any]) -> TickRecord:
    """The :class:`TickRecord` of a row of ``ticks`` (NULL as nan, diag from JSON; the inverse of :func:`tick_row`).

    Parameters
    ----------
    row : sqlite3.Row or mapping of str to object
        A row of ``ticks``.
    """
    d = dict(row)
    for name in _FLOAT_FIELDS:
        d[name] = sql_nan(d.get(name))  # a file of an older schema lacks the columns of later ones
    d["diag"] = {key: sql_nan(v) for key, v in json.loads(d["diag"] or "{}").items()}
    return TickRecord(**d)



TICK_FIELDS = [f.name for f in fields(TickRecord)]
"""The columns of a row of ``ticks``, in order (the fields of :class:`TickRecord`)."""
_FLOAT_FIELDS = {"t", "y", "q0", "y_ref", "y_ref_dot", "D_asked", "D_applied", "D_written", "light_back",
                 "oxygen_rate", "q_led_asked", "q_led_applied"}


def sql_index(k: int | None) -> int | None:
    """``k`` as a Python int (a numpy integer's too), None for None; TypeError on a non-integer.

    Parameters
    ----------
    k : int or None
        A tick index or a status code.
    """
    return None if k is None else operator.index(k)


def tick_row(tk: TickRecord) -> list[object]:
    """The values of one row of ``ticks``: numbers as Python int / float (numpy's too), nan as NULL, diag as JSON.

    Parameters
    ----------
    tk : TickRecord
        The tick.
    """
    d = {n: getattr(tk, n) for n in TICK_FIELDS}
    d["k"], d["y_status"] = operator.index(tk.k), sql_index(tk.y_status)
    for n in _FLOAT_FIELDS:
        d[n] = sql_null(float(d[n]))
    d["diag"] = json.dumps({str(key): sql_null(float(v)) for key, v in tk.diag.items()})
    return [d[n] for n in TICK_FIELDS]


_SECRET = re.compile(r"passw|passphrase|pwd|secret|token|credential|private.?key|api.?key", re.IGNORECASE)
_URL_PASSWORD = re.compile(r"^[a-z][a-z0-9+.-]*://[^/@\s]*:[^/@\s]*@", re.IGNORECASE)


def check_meta(meta: Mapping[str, object], where: str = "") -> dict[str, str]:
    """The settings as JSON texts; ValueError naming a key that looks like a secret, or a bad value.

    Parameters
    ----------
    meta : mapping of str to object
        The run's settings (str, finite numbers, lists, dicts).
    where : str
        The prefix of a nested key in a message (``"outer."``).
    """
    out = {}
    for key, value in meta.items():
        name = f"{where}{key}"
        if not isinstance(key, str) or not key:
            raise ValueError(f"historian setting {name!r}: a key must be a non-empty string")
        if _SECRET.search(key):
            raise ValueError(f"historian setting {name!r} looks like a secret; passwords, tokens and keys are "
                             "never stored in the historian")
        if isinstance(value, str) and _URL_PASSWORD.match(value):
            raise ValueError(f"historian setting {name!r} holds a URL with a password; give the endpoint without it")
        if isinstance(value, Mapping):
            check_meta(value, f"{name}.")
        try:
            out[key] = json.dumps(value, allow_nan=False, sort_keys=True)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"historian setting {name!r}: {exc} (allowed: str, finite numbers, lists, "
                             "dicts)") from None
    return out


def before_reading(k: int, name: str, value: float | None) -> float | None:
    """A reading of what was applied over the interval before tick k, as a float; None: none (or not finite).

    Parameters
    ----------
    k : int
        The tick (named in a message).
    name : str
        The reading's name (``applied_before`` or ``led_before``).
    value : float or None
        The reading [h^-1 or µmol m^-2 s^-1].
    """
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"tick k={k}: {name} {value!r} is not a number") from None
    return v if math.isfinite(v) else None
