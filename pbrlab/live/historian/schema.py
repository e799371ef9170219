"""The file format of a historian: its schema, the check that a file is one (and undamaged), transactions.

Part of :mod:`pbrlab.live.historian`.
"""

from __future__ import annotations

import contextlib
import sqlite3
from pathlib import Path

from .records import VERDICTS

SCHEMA_VERSION = 3
"""Version of the file's schema (``PRAGMA user_version``). Version 2 added the columns ``light_back`` and
``oxygen_rate`` at the end of ``ticks``, version 3 ``q_led_asked`` and ``q_led_applied`` (the LED light the
controller asked and the one applied [µmol m^-2 s^-1], NULL in a run without an LED); a file of an older version
is read as it is (those fields nan) and upgraded in place (the columns added, NULL in its old rows) when a runtime
resumes it (:func:`upgrade`)."""
ADDED = {2: ("light_back", "oxygen_rate"), 3: ("q_led_asked", "q_led_applied")}
"""The columns of ``ticks`` each version added (at the end, REAL, NULL in older rows)."""
APPLICATION_ID = 0x50425248
"""``PRAGMA application_id`` of a pbrlab historian ("PBRH")."""
_TABLES = ("meta", "ticks", "checkpoints", "alarms", "audit")

SCHEMA = f"""
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE ticks (
    k INTEGER PRIMARY KEY CHECK (k >= 0), t REAL NOT NULL, wall TEXT NOT NULL,
    y REAL, y_status INTEGER, y_source TEXT, q0 REAL, y_ref REAL, y_ref_dot REAL,
    verdict TEXT NOT NULL CHECK (verdict IN ({", ".join(repr(v) for v in (*VERDICTS, "missed"))})),
    D_asked REAL, D_applied REAL, D_written REAL,
    mode TEXT CHECK (mode IS NULL OR mode IN ('auto', 'manual')), response TEXT, diag TEXT, reason TEXT,
    light_back REAL, oxygen_rate REAL, q_led_asked REAL, q_led_applied REAL);
CREATE TABLE checkpoints (k INTEGER PRIMARY KEY, state BLOB NOT NULL CHECK (typeof(state) = 'blob'));
CREATE TABLE alarms (id INTEGER PRIMARY KEY, k INTEGER, t REAL, wall TEXT NOT NULL, code TEXT NOT NULL,
    severity INTEGER NOT NULL CHECK (severity BETWEEN 1 AND 1000), message TEXT NOT NULL);
CREATE TABLE audit (id INTEGER PRIMARY KEY, k INTEGER, t REAL, wall TEXT NOT NULL, who TEXT NOT NULL,
    action TEXT NOT NULL, old, new);
PRAGMA application_id = {APPLICATION_ID};
PRAGMA user_version = {SCHEMA_VERSION};
"""


class SchemaError(ValueError):
    """A file that is not a pbrlab historian, one of another schema version, or a damaged one (one line)."""


_COLUMNS: dict[str, tuple[str, ...]] = {}


def columns() -> dict[str, tuple[str, ...]]:
    """The columns of each table of :data:`SCHEMA`, in order (read from the schema itself, built in memory once)."""
    if not _COLUMNS:
        conn = sqlite3.connect(":memory:")
        try:
            conn.executescript(SCHEMA)
            _COLUMNS.update({t: tuple(r[1] for r in conn.execute(f"PRAGMA table_info({t})")) for t in _TABLES})
        finally:
            conn.close()
    return _COLUMNS


def _columns_of(version: int) -> dict[str, tuple[str, ...]]:
    """The columns of each table in a file of schema ``version``."""
    later = {c for v, added in ADDED.items() if v > version for c in added}
    return {t: tuple(c for c in cols if t != "ticks" or c not in later) for t, cols in columns().items()}


def upgrade(conn: sqlite3.Connection, *, within: bool = False, audit_wall: str | None = None) -> int:
    """Bring a checked historian of an older schema to :data:`SCHEMA_VERSION`, in one transaction; the old version.

    Only adds the columns of :data:`ADDED` (NULL in the rows there are): nothing stored is changed.

    Parameters
    ----------
    conn : sqlite3.Connection
        A read-write connection of :func:`open_checked` (autocommit mode).
    within : bool
        The caller holds a transaction (:class:`transaction`) that the upgrade joins: it commits with the
        caller's rows or not at all. False: the upgrade is its own transaction.
    audit_wall : str or None
        With an upgrade, also write its audit row (action ``schema``, old and new version) at this wall time
        (ISO 8601), in the same transaction; None: no row.
    """
    version = int(conn.execute("PRAGMA user_version").fetchone()[0])
    if version < SCHEMA_VERSION:
        with contextlib.nullcontext() if within else transaction(conn):
            for v in range(version + 1, SCHEMA_VERSION + 1):
                for c in ADDED.get(v, ()):
                    conn.execute(f"ALTER TABLE ticks ADD COLUMN {c} REAL")
            conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            if audit_wall is not None:
                conn.execute("INSERT INTO audit (k, t, wall, who, action, old, new) VALUES (?, ?, ?, ?, ?, ?, ?)",
                             (None, None, audit_wall, "pbrlab", "schema", version, SCHEMA_VERSION))
    return version


