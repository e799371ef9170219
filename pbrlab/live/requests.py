"""Operator requests: the dashboard's way to ask the runtime for a mode or reference change.

The dashboard never writes the reactor. With writes allowed it inserts a request (who, action,
value, wall time) into the ``requests`` table of the run's historian file; the runtime side
polls :func:`pending` and hands each request, once, to the runtime's operator queue. The runtime
applies it at its next tick and closes it in the transaction that stores its audit row (that tick's,
as a rule): ``"applied at k=K"`` or ``"refused at k=K: ..."``. A request is never closed without its
audit row, nor audited without being closed. It is applied at least once: a runtime killed after
writing the plant but before that commit finds the request still pending when it resumes on the same
file, and writes the same value again (mode and reference are set-to-value). A request the runtime
side refuses outright is closed ``"refused: ..."`` at once.

Table ``requests`` (created if absent, beside the historian's tables; the historian's schema
version is unchanged): ``id`` (insertion order), ``wall`` (UTC ISO 8601, when it was asked),
``who``, ``action`` (``"mode"`` or ``"reference"``), ``value`` (JSON: ``"auto"``/``"manual"``, or
y_ref in kg m^-3), ``done_wall`` and ``result`` (NULL while pending). Every call is one short
transaction on its own connection, with a busy timeout, so that it never holds up the runtime's
writes to the same WAL file for long.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import sqlite3
from collections.abc import Callable, Iterable
from contextlib import AbstractContextManager, closing, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import cast

from .historian import MODES, close_requests, has_requests_table, open_checked, transaction, utc_now


async def forward(db: str | Path, queue: asyncio.Queue, make_action: Callable[[str, str | float, str, int], object], *,
                  poll: float = 0.5, log: logging.Logger | None = None) -> None:
    """Hand the pending requests of ``db`` to a runtime's operator queue, until cancelled.

    Each pending request is queued once by this bridge, as ``make_action(action, value, who, id)``; the runtime
    closes it in the transaction of the tick that applies it (module docstring). One that ``make_action``
    refuses is closed ``"refused: ..."`` here.

    Parameters
    ----------
    db : str or Path
        The historian the runtime writes (the dashboard submits requests into it).
    queue : asyncio.Queue
        The runtime's operator queue (:func:`pbrlab.live.runtime.run`).
    make_action : callable
        ``make_action(action, value, who, request_id)`` -> the queue's item (e.g.
        :class:`pbrlab.live.runtime.OperatorAction`); ValueError refuses the request.
    poll : float
        Wall time between two looks at the table [s], > 0.
    log : logging.Logger, optional
        Where refusals and failures are logged.
    """
    if not (isinstance(poll, int | float) and 0 < poll < float("inf")):
        raise ValueError(f"poll = {poll!r} is not allowed; allowed: a finite number of seconds > 0")
    log = log or logging.getLogger("pbrlab.live")
    queued: set[int] = set()  # handed to this runtime; pending in the file until its tick closes them
    while True:
        try:
            for r in await asyncio.to_thread(pending, db):
                if r.id in queued:
                    continue
                try:
                    item = make_action(r.action, r.value, r.who, r.id)
                except ValueError as exc:
                    log.warning("operator request %d of %s refused: %s", r.id, r.who, exc)
                    await asyncio.to_thread(mark_done, db, [r.id], f"refused: {exc}")
                    continue
                queue.put_nowait(item)
                queued.add(r.id)
        except sqlite3.Error as exc:  # a busy or locked file: look again at the next poll
            log.warning("operator requests not read: %s", exc)
        except Exception as exc:  # noqa: BLE001 - the bridge outlives one bad poll (a removed file, a full queue)
            log.warning("operator requests not read (%s: %s); trying again", type(exc).__name__, exc)
        await asyncio.sleep(poll)

__all__ = ["ACTIONS", "Request", "check_request", "forward", "history", "mark_done", "pending", "submit"]

ACTIONS = ("mode", "reference")
"""Actions a request may carry."""
BUSY_TIMEOUT_MS = 5000
"""How long a call waits for the runtime's transaction to end before giving up [ms]."""
MAX_WHO = 64
"""Longest user name accepted [characters]."""
X_MAX_REFERENCE = 10.0
"""Largest reference accepted [kg m^-3] (far above any biomass the reactor reaches)."""

_SCHEMA = """
CREATE TABLE IF NOT EXISTS requests (id INTEGER PRIMARY KEY, wall TEXT NOT NULL, who TEXT NOT NULL,
    action TEXT NOT NULL CHECK (action IN ('mode', 'reference')), value TEXT NOT NULL, done_wall TEXT, result TEXT)
"""


@dataclass(frozen=True)
class Request:
    """One operator request as stored.

    Attributes
    ----------
    id : int
        Its number, in insertion order [count].
    wall : str
        When it was asked, UTC ISO 8601.
    who : str
        The operator's name.
    action : str
        ``"mode"`` or ``"reference"``.
    value : str or float
        ``"auto"`` / ``"manual"``, or the reference y_ref [kg m^-3].
    done_wall : str or None
        When it was handled (None while pending), UTC ISO 8601.
    result : str or None
        What the runtime did with it, e.g. ``"applied at k=12"`` or ``"refused: ..."`` (None while pending).
    """

    id: int
    wall: str
    who: str
    action: str
    value: str | float
    done_wall: str | None = None
    result: str | None = None


