"""The LED of a batch's runs (light as a second actuator): its run columns, checked and filled in.

A run table may give ``q_led_init``, ``q_led_min``, ``q_led_max`` [µmol m^-2 s^-1] and ``q_led_rate``
[µmol m^-2 s^-1 h^-1] (:data:`pbrlab.loop.LED_COLUMNS`). A run whose four entries are all nan (or a table without
these columns) has no LED: the light is the scenario's. A run with any of them finite has an LED; its nan entries
take the defaults of :class:`pbrlab.control.LightBounds` (``config`` ``light.q0_min``, ``light.q0_max``,
``light.q0_rate``; q_led_init: q_led_min), and the four obey its rules (0 <= min < max, rate > 0,
min <= init <= max).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import checks, config
from ..loop import LED_COLUMNS

UNITS = {"q_led_init": "µmol m^-2 s^-1", "q_led_min": "µmol m^-2 s^-1", "q_led_max": "µmol m^-2 s^-1",
         "q_led_rate": "µmol m^-2 s^-1 h^-1"}
"""Unit of each LED column."""


def _bad(name: str, v: NDArray[np.float64], ok: NDArray[np.bool_], rule: str) -> None:
    if not np.all(ok):
        raise ValueError(f"run column {name!r}: {float(v[~ok][0])!r} is not allowed; {rule}")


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
    given = {k: checks.numeric(f"run column {k!r}", runs[k]).reshape(-1).copy() for k in LED_COLUMNS if k in runs}
    if not given:
        return rest, None, {}
    for k, v in given.items():
        if v.size != N:
            raise ValueError(f"run column {k!r} must be 1-D with one entry per run ({N}), got {v.size}")
    cols = {k: given.get(k, np.full(N, np.nan)) for k in LED_COLUMNS}
    led = np.stack([cols[k] for k in LED_COLUMNS], axis=1)
    on = np.isfinite(led).any(axis=1)
    init, lo, hi, rate = (led[:, j] for j in range(4))
    lo[on & np.isnan(lo)] = config.get("light.q0_min")
    hi[on & np.isnan(hi)] = config.get("light.q0_max")
    rate[on & np.isnan(rate)] = config.get("light.q0_rate")
    init[on & np.isnan(init)] = lo[on & np.isnan(init)]
    _bad("q_led_min", lo[on], np.isfinite(lo[on]) & (lo[on] >= 0.0), "0 <= q_led_min < q_led_max, finite")
    _bad("q_led_max", hi[on], np.isfinite(hi[on]) & (hi[on] > lo[on]), "q_led_max > q_led_min, finite")
    _bad("q_led_rate", rate[on], np.isfinite(rate[on]) & (rate[on] > 0.0), "q_led_rate > 0, finite")
    _bad("q_led_init", init[on], (init[on] >= lo[on]) & (init[on] <= hi[on]), "q_led_min <= q_led_init <= q_led_max")
    return rest, (led if on.any() else None), {k: led[:, j] for j, k in enumerate(LED_COLUMNS)}


__all__ = ["UNITS", "split_led"]
