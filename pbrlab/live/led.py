"""The LED's part of a tick that the write's answer settles: :func:`settle_led` (see :mod:`pbrlab.live.tick`).

The LED's rules themselves (range, rate limit, hold on a bad decision) are the safety layer's
(:meth:`pbrlab.live.safety.Safety.light`); what a refused LED write leaves in force is here.
"""

from __future__ import annotations

import math
from typing import Any

from .gate import Notice

__all__ = ["settle_led"]


def settle_led(state: Any, d: Any, code: int | None) -> tuple[float, tuple[Notice, ...]]:
    """What the tick's LED write did once answered; updates ``state.led_applied``.

    A refused write (or one that could not be sent) leaves the LED at the light before, with a ``led-write-refused``
    alarm; the next tick writes its light again (the retry).

    Parameters
    ----------
    state : pbrlab.live.tick.TickState
        The state :func:`~pbrlab.live.tick.decide` updated for ``d`` (typed Any here: this module is imported by
        :mod:`pbrlab.live.tick`, which it may not import back).
    d : pbrlab.live.tick.Decision
        The tick's decision.
    code : int or None
        The answer to the write of ``d.q_led_write`` [count: an OPC UA status code] (0 accepted; presumed 0 for
        the write-ahead record); None when nothing was written.

    Returns
    -------
    tuple of (float, tuple of Notice)
        The LED light in force over [t_k, t_k+1) as known now [µmol m^-2 s^-1] (nan: no LED) and the alarms.
    """
    prior = math.nan if d.q_led_prior is None else d.q_led_prior
    if d.q_led_write is None or code is None:
        return prior, ()
    if code == 0:
        state.led_applied = d.q_led_write
        return d.q_led_write, ()
    state.led_applied = d.q_led_prior
    return prior, (Notice("led-write-refused", 700, f"light_target = {d.q_led_write:.6g} µmol m^-2 s^-1 refused "
                                                     f"(0x{code:08X}): the LED holds {prior:.6g}; written again at "
                                                     "the next tick"),)
