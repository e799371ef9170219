"""The safety layer of the live runtime: what D may be written, and whether the pump does what it is told.

One tiny synchronous object, :class:`Safety`, with ``reset()`` and one ``step`` call per tick. Rules, in
the order they act on the D the controller (or the gate's hold) asks for:

1. **Rate of change** (``max_rate`` [h^-1 per h], None = off): \\|D - D_prev\\| <= max_rate Ts, D_prev the D
   applied over the last interval. Alarm ``rate-limit`` when it starts to bite.
2. **Washout guard** (``washout_X`` [kg m^-3], None = off): while a good measurement y < washout_X,
   D <= ``washout_D`` [h^-1] (default 0: no dilution, the culture regrows in batch). It overrides the rate
   limit (cutting dilution is the safe direction). Alarm ``washout`` on entry, ``washout-cleared`` on exit.
3. **Bounds** (:class:`pbrlab.control.Bounds`): D clipped to [D_min, D_max]; a non-finite D gives D_prev
   (D_min when there is none).

**Pump failure**: CurrentValue (the D the pump reports over the last interval) differs from the D written
for that interval by more than ``pump_tol`` [h^-1] on ``pump_ticks`` consecutive ticks: alarm
``pump-failure`` (once per episode; ``pump-recovered`` when they agree again). Agreement counts only on
evidence: a tick whose written D is 0 (within ``pump_tol``) -- which a pump applying a fraction of the command
meets as well -- or, while the pump disagreed, the D it then reported -- which a stuck pump meets -- neither
recovers nor breaks a run of disagreeing ticks, so one continuous fault raises one alarm, not failure,
"recovered", failure ... The runtime feeds the controller the reported D (``Sample.u_prev``), never the
one it asked for.

**The LED** (a run with ``led``, :class:`pbrlab.control.LightBounds`): :meth:`Safety.light` gives the LED light
to write from the one the controller asked (a :class:`pbrlab.control.Move`) through the LED's one saturation,
:func:`pbrlab.control.base.clip_light` (rate limit ``rate * Ts`` around the light applied over the last interval,
then the range [q_min, q_max]); alarm ``led-limit`` when it starts to bite. A bad decision -- a Move whose LED light
is not finite -- holds the last good LED light (the one applied over the last interval), with one ``led-hold``
alarm per streak; so does a tick on which the controller gave no LED light (a plain D, a hold, a safe D).

The defaults (bounds 0..0.5 h^-1 as simulate's actuator, no rate limit, no washout guard, pump check on, no LED)
leave a clean run unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..control import Bounds, LightBounds
from .gate import Notice


@dataclass(frozen=True)
class Limited:
    """The outcome of one step of the safety layer.

    Attributes
    ----------
    D : float
        The D to write [h^-1].
    rules : tuple of str
        The rules that changed it (``rate``, ``washout``, ``bounds``).
    alarms : tuple of Notice
        Raised on this tick.
    """

    D: float
    rules: tuple[str, ...] = ()
    alarms: tuple[Notice, ...] = ()


class Safety:
    """Bounds, rate limit, washout guard and pump-failure detection (see the module docstring).

    Parameters
    ----------
    bounds : Bounds
        Actuator bounds [h^-1].
    Ts : float
        Sampling period [h].
    max_rate : float or None
        Largest rate of change of D [h^-1 per h].
    washout_X : float or None
        Biomass below which dilution is cut [kg m^-3].
    washout_D : float
        Largest D while the guard is on [h^-1].
    pump_tol : float
        Tolerance between written and reported D [h^-1].
    pump_ticks : int
        Consecutive disagreeing ticks that make a pump failure (a count, >= 1).
    led : LightBounds or None
        The LED (range, rate limit); None: no LED.
    """

    def __init__(self, bounds: Bounds, Ts: float, max_rate: float | None = None, washout_X: float | None = None,
                 washout_D: float = 0.0, pump_tol: float = 1e-6, pump_ticks: int = 3,
                 led: LightBounds | None = None) -> None:
        self.bounds, self.Ts, self.max_rate = bounds, Ts, max_rate
        self.washout_X, self.washout_D = washout_X, washout_D
        self.pump_tol, self.pump_ticks = pump_tol, pump_ticks
        self.led = led
        self.reset()

    def reset(self) -> None:
        """Forget the episodes in progress (washout, rate limiting, pump disagreement, LED limit and hold)."""
        self._washout = False
        self._rate = False
        self._led_limit = False
        self._led_hold = False
        self._pump_n = 0  # ticks in a row the pump did not follow; failed while >= pump_ticks
        self._pump_off = math.nan  # the D the pump last reported while it did not follow [h^-1]

    def step(self, D: float, *, y: float, D_prev: float | None, written_prev: float | None = None,
             current: float | None = None) -> Limited:
        """The D to write for the D asked, and the pump check.

        Parameters
        ----------
        D : float
            D asked (controller, hold or safe D) [h^-1].
        y : float
            Biomass [kg m^-3] when the gate found it good, else nan (the washout guard acts on good ones only).
        D_prev : float or None
            D applied over the last interval [h^-1] (None on the first tick).
        written_prev : float or None
            D written for the last interval [h^-1] (None: nothing was written, no pump check).
        current : float or None
            D the pump reports for the last interval [h^-1] (None: not measured, no pump check).
        """
        alarms: list[Notice] = []
        rules: list[str] = []
        b = self.bounds
        D = float(D)
        if not math.isfinite(D):
            D = D_prev if D_prev is not None and math.isfinite(D_prev) else b.D_min
            rules.append("bounds")
        rate_on = False
        if self.max_rate is not None and D_prev is not None and math.isfinite(D_prev):
            step_max = self.max_rate * self.Ts
            lim = min(max(D, D_prev - step_max), D_prev + step_max)
            if lim != D:
                rules.append("rate")
                rate_on = True
                if not self._rate:
                    alarms.append(Notice("rate-limit", 300, f"D {D:.6g} h^-1 limited to {lim:.6g} h^-1 "
                                                            f"(max rate {self.max_rate:g} h^-1 per h)"))
                D = lim
        self._rate = rate_on
        if self.washout_X is not None and math.isfinite(y):
            if y < self.washout_X and not self._washout:
                alarms.append(Notice("washout", 900, f"y = {y:.6g} kg m^-3 below the washout guard "
                                                     f"{self.washout_X:g}: D <= {self.washout_D:g} h^-1"))
            elif y >= self.washout_X and self._washout:
                alarms.append(Notice("washout-cleared", 200, f"y = {y:.6g} kg m^-3 back above {self.washout_X:g}"))
            self._washout = y < self.washout_X
        if self._washout and D > self.washout_D:
            D = self.washout_D
            rules.append("washout")
        clipped = b.clip(D, b.D_min)  # D is finite here
        if clipped != D:
            rules.append("bounds")
        alarms.extend(self._pump(written_prev, current))
        return Limited(clipped, tuple(dict.fromkeys(rules)), tuple(alarms))

    def light(self, q: float, *, prev: float, asked: bool) -> Limited:
        """The LED light to write [µmol m^-2 s^-1] for the one asked (``Limited.D`` holds it).

        Parameters
        ----------
        q : float
            LED light the controller asked [µmol m^-2 s^-1]; nan: hold ``prev``.
        prev : float
            LED light applied over the last interval [µmol m^-2 s^-1] (finite).
        asked : bool
            The controller returned a Move at this tick: a non-finite ``q`` is then a bad decision (``led-hold``).
        """
        if self.led is None:
            raise ValueError("Safety.light: this safety layer has no LED (pass led=LightBounds(...))")
        alarms: list[Notice] = []
        bad = asked and not math.isfinite(q)
        if bad and not self._led_hold:
            alarms.append(Notice("led-hold", 600, f"the LED light asked is {q!r}: the last good LED light "
                                                  f"{prev:.6g} µmol m^-2 s^-1 holds"))
        self._led_hold = bad
        out = self.led.clip(q, prev, self.Ts)  # the one saturation of the LED (pbrlab.control.base.clip_light)
        limited = math.isfinite(q) and out != q
        if limited and not self._led_limit:
            b = self.led
            alarms.append(Notice("led-limit", 300, f"LED light {q:.6g} limited to {out:.6g} µmol m^-2 s^-1 (range "
                                                   f"[{b.q_min:g}, {b.q_max:g}], rate {b.rate:g} per h)"))
        self._led_limit = limited
        rules = ("led-hold",) if bad else ("led-limit",) if limited else ()
        return Limited(out, rules, tuple(alarms))

    def _pump(self, written: float | None, current: float | None) -> list[Notice]:
        if written is None or current is None or not math.isfinite(written):
            return []
        off = not (math.isfinite(current) and abs(current - written) <= self.pump_tol)
        if not off and not self._evidence(written):
            return []  # a command that a failing pump would have met too says nothing either way
        was_failed = self._pump_n >= self.pump_ticks
        self._pump_n = self._pump_n + 1 if off else 0
        if off:
            self._pump_off = current
        if off and self._pump_n == self.pump_ticks:
            return [Notice("pump-failure", 900, f"pump reports D = {current:.6g} h^-1 against {written:.6g} "
                                                f"written, {self._pump_n} ticks in a row")]
        if not off and was_failed:
            return [Notice("pump-recovered", 200, f"pump follows the command again (D = {current:.6g} h^-1)")]
        return []

    def _evidence(self, written: float) -> bool:
        """Whether the pump agreeing on ``written`` shows that it follows: not for a D of 0 (which a pump applying
        a fraction of the command meets too), nor, while it disagreed, for the D it then reported (which a stuck
        pump meets)."""
        tol = self.pump_tol
        stuck = self._pump_n > 0 and math.isfinite(self._pump_off) and abs(written - self._pump_off) <= tol
        return abs(written) > tol and not stuck
