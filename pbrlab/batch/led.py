"""The LED of a batch's runs (light as a second actuator): its run columns, checked and filled in.

A run table may give ``q_led_init``, ``q_led_min``, ``q_led_max`` [µmol m^-2 s^-1] and ``q_led_rate``
[µmol m^-2 s^-1 h^-1] (:data:`pbrlab.loop.LED_COLUMNS`). A run whose four entries are all nan (or a table without
these columns) has no LED: the light is the scenario's. A run with any of them finite has an LED; its nan entries
take the defaults of :class:`pbrlab.control.LightBounds` (``config`` ``light.q0_min``, ``light.q0_max``,
``light.q0_rate``; q_led_init: q_led_min), and the four obey its rules (:meth:`~pbrlab.control.LightBounds.check`:
0 <= min < max <= Q0_MAX, rate > 0, min <= init <= max, all finite; only nan means "not given").
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import checks
from ..control import LightBounds
from ..loop import LED_COLUMNS

UNITS = {"q_led_init": "µmol m^-2 s^-1", "q_led_min": "µmol m^-2 s^-1", "q_led_max": "µmol m^-2 s^-1",
         "q_led_rate": "µmol m^-2 s^-1 h^-1"}
"""Unit of each LED column."""


def split_led(runs: Mapping[str, ArrayLike], N: int) -> tuple[dict[str, ArrayLike], NDArray[np.float64] | None,
                                                               dict[str, np.ndarray]]:
    """(the run table without its LED columns, the LED of each run (N, 4) or None when none has one, the columns).

    Parameters
    ----------
    runs : mapping of str to array_like
        The run table.
    N : int
        Runs (a count).

    Raises
    ------
    ValueError
        On an LED whose entries break the rules of :class:`~pbrlab.control.LightBounds` (naming the column),
        or a column not of N entries.
    TypeError
        On entries that are not numbers (bools and strings included).
    """
    rest = {k: v for k, v in runs.items() if k not in LED_COLUMNS}
    given = {k: checks.numeric(f"run column {k!r}", runs[k]) for k in LED_COLUMNS if k in runs}
    if not given:
        return rest, None, {}
    for k, v in given.items():
        if v.shape != (N,):
            raise ValueError(f"run column {k!r} must be 1-D with one entry per run ({N}), got shape {v.shape}")
    led = np.stack([np.asarray(given[k], dtype=float) if k in given else np.full(N, np.nan) for k in LED_COLUMNS],
                   axis=1)
    on = ~np.isnan(led).all(axis=1)  # only nan means "not given": an infinity is refused below
    order = [LED_COLUMNS.index(f"q_led_{f.removeprefix('q_')}") for f in LightBounds.FIELDS]
    n0, n1, n2, n3 = (f"run column {LED_COLUMNS[j]!r}" for j in order)
    names = (n0, n1, n2, n3)
    for i in np.flatnonzero(on):
        q_min, q_max, rate, q_init = (None if math.isnan(x) else x for x in led[i, order].tolist())
        led[i, order] = LightBounds.check(q_min, q_max, rate, q_init, names=names)
    return rest, (led if on.any() else None), {k: led[:, j] for j, k in enumerate(LED_COLUMNS)}


__all__ = ["UNITS", "split_led"]