def check_request(who: object, action: object, value: object) -> tuple[str, str, str | float]:
    """Check one request; return it normalized, or raise ValueError with one line naming the bad value.

    Parameters
    ----------
    who : str
        The operator's name: 1 to :data:`MAX_WHO` printable characters.
    action : str
        One of :data:`ACTIONS`.
    value : str or float
        For ``"mode"``: ``"auto"`` or ``"manual"``; for ``"reference"``: y_ref in (0, :data:`X_MAX_REFERENCE`]
        [kg m^-3] (a number, or a string holding one), or ``"auto"`` (back to the runtime's own reference).

    Returns
    -------
    tuple of (str, str, str or float)
        ``(who, action, value)``, ``who`` stripped and a reference as a float.
    """
    if not isinstance(who, str) or not who.strip() or len(who.strip()) > MAX_WHO or not who.strip().isprintable():
        raise ValueError(f"who = {who!r} is not allowed; allowed: a user name of 1 to {MAX_WHO} printable characters")
    if action not in ACTIONS:
        raise ValueError(f"action = {action!r} is not allowed; allowed: {', '.join(ACTIONS)}")
    if action == "mode":
        if value not in MODES:
            raise ValueError(f"mode = {value!r} is not allowed; allowed: {', '.join(MODES)}")
        return who.strip(), action, str(value)
    if value == "auto":  # back to the computed or configured reference
        return who.strip(), action, "auto"
    try:
        if isinstance(value, bool):
            raise TypeError
        ref = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        ref = math.nan
    if not (0.0 < ref <= X_MAX_REFERENCE):
        raise ValueError(f"reference = {value!r} is not allowed; allowed: a number in (0, {X_MAX_REFERENCE}] kg m^-3")
    return who.strip(), action, ref


def _connect(db: str | Path) -> sqlite3.Connection:
    """A read-write connection to the historian ``db`` (schema checked), busy timeout set, autocommit."""
    conn = open_checked(Path(db), readonly=False)
    conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
    return conn


def _immediate(conn: sqlite3.Connection) -> AbstractContextManager:
    """One write transaction (the historian's ``BEGIN IMMEDIATE``), or the caller's if one is open."""
    return nullcontext() if conn.in_transaction else transaction(conn)


def submit(db: str | Path, who: str, action: str, value: str | float) -> int:
    """Insert one operator request into the historian ``db`` (one transaction); return its id.

    Parameters
    ----------
    db : str or Path
        The run's historian file (written by a runtime or not).
    who : str
        The operator's name.
    action : str
        ``"mode"`` or ``"reference"``.
    value : str or float
        ``"auto"`` / ``"manual"``, or y_ref [kg m^-3].

    Returns
    -------
    int
        The request's id.

    Raises
    ------
    ValueError
        A bad request (see :func:`check_request`), a missing file, or a database that stays locked
        longer than :data:`BUSY_TIMEOUT_MS`; nothing is inserted.
    SchemaError
        ``db`` is not a pbrlab historian.
    """
    who, action, value = check_request(who, action, value)
    try:
        with closing(_connect(db)) as conn, _immediate(conn):
            conn.execute(_SCHEMA)
            cur = conn.execute("INSERT INTO requests (wall, who, action, value) VALUES (?, ?, ?, ?)",
                               (utc_now(), who, action, json.dumps(value)))
            return int(cast(int, cur.lastrowid))  # an INSERT's row id
    except sqlite3.Error as exc:
        raise ValueError(f"request not stored in {str(db)!r}: {exc}") from None


def _rows(conn: sqlite3.Connection, where: str, args: tuple) -> list[Request]:
    if not has_requests_table(conn):
        return []
    cur = conn.execute(f"SELECT id, wall, who, action, value, done_wall, result FROM requests {where}", args)
    return [Request(id=r[0], wall=r[1], who=r[2], action=r[3], value=json.loads(r[4]), done_wall=r[5], result=r[6])
            for r in cur]


def pending(db: str | Path) -> list[Request]:
    """The requests not yet handled, oldest first (none if the table does not exist yet).

    Parameters
    ----------
    db : str or Path
        The run's historian file.

    Returns
    -------
    list of Request
        In insertion order.
    """
    with closing(_connect(db)) as conn:
        return _rows(conn, "WHERE done_wall IS NULL ORDER BY id", ())


def history(db: str | Path, after: int = 0, limit: int = 1000) -> list[Request]:
    """Every request (pending or handled) with an id above ``after``, oldest first, at most ``limit``.

    Parameters
    ----------
    db : str or Path
        The run's historian file.
    after : int
        Only ids above this one [count].
    limit : int
        At most this many [count].

    Returns
    -------
    list of Request
        In insertion order.
    """
    with closing(_connect(db)) as conn:
        return _rows(conn, "WHERE id > ? ORDER BY id LIMIT ?", (int(after), int(limit)))


def mark_done(conn_or_db: sqlite3.Connection | str | Path, ids: Iterable[int], result: str) -> int:
    """Close the pending requests ``ids`` with ``result`` (one transaction); return how many were closed.

    Parameters
    ----------
    conn_or_db : sqlite3.Connection or str or Path
        An open connection to the historian (its open transaction is used if there is one), or its file.
    ids : iterable of int
        The requests' ids; one already closed or unknown is left alone.
    result : str
        What was done, e.g. ``"applied at k=12"``, ``"refused: <reason>"``.

    Returns
    -------
    int
        Requests closed by this call [count].
    """
    if not isinstance(result, str) or not result.strip():
        raise ValueError(f"result = {result!r} is not allowed; allowed: a non-empty string")
    ids = [int(i) for i in ids]
    own = not isinstance(conn_or_db, sqlite3.Connection)
    conn = conn_or_db if isinstance(conn_or_db, sqlite3.Connection) else _connect(conn_or_db)
    try:
        if not ids:
            return 0
        with _immediate(conn):
            return close_requests(conn, [(i, result) for i in ids])
    finally:
        if own:
            conn.close()
