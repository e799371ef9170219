"""The light the live references use: the gate on a light reading and the forecast from the measured light.

:func:`gate_light` reads a light reading as a reference may use it (a little below 0 is darkness; not finite,
far below 0 or above :data:`~pbrlab.models.Q0_MAX` is bad: no reading). :class:`LightForecast` is the forecast
of ``attainable`` and ``mpc`` (:mod:`pbrlab.live.references`): the light measured up to the last tick, and
beyond it the light measured a whole number of days before once a full day has been measured; until then a
clear-sky day. It remembers two days of light, one value a tick (:data:`MAX_DAY_TICKS` bounds a day).

A plant may publish its own forecast (the ``light_forecast`` node: a Double array of 2 N numbers, N times [h, the
plant's clock] then N lights [µmol m^-2 s^-1]). :func:`check_forecast` validates one reading of it: N in
[2, :data:`MAX_FORECAST`], every number finite, the times strictly increasing, the first no later than the tick
(it covers now), the last after it (a forecast of the past is no forecast: a frozen node stops being used) and
within :data:`FORECAST_REACH` h of it, each light within [LIGHT_DARK, Q0_MAX] (-10..0 counts as 0).
:func:`read_forecast` also refuses a reading that is not Good or whose source timestamp is older than the
runtime's ``stale_after`` (a node no longer published). :meth:`LightForecast.use_node` gives a valid one to the
forecast: over its span, after the last tick measured, it replaces yesterday's light (or the clear sky); outside
its span those hold.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import checks
from ..models import Q0_MAX
from ..scenarios import DaylightProfile

__all__ = ["FORECAST_REACH", "LIGHT_DARK", "MAX_DAY_TICKS", "MAX_FORECAST", "MAX_PERIOD", "LightForecast",
           "check_forecast", "day_ticks", "gate_light", "read_forecast"]

MAX_PERIOD = 48.0
"""Longest ``[reference.clear_sky] period`` [h] (a day of the plant's light)."""
MAX_DAY_TICKS = 100_000
"""Most ticks of one ``period`` [count]: the forecast remembers two days of light, 16 bytes a tick of a day, in
memory and in every checkpoint (1.4 MB at Ts = 1 s and 24 h)."""
MAX_FORECAST = 100_000
"""Most points of a forecast node's reading [count]."""
FORECAST_REACH = 1e4
"""Farthest a forecast node's last time may lie past the tick [h]."""
LIGHT_DARK = -10.0
"""The lowest light reading [µmol m^-2 s^-1] read as darkness (0); below it a reading is bad."""


def gate_light(q0: float) -> tuple[float, bool]:
    """The light a reference uses [µmol m^-2 s^-1] of a reading q0, and whether the reading was bad.

    Parameters
    ----------
    q0 : float
        The light reading [µmol m^-2 s^-1] (nan: none).

    Returns
    -------
    (float, bool)
        q0 within [0, Q0_MAX]; 0 for q0 in [LIGHT_DARK, 0); nan (and True) for a reading that is not finite or
        lies below LIGHT_DARK or above Q0_MAX; nan (and False) for none.
    """
    if isinstance(q0, bool) or not isinstance(q0, int | float):
        return math.nan, True
    q = float(q0)
    if math.isnan(q):
        return math.nan, False
    if not math.isfinite(q) or q < LIGHT_DARK or q > Q0_MAX:
        return math.nan, True
    return max(q, 0.0), False


def check_forecast(value: object, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]] | str:
    """The (times [h], light [µmol m^-2 s^-1]) of a forecast node's reading at the tick t [h], or why it is unusable.

    Parameters
    ----------
    value : object
        The reading's value: a sequence of 2 N numbers, N times [h, the plant's clock] then N lights
        [µmol m^-2 s^-1] (see the module docstring).
    t : float
        The tick's time [h], finite.

    Returns
    -------
    tuple of ndarray, or str
        The times (N,) and the lights (N,) (-10..0 read as 0); a one-line reason when the reading is not a usable
        forecast.

    Raises
    ------
    TypeError, ValueError
        `t` is not a finite number.

    Examples
    --------
    >>> check_forecast([0.0, 1.0, 500.0, 400.0], 0.5)
    (array([0., 1.]), array([500., 400.]))
    >>> check_forecast([1.0, 0.0, 500.0, 400.0], 0.0)
    'the times are not strictly increasing'
    >>> check_forecast([0.0, 1.0, 500.0, 400.0], 50.0)
    'the times 0..1 h end by the tick t = 50 h (a forecast of the past)'
    """
    t = checks.real("t", t, "h")
    if isinstance(value, str | bytes) or not isinstance(value, list | tuple | np.ndarray):
        return f"not an array of numbers ({type(value).__name__})"
    if any(isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer) for v in value):
        return "not an array of numbers"
    a = np.asarray(value, dtype=float)
    n = a.size // 2
    if a.ndim != 1 or a.size % 2 or not 2 <= n <= MAX_FORECAST:
        return f"{a.size} numbers, not 2 N (N times, then N lights) with N in [2, {MAX_FORECAST}]"
    if not np.all(np.isfinite(a)):
        return "a number that is not finite"
    times, light = a[:n], a[n:]
    if np.any(np.diff(times) <= 0.0):
        return "the times are not strictly increasing"
    if not times[-1] > t:
        return f"the times {times[0]:.6g}..{times[-1]:.6g} h end by the tick t = {t:.6g} h (a forecast of the past)"
    if times[0] > t + 1e-6 or times[-1] > t + FORECAST_REACH:
        return (f"the times {times[0]:.6g}..{times[-1]:.6g} h do not start by the tick t = {t:.6g} h or reach past "
                f"t + {FORECAST_REACH:g} h")
    if np.any(light < LIGHT_DARK) or np.any(light > Q0_MAX):
        return f"a light outside [{LIGHT_DARK:g}, {Q0_MAX:g}] µmol m^-2 s^-1"
    return times, np.maximum(light, 0.0)


