"""What the live runtime needs of a historian (:class:`HistorianProtocol`), whatever stores it.

Part of :mod:`pbrlab.live.historian`; :class:`pbrlab.live.historian.Historian` (SQLite) is the one here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

from .records import Alarm, Audit, TickRecord


@runtime_checkable
class HistorianProtocol(Protocol):
    """The historian of :func:`pbrlab.live.runtime.run`: where ticks, checkpoints, alarms and audit rows go.

    Every call that stores is one durable transaction: all of it is stored or none.
    """

    def last(self) -> tuple[TickRecord, bytes | None] | None:
        """The last tick row (largest k, missed or not) and the checkpoint stored with it, or None."""
        ...

    def checkpoint(self) -> tuple[TickRecord, bytes] | None:
        """The latest checkpoint and the tick that stored it (what a resume restores), or None."""
        ...

    def record(self, tick: TickRecord, *, state: bytes | None, alarms: Sequence[Alarm] = (),
               audit: Sequence[Audit] = (), applied_before: float | None = None,
               led_before: float | None = None) -> None:
        """Store one tick.

        Parameters
        ----------
        tick : TickRecord
            The tick's row.
        state : bytes or None
            The controller's checkpoint after it (None: keep the earlier ones).
        alarms : sequence of Alarm
            Alarms raised at it.
        audit : sequence of Audit
            Actions taken at it.
        applied_before : float, optional
            The D the pump reports over the interval before it [h^-1] (the D_applied of tick k - 1).
        led_before : float, optional
            The LED light the LED reports over the interval before it [µmol m^-2 s^-1] (the q_led_applied of
            tick k - 1).
        """
        ...

    def record_missed(self, ks: Sequence[int], t: Sequence[float], reason: str, *, alarms: Sequence[Alarm] = (),
                      audit: Sequence[Audit] = ()) -> None:
        """Store ticks that did not run.

        Parameters
        ----------
        ks : sequence of int
            Their indices [count].
        t : sequence of float
            Their times [h].
        reason : str
            Why they were missed.
        alarms : sequence of Alarm
            Alarms to store with them.
        audit : sequence of Audit
            Audit rows to store with them.
        """
        ...

    def settle(self, k: int, *, D_applied: float | None = None, missed: str | None = None,
               alarms: Sequence[Alarm] = (), q_led_applied: float | None = None) -> None:
        """Settle tick ``k``, recorded write-ahead, once the pump answered its command.

        Parameters
        ----------
        k : int
            The tick [count].
        D_applied : float, optional
            The D applied over its interval [h^-1].
        missed : str, optional
            Its command was never sent: the row becomes a missed one, with this reason.
        alarms : sequence of Alarm
            Alarms to store with it.
        q_led_applied : float, optional
            The LED light in force over its interval [µmol m^-2 s^-1] (a refused LED write: the one before).
        """
        ...

    def add_events(self, *, alarms: Sequence[Alarm] = (), audit: Sequence[Audit] = ()) -> None:
        """Store alarms and audit rows not tied to a recorded tick.

        Parameters
        ----------
        alarms : sequence of Alarm
            The alarms.
        audit : sequence of Audit
            The audit rows.
        """
        ...
