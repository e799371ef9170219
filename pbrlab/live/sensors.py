"""The plant's extra measurements and its light forecast, as the virtual reactor and the memory plant publish them.

:class:`PlantSensors` measures, at each sample k, two more quantities of the plant's true state (X, q0):

``light_back``
    The light transmitted at the back of the culture, G(L) [µmol m^-2 s^-1]
    (:func:`pbrlab.models.backlight.back_irradiance`): what a photodiode behind the reactor reads.
``oxygen_rate``
    The culture's oxygen production rate, <J_O2> X [mol m^-3 s^-1] (the plant's
    :meth:`~pbrlab.models.TakacheModel.mean_oxygen_rate` times X): what an off-gas or dissolved-oxygen balance
    gives.

Each has its own relative noise, ``sensor.light_back`` (2 %) and ``sensor.oxygen_rate`` (5 %) of
:mod:`pbrlab.config` by default, drawn as the biomass is (:func:`pbrlab.core.measure`: value (1 + sd eps)) from its
own stream, the one :func:`pbrlab.sensors.sensor_draws` gives ``simulate(..., sensors=...)`` for the same seed (the
true values are :func:`pbrlab.sensors.true_value`'s): the virtual reactor's readings of a run are simulate's, and
the biomass's stream is untouched, so y is bit for bit what it was without these sensors. A plant with no
light profile (the simplified model) has neither: :attr:`PlantSensors.available` is
False and the servers publish them with a Bad status (BadNotSupported).

:func:`light_forecast` is the value of the forecast node (``Reactor/Light/Forecast``): the scenario's light over
the next hours, one point per sample, as a flat Double array of 2 N numbers, the N times [h, the plant's clock]
then the N lights [µmol m^-2 s^-1] (a 2 x N matrix, row-major); the runtime reads it with
:func:`pbrlab.live.forecast.check_forecast`.
"""

from __future__ import annotations

import math

import numpy as np

from .. import checks
from ..core import measure
from ..models import GrowthModel, TakacheModel
from ..scenarios import Scenario
from ..sensors import SENSORS, check_sensor_noise, sensor_draws, true_value
from .forecast import FORECAST_REACH, MAX_FORECAST

__all__ = ["BAD_NOT_SUPPORTED", "SENSORS", "PlantSensors", "check_forecast_hours", "light_forecast"]

BAD_NOT_SUPPORTED = 0x803D0000
"""OPC UA BadNotSupported: the status of a sensor the plant does not have, or of a forecast not published."""


class PlantSensors:
    """The noisy G(L) and <J_O2> X of one plant run (see the module docstring).

    Parameters
    ----------
    plant : TakacheModel or SimplifiedModel, optional
        The plant's model; None: Table 1.
    seed : int
        The run's noise seed (dimensionless); the sensors draw as :func:`pbrlab.sensors.sensor_draws`.
    n : int
        Sample intervals of the run [count] (n + 1 draws a stream).
    light_back, oxygen_rate : float, optional
        Noise sd as a fraction of the value, in [0, 1); None: ``sensor.light_back`` / ``sensor.oxygen_rate``
        of :mod:`pbrlab.config`.
    """

    def __init__(self, plant: GrowthModel | None, seed: int, n: int, *, light_back: float | None = None,
                 oxygen_rate: float | None = None) -> None:
        self.model = plant if plant is not None else TakacheModel()
        self.available = isinstance(self.model, TakacheModel)
        seed = checks.integer("seed", seed, low=0, high=2**63 - 1)
        n = checks.integer("n", n, low=0)
        given = {name: v for name, v in (("light_back", light_back), ("oxygen_rate", oxygen_rate)) if v is not None}
        self.noise = check_sensor_noise(SENSORS, given)
        self.n = n
        self._eps = sensor_draws(seed, SENSORS, self.noise, n)

    def truth(self, X: float, q0: float) -> dict[str, float]:
        """G(L) [µmol m^-2 s^-1] and <J_O2> X [mol m^-3 s^-1] without noise (nan for a plant without them).

        Parameters
        ----------
        X : float
            Biomass [kg m^-3].
        q0 : float
            Incident light [µmol m^-2 s^-1].
        """
        if not self.available:
            return dict.fromkeys(SENSORS, math.nan)
        m = self.model
        assert isinstance(m, TakacheModel)  # available
        return {name: float(true_value(name, X, q0, m)) for name in SENSORS}

    def measure(self, k: int, X: float, q0: float) -> dict[str, float]:
        """The measurements of sample k [count] of the state (X [kg m^-3], q0 [µmol m^-2 s^-1]): truth (1 + sd eps_k).

        Parameters
        ----------
        k : int
            Sample index (a count), within [0, n].
        X : float
            Biomass [kg m^-3].
        q0 : float
            Incident light [µmol m^-2 s^-1].

        Returns
        -------
        dict of str to float
            ``light_back`` [µmol m^-2 s^-1] and ``oxygen_rate`` [mol m^-3 s^-1] (nan for a plant without them).

        Raises
        ------
        ValueError, TypeError
            k not an integer in [0, n].
        """
        k = checks.integer("k", k, low=0, high=self.n)
        return {name: float(measure(v, self.noise[name], float(self._eps[name][k])))
                for name, v in self.truth(X, q0).items()}


def check_forecast_hours(hours: float, Ts: float, name: str = "forecast") -> float:
    """`hours` checked as the reach [h] of a published forecast: in [Ts, min(FORECAST_REACH, (MAX_FORECAST - 1) Ts)].

    The bound keeps the node's points (one per Ts) within :data:`~pbrlab.live.forecast.MAX_FORECAST`, what
    :func:`~pbrlab.live.forecast.check_forecast` accepts, and its end within
    :data:`~pbrlab.live.forecast.FORECAST_REACH` h.

    Parameters
    ----------
    hours : float
        How far the forecast reaches [h].
    Ts : float
        The spacing of its points [h], > 0.
    name : str
        The argument's name in the message.

    Returns
    -------
    float

    Examples
    --------
    >>> check_forecast_hours(1e4, 0.1)
    Traceback (most recent call last):
    ...
    ValueError: forecast must be finite and >= 0.1 and <= 9999.9 h, got 10000.0
    """
    Ts = checks.positive("Ts", Ts, "h")
    return checks.real(name, hours, "h", low=Ts, high=min(FORECAST_REACH, (MAX_FORECAST - 1) * Ts))


def light_forecast(scenario: Scenario, t: float, hours: float, Ts: float) -> list[float]:
    """The forecast node's value at the sample time t: the scenario's light at t, t + Ts, ... up to t + hours.

    Parameters
    ----------
    scenario : Scenario
        The scenario the plant plays (its ``light(t)``).
    t : float
        The sample's time [h].
    hours : float
        How far the forecast reaches [h], in [Ts, min(FORECAST_REACH, (MAX_FORECAST - 1) Ts)]
        (:func:`check_forecast_hours`).
    Ts : float
        The spacing of its points [h] (the sampling period), > 0.

    Returns
    -------
    list of float
        2 N numbers: N times [h] then N lights [µmol m^-2 s^-1], N = round(hours / Ts) + 1.

    Raises
    ------
    ValueError, TypeError
        A bad argument (named).
    """
    checks.instance("scenario", scenario, Scenario, "a Scenario")
    t = checks.real("t", t, "h")
    hours = check_forecast_hours(hours, Ts, "hours")
    n = int(round(hours / Ts)) + 1
    times = t + Ts * np.arange(n)
    light = np.asarray(scenario.light(times), dtype=float) * np.ones(n)
    return [float(v) for v in np.concatenate([times, light])]