def read_forecast(value: object, status: int, t: float, source: float = math.nan,
                  stale_after: float = math.inf) -> tuple[NDArray[np.float64], NDArray[np.float64]] | str:
    """:func:`check_forecast` of a forecast node's reading, after its status and age.

    A status that is not Good is unusable, and so is a reading whose source time is older than `stale_after` at
    the tick (the node is no longer published: the runtime passes its ``stale_after``, the limit of every reading).

    Parameters
    ----------
    value : object
        The reading's value (None: no reading).
    status : int
        Its OPC UA status code (0 = Good).
    t : float
        The tick's time [h], finite.
    source : float
        The reading's source time on the run's clock [h] (nan: unknown, its age not judged).
    stale_after : float
        Largest age of the reading [h], > 0 (inf: not judged).

    Returns
    -------
    tuple of ndarray, or str
        As :func:`check_forecast`.

    Examples
    --------
    >>> read_forecast([0.0, 9.0, 500.0, 400.0], 0, 1.0, source=0.5, stale_after=0.2)
    'published at 0.5 h, 0.5 h before the tick (older than 0.2 h)'
    """
    t = checks.real("t", t, "h")
    if not (isinstance(source, float | np.floating) and math.isnan(source)):  # nan: unknown
        source = checks.real("source", source, "h")
    stale_after = checks.real("stale_after", stale_after, "h", low=0.0, low_open=True, finite=False)
    if (int(status) & 0xFFFFFFFF) >> 30:
        return f"status 0x{int(status) & 0xFFFFFFFF:08X}"
    if math.isfinite(source) and t - source > stale_after + 1e-9:  # 1e-9 h: the rounding of timestamps
        return f"published at {source:.6g} h, {t - source:.6g} h before the tick (older than {stale_after:g} h)"
    if value is None:
        return "no reading"
    return check_forecast(value, t)


def day_ticks(period: float, Ts: float) -> int:
    """The ticks of one forecast day [count]; ValueError unless Ts <= period [h] and it is <= MAX_DAY_TICKS."""
    n = round(period / Ts)
    if period < Ts * (1 - 1e-9) or n > MAX_DAY_TICKS:
        raise ValueError(f"reference.clear_sky.period must be in [Ts, {MAX_DAY_TICKS} Ts] = [{Ts:g}, "
                         f"{MAX_DAY_TICKS * Ts:g}] h (the forecast remembers two days of light, by tick), got "
                         f"{period:g} h")
    return max(1, n)


