"""An in-memory plant and Transport, in lockstep: the live runtime's test double (no network, no wall clock).

:class:`MemoryPlant` is the plant of :func:`pbrlab.simulate.simulate` (:class:`pbrlab.simulate.PlantStepper`:
same grid, RK4, noise stream and pump clip) published the way the virtual reactor publishes it: every value
of sample k with the source timestamp ``epoch + t_k``, and ``finished`` 1.0 once the horizon is reached (0.0
before; an OPC UA client reads the virtual reactor's Boolean Reactor/Finished as these numbers). It advances
one interval as soon as the command for sample k arrives (lockstep), or, when none came, as soon as a client
waits for the next sample (the deadline of the virtual reactor, with no wall time): the D in force then holds.

:class:`MemoryTransport` implements :class:`pbrlab.live.transport.Transport` over it, with hooks that make
faults on demand: readings rewritten per tick (``tamper``), a pump that does something else (``pump``), a
clock that jumps (:meth:`MemoryPlant.jump`), a link that drops (:meth:`MemoryTransport.drop`), and an operator
on the plant's side (:meth:`MemoryPlant.operate`).

Examples
--------
>>> import asyncio
>>> from pbrlab import get_scenario
>>> t = MemoryTransport(MemoryPlant(get_scenario("light-step"), seed=0))
>>> asyncio.run(t.connect()); r = asyncio.run(t.read(["clock", "biomass"]))
>>> r["clock"].value, round(r["biomass"].value, 4)   # h, kg m^-3
(0.0, 0.1702)
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Iterable, Sequence
from datetime import UTC, datetime, timedelta
from typing import cast

from ..control import Bounds, LightBounds
from ..scenarios import Scenario
from ..simulate import PlantStepper
from .nodes import NAMES, SENSORS
from .sensors import BAD_NOT_SUPPORTED, PlantSensors, check_forecast_hours, light_forecast
from .transport import ConnectionLost, Reading

__all__ = ["EPOCH", "MemoryPlant", "MemoryTransport", "NAMES", "BAD_OUT_OF_RANGE", "BAD_TYPE_MISMATCH"]

EPOCH = datetime(2026, 1, 1, tzinfo=UTC)
"""Source time of t = 0 (UTC)."""
BAD_OUT_OF_RANGE = 0x803C0000
BAD_TYPE_MISMATCH = 0x80740000
BAD_WAITING = 0x80320000
"""BadWaitingForInitialData: d_current before any interval ran."""


class MemoryPlant:
    """The plant of simulate, one interval per command (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        Light, reference, X0 and horizon.
    noise, seed, Ts, bounds, plant, n_sub
        As :class:`pbrlab.simulate.PlantStepper` (noise a fraction of X, Ts [h], bounds [h^-1]).
    epoch : datetime
        Source time of t = 0 (UTC, aware).
    forecast : float, optional
        Publish the scenario's light over the next ``forecast`` h as ``light_forecast``
        (:func:`pbrlab.live.sensors.light_forecast`) [h]; None: it reads BadNotSupported.
    led : LightBounds, optional
        The reactor's LED (:class:`pbrlab.control.LightBounds`): ``light_target`` is writable within its range, the
        light in force is added to the scenario's (ambient) one through the LED's rate limit and range (the plant
        of ``simulate(..., led=)``), ``light_applied`` reads the LED light applied over the last interval and
        ``light`` the incident light. None: both LED nodes read BadNotSupported.
    """

    def __init__(self, scenario: Scenario, *, noise: float = 0.01, seed: int = 0, Ts: float = 0.1,
                 bounds: Bounds | None = None, plant=None, n_sub: int | None = None,
                 epoch: datetime = EPOCH, forecast: float | None = None, led: LightBounds | None = None) -> None:
        self.stepper = PlantStepper(scenario, plant=plant, noise=noise, seed=seed, Ts=Ts, bounds=bounds,
                                    n_sub=n_sub, led=led)
        self.led = led
        self.q_led = math.nan  # the LED light in force (the last accepted light_target); nan: none (hold)
        self.scenario = scenario
        self.forecast = None if forecast is None else check_forecast_hours(forecast, self.stepper.Ts)
        self.sensors = PlantSensors(plant, seed, len(self.stepper.case.t) - 1)
        self.bounds = bounds if bounds is not None else Bounds()
        self.epoch = epoch
        self.D = math.nan  # D in force (the last accepted TargetValue); nan before any
        self.mode = "auto"
        self.reference: float | None = None  # an operator's reference (then the rate is 0)
        self.late = 0  # commands for an earlier sample (ignored)
        self.pump: Callable[[int, float], float] | None = None
        self._jump = 0
        self.applied: list[float] = []  # D applied over each interval
        self.X: list[float] = [self.stepper.X]

    @property
    def last_applied(self) -> float:
        """D the pump applied over the last interval [h^-1] (nan before the first)."""
        return self.applied[-1] if self.applied else math.nan

    @property
    def k(self) -> int:
        """Current sample index."""
        return self.stepper.k

    @property
    def t(self) -> float:
        """Current sample time [h]."""
        return self.stepper.t

    def stamp(self, t: float) -> datetime:
        """Source time of a sample time.

        Parameters
        ----------
        t : float
            Sample time [h].
        """
        return self.epoch + timedelta(hours=t)

    def jump(self, n: int) -> None:
        """Make the next advance run n + 1 intervals and publish only the last (the clock jumps n samples).

        Parameters
        ----------
        n : int
            Samples skipped [count].
        """
        self._jump = int(n)

    def operate(self, *, mode: str | None = None, D: float | None = None) -> None:
        """An operator on the plant's side (another OPC UA client): set the mode and/or the D in force.

        Parameters
        ----------
        mode : str, optional
            ``"auto"`` or ``"manual"``.
        D : float, optional
            Dilution rate to hold [h^-1].
        """
        if mode is not None:
            self.mode = mode
        if D is not None:
            self.D = float(D)

    def command(self, D: float, source_time: datetime | None) -> None:
        """A command for one sample: hold D and advance (lockstep); a late one is counted and ignored.

        Parameters
        ----------
        D : float
            Dilution rate [h^-1].
        source_time : datetime or None
            The sample it answers (None: the current one).
        """
        if source_time is not None and source_time < self.stamp(self.t) - timedelta(microseconds=1):
            self.late += 1
            return
        self.D = D
        self.advance()

    def advance(self) -> bool:
        """Run the interval(s) with the D in force; False at the horizon."""
        for _ in range(self._jump + 1):
            if self.stepper.done:
                return False
            D = self.D if math.isfinite(self.D) else self.bounds.D_min
            if self.pump is not None:
                D = self.pump(self.k, D)
            led = () if self.led is None else (self.q_led,)  # nan: the LED holds; no LED: the call as it was
            self.applied.append(cast(float, self.stepper.advance(D, *led)))  # a float D: a float
            self.X.append(self.stepper.X)
        self._jump = 0
        return True

    def readings(self) -> dict[str, Reading]:
        """Every node's reading of the current sample."""
        y, q0, y_ref, y_ref_dot = self.stepper.measurement()
        if self.reference is not None:
            y_ref, y_ref_dot = self.reference, 0.0
        st = self.stamp(self.t)

        def r(v: float | str | tuple[float, ...], status: int = 0) -> Reading:
            return Reading(v, status, st, st)

        cur = r(self.last_applied) if math.isfinite(self.last_applied) else r(math.nan, BAD_WAITING)
        extra = self.sensors.measure(self.k, self.stepper.X, q0)
        sensors = {n: r(extra[n]) if self.sensors.available else r(math.nan, BAD_NOT_SUPPORTED) for n in SENSORS}
        fc = (r(tuple(light_forecast(self.scenario, self.t, self.forecast, self.stepper.Ts)))
              if self.forecast is not None else r(math.nan, BAD_NOT_SUPPORTED))
        led = ({"light_target": r(self.q_led) if math.isfinite(self.q_led) else r(math.nan, BAD_WAITING),
                "light_applied": r(float(self.stepper.q_led[0]))} if self.led is not None else
               {n: r(math.nan, BAD_NOT_SUPPORTED) for n in ("light_target", "light_applied")})
        return {**sensors, **led, "light_forecast": fc,
                "biomass": r(y), "light": r(q0), "reference": r(y_ref), "reference_rate": r(y_ref_dot),
                "d_current": cur, "d_target": r(self.D) if math.isfinite(self.D) else r(math.nan, BAD_WAITING),
                "mode": r(self.mode), "clock": r(self.t), "tick": r(float(self.k)), "period": r(self.stepper.Ts),
                "finished": r(float(self.stepper.done))}


class MemoryTransport:
    """A :class:`~pbrlab.live.transport.Transport` to a :class:`MemoryPlant` (see the module docstring).

    Parameters
    ----------
    plant : MemoryPlant
        The plant.
    names : iterable of str, optional
        The mapped names (default all of :data:`NAMES`); an optional one left out is "not mapped".
    tamper : callable, optional
        ``tamper(k, name, reading) -> reading``: rewrites what a read returns at sample k (faults).
    """

    def __init__(self, plant: MemoryPlant, *, names: Iterable[str] | None = None,
                 tamper: Callable[[int, str, Reading], Reading] | None = None) -> None:
        self.plant = plant
        self.nodes = frozenset(NAMES if names is None else names)
        self.tamper = tamper
        self.up = False
        self.connects = 0
        self._drop = 0
        self._refuse = 0
        self.writes: list[tuple[int, str, float | str]] = []

    def drop(self, calls: int, *, refuse_connects: int = 0) -> None:
        """Lose the link: the next calls raise ConnectionLost (a successful connect clears them), then connects fail.

        Parameters
        ----------
        calls : int
            Calls that raise ConnectionLost [count].
        refuse_connects : int
            Connect attempts refused after that [count].
        """
        self._drop, self._refuse = int(calls), int(refuse_connects)

    def _check(self) -> None:
        if self._drop > 0:
            self._drop -= 1
            self.up = False
            raise ConnectionLost("memory transport: link dropped (test)")
        if not self.up:
            raise ConnectionLost("memory transport: not connected")

    async def connect(self) -> None:
        """Open the link (fails while refusals are pending)."""
        if self._refuse > 0:
            self._refuse -= 1
            raise ConnectionLost("memory transport: connect refused (test)")
        self._drop = 0
        self.up = True
        self.connects += 1

    async def close(self) -> None:
        """Close the link."""
        self.up = False

    async def read(self, names: Sequence[str]) -> dict[str, Reading]:
        """The current sample's readings (KeyError for an unmapped name).

        Parameters
        ----------
        names : sequence of str
            Logical names.
        """
        self._check()
        unknown = [n for n in names if n not in self.nodes]
        if unknown:
            raise KeyError(f"node name {unknown[0]!r} is not mapped")
        all_ = self.plant.readings()
        out = {n: all_[n] for n in names}
        if self.tamper is not None:
            out = {n: self.tamper(self.plant.k, n, r) for n, r in out.items()}
        return out

    async def write(self, name: str, value: float | str, source_time: datetime | None = None) -> int:
        """Write d_target (advances the plant, lockstep), light_target, reference or mode; returns the status code.

        Parameters
        ----------
        name : str
            ``"d_target"``, ``"reference"`` or ``"mode"``.
        value : float or str
            D [h^-1], the LED light [µmol m^-2 s^-1], y_ref [kg m^-3] or the mode.
        source_time : datetime or None
            The sample a D answers (None: the current one).
        """
        self._check()
        p = self.plant
        if name == "mode":
            if value not in ("auto", "manual"):
                return BAD_OUT_OF_RANGE
            p.mode = str(value)
        elif name in ("d_target", "reference", "light_target"):
            if isinstance(value, str | bool) or not isinstance(value, int | float):
                return BAD_TYPE_MISMATCH
            v = float(value)
            if name == "light_target":
                if p.led is None:
                    return BAD_NOT_SUPPORTED
                if not (math.isfinite(v) and p.led.q_min <= v <= p.led.q_max):
                    return BAD_OUT_OF_RANGE
                self.writes.append((p.k, name, v))
                p.q_led = v
            elif name == "reference":
                if not (math.isfinite(v) and v > 0):
                    return BAD_OUT_OF_RANGE
                p.reference = v
            else:
                if not (math.isfinite(v) and p.bounds.D_min <= v <= p.bounds.D_max):
                    return BAD_OUT_OF_RANGE
                self.writes.append((p.k, name, v))
                p.command(v, source_time)
        else:
            raise KeyError(f"node {name!r} is not writable")
        return 0

    async def wait_update(self, name: str, after: datetime | None, timeout: float) -> Reading | None:
        """The current reading of ``name`` if newer than ``after``; else the plant's deadline.

        At the deadline the plant advances with the D in force and publishes the next sample; None at the horizon.

        Parameters
        ----------
        name : str
            Logical name.
        after : datetime or None
            Only a reading stamped later counts.
        timeout : float
            Unused (no wall time here) [s].
        """
        self._check()
        p = self.plant
        if after is not None and not p.stamp(p.t) > after and not p.advance():
            await asyncio.sleep(min(timeout, 0.01))  # the horizon: nothing new will come
            return None
        r = p.readings()[name]
        return self.tamper(p.k, name, r) if self.tamper is not None else r
