"""The historian of a live run: one SQLite file that loses no committed tick.

Durability
----------
The file is in WAL mode with ``synchronous=FULL``: every commit is flushed to disk (fsync of
the write-ahead log) before :meth:`Historian.record` returns, so a ``kill -9`` of the runtime
or a power cut never loses a tick that was committed (``NORMAL`` would only keep the database
consistent, and could drop the last ticks on a power cut). Each tick is ONE transaction: its
row, the controller's checkpoint, its alarms and its audit rows (and the closing of the operator
requests those rows answer) are all stored or none is; a
tick index recorded twice is refused and its transaction rolled back whole. A tick the runtime
could not run (an outage) is a row with the verdict ``"missed"`` and no sample.

File format
-----------
``PRAGMA application_id`` = :data:`APPLICATION_ID` marks a pbrlab historian and ``PRAGMA
user_version`` = :data:`SCHEMA_VERSION` its schema; any other file is refused with one line
(:class:`SchemaError`). Tables: ``ticks`` (one row per k, the fields of :class:`TickRecord`;
``diag`` as JSON), ``checkpoints`` (k, state: the last ``keep_checkpoints`` controller
checkpoints, pruned in the tick's transaction), ``alarms`` and ``audit`` (in insertion order,
column ``id``), ``meta`` (key, JSON value: the run's settings). A nan is stored as NULL.
No secret is ever stored: :meth:`Historian.__init__` refuses a setting whose name looks like one.

One writer
----------
A :class:`Historian` holds an exclusive lock on a side file (``RUN.sqlite.lock``, ``flock``, holding the
writer's pid, removed at :meth:`Historian.close`) from its opening to its close: a second runtime on the same
file is refused before it touches the plant. Readers (:class:`RunLog`: the export, the dashboard) take no
lock. The lock is never taken on the database file itself: closing any descriptor of that file would drop
SQLite's POSIX locks.
"""

from __future__ import annotations

import json
import math
import operator
import os
import re
import secrets
import sqlite3
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

from .gate import RESPONSES

try:
    import fcntl
except ImportError:  # Windows: filelock's lock (no pid in the message)
    fcntl = None

SCHEMA_VERSION = 1
"""Version of the file's schema (``PRAGMA user_version``)."""
APPLICATION_ID = 0x50425248
"""``PRAGMA application_id`` of a pbrlab historian ("PBRH")."""
VERDICTS = ("good", "bad-status", "stale", "stuck", "outlier", "range", "no-update")
"""Gate verdicts that :meth:`Historian.record` accepts (missed ticks: :meth:`Historian.record_missed`)."""
MODES = ("auto", "manual")
_SECRET = re.compile(r"passw|passphrase|pwd|secret|token|credential|private.?key|api.?key", re.IGNORECASE)
_URL_PASSWORD = re.compile(r"^[a-z][a-z0-9+.-]*://[^/@\s]*:[^/@\s]*@", re.IGNORECASE)
_TABLES = ("meta", "ticks", "checkpoints", "alarms", "audit")

_SCHEMA = f"""
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE ticks (
    k INTEGER PRIMARY KEY CHECK (k >= 0), t REAL NOT NULL, wall TEXT NOT NULL,
    y REAL, y_status INTEGER, y_source TEXT, q0 REAL, y_ref REAL, y_ref_dot REAL,
    verdict TEXT NOT NULL CHECK (verdict IN ({", ".join(repr(v) for v in (*VERDICTS, "missed"))})),
    D_asked REAL, D_applied REAL, D_written REAL,
    mode TEXT CHECK (mode IS NULL OR mode IN ('auto', 'manual')), response TEXT, diag TEXT, reason TEXT);
CREATE TABLE checkpoints (k INTEGER PRIMARY KEY, state BLOB NOT NULL CHECK (typeof(state) = 'blob'));
CREATE TABLE alarms (id INTEGER PRIMARY KEY, k INTEGER, t REAL, wall TEXT NOT NULL, code TEXT NOT NULL,
    severity INTEGER NOT NULL CHECK (severity BETWEEN 1 AND 1000), message TEXT NOT NULL);
CREATE TABLE audit (id INTEGER PRIMARY KEY, k INTEGER, t REAL, wall TEXT NOT NULL, who TEXT NOT NULL,
    action TEXT NOT NULL, old, new);
PRAGMA application_id = {APPLICATION_ID};
PRAGMA user_version = {SCHEMA_VERSION};
"""


