"""The virtual plant's measurements beside y: the back light G(L) and the oxygen production rate.

A reactor may carry two more sensors than the biomass probe (issue 19, item 1):

* ``light_back``: a photodiode behind the culture reads the light transmitted at the back, G(L) of eq. (5)
  [µmol m^-2 s^-1] (:func:`pbrlab.models.backlight.back_irradiance`);
* ``oxygen_rate``: an off-gas or dissolved-oxygen balance gives the oxygen production rate of the culture,
  <J_O2> X [mol m^-3 s^-1] (:meth:`pbrlab.models.TakacheModel.mean_oxygen_rate` times X).

Each reads its true value at the sampling instant t_k (the true X(t_k) and the light q0(t_k)) with a
multiplicative Gaussian noise of its own level s (a fraction of the value, defaults ``config``
``sensor.light_back`` = 0.02 and ``sensor.oxygen_rate`` = 0.05), through the one noise model of the
biomass probe, :func:`pbrlab.core.measure`: value (1 + s eps).

Randomness
----------
The draws of sensor j (its index in :data:`SENSORS`) of a run with seed ``seed`` are
``numpy.random.default_rng(numpy.random.SeedSequence(seed, spawn_key=(SPAWN_KEY, j))).standard_normal(n + 1)``
(zeros when its noise is 0): a stream of its own, apart from y's ``default_rng(seed)``, so that asking for a
sensor changes no other number of a run, and asking for one sensor or both gives it the same values.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import checks, config
from .core import measure
from .models import TakacheModel
from .models.backlight import back_irradiance, oxygen_rate_of
from .models.kernels import P_CONV
from .registry import NOISE_MAX, SEED_MAX
from .trajectory import UNITS as _COLUMN_UNITS

Array = NDArray[np.float64]

SENSORS = ("light_back", "oxygen_rate")
"""The sensors a run may ask for, in the order of their columns."""
UNITS = {s: _COLUMN_UNITS[s] for s in SENSORS}
"""Unit of each sensor's value (its trajectory column's, :data:`pbrlab.trajectory.UNITS`)."""
SPAWN_KEY = 1
"""First entry of the spawn key of the sensors' noise streams in each run's ``SeedSequence``."""


def check_sensors(sensors: Any) -> tuple[str, ...]:
    """The sensors asked for, checked, in the order of :data:`SENSORS` (``()`` for None).

    Parameters
    ----------
    sensors : sequence of str, str or None
        Names of :data:`SENSORS` (a single name may be given as a str), each at most once.

    Raises
    ------
    ValueError
        On a name that is not a sensor (naming it and the allowed ones), or a name given twice.
    TypeError
        On anything but a str or a sequence of str.
    """
    if sensors is None:
        return ()
    names = (sensors,) if isinstance(sensors, str) else sensors
    if not isinstance(names, Sequence) or not all(isinstance(s, str) for s in names):
        raise TypeError(f"sensors must be a sequence of names from {', '.join(SENSORS)}, got {checks.show(sensors)}")
    for s in names:
        if s not in SENSORS:
            raise ValueError(f"unknown sensor {s!r}; allowed: {', '.join(SENSORS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"sensors: each sensor at most once, got {', '.join(names)}")
    return tuple(s for s in SENSORS if s in names)


def check_sensor_noise(sensors: tuple[str, ...], sensor_noise: Any) -> dict[str, float]:
    """The noise level of each sensor asked for, a fraction of its value in [0, 1).

    Parameters
    ----------
    sensors : tuple of str
        The sensors asked for (:func:`check_sensors`).
    sensor_noise : mapping of str to float, or None
        Noise sd of some of them as a fraction of the value; the others (all of them for None) read
        ``config`` ``sensor.<name>``.

    Raises
    ------
    ValueError
        On a level that is negative, >= 1 or not finite, or one given for a sensor not asked for.
    TypeError
        On a level that is not a real number (bools included), or ``sensor_noise`` not a mapping.
    """
    given = {} if sensor_noise is None else sensor_noise
    if not isinstance(given, Mapping):
        raise TypeError(f"sensor_noise must be a mapping of sensor name to noise level, "
                        f"got {checks.show(sensor_noise)}")
    for name in given:
        if name not in sensors:
            raise ValueError(f"sensor_noise: {name!r} is not a sensor asked for; asked: {', '.join(sensors) or 'none'}"
                             f" (allowed: {', '.join(SENSORS)})")
    return {s: checks.noise_level(f"sensor_noise[{s!r}]", given[s] if s in given else config.get(f"sensor.{s}"))
            for s in sensors}


def true_value(name: str, X: ArrayLike, q0: ArrayLike, plant: TakacheModel | None = None) -> Array:
    """The true value a sensor reads at biomass X [kg m^-3] under the light q0 [µmol m^-2 s^-1].

    Parameters
    ----------
    name : str
        A name of :data:`SENSORS`.
    X, q0 : array_like
        Biomass [kg m^-3] and incident light [µmol m^-2 s^-1], broadcast together.
    plant : TakacheModel, optional
        The plant (Table 1 by default).

    Returns
    -------
    ndarray
        G(L) [µmol m^-2 s^-1] or <J_O2> X [mol m^-3 s^-1], shape ``broadcast(X, q0)``.
    """
    checks.choice("sensor", name, SENSORS)
    what = "a TakacheModel (the sensors read the two-flux plant)"
    plant = TakacheModel() if plant is None else checks.instance("plant", plant, TakacheModel, what)
    if name == "light_back":  # both the compiled scalars the compiled loop's sensors call (pbrlab.models.backlight)
        return np.asarray(back_irradiance(X, q0, plant), dtype=float)
    return np.asarray(oxygen_rate_of(X, q0, plant), dtype=float)


def sensor_draws(seed: int, sensors: tuple[str, ...], noise: Mapping[str, float], n: int) -> dict[str, Array]:
    """The standard normal draws of each sensor of one run, n + 1 a sensor (see the module docstring).

    Parameters
    ----------
    seed : int
        The run's seed, in [0, 2**63 - 1] (dimensionless).
    sensors : tuple of str
        The sensors asked for.
    noise : mapping of str to float
        Each sensor's level (a fraction); a level of 0 gives zeros (no draw).
    n : int
        Sample intervals of the run (a count), in [0, ``checks.SIZE_MAX``].

    Raises
    ------
    ValueError
        On an unknown sensor, a sensor without a level in ``noise``, a level outside [0, 1) or a bad n or seed.
    TypeError
        On a seed, n or level that is not an integer / a number (bools included).
    """
    seed = checks.integer("seed", seed, low=0, high=SEED_MAX)
    n = checks.integer("n", n, low=0, high=checks.SIZE_MAX)
    names = check_sensors(sensors)
    if not isinstance(noise, Mapping):
        raise TypeError(f"noise must be a mapping of sensor name to noise level, got {checks.show(noise)}")
    missing = [s for s in names if s not in noise]
    if missing:
        raise ValueError(f"noise: no level for the sensor {missing[0]!r}")
    levels = {s: checks.noise_level(f"noise[{s!r}]", noise[s]) for s in names}
    out = {}
    for s in names:
        if levels[s] > 0.0:
            ss = np.random.SeedSequence(seed, spawn_key=(SPAWN_KEY, SENSORS.index(s)))
            out[s] = np.random.default_rng(ss).standard_normal(n + 1)
        else:
            out[s] = np.zeros(n + 1)
    return out


def loop_draws(seeds: ArrayLike, levels: ArrayLike, n: int) -> tuple[Array, Array]:
    """The draws of the sensors of N runs for the compiled loop: (light_back, oxygen_rate), each (N, n+1).

    Run i's row of a sensor is its :func:`sensor_draws` stream (the same numbers ``simulate(..., sensors=...)``
    measures with); a level that is not > 0 (0: no noise, nan: not read) gives zeros, no draw.

    Parameters
    ----------
    seeds : array_like of int, shape (N,)
        The runs' seeds, in [0, 2**63 - 1].
    levels : array_like, shape (N, 2)
        Each run's noise level of light_back and oxygen_rate (fractions in [0, 1); nan: the run does not read it).
    n : int
        Sample intervals of a run (a count).
    """
    seeds = checks.integers("seeds", seeds, low=0, high=SEED_MAX)
    lv = checks.numeric("levels", levels, shape=(seeds.size, len(SENSORS)))
    n = checks.integer("n", n, low=0, high=checks.SIZE_MAX)
    out = tuple(np.zeros((seeds.size, n + 1)) for _ in SENSORS)
    for i in range(seeds.size):
        on = {s: float(lv[i, j]) for j, s in enumerate(SENSORS) if lv[i, j] > 0.0}
        for s, e in sensor_draws(int(seeds[i]), tuple(on), on, n).items():
            out[SENSORS.index(s)][i] = e
    return out  # type: ignore[return-value]


def measured(true: ArrayLike, noise: ArrayLike, eps: ArrayLike) -> Array:
    """true (1 + noise eps): the one noise model of the plant's measurements (:func:`pbrlab.core.measure`).

    Parameters
    ----------
    true : array_like
        The true values (a sensor's unit).
    noise : array_like
        The noise level, a fraction of the value in [0, 1).
    eps : array_like
        Standard normal draws; all three broadcast to one shape.

    Raises
    ------
    ValueError
        On a noise level outside [0, 1) or not finite, or shapes that do not broadcast.
    TypeError
        On entries that are not numbers (bools and strings included).
    """
    a, s, e = np.broadcast_arrays(checks.numeric("true", true), checks.noise_levels("noise", noise),
                                  checks.numeric("eps", eps))
    flat = (np.array(v, dtype=float).reshape(-1) for v in (a, s, e))  # one compiled signature: 1-D, C order
    return np.asarray(measure(*flat)).reshape(a.shape)


def measure_runs(sensors: tuple[str, ...], X: Array, q0: Array, plants: Sequence[TakacheModel],
                 noise: Mapping[str, ArrayLike], seeds: ArrayLike) -> dict[str, Array]:
    """The sensors' columns of N recorded runs: their true X (N, n+1) under the light q0 (n+1,), measured.

    Parameters
    ----------
    sensors : tuple of str
        The sensors asked for.
    X : ndarray, shape (N, n+1)
        True biomass of each run at the samples [kg m^-3].
    q0 : ndarray, shape (n+1,) or (N, n+1)
        Incident light at the samples [µmol m^-2 s^-1], shared or per run (an LED's light added).
    plants : sequence of TakacheModel
        The plant of each run (N entries).
    noise : mapping of str to array_like
        Each sensor's level (a fraction in [0, 1)): one value or one per run (N,).
    seeds : array_like of int, shape (N,)
        The runs' seeds, integers in [0, 2**63 - 1].

    Returns
    -------
    dict of str to ndarray, shape (N, n+1)
        Each sensor's readings, in its unit (:data:`UNITS`).
    """
    sensors = check_sensors(sensors)
    X = checks.numeric("X", X)
    if X.ndim != 2 or X.shape[1] < 1:
        raise ValueError(f"X must be 2-D (runs, samples) with at least one sample, got shape {X.shape}")
    N, m = X.shape
    q0 = checks.numeric("q0", q0)
    if q0.shape not in ((m,), (N, m)):
        raise ValueError(f"q0 must have shape ({m},) or ({N}, {m}) (one light for all runs or one per run), "
                         f"got {q0.shape}")
    if isinstance(plants, str | bytes) or not isinstance(plants, Sequence) or len(plants) != N:
        raise ValueError(f"plants must be a sequence of one TakacheModel per run ({N}), got {checks.show(plants)}")
    for i, p in enumerate(plants):
        checks.instance(f"plants[{i}]", p, TakacheModel, "a TakacheModel")
    seeds = checks.integers("seeds", seeds, low=0, high=SEED_MAX, shape=(N,))
    if not isinstance(noise, Mapping) or any(s not in noise for s in sensors):
        raise ValueError(f"noise must map each sensor asked for ({', '.join(sensors)}) to its level, "
                         f"got {checks.show(noise)}")
    out = {s: np.empty((N, m)) for s in sensors}
    levels = {}
    for s in sensors:
        lv = checks.noise_levels(f"noise[{s!r}]", noise[s])
        if lv.shape not in ((), (N,)):
            raise ValueError(f"noise[{s!r}] must be one level or one per run ({N}), got shape {lv.shape}")
        levels[s] = np.broadcast_to(lv, (N,))
    groups: dict[int, list[int]] = {}
    for i, p in enumerate(plants):  # the runs of one plant at once (a batch holds a few distinct plants)
        groups.setdefault(id(p), []).append(i)
    for rows in groups.values():
        r = np.asarray(rows)
        for s in sensors:
            out[s][r] = true_value(s, X[r], q0 if q0.ndim == 1 else q0[r], plants[rows[0]])
    eps = {s: np.empty((N, m)) for s in sensors}
    for i in range(N):  # one Generator per run and sensor: its own stream
        for s, e in sensor_draws(int(seeds[i]), sensors, {s: float(levels[s][i]) for s in sensors}, m - 1).items():
            eps[s][i] = e
    return {s: measured(out[s], levels[s][:, None], eps[s]) for s in sensors}


def oxygen_conversion(plant: TakacheModel | None = None) -> float:
    """The plant's conversion of <J_O2> into mu, M_x / nu_O2-X x 3600 [kg mol^-1 s h^-1] (eq. 2).

    mu [h^-1] = conversion x (oxygen rate [mol m^-3 s^-1]) / X [kg m^-3]: what the growth-rate kind needs to
    read mu off the oxygen sensor (:class:`pbrlab.control.GrowthRateController`, ``oxygen_conversion``).

    Parameters
    ----------
    plant : TakacheModel, optional
        The plant (Table 1 by default).

    Examples
    --------
    >>> round(oxygen_conversion(), 4)  # Table 1: 0.024 / 1.183 x 3600
    73.0347
    """
    plant = TakacheModel() if plant is None else checks.instance("plant", plant, TakacheModel, "a TakacheModel")
    return float(plant.packed[P_CONV])


__all__ = ["NOISE_MAX", "SENSORS", "SPAWN_KEY", "UNITS", "check_sensor_noise", "check_sensors", "loop_draws",
           "measure_runs",
           "measured", "oxygen_conversion", "sensor_draws", "true_value"]
