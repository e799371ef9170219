"""What the dashboard reads from a historian: the rows added since a cursor, as JSON-ready dicts.

The historian's file is opened afresh for each read, in one short read transaction (so ticks,
alarms, audit rows and requests are of one committed state), and never written: the runtime may
be writing it meanwhile (WAL). The tables are those documented in :mod:`pbrlab.live.historian`
(``ticks`` keyed by k, ``alarms`` and ``audit`` by insertion id) and :mod:`pbrlab.live.requests`.
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from ..live.historian import RunLog, has_requests_table

WINDOW = 5000
"""Ticks sent to a page that connects afresh (the latest ones) [count]."""
EVENTS_WINDOW = 500
"""Alarms, audit rows and requests sent to a page that connects afresh (the latest ones) [count]."""
BATCH = 5000
"""Most rows of one table sent in one update [count]."""
CURSOR_MAX = 2**63 - 1
"""Largest part of a cursor (the largest SQLite integer)."""



@dataclass(frozen=True)
class Cursor:
    """What a page has: the last tick k, alarm id, audit id, request id (-1: none yet), requests closed [count]."""

    k: int = -1
    alarm: int = -1
    audit: int = -1
    request: int = -1
    done: int = -1

    def __str__(self) -> str:
        return f"{self.k}:{self.alarm}:{self.audit}:{self.request}:{self.done}"

    @property
    def fresh(self) -> bool:
        """True for a page that has nothing yet."""
        return self == Cursor()

    @classmethod
    def parse(cls, text: str | None) -> Cursor:
        """The cursor written by ``str(cursor)``; a fresh one for None, an empty or a malformed text.

        Each part must lie in [-1, 2**63) (:data:`CURSOR_MAX`: SQLite's integers are 64-bit signed);
        one outside reads as malformed.
        """
        try:
            parts = [int(p) for p in (text or "").split(":")]
        except ValueError:
            return cls()
        if len(parts) != 5 or min(parts) < -1 or max(parts) > CURSOR_MAX:
            return cls()
        return cls(*parts)


def check_historian(db: str | Path) -> dict[str, object]:
    """Check that ``db`` is a pbrlab historian the dashboard can read; return its settings.

    The historian's own check at open (:class:`pbrlab.live.historian.RunLog`: an SQLite file of this schema
    version whose tables have exactly their columns, and which passes SQLite's ``quick_check``) refuses a
    renamed or dropped column or a corrupted page here, not as a failing stream later.

    Parameters
    ----------
    db : str or Path
        The historian file.

    Returns
    -------
    dict
        Its settings (the ``meta`` table).

    Raises
    ------
    ValueError
        One line (a :class:`~pbrlab.live.historian.SchemaError` for a file that is not a readable historian).
    """
    with RunLog(db) as log:
        return log.meta


def writer_running(db: str | Path) -> bool:
    """Whether a runtime writes the historian ``db`` now: its writer lock file (``RUN.sqlite.lock``,
    :class:`pbrlab.live.historian.Historian`) exists and names a live process.

    A runtime that closed its historian removed the file; one killed left it behind, naming a process that is
    gone. The process is looked up on this machine (the dashboard serves loopback only, beside the runtime).

    Parameters
    ----------
    db : str or Path
        The historian file.

    Returns
    -------
    bool
        True while the writer's process lives.
    """
    try:
        with open(f"{db}.lock", "rb") as f:
            text = f.read(32).decode("ascii", "replace").strip()
    except OSError:
        return False
    if not text.isdigit() or not 0 < int(text) < 2**31:
        return False
    try:
        os.kill(int(text), 0)
    except PermissionError:  # alive, another user's
        return True
    except (OSError, OverflowError):
        return False
    return True


def _connect(db: Path) -> sqlite3.Connection:
    # like RunLog: read-write where allowed (nothing is written, query_only), so that no empty -wal/-shm is left
    writable = os.access(db, os.W_OK) and os.access(db.parent, os.W_OK)
    conn = sqlite3.connect(f"{db.resolve().as_uri()}?mode={'rw' if writable else 'ro'}", uri=True,
                           isolation_level=None)
    conn.row_factory = sqlite3.Row
    conn.execute("PRAGMA busy_timeout = 2000")
    conn.execute("PRAGMA query_only = ON")
    return conn


def _clean(v: object) -> object:
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _tick(row: sqlite3.Row) -> dict[str, object]:
    d = {key: _clean(row[key]) for key in row.keys()}
    diag = json.loads(cast(str, d.pop("diag") or "{}"))
    clean: dict[str, Any] = {key: _clean(v) for key, v in diag.items()}
    d["diag"] = clean
    d["X"] = clean.get("X")  # the true biomass is not measured live: null unless a virtual plant reports it
    return d


def _latest(conn: sqlite3.Connection, table: str, key: str, after: int, fresh: bool, window: int,
            where: str = "") -> list[sqlite3.Row]:
    if fresh:
        sql = f"SELECT * FROM (SELECT * FROM {table} {where} ORDER BY {key} DESC LIMIT ?) ORDER BY {key}"
        return conn.execute(sql, (window,)).fetchall()
    cond = f"{where} AND {key} > ?" if where else f"WHERE {key} > ?"
    return conn.execute(f"SELECT * FROM {table} {cond} ORDER BY {key} LIMIT ?", (after, BATCH)).fetchall()


def read_since(db: str | Path, cur: Cursor) -> tuple[dict[str, list[dict[str, object]]], Cursor]:
    """The rows added since ``cur`` (the latest windows for a fresh cursor) and the cursor after them.

    Parameters
    ----------
    db : str or Path
        The historian file.
    cur : Cursor
        What the page has.

    Returns
    -------
    tuple of (dict, Cursor)
        ``{"ticks": [...], "alarms": [...], "audit": [...], "requests": [...]}`` (nan as None; a tick
        carries its diag as a dict and ``X``), and the new cursor.
    """
    fresh = cur.fresh
    with closing(_connect(Path(db))) as conn:
        conn.execute("BEGIN")
        try:
            ticks = [_tick(r) for r in _latest(conn, "ticks", "k", cur.k, fresh, WINDOW)]
            alarms = [dict(r) for r in _latest(conn, "alarms", "id", cur.alarm, fresh, EVENTS_WINDOW)]
            audit = [dict(r) for r in _latest(conn, "audit", "id", cur.audit, fresh, EVENTS_WINDOW)]
            has_requests = has_requests_table(conn)
            requests, last_request, done = [], cur.request, cur.done
            if has_requests:
                last_request, done = conn.execute(
                    "SELECT coalesce(max(id), -1), count(done_wall) FROM requests").fetchone()
                if (last_request, done) != (cur.request, cur.done):  # new or closed ones: the page replaces by id
                    requests = [dict(r) for r in _latest(conn, "requests", "id", -1, True, EVENTS_WINDOW)]
        finally:
            conn.execute("COMMIT")
    for r in alarms + audit:
        for key in ("t", "old", "new"):
            if key in r:
                r[key] = _clean(r[key])
    for r in requests:
        r["value"] = json.loads(r["value"])
    new = Cursor(k=cast(int, ticks[-1]["k"]) if ticks else cur.k, alarm=alarms[-1]["id"] if alarms else cur.alarm,
                 audit=audit[-1]["id"] if audit else cur.audit, request=last_request, done=done)
    return {"ticks": ticks, "alarms": alarms, "audit": audit, "requests": requests}, new
