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

Layout
------
One concern per module: :mod:`.records` (the tick, alarm and audit records and their row form),
:mod:`.schema` (the file format, the check that a file is an undamaged historian of this schema,
transactions), :mod:`.writer` (:class:`Historian` and its lock), :mod:`.reader` (:class:`RunLog`),
:mod:`.requests` (closing operator requests in a tick's transaction) and :mod:`.protocol`
(:class:`HistorianProtocol`, what the runtime needs of a historian).
"""

from __future__ import annotations

from .protocol import HistorianProtocol
from .reader import RunLog
from .records import MODES, REQUEST_MAX, VERDICTS, Alarm, Audit, TickRecord, check_request_id, utc_now
from .requests import close_requests, has_requests_table
from .schema import APPLICATION_ID, SCHEMA_VERSION, SchemaError, open_checked, transaction
from .writer import DuplicateTickError, Historian

__all__ = ["APPLICATION_ID", "MODES", "REQUEST_MAX", "SCHEMA_VERSION", "VERDICTS", "Alarm", "Audit",
           "DuplicateTickError", "Historian", "HistorianProtocol", "RunLog", "SchemaError", "TickRecord",
           "check_request_id", "close_requests", "has_requests_table", "open_checked", "transaction", "utc_now"]