class SchemaError(ValueError):
    """A file that is not a pbrlab historian, or one of another schema version (one line)."""


class DuplicateTickError(ValueError):
    """A tick index already in the historian (nothing of the refused tick is stored)."""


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


def has_requests_table(conn: sqlite3.Connection) -> bool:
    """Whether the historian behind ``conn`` holds the ``requests`` table of :mod:`pbrlab.live.requests`."""
    return conn.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'requests'").fetchone() is not None


def close_requests(conn: sqlite3.Connection, closes: Sequence[tuple[int, str]]) -> int:
    """Close pending operator requests in the caller's open transaction.

    The ``requests`` table is :mod:`pbrlab.live.requests`'s; a file without it closes nothing. A request
    already closed, or unknown, is left alone.

    Parameters
    ----------
    conn : sqlite3.Connection
        A connection to the historian, inside the transaction that the closing belongs to.
    closes : sequence of (int, str)
        ``(id, result)`` pairs: the request's id [count] and what was done, e.g. ``"applied at k=12"``.

    Returns
    -------
    int
        Requests closed [count].
    """
    if not closes or not has_requests_table(conn):
        return 0
    now = utc_now()
    return sum(conn.execute("UPDATE requests SET done_wall = ?, result = ? WHERE id = ? AND done_wall IS NULL",
                            (now, result, operator.index(i))).rowcount for i, result in closes)


REQUEST_MAX = 2**63 - 1
"""Largest operator request id (an SQLite INTEGER PRIMARY KEY) [count]."""


def check_request_id(i: object) -> int:
    """Return ``i`` if it is an operator request id (an int in [1, :data:`REQUEST_MAX`]), else ValueError."""
    if isinstance(i, bool) or not isinstance(i, int) or not 1 <= i <= REQUEST_MAX:
        raise ValueError(f"request = {i!r} is not allowed; allowed: None or a request id, an integer in "
                         f"[1, {REQUEST_MAX}]")
    return i


def _null(x: float | None) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else x


def _nan(x: float | None) -> float:
    return math.nan if x is None else float(x)


def _check_meta(meta: Mapping[str, object], where: str = "") -> dict[str, str]:
    """The settings as JSON texts; ValueError naming a key that looks like a secret, or a bad value."""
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
            _check_meta(value, f"{name}.")
        try:
            out[key] = json.dumps(value, allow_nan=False, sort_keys=True)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"historian setting {name!r}: {exc} (allowed: str, finite numbers, lists, "
                             "dicts)") from None
    return out


def _tables(conn: sqlite3.Connection) -> set[str]:
    return {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}


def _open_checked(path: Path, *, readonly: bool) -> sqlite3.Connection:
    """A connection to the historian at ``path``, after checking it is one of this schema (nothing written)."""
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
        if version != SCHEMA_VERSION:
            raise SchemaError(f"{str(path)!r} is a pbrlab historian of schema version {version}; this pbrlab "
                              f"reads version {SCHEMA_VERSION}")
        missing = [t for t in _TABLES if t not in _tables(conn)]
        if missing:
            raise SchemaError(f"{str(path)!r} is a damaged pbrlab historian: table(s) {', '.join(missing)} missing")
    except sqlite3.DatabaseError as exc:
        conn.close()
        what = "not an SQLite database" if "not a database" in str(exc) else str(exc)
        raise SchemaError(f"{str(path)!r} is not a pbrlab historian: {what}") from None
    except BaseException:
        conn.close()
        raise
    return conn


def _tick(row: sqlite3.Row) -> TickRecord:
    d = dict(row)
    for name in _FLOAT_FIELDS:
        d[name] = _nan(d[name])
    d["diag"] = {key: _nan(v) for key, v in json.loads(d["diag"] or "{}").items()}
    return TickRecord(**d)


