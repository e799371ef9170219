"""Writing a historian: :class:`Historian`, one durable transaction per tick, one writer at a time (its lock).

Part of :mod:`pbrlab.live.historian`.
"""

from __future__ import annotations

import contextlib
import json
import math
import operator
import os
import secrets
import sqlite3
from collections.abc import Iterator, Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import cast

from ..gate import RESPONSES
from .reader import RunLog
from .records import (
    MODES,
    TICK_FIELDS,
    VERDICTS,
    Alarm,
    Audit,
    TickRecord,
    before_reading,
    check_meta,
    check_request_id,
    sql_index,
    sql_null,
    tick_row,
    utc_now,
)
from .requests import close_requests
from .schema import SCHEMA, open_checked, transaction, upgrade

try:
    import fcntl
except ImportError:  # Windows: filelock's lock (no pid in the message)
    fcntl = None  # type: ignore[assignment]

class DuplicateTickError(ValueError):
    """A tick index already in the historian (nothing of the refused tick is stored)."""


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
        refused (ValueError). With it a missing or empty file starts a new historian; one of an older schema
        is upgraded (audited) in the first write's transaction (a resume refused before it leaves it as it was).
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
        self._meta = check_meta({**(meta or {}), "pbrlab_version": version})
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
        tick leaves nothing behind -- and a file that was empty when it was opened is left empty, as found (with
        its permission bits)."""
        super().close()
        for suffix in ("", "-wal", "-shm"):
            Path(f"{self.path}{suffix}").unlink(missing_ok=True)
        if self._empty_mode is not None:
            os.close(os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, self._empty_mode))
            os.chmod(self.path, self._empty_mode)
        self._lock.release()

    def _connect_locked(self) -> sqlite3.Connection:
        path = self.path
        exists = path.exists() and not (path.is_file() and path.stat().st_size == 0)
        self._empty_mode = path.stat().st_mode & 0o7777 if path.exists() and not exists else None
        if exists and not self._resume:
            raise ValueError(f"historian {str(path)!r} already exists; resume it (--resume) or choose another file")
        if not exists:
            self._create(path)
        conn = open_checked(path, readonly=False)
        try:
            conn.execute("PRAGMA journal_mode = WAL")
            conn.execute("PRAGMA synchronous = FULL")
            self._pending = exists  # the schema upgrade waits for the first write (_transaction)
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
                conn.executescript(SCHEMA)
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
        with transaction(conn):
            conn.executemany("INSERT OR REPLACE INTO meta VALUES (?, ?)", changed.items())
            conn.executemany("INSERT INTO audit (k, t, wall, who, action, old, new) VALUES (?, ?, ?, ?, ?, ?, ?)",
                             [(None, None, wall, "pbrlab", f"setting:{k}", old.get(k), v) for k, v in changed.items()])

    @contextlib.contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        """One write transaction; the first to a resumed file of an older schema upgrades it (and audits that) within
        it: a resume refused before its first tick leaves the file as it was, a kill leaves both or neither."""
        conn = self._conn
        with transaction(conn):
            if self._pending:
                upgrade(conn, within=True, audit_wall=utc_now())
            yield conn
        self._pending = False

    def record(self, tick: TickRecord, *, state: bytes | None, alarms: Sequence[Alarm] = (),
               audit: Sequence[Audit] = (), applied_before: float | None = None,
               led_before: float | None = None) -> None:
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
        led_before : float, optional
            The LED light the LED reports it applied over the interval before this tick [µmol m^-2 s^-1]
            (the ``light_applied`` node); stored as the ``q_led_applied`` of tick k - 1 likewise.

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
        self._write(tick.k, [tick], state, alarms, audit, before_reading(tick.k, "applied_before", applied_before),
                    before_reading(tick.k, "led_before", led_before))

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

    def settle(self, k: int, *, D_applied: float | None = None, missed: str | None = None,
               alarms: Sequence[Alarm] = (), q_led_applied: float | None = None) -> None:
        """Settle tick ``k``, recorded write-ahead, once the pump answered its command; one transaction.

        Parameters
        ----------
        k : int
            The tick [count].
        D_applied : float, optional
            The D applied over its interval [h^-1] (its write was refused: the D before).
        missed : str, optional
            Its command was never sent (a link that came back past its interval): the row becomes a missed one
            with this reason, as :meth:`record_missed` writes it (its checkpoint is kept: the controller was
            stepped on its sample).
        alarms : sequence of Alarm
            Alarms to store with it.
        q_led_applied : float, optional
            The LED light in force over its interval [µmol m^-2 s^-1] (its LED write was refused: the one before).
        """
        k = operator.index(k)
        before = None if D_applied is None or not math.isfinite(float(D_applied)) else float(D_applied)
        led = None if q_led_applied is None or not math.isfinite(float(q_led_applied)) else float(q_led_applied)
        try:
            rows = _alarm_rows(alarms)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"tick k={k} not settled (nothing of it was stored): {exc}") from None
        try:
            with self._transaction():
                if missed is not None:
                    row = tick_row(TickRecord(k=k, t=0.0, wall=utc_now(), verdict="missed", mode=None,
                                               response=None, reason=str(missed)))
                    keep = ("k", "t")
                    sets = [n for n in TICK_FIELDS if n not in keep]
                    self._conn.execute(f"UPDATE ticks SET {', '.join(f'{n} = ?' for n in sets)} WHERE k = ?",
                                       [v for n, v in zip(TICK_FIELDS, row) if n not in keep] + [k])
                elif D_applied is not None:
                    self._conn.execute("UPDATE ticks SET D_applied = ? WHERE k = ? AND verdict != 'missed'",
                                       (before, k))
                if missed is None and q_led_applied is not None:
                    self._conn.execute("UPDATE ticks SET q_led_applied = ? WHERE k = ? AND verdict != 'missed'",
                                       (led, k))
                self._conn.executemany("INSERT INTO alarms (k, t, wall, code, severity, message) "
                                       "VALUES (?, ?, ?, ?, ?, ?)", rows)
        except sqlite3.Error as exc:
            raise ValueError(f"tick k={k} not settled (nothing of it was stored): {exc}") from None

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
               audit: Sequence[Audit], applied_before: float | None = None,
               led_before: float | None = None) -> None:
        conn = self._conn
        try:
            rows = [tick_row(tk) for tk in ticks]
            k = cast(int, rows[0][0]) if rows else k
            alarm_rows = _alarm_rows(alarms)
            audit_rows = [(sql_index(a.k), sql_null(float(a.t)), a.wall, a.who, a.action, sql_null(a.old),
                           sql_null(a.new)) for a in audit]
            closes = [(check_request_id(a.request), a.result) for a in audit if a.request is not None]
        except (TypeError, ValueError) as exc:
            raise ValueError(f"tick k={k} not recorded (nothing of it was stored): {exc}") from None
        try:
            with self._transaction():
                conn.executemany(f"INSERT INTO ticks ({', '.join(TICK_FIELDS)}) VALUES "
                                 f"({', '.join('?' * len(TICK_FIELDS))})", rows)
                if applied_before is not None and rows:
                    conn.execute("UPDATE ticks SET D_applied = ? WHERE k = ? AND verdict != 'missed'",
                                 (applied_before, cast(int, rows[0][0]) - 1))
                if led_before is not None and rows:
                    conn.execute("UPDATE ticks SET q_led_applied = ? WHERE k = ? AND verdict != 'missed'",
                                 (led_before, cast(int, rows[0][0]) - 1))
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


def _alarm_rows(alarms: Sequence[Alarm]) -> list[tuple]:
    """The rows of ``alarms`` in the ``alarms`` table (TypeError or ValueError for a bad field)."""
    return [(sql_index(a.k), sql_null(float(a.t)), a.wall, a.code, operator.index(a.severity), a.message)
            for a in alarms]
