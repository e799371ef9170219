"""The sensors of a batch (:mod:`pbrlab.sensors`): their run columns, and their readings of the recorded runs.

``simulate_batch(..., sensors=("light_back", "oxygen_rate"), record=True)`` measures, after the compiled loop,
the recorded true X of each run under the light q0 at every sample, with each run's own noise streams
(:func:`pbrlab.sensors.sensor_draws`, apart from y's): the numbers of ``simulate`` with the same sensors, seed
and plant. A run column ``sensor.<name>`` sets a sensor's noise level run by run (a fraction of the value,
default ``config`` ``sensor.<name>``).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import checks
from ..models import PlantParams, TakacheModel
from ..sensors import SENSORS, check_sensor_noise, measure_runs

PREFIX = "sensor."
"""Run columns of the sensors' noise levels: ``sensor.light_back``, ``sensor.oxygen_rate``."""


def split_columns(runs: Mapping[str, ArrayLike], sensors: tuple[str, ...],
                  N: int) -> tuple[dict[str, ArrayLike], dict[str, np.ndarray]]:
    """(the run table without its ``sensor.*`` columns, each sensor's noise column (N,), checked).

    Parameters
    ----------
    runs : mapping of str to array_like
        The run table.
    sensors : tuple of str
        The sensors asked for (:func:`pbrlab.sensors.check_sensors`).
    N : int
        Runs (a count).

    Raises
    ------
    ValueError
        On a ``sensor.*`` column of a sensor not asked for, or a level that is not in [0, 1) and finite.
    TypeError
        On a level that is not a number (bools and strings included).
    """
    rest = {k: v for k, v in runs.items() if not k.startswith(PREFIX)}
    given = {k[len(PREFIX):]: v for k, v in runs.items() if k.startswith(PREFIX)}
    for name in given:
        if name not in sensors:
            allowed = ", ".join(PREFIX + s for s in sensors) or "none (no sensor asked for)"
            raise ValueError(f"run column {PREFIX + name!r} is not a sensor asked for (sensors: "
                             f"{', '.join(SENSORS)}); allowed here: {allowed}")
    levels = check_sensor_noise(sensors, None)  # the defaults
    out = {}
    for s in sensors:
        if s not in given:
            out[s] = np.broadcast_to(np.float64(levels[s]), (N,))
            continue
        out[s] = checks.noise_levels(f"run column {PREFIX + s!r}", given[s], shape=(N,)).copy()
    return rest, out


def readings(sensors: tuple[str, ...], X: NDArray[np.float64], q0: NDArray[np.float64],
             columns: Mapping[str, np.ndarray], plant_fields: tuple[str, ...],
             plant_of: np.ndarray) -> dict[str, NDArray[np.float64]]:
    """Each sensor's readings (N, n+1) of the recorded runs (true X (N, n+1) under the light q0 (n+1,)).

    Parameters
    ----------
    sensors : tuple of str
        The sensors asked for.
    X : ndarray, shape (N, n+1)
        True biomass [kg m^-3].
    q0 : ndarray, shape (n+1,) or (N, n+1)
        Incident light [µmol m^-2 s^-1] (per run with an LED).
    columns : mapping of str to ndarray
        The filled-in run table (``seed``, ``plant.<field>``, ``sensor.<name>``).
    plant_fields : tuple of str
        The fields of :class:`~pbrlab.models.PlantParams`.
    plant_of : ndarray of int, shape (N,)
        The distinct plant of each run.
    """
    N = X.shape[0]
    models: dict[int, TakacheModel] = {}
    for m in np.unique(plant_of):
        i = int(np.nonzero(plant_of == m)[0][0])
        models[int(m)] = TakacheModel(PlantParams(**{k: float(columns[f"plant.{k}"][i]) for k in plant_fields}))
    plants = [models[int(m)] for m in plant_of]
    return measure_runs(sensors, X, q0, plants, {s: columns[PREFIX + s] for s in sensors},
                        np.asarray(columns["seed"]).reshape(N))


__all__ = ["PREFIX", "readings", "split_columns"]
