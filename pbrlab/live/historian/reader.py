"""Reading a historian: :class:`RunLog` (the export, the dashboard, tests), safe while a runtime writes.

Part of :mod:`pbrlab.live.historian`.
"""

from __future__ import annotations

import json
import os
import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .records import Alarm, Audit, TickRecord, sql_nan, tick_of_row
from .schema import open_checked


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
        return open_checked(self.path, readonly=not writable)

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
    def schema_version(self) -> int:
        """The file's schema version (``PRAGMA user_version``: 1 or :data:`SCHEMA_VERSION`)."""
        return int(self._conn.execute("PRAGMA user_version").fetchone()[0])

    @property
    def meta(self) -> dict[str, object]:
        """The run's settings (JSON values decoded)."""
        return {k: json.loads(v) for k, v in self._conn.execute("SELECT key, value FROM meta ORDER BY key")}

    def ticks(self) -> list[TickRecord]:
        """Every tick row (missed ones included), in order of k."""
        return [tick_of_row(r) for r in self._conn.execute("SELECT * FROM ticks ORDER BY k")]

    def alarms(self) -> list[Alarm]:
        """Every alarm, in the order recorded."""
        return [Alarm(**{**dict(r), "t": sql_nan(r["t"])}) for r in
                self._conn.execute("SELECT k, t, wall, code, severity, message FROM alarms ORDER BY id")]

    def audit(self) -> list[Audit]:
        """Every audit row, in the order recorded."""
        return [Audit(**{**dict(r), "t": sql_nan(r["t"])}) for r in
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
        return tick_of_row(row), None if state is None else state[0]

    def checkpoint(self) -> tuple[TickRecord, bytes] | None:
        """The latest checkpoint and the tick that stored it (what a resume restores), or None."""
        row = self._conn.execute("SELECT ticks.*, checkpoints.state AS _state FROM checkpoints JOIN ticks "
                                 "USING (k) ORDER BY k DESC LIMIT 1").fetchone()
        if row is None:
            return None
        d = dict(row)
        state = d.pop("_state")
        return tick_of_row(d), state