class LightForecast:
    """The light forecast q0(t) [µmol m^-2 s^-1] from the light the runtime measured (see the module docstring).

    Parameters
    ----------
    Ts : float
        Sampling period [h], > 0.
    clear_sky : DaylightProfile
        The forecast until a full day has been measured; its period [h] in [Ts, MAX_DAY_TICKS Ts].
    """

    def __init__(self, Ts: float, clear_sky: DaylightProfile) -> None:
        self.Ts = checks.positive("Ts", Ts, "h")
        self.clear_sky = checks.instance("clear_sky", clear_sky, DaylightProfile, "a DaylightProfile")
        self.period = float(clear_sky.period)
        self.day = day_ticks(self.period, self.Ts)
        self._buf = np.full(2 * self.day + 2, np.nan)  # a ring of the last two days, by tick
        self.reset()

    def reset(self) -> None:
        """Forget every measurement."""
        self._buf[:] = np.nan
        self.k_first: int | None = None
        self.k_last: int | None = None
        self.node: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None

    def use_node(self, node: tuple[NDArray[np.float64], NDArray[np.float64]] | None) -> None:
        """Use the plant's forecast (times [h], light [µmol m^-2 s^-1]) of :func:`check_forecast`; None: none."""
        self.node = node

    def record(self, k: int, q0: float) -> None:
        """Remember the light q0 [µmol m^-2 s^-1] measured at tick k [count] (nan: none; k only moves forward)."""
        if self.k_last is not None and k <= self.k_last:
            if k == self.k_last and math.isfinite(q0):
                self._buf[k % self._buf.size] = q0
            return
        n = self._buf.size
        if self.k_last is not None:  # ticks in between (missed) have no light
            for j in range(self.k_last + 1, min(k, self.k_last + 1 + n)):
                self._buf[j % n] = np.nan
        self._buf[k % n] = q0 if math.isfinite(q0) else np.nan
        self.k_first = k if self.k_first is None else self.k_first
        self.k_last = k

    @property
    def day_seen(self) -> bool:
        """Whether a full day has been measured."""
        return self.k_first is not None and self.k_last is not None and self.k_last - self.k_first >= self.day

    def _at(self, kk: NDArray[np.int64]) -> NDArray[np.float64]:
        out = np.full(kk.shape, np.nan)
        if self.k_first is None or self.k_last is None:
            return out
        ok = (kk >= self.k_first) & (kk <= self.k_last) & (kk > self.k_last - self._buf.size)
        out[ok] = self._buf[kk[ok] % self._buf.size]
        return out

    def __call__(self, t: ArrayLike) -> NDArray[np.float64]:
        """q0 at the times t [h] (any shape): measured up to the last tick, then yesterday's (or a clear sky)."""
        t = np.asarray(t, dtype=float)
        sky = np.asarray(self.clear_sky(t), dtype=float)
        if self.k_last is None:
            return sky
        t_last = self.k_last * self.Ts
        back = np.where(t > t_last + 1e-9 * self.Ts, np.ceil((t - t_last) / self.period - 1e-9), 0.0)
        if not self.day_seen:
            back = np.where(back > 0, np.inf, back)  # the future: clear sky until a day has been seen
        ts = t - np.where(np.isfinite(back), back, 0.0) * self.period
        kf = ts / self.Ts
        k0 = np.floor(kf + 1e-9).astype(np.int64)
        frac = np.clip(kf - k0, 0.0, 1.0)
        a, b = self._at(k0), self._at(k0 + 1)
        b = np.where(np.isfinite(b) & (frac > 1e-9), b, a)
        q = (1.0 - frac) * a + frac * b
        out = np.where(np.isfinite(back) & np.isfinite(q), q, sky)
        node = getattr(self, "node", None)  # a checkpoint of an older pbrlab has none
        if node is not None:
            nt, nq = node
            ahead = (t > t_last + 1e-9 * self.Ts) & (t >= nt[0]) & (t <= nt[-1])
            out = np.where(ahead, np.interp(t, nt, nq), out)
        return out


