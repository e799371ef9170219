"""The figures of an LED (light as a second actuator): its mean light and the electricity it drew over a run.

``q_led_mean`` [µmol m^-2 s^-1] and ``led_energy`` [kWh m^-2] of :data:`pbrlab.metrics.RUN_FIGURES`, from the
integral of a run's LED light (:func:`led_integral` over a trajectory, the compiled loop's own sum in a batch).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray


def led_integral(q_led: NDArray, Ts: float) -> float:
    """int q_led dt [µmol m^-2 s^-1 h] of an LED light (n+1,) held over n intervals of Ts [h] (the last entry is not
    applied), summed in order as the compiled loop sums it (the same bits)."""
    return float(np.cumsum(np.asarray(q_led, dtype=float)[:-1])[-1] * Ts) if np.size(q_led) > 1 else 0.0


def led_figures(integral: NDArray, duration: float) -> tuple[NDArray, NDArray]:
    """(q_led_mean [µmol m^-2 s^-1], led_energy [kWh m^-2]) from the runs' LED integrals [µmol m^-2 s^-1 h] (N,)
    (nan: no LED) over ``duration`` [h]: the energy is :meth:`pbrlab.light_value.Prices.power` [W m^-2] x h / 1000."""
    from .light_value import Prices  # (only with an LED: the economics of light load nothing before)

    a = np.asarray(integral, dtype=float)
    energy, lit = np.full(a.shape, math.nan), np.isfinite(a)
    if lit.any():
        energy[lit] = Prices().power(a[lit]) / 1000.0
    return a / duration, energy


__all__ = ["led_figures", "led_integral"]
