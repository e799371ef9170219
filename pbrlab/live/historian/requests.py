"""The historian's side of the operator requests of :mod:`pbrlab.live.requests`: closing them in a tick's transaction.

Part of :mod:`pbrlab.live.historian`.
"""

from __future__ import annotations

import operator
import sqlite3
from collections.abc import Sequence

from .records import utc_now


def has_requests_table(conn: sqlite3.Connection) -> bool:
    """Whether the historian behind ``conn`` holds the ``requests`` table of :mod:`pbrlab.live.requests`.

    Parameters
    ----------
    conn : sqlite3.Connection
        A connection to the historian.
    """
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

