"""The quality gate of the live runtime: which samples the controller may see, and what D holds when it may not.

Two tiny synchronous objects, each with ``reset()`` and one ``step`` call:

* :class:`Gate` classifies one biomass sample (value, status code, age of its source timestamp).
* :class:`Hold` decides the response while no usable sample (or no usable controller output) comes;
  :func:`track` makes a controller follow the D an operator applies (manual mode).

Verdicts, checked in this order (the first that applies is the verdict)
----------------------------------------------------------------------
``bad-status``
    The status code's severity is Bad (``status >> 30`` of 2 or 3); also Uncertain (severity 1) unless
    ``accept_uncertain`` (default False: an Uncertain reading -- a sensor out of calibration, a value the
    device itself doubts -- is not fed to a controller whose estimator integrates it).
    With ``accept_uncertain`` the value goes on through the checks below and an ``uncertain`` alarm is raised.
``no-update``
    No value (nan, inf) under a status that is not Bad, or a source timestamp not newer than that of the
    previous sample (the sensor stopped publishing: the same sample read again).
``stale``
    A newer source timestamp, but older than ``stale_after`` [h] at the tick (a delayed update).
    A reading with no source timestamp cannot be judged stale (age nan passes), nor repeated.
``range``
    y outside ``y_range`` [kg m^-3] (inclusive bounds).
``stuck``
    The last ``stuck_n`` fresh values (this one included) are identical (``stuck_n`` = 0: off; the runtime's
    default, :class:`pbrlab.live.config.GateConfig`, is 3: a noisy measurement never repeats bit for bit).
``outlier``
    Hampel: \\|y - median\\| > ``hampel_k`` * 1.4826 * MAD over the previous ``hampel_window`` fresh values
    (off while the window is not full, when MAD = 0, or when ``hampel_window`` = 0). Every fresh finite
    value enters the window, outliers included, so that a true level shift is accepted after about half
    a window. The window looks back only (the median of the previous values, not a centred one): a steady
    trend puts y about (w + 1) / 2 samples of slope away from the median, and with a small MAD (little
    noise) that trips the test on a ramp that is not an outlier. It is off by default; when turned on, size
    ``hampel_k`` and ``hampel_window`` so that the plant's fastest slope over half a window stays within k
    robust standard deviations.
``good``
    None of the above.

Responses (:class:`Hold`)
-------------------------
``control``: the controller is stepped and its D used. Otherwise the controller is *not* stepped and the
response is ``hold`` -- the D applied before the gap keeps -- for at most ``hold_max`` [h] after the last
tick that controlled, then ``safe``: ``safe_D`` [h^-1] until a usable sample returns. An alarm is raised
when the verdict turns bad (code ``gate-<verdict>``), when the response turns ``safe`` (``gate-safe``),
and when control resumes (``gate-recovered``).

What the controllers make of a gap
----------------------------------
The controller is not stepped on a rejected sample, so it sees the next good one after a time gap:

* model-free (iP): a gap other than Ts restarts its window (:func:`pbrlab.control.model_free.ip_step`);
  it then returns its own last D for two samples (the window needs two intervals), then estimates F on the
  short window it has, growing back to tau.
* PI: its integral is frozen over the gap (it is not stepped); it resumes from there (no windup).
* model-based: memoryless, it resumes with the law's D for the new sample.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

from ..control import Controller, Sample
from .forecast import gate_light
from .transport import severity

VERDICTS = ("good", "bad-status", "no-update", "stale", "range", "stuck", "outlier")
RESPONSES = ("control", "hold", "safe", "manual")
HAMPEL_SCALE = 1.4826
"""MAD to standard deviation for normal data (1 / Phi^-1(3/4))."""


@dataclass(frozen=True)
class Notice:
    """An alarm raised by the gate, the hold or the safety layer (the runtime stamps k, t, wall and records it).

    Attributes
    ----------
    code : str
        Short code (``gate-stale``, ``gate-safe``, ``washout`` ...).
    severity : int
        1..1000 (OPC UA severity).
    message : str
        One line.
    """

    code: str
    severity: int
    message: str


@dataclass(frozen=True)
class Verdict:
    """The gate's verdict on one sample.

    Attributes
    ----------
    verdict : str
        One of :data:`VERDICTS`.
    y : float
        The value [kg m^-3] (nan when there was none).
    alarms : tuple of Notice
        Raised by this sample.
    """

    verdict: str
    y: float
    alarms: tuple[Notice, ...] = ()

    @property
    def usable(self) -> bool:
        """True when the controller may be stepped on this sample."""
        return self.verdict == "good"


class Gate:
    """The quality gate of one measurement (see the module docstring).

    Parameters
    ----------
    stale_after : float
        Largest age of the source timestamp at the tick [h], > 0.
    stuck_n : int
        Identical fresh values that make a stuck sensor (a count, 0 = off, else >= 2).
    hampel_window : int
        Values in the Hampel window (a count, 0 = off, else >= 3).
    hampel_k : float
        Threshold in robust standard deviations, > 0.
    y_range : tuple of float
        Plausible measurements (lo, hi) [kg m^-3].
    accept_uncertain : bool
        Whether an Uncertain status passes on to the other checks.
    """

    def __init__(self, stale_after: float, stuck_n: int = 0, hampel_window: int = 0, hampel_k: float = 3.0,
                 y_range: tuple[float, float] = (0.0, math.inf), accept_uncertain: bool = False) -> None:
        self.stale_after, self.stuck_n, self.hampel_window = stale_after, stuck_n, hampel_window
        self.hampel_k, self.y_range, self.accept_uncertain = hampel_k, y_range, accept_uncertain
        self.reset()

    def reset(self) -> None:
        """Forget the history (stuck run, Hampel window, last source time, last verdict)."""
        self._window: deque[float] = deque(maxlen=max(self.hampel_window, 1))
        self._same = 0
        self._last_value = math.nan
        self._last_source = math.nan
        self._last_verdict = "good"

    def step(self, y: float, status: int, source: float, t: float) -> Verdict:
        """Classify one sample.

        Parameters
        ----------
        y : float
            The measured value [kg m^-3] (nan: none).
        status : int
            OPC UA status code of the reading (0 = Good).
        source : float
            Its source timestamp on the run's clock [h] (nan: unknown).
        t : float
            The tick's time on the server's clock [h].
        """
        y = float(y)
        alarms: list[Notice] = []
        sev = severity(status)
        verdict = "good"
        if sev >= 2 or (sev == 1 and not self.accept_uncertain):
            verdict = "bad-status"
        elif not math.isfinite(y) or (math.isfinite(self._last_source) and math.isfinite(source)
                                      and not source > self._last_source + 1e-9):  # 1e-9 h: rounding
            verdict = "no-update"
        if sev == 1 and self.accept_uncertain:
            alarms.append(Notice("uncertain", 300, f"biomass reading Uncertain (status 0x{int(status):08X}), used"))
        if verdict == "good":
            if math.isfinite(source):
                self._last_source = source
            verdict = self._fresh(y, t - source if math.isfinite(source) else math.nan)
        if verdict != "good" and verdict != self._last_verdict:
            alarms.append(Notice(f"gate-{verdict}", 600, f"biomass sample rejected: {verdict} (y = {y:.6g}, "
                                                          f"status 0x{int(status) & 0xFFFFFFFF:08X})"))
        self._last_verdict = verdict
        return Verdict(verdict, y, tuple(alarms))

    def _fresh(self, y: float, age: float) -> str:
        """Checks of a new value: stale, range, stuck, outlier (in that order); updates the history."""
        if age > self.stale_after + 1e-9:  # 1e-9 h: the rounding of timestamps
            return "stale"
        lo, hi = self.y_range
        self._same = self._same + 1 if y == self._last_value else 1
        self._last_value = y
        window = list(self._window)
        if self.hampel_window:
            self._window.append(y)
        if not lo <= y <= hi:
            return "range"
        if self.stuck_n and self._same >= self.stuck_n:
            return "stuck"
        if self.hampel_window and len(window) == self.hampel_window:
            med = statistics.median(window)
            mad = statistics.median(abs(v - med) for v in window)
            if mad > 0 and abs(y - med) > self.hampel_k * HAMPEL_SCALE * mad:
                return "outlier"
        return "good"


def gate_sensor(value: float, status: int, age: float, stale_after: float) -> str | None:
    """Why one reading of an extra sensor (``light_back``, ``oxygen_rate``) is not used, or None when it is good.

    The same checks as the biomass's, first ones (a sensor the controller does not integrate needs no stuck or
    Hampel test): ``bad-status`` (Bad, and Uncertain too: never taken for good), ``no-update`` (no finite value),
    ``stale`` (source timestamp older than ``stale_after``).

    Parameters
    ----------
    value : float
        The reading [its unit] (nan: none).
    status : int
        Its OPC UA status code (0 = Good).
    age : float
        Age of its source timestamp at the tick [h] (nan: unknown, not judged).
    stale_after : float
        Largest age [h].

    Returns
    -------
    str or None
        A verdict of :data:`VERDICTS`, or None for a good reading.

    Examples
    --------
    >>> gate_sensor(12.5, 0, 0.0, 0.2), gate_sensor(12.5, 0x40000000, 0.0, 0.2), gate_sensor(12.5, 0, 0.3, 0.2)
    (None, 'bad-status', 'stale')
    """
    if severity(status) >= 1:
        return "bad-status"
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return "no-update"
    if age > stale_after + 1e-9:  # 1e-9 h: the rounding of timestamps
        return "stale"
    return None


def gate_sensors(raw: Mapping[str, tuple[float, int, float] | None], t: float, stale_after: float,
                 streak: dict[str, bool], last: dict[str, tuple[float, float]] | None = None,
                 ) -> tuple[dict[str, float | None], list[Notice]]:
    """The Sample's fields of the extra sensors of one tick: None unmapped, nan rejected, else the value.

    Each reading goes through :func:`gate_sensor`, then, as the biomass's gate does, a repeated sample is
    ``no-update`` (a controller that filters the reading, the oxygen route of
    :class:`~pbrlab.control.growth_rate.GrowthRateController`, would fuse it again): a source time not newer than
    that of the last reading used, or, with no source time (nan), the very value of the last reading used (a
    measurement with noise never repeats bit for bit; without this a frozen sensor with no timestamps would be
    used forever). ``light_back`` also goes through
    :func:`~pbrlab.live.forecast.gate_light` (-10..0 reads 0; lower, or above 1e6, is rejected as ``range``). A
    rejected reading raises one ``<name>-bad`` alarm at the first of a streak.

    Parameters
    ----------
    raw : mapping of str to tuple of (float, int, float) or None
        For each sensor (``light_back`` [µmol m^-2 s^-1], ``oxygen_rate`` [mol m^-3 s^-1]): its value, status code
        and source time on the run's clock [h] (nan: unknown); None: not mapped.
    t : float
        The server's clock at the tick [h].
    stale_after : float
        Largest age of a source timestamp [h].
    streak : dict of str to bool
        Whether each sensor's last reading was rejected; updated in place.
    last : dict of str to tuple of (float, float) or None
        Source time [h] (nan: unknown) and value of each sensor's last reading used; updated in place. None:
        no memory (repeats are not detected).

    Returns
    -------
    values : dict of str to float or None
        The Sample's value of each sensor.
    alarms : list of Notice
        The ``<name>-bad`` alarms raised.
    """
    out: dict[str, float | None] = {}
    alarms: list[Notice] = []
    for name, reading in raw.items():
        if reading is None:
            out[name] = None
            continue
        value, status, source = reading
        why = gate_sensor(value, status, t - source if math.isfinite(source) else math.nan, stale_after)
        seen = None if last is None else last.get(name)
        if why is None and seen is not None and (
                not source > seen[0] + 1e-9 if math.isfinite(source) and math.isfinite(seen[0])  # 1e-9 h: rounding
                else not math.isfinite(source) and value == seen[1]):
            why = "no-update"
        if why is None and last is not None:
            last[name] = (float(source), float(value))
        if why is None and name == "light_back":
            value, bad = gate_light(value)
            why = "range" if bad else None
        out[name] = float(value) if why is None else math.nan
        if why is not None and not streak.get(name):
            alarms.append(Notice(f"{name}-bad", 400, f"the {name} reading is not used: {why} (value {value!r}, "
                                                    f"status 0x{int(status) & 0xFFFFFFFF:08X}); the sample says "
                                                    "nan until a good one"[:300]))
        streak[name] = why is not None
    return out, alarms


def track(controller: Controller, sample: Sample, D: float) -> None:
    """Make ``controller`` follow D [h^-1] applied by someone else (manual mode), after it was stepped on ``sample``.

    A controller with a ``track(sample, D)`` method is asked to do it. The iP needs nothing more: it was stepped
    with u_prev = the applied D, so its estimate of F holds and its law answers the plant at the switch. The PI
    (:meth:`pbrlab.control.PIController.track`) sets its integral so that its output would be D (I = D - Kc e,
    clipped to its bounds), so that at the switch back to auto D moves only by Kc (e_new - e) + Kc Ts / Ti e_new
    -- as long as D - Kc e lies within the bounds: the PI keeps its integral there (its anti-windup), so after a
    manual stretch that drove the error far, the switch is not bumpless (``SafetyConfig.max_rate`` bounds the
    step). The model-based law has no state: at the switch it gives the law's D for the sample (bound the step
    with ``SafetyConfig.max_rate``).

    Parameters
    ----------
    controller : Controller
        The controller.
    sample : Sample
        The sample it was just stepped on.
    D : float
        The D the operator applies [h^-1].
    """
    own = getattr(controller, "track", None)
    if callable(own):
        own(sample, D)


class Hold:
    """The response while the controller cannot be used: hold D, then the safe D (see the module docstring).

    Parameters
    ----------
    hold_max : float
        Longest hold after the last tick that controlled [h], >= 0.
    safe_D : float
        Dilution rate after the hold [h^-1].
    """

    def __init__(self, hold_max: float, safe_D: float) -> None:
        self.hold_max, self.safe_D = hold_max, safe_D
        self.reset()

    def reset(self) -> None:
        """Forget the last tick that controlled (the next bad one starts the hold clock)."""
        self._t_ok = math.nan
        self._response = "control"

    def step(self, t: float, usable: bool, held: float | None,
             reason: str = "") -> tuple[str, float, tuple[Notice, ...]]:
        """The response at tick time t [h].

        Parameters
        ----------
        t : float
            Tick time [h].
        usable : bool
            True when the controller's D is used (``control``) or an operator is in charge (``manual``).
        held : float or None
            D applied before this tick [h^-1] (None: unknown, the safe D is used at once).
        reason : str
            Why the controller cannot be used (for the alarm).

        Returns
        -------
        response : str
            ``control``, ``hold`` or ``safe``.
        D : float
            The D of a hold or safe response [h^-1] (nan for ``control``).
        alarms : tuple of Notice
        """
        alarms: list[Notice] = []
        if usable:
            if self._response != "control":
                alarms.append(Notice("gate-recovered", 200, f"control resumed after {self._response}"))
            self._t_ok, self._response = t, "control"
            return "control", math.nan, tuple(alarms)
        if math.isnan(self._t_ok):
            self._t_ok = t
        if held is not None and math.isfinite(held) and t - self._t_ok <= self.hold_max + 1e-9:
            response, D = "hold", float(held)
        else:
            response, D = "safe", self.safe_D
            if self._response != "safe":
                alarms.append(Notice("gate-safe", 800, f"no usable control for {t - self._t_ok:.4g} h"
                                                      f"{' (' + reason + ')' if reason else ''}: safe D = "
                                                      f"{self.safe_D:g} h^-1"))
        self._response = response
        return response, D, tuple(alarms)