class RunLog:
    """A historian opened for reading (the export, a dashboard, tests); safe while a runtime writes it.

    Parameters
    ----------
    path : str or Path
        The historian file.

    Raises
    ------
    ValueError
        The file does not exist.
    SchemaError
        It is not a pbrlab historian of :data:`SCHEMA_VERSION`.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._conn = self._connect()
        self._conn.row_factory = sqlite3.Row

    def _connect(self) -> sqlite3.Connection:
        # read-write where allowed, though nothing is written: a read-only connection leaves empty -wal and
        # -shm files beside a closed historian, where the last read-write one to close removes them
        writable = os.access(self.path, os.W_OK) and os.access(self.path.parent, os.W_OK)
        return _open_checked(self.path, readonly=not writable)

    def __enter__(self) -> RunLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the file."""
        self._conn.close()

    @contextmanager
    def snapshot(self) -> Iterator[RunLog]:
        """A block in which every read sees the same committed state (a read transaction), even while a runtime writes.

        Yields
        ------
        RunLog
            This log.
        """
        self._conn.execute("BEGIN")
        try:
            yield self
        finally:
            self._conn.execute("COMMIT")

    @property
    def meta(self) -> dict[str, object]:
        """The run's settings (JSON values decoded)."""
        return {k: json.loads(v) for k, v in self._conn.execute("SELECT key, value FROM meta ORDER BY key")}

    def ticks(self) -> list[TickRecord]:
        """Every tick row (missed ones included), in order of k."""
        return [_tick(r) for r in self._conn.execute("SELECT * FROM ticks ORDER BY k")]

    def alarms(self) -> list[Alarm]:
        """Every alarm, in the order recorded."""
        return [Alarm(**{**dict(r), "t": _nan(r["t"])}) for r in
                self._conn.execute("SELECT k, t, wall, code, severity, message FROM alarms ORDER BY id")]

    def audit(self) -> list[Audit]:
        """Every audit row, in the order recorded."""
        return [Audit(**{**dict(r), "t": _nan(r["t"])}) for r in
                self._conn.execute("SELECT k, t, wall, who, action, old, new FROM audit ORDER BY id")]

    def checkpoints(self) -> dict[int, bytes]:
        """The checkpoints kept, by tick index."""
        return {r[0]: r[1] for r in self._conn.execute("SELECT k, state FROM checkpoints ORDER BY k")}

    def table(self, name: str) -> tuple[list[str], list[tuple]]:
        """Column names and rows of one table, as stored (NULL: None).

        Parameters
        ----------
        name : str
            ``"ticks"``, ``"alarms"``, ``"audit"`` or ``"meta"``.

        Returns
        -------
        tuple of (list of str, list of tuple)
            The column names and the rows, in the order recorded.
        """
        if name not in ("ticks", "alarms", "audit", "meta"):
            raise ValueError(f"unknown historian table {name!r}; allowed: ticks, alarms, audit, meta")
        cur = self._conn.execute(f"SELECT * FROM {name} ORDER BY {'key' if name == 'meta' else 'rowid'}")
        return [d[0] for d in cur.description], [tuple(r) for r in cur]

    def last(self) -> tuple[TickRecord, bytes | None] | None:
        """The last tick row (largest k, missed or not) and the checkpoint stored with it (None if none)."""
        row = self._conn.execute("SELECT * FROM ticks ORDER BY k DESC LIMIT 1").fetchone()
        if row is None:
            return None
        state = self._conn.execute("SELECT state FROM checkpoints WHERE k = ?", (row["k"],)).fetchone()
        return _tick(row), None if state is None else state[0]

    def checkpoint(self) -> tuple[TickRecord, bytes] | None:
        """The latest checkpoint and the tick that stored it (what a resume restores), or None."""
        row = self._conn.execute("SELECT ticks.*, checkpoints.state AS _state FROM checkpoints JOIN ticks "
                                 "USING (k) ORDER BY k DESC LIMIT 1").fetchone()
        if row is None:
            return None
        d = dict(row)
        state = d.pop("_state")
        return _tick(d), state


