"""What one tick read from the plant, as plain values: :class:`Readings` (the input of :func:`pbrlab.live.tick.decide`).

The async shell (:mod:`pbrlab.live.runtime`) converts the transport's readings into one; the tests of the tick
build them by hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Readings"]


@dataclass(frozen=True)
class Readings:
    """What one tick read from the plant, as plain values (the shell converts the transport's readings).

    Parameters
    ----------
    k : int
        Tick index, t = k Ts [count].
    t_clock : float
        The server's clock at the read [h].
    y : float
        Biomass [kg m^-3] (nan: none, or a Bad reading).
    status : int
        OPC UA status code of y [count: a 32-bit code] (0 = Good).
    source : float
        Source time of y on the run's clock [h] (nan: unknown).
    q0 : float
        Incident light [µmol m^-2 s^-1] (nan: none). :func:`decide` gates it
        (:func:`pbrlab.live.forecast.gate_light`): the controller's sample and the reference see -10..0 as 0
        and a bad reading as none (a ``light-bad`` alarm); the historian records the reading as read.
    reference : float
        y_ref as the reference node shows it [kg m^-3] (nan: no node, or not Good).
    reference_rate : float
        Its time derivative [kg m^-3 h^-1] (nan: none).
    current : float or None
        D the pump reports over the last interval [h^-1] (None: not measured).
    mode : str or None
        The mode the plant shows (``"auto"`` / ``"manual"``; None: no node, or not Good).
    light_back, oxygen_rate : tuple of (float, int, float) or None
        The reading of that sensor (G(L) [µmol m^-2 s^-1], <J_O2> X [mol m^-3 s^-1]): its value (nan: none),
        status code and source time on the run's clock [h] (nan: unknown); None: the sensor is not mapped (the
        Sample says None). :func:`decide` gates each (:func:`pbrlab.live.gate.gate_sensor`; light_back also
        as a light, :func:`~pbrlab.live.forecast.gate_light`): a rejected one is nan in the Sample, with one
        ``<name>-bad`` alarm per streak.
    light_forecast : object
        The value of the plant's forecast node (2 N numbers; None: not read). Used by a reference with
        ``forecast = "node"`` when :func:`~pbrlab.live.forecast.check_forecast` accepts it.
    forecast_status, forecast_source : int, float
        The forecast reading's OPC UA status code (0 = Good) and source time on the run's clock [h] (nan: unknown).
    q_led_applied : float
        The LED light the reactor reports it applied over the last interval, a Good reading of ``light_applied``
        [µmol m^-2 s^-1] (nan: none, or the run has no LED).
    """

    k: int
    t_clock: float
    y: float
    status: int
    source: float = math.nan
    q0: float = math.nan
    reference: float = math.nan
    reference_rate: float = math.nan
    current: float | None = None
    mode: str | None = None
    light_back: tuple[float, int, float] | None = None
    oxygen_rate: tuple[float, int, float] | None = None
    light_forecast: object = None
    forecast_status: int = 0
    forecast_source: float = math.nan
    q_led_applied: float = math.nan