def _damage(conn: sqlite3.Connection, version: int = SCHEMA_VERSION) -> str | None:
    """What is wrong with an open historian's tables (a column lost, renamed or added; a corrupted page), or None."""
    for table, want in _columns_of(version).items():
        have = tuple(r[1] for r in conn.execute(f"PRAGMA table_info({table})"))
        if have != want:
            lost = [c for c in want if c not in have]
            extra = [c for c in have if c not in want]
            what = "; ".join(x for x in (f"lost column(s) {', '.join(lost)}" if lost else "",
                                         f"unknown column(s) {', '.join(extra)}" if extra else "") if x)
            return f"table {table} has {what or 'its columns in another order'}"
    bad = [r[0] for r in conn.execute("PRAGMA quick_check(3)")]
    if bad != ["ok"]:
        what = " ".join(" ".join(str(b) for b in bad).replace("*** in database main ***", "").split())
        return f"the file is corrupted ({what[:200]})"
    return None


def _tables(conn: sqlite3.Connection) -> set[str]:
    return {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}


def open_checked(path: Path, *, readonly: bool) -> sqlite3.Connection:
    """A connection to the historian at ``path``, after checking it is one of this schema (nothing written).

    The check reads the application id, the schema version, the tables and their columns (none lost, renamed
    or added) and runs SQLite's ``quick_check`` (a corrupted page): a file that fails any is refused with one
    line (:class:`SchemaError`) before anything reads or writes it.

    Parameters
    ----------
    path : Path
        The historian file.
    readonly : bool
        Open it read-only.
    """
    if not path.exists():
        raise ValueError(f"no historian at {str(path)!r}: the file does not exist")
    if not path.is_file():
        raise SchemaError(f"{str(path)!r} is not a pbrlab historian: it is not a file")
    # The file is opened by SQLite only: a plain open() and close() of it in this process would drop every
    # POSIX lock the process holds on it (SQLite's included), and another connection closing then would
    # checkpoint and delete the WAL under a runtime still writing into it. A file that is not a database
    # fails SQLite's first read below (DatabaseError), which is reported the same way.
    conn = sqlite3.connect(f"{path.resolve().as_uri()}?mode={'ro' if readonly else 'rw'}", uri=True,
                           isolation_level=None, check_same_thread=False)
    try:
        app, version = (conn.execute(f"PRAGMA {p}").fetchone()[0] for p in ("application_id", "user_version"))
        if app != APPLICATION_ID:
            raise SchemaError(f"{str(path)!r} is not a pbrlab historian: an SQLite database of another "
                              f"application (application_id {app:#x})")
        if not 1 <= version <= SCHEMA_VERSION:
            raise SchemaError(f"{str(path)!r} is a pbrlab historian of schema version {version}; this pbrlab "
                              f"reads versions 1 to {SCHEMA_VERSION}")
        missing = [t for t in _TABLES if t not in _tables(conn)]
        if missing:
            raise SchemaError(f"{str(path)!r} is a damaged pbrlab historian: table(s) {', '.join(missing)} missing")
        damage = _damage(conn, version)
        if damage is not None:
            raise SchemaError(f"{str(path)!r} is a damaged pbrlab historian: {damage}; nothing was read or written")
    except sqlite3.DatabaseError as exc:
        conn.close()
        if "not a database" in str(exc):
            raise SchemaError(f"{str(path)!r} is not a pbrlab historian: not an SQLite database") from None
        what = " ".join(str(exc).split())
        raise SchemaError(f"{str(path)!r} is a damaged pbrlab historian: {what}; nothing was read or written") from None
    except BaseException:
        conn.close()
        raise
    return conn



class transaction:
    """``BEGIN IMMEDIATE`` ... ``COMMIT``, or ``ROLLBACK`` on any exception (Ctrl-C included).

    Parameters
    ----------
    conn : sqlite3.Connection
        A connection in autocommit mode (``isolation_level=None``).
    """

    def __init__(self, conn: sqlite3.Connection) -> None:
        self.conn = conn

    def __enter__(self) -> None:
        self.conn.execute("BEGIN IMMEDIATE")

    def __exit__(self, kind: type | None, *exc: object) -> None:
        if kind is None:
            self.conn.execute("COMMIT")
        elif self.conn.in_transaction:
            self.conn.execute("ROLLBACK")