class _WriterLock:
    """The exclusive lock of one historian's writer on ``path + ".lock"`` (ValueError naming the holder)."""

    def __init__(self, db: Path) -> None:
        self.path = Path(f"{db}.lock")
        self._fd: int | None = None
        self._other = None
        if fcntl is None:
            from filelock import FileLock, Timeout

            self._other = FileLock(str(self.path), timeout=0)
            try:
                self._other.acquire()
            except Timeout:
                raise ValueError(f"historian {str(db)!r} is in use by another runtime") from None
            return
        for _ in range(5):  # bounded: another writer may unlink the file between our open and our lock
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise ValueError(f"cannot lock historian {str(db)!r}: {exc.strerror or exc}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = os.read(fd, 32).decode("ascii", "replace").strip() or "unknown"
                os.close(fd)
                raise ValueError(f"historian {str(db)!r} is in use by another runtime (pid {holder}); stop it "
                                 "first, or choose another file") from None
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # we locked a file its last writer had unlinked: take the new one
        else:
            raise ValueError(f"cannot lock historian {str(db)!r}: its lock file keeps changing")
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._fd = fd

    def release(self) -> None:
        """Release the lock (idempotent), removing the lock file first (a writer that opened it meanwhile sees
        that it locked an unlinked file, and takes a new one)."""
        if self._other is not None:
            self._other.release()  # filelock removes its file where that is safe
            self._other = None
        if self._fd is not None:
            self.path.unlink(missing_ok=True)
            os.close(self._fd)
            self._fd = None


class Historian(RunLog):
    """The historian a runtime writes: one transaction per tick, durable at each commit (see the module doc).

    Parameters
    ----------
    path : str or Path
        The SQLite file. A new one is built aside and linked into place complete, so a refused or
        failed open leaves nothing half-written.
    resume : bool
        Open an existing historian to go on writing it. Without it an existing non-empty file is
        refused (ValueError). With it a missing or empty file starts a new historian.
    meta : mapping of str to object
        The run's settings (endpoint, controller, tuning, Ts, node map, ...), JSON-encodable; the
        pbrlab version is added. On resume a changed setting is overwritten and the change is
        written as an audit row (action ``"setting"``). A key that looks like a secret
        (password, secret, token, key, credential) or a URL with a password is refused (ValueError).
    keep_checkpoints : int
        How many of the latest checkpoints to keep [count].

    Raises
    ------
    ValueError
        Refused settings, an existing file without ``resume``, a folder that does not exist.
    SchemaError
        An existing file that is not a pbrlab historian of :data:`SCHEMA_VERSION`.
    """

    def __init__(self, path: str | Path, *, resume: bool = False, meta: Mapping[str, object] | None = None,
                 keep_checkpoints: int = 1) -> None:
        if isinstance(keep_checkpoints, bool) or not isinstance(keep_checkpoints, int) or keep_checkpoints < 1:
            raise ValueError(f"keep_checkpoints must be an integer >= 1, got {keep_checkpoints!r}")
        self.keep_checkpoints = keep_checkpoints
        try:
            version = metadata.version("pbrlab")
        except metadata.PackageNotFoundError:
            version = "unknown"
        self._meta = _check_meta({**(meta or {}), "pbrlab_version": version})
        self._resume = resume
        super().__init__(path)

    def _connect(self) -> sqlite3.Connection:
        path = self.path
        if not path.parent.is_dir():
            raise ValueError(f"folder {str(path.parent)!r} of the historian does not exist")
        self._lock = _WriterLock(path)
        try:
            return self._connect_locked()
        except BaseException:
            self._lock.release()
            raise

    def close(self) -> None:
        """Close the file and release the writer's lock."""
        try:
            super().close()
        finally:
            lock = getattr(self, "_lock", None)
            if lock is not None:
                lock.release()

    def remove(self) -> None:
        """Close and delete the historian's files (the database, its WAL, its lock): a run refused before its first
        tick leaves nothing behind."""
        super().close()
        for suffix in ("", "-wal", "-shm"):
            Path(f"{self.path}{suffix}").unlink(missing_ok=True)
        self._lock.release()

    def _connect_locked(self) -> sqlite3.Connection:
        path = self.path
        exists = path.exists() and not (path.is_file() and path.stat().st_size == 0)
        if exists and not self._resume:
            raise ValueError(f"historian {str(path)!r} already exists; resume it (--resume) or choose another file")
        if not exists:
            self._create(path)
        conn = _open_checked(path, readonly=False)
        try:
            conn.execute("PRAGMA journal_mode = WAL")
            conn.execute("PRAGMA synchronous = FULL")
            if exists:
                self._merge_meta(conn)
        except BaseException:
            conn.close()
            raise
        return conn

    def _create(self, path: Path) -> None:
        """Build a new historian aside and link it into place (never over an existing non-empty file)."""
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")
        try:
            conn = sqlite3.connect(tmp, isolation_level=None)
            try:
                conn.executescript(_SCHEMA)
                conn.execute("BEGIN")
                conn.executemany("INSERT INTO meta VALUES (?, ?)",
                                 [*self._meta.items(), ("created", json.dumps(utc_now()))])
                conn.execute("COMMIT")
                conn.execute("PRAGMA journal_mode = WAL")
            finally:
                conn.close()
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
            if path.exists():  # an empty file (checked by the caller)
                os.replace(tmp, path)
            else:
                try:
                    os.link(tmp, path)  # never replaces: a file that appeared meanwhile is kept
                except FileExistsError:
                    raise ValueError(f"historian {str(path)!r} appeared while it was being created; "
                                     "nothing was replaced") from None
                except OSError:  # a file system without hard links
                    os.rename(tmp, path)
        finally:
            for leftover in (tmp, *(tmp.with_name(tmp.name + x) for x in ("-wal", "-shm", "-journal"))):
                if leftover.exists():
                    leftover.unlink()
        try:
            fd = os.open(path.parent, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError:
            pass

    def _merge_meta(self, conn: sqlite3.Connection) -> None:
        old = dict(conn.execute("SELECT key, value FROM meta"))
        changed = {k: v for k, v in self._meta.items() if old.get(k) != v}
        if not changed:
            return
        wall = utc_now()
        with _transaction(conn):
            conn.executemany("INSERT OR REPLACE INTO meta VALUES (?, ?)", changed.items())
            conn.executemany("INSERT INTO audit (k, t, wall, who, action, old, new) VALUES (?, ?, ?, ?, ?, ?, ?)",
                             [(None, None, wall, "pbrlab", f"setting:{k}", old.get(k), v) for k, v in changed.items()])

    def record(self, tick: TickRecord, *, state: bytes | None, alarms: Sequence[Alarm] = (),
               audit: Sequence[Audit] = (), applied_before: float | None = None) -> None:
        """Store one tick in ONE durable transaction: its row, the checkpoint, its alarms and audit rows.

        A tick's ``D_applied`` is what the runtime knows when it records it (the D written and accepted);
        what the pump did over [t_k, t_k+1] is known only at tick k+1, which passes it as ``applied_before``
        to correct row k in the same transaction.

        Parameters
        ----------
        tick : TickRecord
            The tick; its verdict one of :data:`VERDICTS`.
        state : bytes or None
            The controller's checkpoint after this tick (``pickle.dumps(controller)``); None keeps
            the earlier checkpoints as they are.
        alarms : sequence of Alarm
            Alarms raised at this tick.
        audit : sequence of Audit
            Actions taken at this tick.
        applied_before : float, optional
            The D the pump reports it applied over the interval before this tick [h^-1]; stored as the
            ``D_applied`` of tick k - 1 when that row is a recorded tick (not a missed one).

        Raises
        ------
        DuplicateTickError
            ``tick.k`` is already recorded.
        ValueError
            A bad field, or anything that could not be stored; nothing of the tick is stored.
        """
        if tick.verdict not in VERDICTS:
            raise ValueError(f"tick k={tick.k}: verdict {tick.verdict!r} is not one of {', '.join(VERDICTS)}")
        if tick.mode not in MODES or tick.response not in RESPONSES:
            raise ValueError(f"tick k={tick.k}: mode {tick.mode!r} / response {tick.response!r}; allowed "
                             f"{', '.join(MODES)} / {', '.join(RESPONSES)}")
        before = None
        if applied_before is not None:
            try:
                before = float(applied_before)
            except (TypeError, ValueError):
                raise ValueError(f"tick k={tick.k}: applied_before {applied_before!r} is not a number") from None
            before = before if math.isfinite(before) else None
        self._write(tick.k, [tick], state, alarms, audit, before)

    def record_missed(self, ks: Sequence[int], t: Sequence[float], reason: str, *, alarms: Sequence[Alarm] = (),
                      audit: Sequence[Audit] = ()) -> None:
        """Store ticks that did not run (an outage) as rows with the verdict ``"missed"``, in one transaction.

        Parameters
        ----------
        ks : sequence of int
            Their indices [count].
        t : sequence of float
            Their times [h].
        reason : str
            Why they were missed (e.g. ``"runtime down"``, ``"connection lost"``).
        alarms : sequence of Alarm
            Alarms to store with them.
        audit : sequence of Audit
            Audit rows to store with them.

        Raises
        ------
        DuplicateTickError
            One of ``ks`` is already recorded (none of them is stored).
        """
        if len(ks) != len(t):
            raise ValueError(f"record_missed: {len(ks)} tick indices but {len(t)} times")
        wall = utc_now()
        rows = [TickRecord(k=int(k), t=float(tk), wall=wall, verdict="missed", mode=None, response=None, reason=reason)
                for k, tk in zip(ks, t)]
        self._write(rows[0].k if rows else None, rows, None, alarms, audit)

    def add_events(self, *, alarms: Sequence[Alarm] = (), audit: Sequence[Audit] = ()) -> None:
        """Store alarms and audit rows not tied to a recorded tick (e.g. at start-up), in one transaction.

        Parameters
        ----------
        alarms : sequence of Alarm
            The alarms.
        audit : sequence of Audit
            The audit rows.
        """
        self._write(None, [], None, alarms, audit)

    def _write(self, k: int | None, ticks: Sequence[TickRecord], state: bytes | None, alarms: Sequence[Alarm],
               audit: Sequence[Audit], applied_before: float | None = None) -> None:
        conn = self._conn
        try:
            rows = [_tick_row(tk) for tk in ticks]
            k = rows[0][0] if rows else k
            alarm_rows = [(_index(a.k), _null(float(a.t)), a.wall, a.code, operator.index(a.severity), a.message)
                          for a in alarms]
            audit_rows = [(_index(a.k), _null(float(a.t)), a.wall, a.who, a.action, _null(a.old), _null(a.new))
                          for a in audit]
            closes = [(check_request_id(a.request), a.result) for a in audit if a.request is not None]
        except (TypeError, ValueError) as exc:
            raise ValueError(f"tick k={k} not recorded (nothing of it was stored): {exc}") from None
        try:
            with _transaction(conn):
                conn.executemany(f"INSERT INTO ticks ({', '.join(_TICK_FIELDS)}) VALUES "
                                 f"({', '.join('?' * len(_TICK_FIELDS))})", rows)
                if applied_before is not None and rows:
                    conn.execute("UPDATE ticks SET D_applied = ? WHERE k = ? AND verdict != 'missed'",
                                 (applied_before, rows[0][0] - 1))
                if state is not None:
                    conn.execute("INSERT INTO checkpoints (k, state) VALUES (?, ?)", (k, state))
                    conn.execute("DELETE FROM checkpoints WHERE k NOT IN (SELECT k FROM checkpoints ORDER BY k DESC "
                                 "LIMIT ?)", (self.keep_checkpoints,))
                conn.executemany("INSERT INTO alarms (k, t, wall, code, severity, message) VALUES (?, ?, ?, ?, ?, ?)",
                                 alarm_rows)
                conn.executemany("INSERT INTO audit (k, t, wall, who, action, old, new) VALUES (?, ?, ?, ?, ?, ?, ?)",
                                 audit_rows)
                close_requests(conn, closes)
        except sqlite3.IntegrityError as exc:
            if "ticks.k" in str(exc):
                ks = [r[0] for r in rows]
                dup = [j for j in ks if conn.execute("SELECT 1 FROM ticks WHERE k = ?", (j,)).fetchone()]
                dup = dup or [j for i, j in enumerate(ks) if j in ks[:i]]  # a k repeated within one call
                raise DuplicateTickError(f"tick k={dup[0]} is already in {str(self.path)!r}; a tick is recorded "
                                         "once (nothing of this one was stored)") from None
            raise ValueError(f"tick k={k} not recorded (nothing of it was stored): {exc}") from None
        except sqlite3.Error as exc:
            raise ValueError(f"tick k={k} not recorded (nothing of it was stored): {exc}") from None


_TICK_FIELDS = [f.name for f in fields(TickRecord)]
_FLOAT_FIELDS = {"t", "y", "q0", "y_ref", "y_ref_dot", "D_asked", "D_applied", "D_written"}


def _index(k: int | None) -> int | None:
    return None if k is None else operator.index(k)


def _tick_row(tk: TickRecord) -> list[object]:
    """The values of one row of ``ticks``: numbers as Python int / float (numpy's too), nan as NULL, diag as JSON."""
    d = {n: getattr(tk, n) for n in _TICK_FIELDS}
    d["k"], d["y_status"] = operator.index(tk.k), _index(tk.y_status)
    for n in _FLOAT_FIELDS:
        d[n] = _null(float(d[n]))
    d["diag"] = json.dumps({str(key): _null(float(v)) for key, v in tk.diag.items()})
    return [d[n] for n in _TICK_FIELDS]


class _transaction:
    """``BEGIN IMMEDIATE`` ... ``COMMIT``, or ``ROLLBACK`` on any exception (Ctrl-C included)."""

    def __init__(self, conn: sqlite3.Connection) -> None:
        self.conn = conn

    def __enter__(self) -> None:
        self.conn.execute("BEGIN IMMEDIATE")

    def __exit__(self, kind: type | None, *exc: object) -> None:
        if kind is None:
            self.conn.execute("COMMIT")
        elif self.conn.in_transaction:
            self.conn.execute("ROLLBACK")
