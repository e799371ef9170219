"""The virtual reactor: the Table 1 plant (:class:`pbrlab.simulate.PlantStepper`) served over OPC UA by asyncua.

Address space (namespace ``urn:pbrlab:virtual-reactor``, under Objects/Reactor): Biomass/SensorValue
(y [kg m^-3], EURange), Light/SensorValue (q0 [µmol m^-2 s^-1]), DilutionRate/TargetValue (D asked [h^-1],
writable, EURange), DilutionRate/CurrentValue (D the pump applies [h^-1]), Reference/TargetValue (y_ref
[kg m^-3], writable), Reference/Rate (y_ref_dot [kg m^-3 h^-1]), Mode ("auto" | "manual", writable), Clock
(t [h]), Tick (k), SamplingPeriod (Ts [h]), Finished (Boolean: False while the plant runs, True once it reached its
horizon), LightBack/SensorValue (G(L) [µmol m^-2 s^-1]) and OxygenRate/SensorValue (<J_O2> X [mol m^-3 s^-1]),
each with its own noise (:class:`pbrlab.live.sensors.PlantSensors`; BadNotSupported for a plant without them),
and Light/Forecast (a Double array: the scenario's light over the next ``forecast`` h, N times [h] then N lights
[µmol m^-2 s^-1], :func:`pbrlab.live.sensors.light_forecast`; BadNotSupported unless ``forecast`` is set).
With an LED (``led``, ``serve-plant --led``): Light/Target (the LED light asked [µmol m^-2 s^-1], writable, EURange
the LED's range; it holds until the next accepted write) and Light/Applied (the LED light applied over the last
interval, after the LED's rate limit and range), and Light/SensorValue is the incident light, the scenario's
(ambient) light + the LED's; without one both read BadNotSupported and a write of Target is refused so.
Every value of sample k carries SourceTimestamp = epoch + t_k; Clock and Tick are written last, and at the horizon
Finished = True after them (stamped with the last sample's time): a client that reads Finished True
knows that the sample it has is the last one. Alarms are events of type ``ReactorAlarmType`` (BaseEventType with Code,
Tick and SimTime) emitted by the Reactor object: ``watchdog``, ``watchdog-clear``, ``refused-write``,
``late-command``, ``deadline``, ``fault-start``, ``fault-end``, ``mode``, ``reference``, ``start``, ``horizon``.

Writes are checked per item at the server's write service: a DilutionRate/TargetValue outside
[D_min, D_max] is refused with BadOutOfRange, a value that is not a Double with BadTypeMismatch (Mode: not a
String, or not "auto"/"manual"; Reference: not a Double in (0, X_MAX]), a value whose DataValue carries a Bad or
Uncertain status with BadWriteNotSupported (the last good value holds); each refusal is logged and emitted as a
``refused-write`` event; the other items of the request go through. With security on, an anonymous session
may read but not write (BadUserAccessDenied).

Time: ``speed`` K (simulated time runs K times wall time; 1 is real time) or ``lockstep`` (the plant advances
over [t_k, t_k+1] once the command for tick k arrived, or at the wall ``deadline``, after which the previous D
holds; a command whose SourceTimestamp is before t_k is late: logged, an event, not applied and answered
BadInvalidTimestamp; one with no SourceTimestamp counts for the current tick; after the horizon a command is
answered BadInvalidState). With ``speed``, the clock holds t = 0 until the first accepted command (as a real
plant's run starts when its operator starts it), at most ``start_wait`` s of wall time; then it starts anyway (a
``start`` event). Watchdog: from the first accepted command on, with no accepted write of TargetValue for
``watchdog`` h of simulated time the pump goes to ``safe_D`` until the next one (before any command, the pump is at
``safe_D`` already: the watchdog does not fire before a client came). The pump starts at ``safe_D``. At the
horizon the plant stops and the last sample stays published.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any, cast
from urllib.parse import ParseResult, urlparse

from asyncua import Server, ua
from asyncua.crypto.permission_rules import UserRole

from ..checks import real
from ..config import get as get_default
from ..control import Bounds, LightBounds
from ..models import X_MAX, GrowthModel
from ..registry import check_noise, check_seed
from ..sampling import check_Ts, sampling_grid
from ..scenarios import SCENARIOS, Scenario, get_scenario
from ..simulate import PlantStepper
from .faults import Fault, FaultPlan, Restart, load_faults
from .nodes import PATHS, SENSORS, VIRTUAL_REACTOR_URI, WRITABLE
from .security import SecurityConfig, apply_server_security, check_host, is_anonymous
from .sensors import BAD_NOT_SUPPORTED, PlantSensors, check_forecast_hours, light_forecast
from .transport import is_loopback

log = logging.getLogger("pbrlab.live")

NAMESPACE = VIRTUAL_REACTOR_URI
"""Namespace URI of the reactor's nodes (look its index up by URI)."""
ALARM_TYPE = "ReactorAlarmType"
"""Browse name of the reactor's event type (a BaseEventType with Code, Tick, SimTime)."""


def _status_name(code: int) -> str:
    try:
        return ua.StatusCode(code).name
    except Exception:  # noqa: BLE001 - a code asyncua has no name for
        return f"0x{code:08X}"


SPEED_RANGE = (1e-3, 1e5)
"""Speeds allowed (simulated time per wall time): a Ts of 0.1 h then lasts 100 h to 3.6 ms of wall time (faster,
the server could not publish each sample; slower, a run would never visibly tick)."""
WALL_MAX_S = 1e6
"""Longest wall-time setting allowed (deadline, start_wait, linger) [s], about 11.6 days."""


@dataclass(frozen=True)
class ServerConfig:
    """Settings of the virtual reactor (``pbrlab serve-plant``), checked when built (ValueError naming the bad value).

    Parameters
    ----------
    endpoint : str
        ``opc.tcp://HOST:PORT[/path]``; port 0 binds a free port. A non-loopback HOST must be written out
        (and without security gets a warning in the log).
    scenario : str or Scenario
        A named scenario (:data:`pbrlab.scenarios.SCENARIOS`) or one built in Python.
    speed : float, optional
        Simulated time per wall time (dimensionless, within :data:`SPEED_RANGE`, 0.001 to 1e5; 1: real time);
        None (the default): 1 unless ``lockstep``. Not with ``lockstep``.
    lockstep : bool
        Advance one interval per command (or deadline) instead of on a clock.
    deadline : float
        Lockstep: how long to wait for the command of a tick [s of wall time], > 0 and <= 1e6.
    start_wait : float
        Speed mode: the longest the clock holds t = 0 waiting for the first command [s of wall time], >= 0
        (0: the clock starts at once), <= 1e6; None: ``config.get("live.start_wait")``, 600 s. Not used in lockstep.
    linger : float
        :func:`serve`: how long to go on serving after the horizon, so that clients read the last sample and
        Finished = True [s of wall time], >= 0 and <= 1e6; None: ``config.get("live.linger")``, 60 s.
    seed : int
        Seed of the noise stream, an integer in [0, 2**63 - 1] (dimensionless).
    noise : float
        Measurement noise, a fraction of X in [0, 1).
    Ts : float
        Sampling period [h].
    faults : path or sequence of Fault
        A FAULTS.toml file or the faults themselves (:mod:`pbrlab.live.faults`).
    watchdog : float, optional
        Simulated time without an accepted write of TargetValue before the pump goes to ``safe_D``
        [h], > 0 and <= 1e6; None: no watchdog.
    safe_D : float
        Safe dilution rate [h^-1], within ``bounds`` (also the pump's D until the first command).
    security : SecurityConfig, optional
        Basic256Sha256 SignAndEncrypt, trusted client certificates, users; None: no security.
    bounds : Bounds
        Pump bounds [h^-1].
    led : LightBounds, optional
        The reactor's LED (:class:`pbrlab.control.LightBounds`; the plant of ``simulate(..., led=)``); None: none.
    forecast : float, optional
        Publish the scenario's light over the next ``forecast`` h at each sample as Reactor/Light/Forecast [h],
        within [Ts, min(1e4, (MAX_FORECAST - 1) Ts)] (at most :data:`~pbrlab.live.forecast.MAX_FORECAST` points)
        (:func:`pbrlab.live.sensors.check_forecast_hours`); None (the default): the node reads
        BadNotSupported.
    """

    endpoint: str = "opc.tcp://127.0.0.1:4840"
    scenario: str | Scenario = "light-step"
    speed: float | None = None
    lockstep: bool = False
    deadline: float = 10.0
    start_wait: float | None = None
    linger: float | None = None
    seed: int = 0
    noise: float = 0.01
    Ts: float = 0.1
    faults: str | Path | Sequence[Fault] | None = None
    watchdog: float | None = 1.0
    safe_D: float = 0.0
    security: SecurityConfig | None = None
    bounds: Bounds = field(default_factory=Bounds)
    forecast: float | None = None
    led: LightBounds | None = None

    def __post_init__(self) -> None:
        u: ParseResult | None = urlparse(self.endpoint) if isinstance(self.endpoint, str) else None
        try:
            port = u.port if u is not None else None
        except ValueError:
            u = None
        if u is None or u.scheme != "opc.tcp" or not u.hostname or port is None:
            raise ValueError(f"endpoint must be opc.tcp://HOST:PORT, got {self.endpoint!r}")
        check_host("the endpoint's HOST", u.hostname)  # a 64-character label failed in idna, a traceback
        if not isinstance(self.scenario, Scenario) and self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}; choose from {', '.join(SCENARIOS)}")
        if self.lockstep and self.speed is not None:
            raise ValueError(f"choose speed or lockstep, not both (got speed={self.speed!r} and lockstep)")
        if self.speed is not None:
            real("speed", self.speed, "(simulated time per wall time)", low=SPEED_RANGE[0], high=SPEED_RANGE[1])
        real("deadline", self.deadline, "s", low=0.0, low_open=True, high=WALL_MAX_S)
        for name in ("start_wait", "linger"):
            value = real(name, get_default(f"live.{name}", getattr(self, name)), "s", low=0.0, high=WALL_MAX_S)
            object.__setattr__(self, name, value)
        check_seed(self.seed)
        check_noise(self.noise)
        object.__setattr__(self, "Ts", check_Ts(self.Ts))
        if self.watchdog is not None:
            real("watchdog", self.watchdog, "h", low=0.0, low_open=True, high=WALL_MAX_S)
        if not isinstance(self.bounds, Bounds):
            raise ValueError(f"bounds must be a pbrlab.control.Bounds, got {self.bounds!r}")
        sd = self.safe_D
        if not (isinstance(sd, int | float) and not isinstance(sd, bool) and self.bounds.D_min <= sd
                <= self.bounds.D_max):
            raise ValueError(f"safe_D must be within [{self.bounds.D_min:g}, {self.bounds.D_max:g}] h^-1, got {sd!r}")
        if self.faults is None:
            faults: tuple[Fault, ...] = ()
        elif isinstance(self.faults, str | Path):
            faults = load_faults(self.faults)
        else:
            faults = tuple(self.faults)
            bad = [f for f in faults if not isinstance(f, Fault)]
            if bad:
                raise ValueError(f"faults must be pbrlab.live.faults.Fault objects, got {bad[0]!r}")
        object.__setattr__(self, "faults", faults)
        FaultPlan(faults, self.Ts)  # what only the sampling period decides (a delay of 0 samples), refused now
        if self.security is not None and not isinstance(self.security, SecurityConfig):
            raise ValueError(f"security must be a SecurityConfig, got {type(self.security).__name__}")
        if self.forecast is not None:
            check_forecast_hours(self.forecast, self.Ts)
        if self.led is not None and not isinstance(self.led, LightBounds):
            raise ValueError(f"led must be a pbrlab.control.LightBounds or None, got {self.led!r}")
        sampling_grid(self.make_scenario(), self.Ts)

    @property
    def loopback(self) -> bool:
        """True when the endpoint's host is a loopback address or ``localhost``."""
        return is_loopback(urlparse(self.endpoint).hostname or "")

    def make_scenario(self) -> Scenario:
        """The scenario, built for Ts and the bounds."""
        if isinstance(self.scenario, Scenario):
            return self.scenario
        return get_scenario(self.scenario, Ts=self.Ts, bounds=self.bounds)


def exposure_warning(config: ServerConfig) -> str | None:
    """The warning to log for a server that anyone on the network may write to.

    Parameters
    ----------
    config : ServerConfig
        The server's settings.

    Returns
    -------
    str or None
        One line for a non-loopback endpoint without security; None otherwise.
    """
    if config.loopback or config.security is not None:
        return None
    return f"serving {config.endpoint} on a non-loopback address without security: anyone on the network may write"


@dataclass(frozen=True)
class AlarmRecord:
    """One event the reactor emitted (also sent to clients as a ``ReactorAlarmType`` event).

    Parameters
    ----------
    code : str
        What happened: ``watchdog``, ``watchdog-clear``, ``refused-write``, ``late-command``, ``deadline``,
        ``fault-start``, ``fault-end``, ``mode``, ``reference``, ``start`` or ``horizon``.
    k : int
        Sample index when it was emitted (a count).
    t : float
        Simulated time when it was emitted [h].
    message : str
        One line for a person.
    severity : int
        OPC UA event severity [-], 1 (lowest) to 1000.
    """

    code: str
    k: int
    t: float
    message: str
    severity: int


class VirtualReactor:
    """The plant as an OPC UA server; ``async with VirtualReactor(cfg) as r: ...`` (or ``start()`` / ``stop()``).

    Parameters
    ----------
    config : ServerConfig, optional
        The reactor's settings; None: ``ServerConfig()`` (loopback, scenario ``light-step``, real time).
    plant : TakacheModel or SimplifiedModel, optional
        The plant's model; None: the Takache model with the Table 1 parameters.
    """

    def __init__(self, config: ServerConfig | None = None, *, plant: GrowthModel | None = None) -> None:
        self.config = cfg = config if config is not None else ServerConfig()
        self._plant = plant
        self.stepper = PlantStepper(cfg.make_scenario(), plant=plant, noise=cfg.noise, seed=cfg.seed, Ts=cfg.Ts,
                                    bounds=cfg.bounds, led=cfg.led)
        self._q_led = math.nan  # the LED light asked (the last accepted Light/Target); nan: hold
        self.scenario = cfg.make_scenario()
        self.sensors = PlantSensors(plant, cfg.seed, len(self.stepper.case.t) - 1)
        self.fault_plan = FaultPlan(cast(tuple[Fault, ...], cfg.faults), cfg.Ts)  # a tuple once the config is built
        self.alarms: deque[AlarmRecord] = deque(maxlen=10_000)
        self.late = 0
        self.missed = 0
        self.epoch = datetime.now(UTC).replace(microsecond=0)
        self.finished = asyncio.Event()
        self._D = self._applied = float(cfg.safe_D)
        self._last_write = 0.0
        self._commanded = False  # an accepted command came (the watchdog is armed)
        self._tripped = False
        self._op_ref: float | None = None
        self._mode = "auto"
        self._cmd = asyncio.Event()
        self._server: Server | None = None
        self._nodes: dict[str, Any] = {}
        self._checks: dict[tuple[int, Any], str] = {}
        self._tasks: list[asyncio.Task] = []
        self._port = 0

    # -- public --------------------------------------------------------------------------------------------

    @property
    def endpoint(self) -> str:
        """The endpoint URL, with the port actually bound."""
        u = urlparse(self.config.endpoint)
        host = u.hostname or ""
        host = f"[{host}]" if ":" in host else host
        return f"opc.tcp://{host}:{self._port or u.port}{u.path}"

    @property
    def k(self) -> int:
        """Current sample index."""
        return self.stepper.k

    @property
    def t(self) -> float:
        """Current simulated time [h]."""
        return self.stepper.t

    @property
    def D(self) -> float:
        """D in force [h^-1] (last accepted command, or safe_D after the watchdog)."""
        return self._D

    @property
    def last_command(self) -> float:
        """Simulated time [h] of the last accepted command (0 before any)."""
        return self._last_write

    def stamp(self, k: int) -> datetime:
        """The SourceTimestamp of sample ``k``.

        Parameters
        ----------
        k : int
            Sample index (a count).

        Returns
        -------
        datetime
            ``epoch`` + k Ts of simulated time, in UTC (to the microsecond).
        """
        return self.epoch + timedelta(microseconds=round(k * self.config.Ts * 3.6e9))

    async def __aenter__(self) -> VirtualReactor:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    async def start(self) -> None:
        """Build the address space, publish sample 0 and listen."""
        cfg = self.config
        server = self._server = Server()
        await server.init()
        server.set_endpoint(cfg.endpoint)
        server.set_server_name("pbrlab virtual reactor")
        await apply_server_security(server, cfg.security)
        warning = exposure_warning(cfg)
        if warning is not None:
            log.warning(warning)
        await asyncio.to_thread(self._warm)
        await self._build(server)
        self._install_hook(server)
        await self._publish()
        await self._write("finished", self.stepper.done, ua.VariantType.Boolean, self.k)
        await server.start()
        self._port = server.bserver.port
        log.info("virtual reactor at %s (%s)", self.endpoint,
                 "lockstep" if cfg.lockstep else f"speed {cfg.speed or 1.0:g}")
        await self._transitions()
        self._tasks.append(asyncio.create_task(self._run()))

    def _warm(self) -> None:
        """One step of a throwaway copy of the plant, before the server listens: the compiled step is built (or read
        from numba's cache) now, not at the first tick, where it would stall the server's loop for seconds while a
        client connects (on a cold cache and a loaded machine, past the client's connect timeout)."""
        cfg = self.config
        probe = PlantStepper(cfg.make_scenario(), plant=self._plant, noise=cfg.noise, seed=cfg.seed, Ts=cfg.Ts,
                             bounds=cfg.bounds, led=cfg.led)
        probe.advance(float(cfg.safe_D), *(() if cfg.led is None else (math.nan,)))

    async def stop(self) -> None:
        """Stop the clock and the server."""
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            try:
                await task
            except (asyncio.CancelledError, Exception):
                pass
        self._tasks.clear()
        if self._server is not None:
            tick = self._server.iserver.time_task   # asyncua's 1 s server-time loop: do not wait out its sleep
            if tick is not None:
                tick.cancel()
                try:
                    await tick
                except asyncio.CancelledError:
                    pass
                self._server.iserver.time_task = None
            await self._server.stop()
            self._server = None

    async def restart(self, wall: float) -> None:
        """Stop listening, wait, then listen again on the same port (address space and plant kept).

        Emits a ``fault-end`` alarm once listening again.

        Parameters
        ----------
        wall : float
            How long not to listen [s of wall time], > 0.
        """
        bs = cast(Server, self._server).bserver  # serving
        await bs.stop()
        log.warning("server restart: not listening for %g s", wall)
        await asyncio.sleep(wall)
        bs.port = self._port
        await bs.start()
        await self._alarm("fault-end", f"restart: listening again at {self.endpoint}", 300)

    # -- address space -------------------------------------------------------------------------------------

    async def _build(self, server: Server) -> None:
        cfg = self.config
        idx = await server.register_namespace(NAMESPACE)
        reactor = await server.nodes.objects.add_object(idx, "Reactor")
        parents: dict[str, Any] = {}
        D, S, I64 = ua.VariantType.Double, ua.VariantType.String, ua.VariantType.Int64
        kinds = {"mode": (S, "auto"), "tick": (I64, 0), "period": (D, cfg.Ts),
                 "finished": (ua.VariantType.Boolean, False), "light_forecast": (D, [0.0, 0.0])}
        for name, path in PATHS.items():
            parent = reactor
            if len(path) == 2:
                if path[0] not in parents:
                    parents[path[0]] = await reactor.add_object(idx, path[0])
                parent = parents[path[0]]
            vt, v0 = kinds.get(name, (D, 0.0))
            node = self._nodes[name] = await parent.add_variable(idx, path[-1], ua.Variant(v0, vt))
            if name == "light_forecast":
                await node.write_value_rank(ua.ValueRank.OneDimension)
            if name in WRITABLE:
                await node.set_writable()
                self._checks[(node.nodeid.NamespaceIndex, node.nodeid.Identifier)] = name
        lo, hi = cfg.bounds.D_min, cfg.bounds.D_max
        led = () if cfg.led is None else (("light_target", (cfg.led.q_min, cfg.led.q_max)),)
        for name, rng in (("biomass", (0.0, X_MAX)), ("reference", (0.0, X_MAX)), ("d_target", (lo, hi)),
                          ("d_current", (lo, hi)), *led):
            await self._nodes[name].add_property(idx, "EURange", ua.Range(*rng),
                                                 datatype=ua.NodeId(ua.ObjectIds.Range))
        etype = await server.create_custom_event_type(idx, ALARM_TYPE, ua.ObjectIds.BaseEventType,
                                                      [("Code", S), ("Tick", I64), ("SimTime", D)])
        self._evgen = await server.get_event_generator(etype, reactor)

    async def _write(self, name: str, value: Any, vtype: ua.VariantType, k: int, status: int = 0) -> None:
        variant = ua.Variant(value, vtype) if value is not None else ua.Variant()
        dv = ua.DataValue(variant, ua.StatusCode(status), SourceTimestamp=self.stamp(k),
                          ServerTimestamp=datetime.now(UTC))
        await cast(Server, self._server).write_attribute_value(self._nodes[name].nodeid, dv)

    async def _publish(self) -> None:
        """Publish sample k: biomass (faults applied), light, reference, rate, d_current, then clock and tick."""
        st, D = self.stepper, ua.VariantType.Double
        k, t = st.k, st.t
        y, q0, y_ref, y_ref_dot = st.measurement()
        if self._op_ref is not None:
            y_ref, y_ref_dot = self._op_ref, 0.0
        out = self.fault_plan.sensor(k, t, y)
        if out is not None:
            await self._write("biomass", out.value, D, out.k_source, out.status)
        for name, v in (("light", q0), ("reference", y_ref), ("reference_rate", y_ref_dot),
                        ("d_current", self._applied)):
            await self._write(name, v, D, k)
        extra = self.sensors.measure(k, st.X, q0)
        for name in SENSORS:
            v = extra[name]
            await self._write(name, v if self.sensors.available else None, D, k,
                              0 if self.sensors.available else BAD_NOT_SUPPORTED)
        for name, v in (("light_target", self._q_led), ("light_applied", float(st.q_led[0]))):
            if self.config.led is None:
                if k == 0:
                    await self._write(name, None, D, k, BAD_NOT_SUPPORTED)
            elif name == "light_applied" or math.isfinite(v):
                await self._write(name, v, D, k)
        hours = self.config.forecast
        if hours is not None:
            await self._write("light_forecast", light_forecast(self.scenario, t, hours, st.Ts), D, k)
        elif k == 0:  # not published: BadNotSupported, once
            await self._write("light_forecast", None, D, k, BAD_NOT_SUPPORTED)
        await self._write("clock", t, D, k)
        await self._write("tick", k, ua.VariantType.Int64, k)

    async def _alarm(self, code: str, message: str, severity: int = 500) -> None:
        self.alarms.append(AlarmRecord(code, self.k, self.t, message, severity))
        log.log(logging.WARNING if severity >= 500 else logging.INFO, "%s at t = %g h: %s", code, self.t, message)
        ev = self._evgen.event
        ev.Code, ev.Tick, ev.SimTime, ev.Severity = code, self.k, self.t, severity
        await self._evgen.trigger(message=message)

    # -- writes --------------------------------------------------------------------------------------------

    def _install_hook(self, server: Server) -> None:
        service = server.iserver.attribute_service
        original = service.write

        async def write(params: ua.WriteParameters, user: Any = None) -> list[ua.StatusCode]:
            if user is None or user.role == UserRole.Admin:  # the server's own session
                return await original(params) if user is None else await original(params, user=user)
            items = params.NodesToWrite
            results: list[ua.StatusCode | None] = [None] * len(items)
            passed, commits = [], {}
            for i, wv in enumerate(items):
                name = self._checks.get((wv.NodeId.NamespaceIndex, wv.NodeId.Identifier))
                if name is None or wv.AttributeId != ua.AttributeIds.Value:
                    passed.append(i)
                    continue
                status = await self._check(name, wv.Value, user)
                if status is None:
                    passed.append(i)
                    commits[i] = name
                else:
                    results[i] = ua.StatusCode(status)
            if passed:
                sub = ua.WriteParameters(NodesToWrite=[items[i] for i in passed])
                for i, r in zip(passed, await original(sub, user=user)):
                    results[i] = r
                    if i in commits and r.is_good():
                        await self._commit(commits[i], items[i].Value.Value.Value)
            return results

        service.write = write

    async def _check(self, name: str, dv: ua.DataValue, user: Any) -> int | None:
        """None to let the write through; else the Bad status to answer (the write is not applied)."""
        if self.config.security is not None and is_anonymous(user):
            return await self._refuse(name, ua.StatusCodes.BadUserAccessDenied, "anonymous session")
        status = dv.StatusCode
        if status is not None and not status.is_good():  # a value the writer itself calls Bad or Uncertain
            return await self._refuse(name, ua.StatusCodes.BadWriteNotSupported,
                                      f"the value carries status {_status_name(status.value)}; only a Good value "
                                      "is applied (the last good one holds)")
        var = dv.Value
        want = ua.VariantType.String if name == "mode" else ua.VariantType.Double
        if var is None or var.VariantType != want or var.is_array:
            if var is None or var.VariantType == ua.VariantType.Null:
                got = "no value"
            elif var.is_array:
                got = f"an array of {var.VariantType.name}"
            else:
                got = f"a {var.VariantType.name}"
            return await self._refuse(name, ua.StatusCodes.BadTypeMismatch, f"{got}, not a single {want.name}")
        v = var.Value
        if name == "mode":
            if v not in ("auto", "manual"):
                return await self._refuse(name, ua.StatusCodes.BadOutOfRange, f"{v!r} is not 'auto' or 'manual'")
            return None
        if name == "light_target" and self.config.led is None:
            return await self._refuse(name, ua.StatusCodes.BadNotSupported,
                                      "this reactor has no LED (serve-plant --led)")
        lo, hi = (self.config.bounds.D_min, self.config.bounds.D_max) if name == "d_target" else (0.0, X_MAX)
        if name == "light_target":
            lo, hi = self.config.led.q_min, self.config.led.q_max  # type: ignore[union-attr]  # an LED: checked above
        if not (math.isfinite(v) and lo <= v <= hi and (name in ("d_target", "light_target") or v > 0)):
            return await self._refuse(name, ua.StatusCodes.BadOutOfRange, f"{v!r} outside [{lo:g}, {hi:g}]")
        if name == "d_target" and self.config.lockstep:
            if self.stepper.done:
                log.info("command D = %g h^-1 after the horizon: refused", v)
                return ua.StatusCodes.BadInvalidState
            if dv.SourceTimestamp is not None:
                kc = round((dv.SourceTimestamp - self.epoch).total_seconds() / (self.config.Ts * 3600.0))
                if kc < self.k:
                    self.late += 1
                    await self._alarm("late-command", f"command D = {v:g} h^-1 for tick {kc} arrived at tick "
                                      f"{self.k}: not applied", 500)
                    return ua.StatusCodes.BadInvalidTimestamp
        return None

    async def _refuse(self, name: str, status: int, why: str) -> int:
        code = ua.StatusCode(status).name
        await self._alarm("refused-write", f"write to {'/'.join(PATHS[name])} refused ({code}): {why}", 300)
        return status

    async def _commit(self, name: str, v: Any) -> None:
        if name == "d_target":
            self._D, self._last_write, self._commanded = float(v), self.t, True
            if self._tripped:
                self._tripped = False
                await self._alarm("watchdog-clear", f"command D = {v:g} h^-1 received: watchdog cleared", 300)
            self._cmd.set()
        elif name == "light_target":
            self._q_led = float(v)
        elif name == "reference":
            self._op_ref = float(v)
            await self._alarm("reference", f"operator reference {v:g} kg m^-3", 200)
        else:
            old, self._mode = self._mode, v
            await self._alarm("mode", f"mode {old} -> {v}", 200)

    # -- time ----------------------------------------------------------------------------------------------

    async def _run(self) -> None:
        cfg, st = self.config, self.stepper
        loop = asyncio.get_running_loop()
        if cfg.lockstep:
            while not st.done:
                try:
                    await asyncio.wait_for(self._cmd.wait(), cfg.deadline)
                except TimeoutError:
                    self.missed += 1
                    await self._alarm("deadline", f"no command for tick {st.k} within {cfg.deadline:g} s: "
                                      f"D = {self._D:g} h^-1 holds", 300)
                self._cmd.clear()
                await self._step()
        else:
            period = cfg.Ts * 3600.0 / (cfg.speed or 1.0)
            if cast(float, cfg.start_wait) > 0 and not self._commanded:  # a number once the config is built
                try:
                    await asyncio.wait_for(self._cmd.wait(), cfg.start_wait)
                except TimeoutError:
                    await self._alarm("start", f"no command within {cfg.start_wait:g} s of wall time: the clock "
                                      "starts without a client (the pump at safe D)", 500)
            self._cmd.clear()
            t0 = loop.time()
            while not st.done:
                await asyncio.sleep(max(0.0, t0 + (st.k + 1) * period - loop.time()))
                await self._step()

    async def _step(self) -> None:
        st = self.stepper
        D = self.fault_plan.pump(st.t, self._D)
        led = () if self.config.led is None else (self._q_led,)  # no LED: the call of a run without one, as it was
        self._applied = cast(float, st.advance(D, *led))  # a float D: a float
        wd = self.config.watchdog
        if wd is not None and self._commanded and not self._tripped and st.t - self._last_write >= wd - 1e-9:
            self._tripped, self._D = True, float(self.config.safe_D)
            await self._alarm("watchdog", f"no command for {st.t - self._last_write:g} h: pump to safe D = "
                              f"{self._D:g} h^-1", 700)
        await self._transitions()
        await self._publish()
        if st.done:
            await self._write("finished", True, ua.VariantType.Boolean, st.k)
            await self._alarm("horizon", f"horizon t = {st.t:g} h reached: the plant stops", 200)
            self.finished.set()

    async def _transitions(self) -> None:
        for f, what in self.fault_plan.transitions(self.t):
            await self._alarm(f"fault-{what}", f"{f.kind} fault {what}s ({f})", 600)
            if isinstance(f, Restart):
                self._tasks.append(asyncio.create_task(self.restart(f.wall)))


async def serve(config: ServerConfig, announce: Callable[[str], object] = print, *,
                plant: GrowthModel | None = None) -> float:
    """Run the virtual reactor to its horizon and ``config.linger`` s past it; the backend of ``pbrlab serve-plant``.

    Announces one line with the endpoint once the server listens, and one when the horizon is reached (Finished
    is True then; the server goes on serving the last sample for ``config.linger`` s so that clients read it).
    Ctrl-C (cancellation) stops it earlier.

    Parameters
    ----------
    config : ServerConfig
        The reactor's settings.
    announce : callable
        Called with each line to show (default :func:`print`).
    plant : TakacheModel or SimplifiedModel, optional
        The plant's model (default the Takache model with the Table 1 parameters).

    Returns
    -------
    float
        The horizon reached [h of simulated time].
    """
    async with VirtualReactor(config, plant=plant) as reactor:
        announce(f"pbrlab virtual reactor at {reactor.endpoint}")
        await reactor.finished.wait()
        announce(f"pbrlab virtual reactor: horizon t = {reactor.t:g} h reached (Reactor/Finished = True); serving the "
                 f"last sample {config.linger:g} s more for the clients, then exiting")
        await asyncio.sleep(cast(float, config.linger))  # a number once the config is built
        return reactor.t


__all__ = ["ALARM_TYPE", "NAMESPACE", "PATHS", "SPEED_RANGE", "WALL_MAX_S", "AlarmRecord", "ServerConfig",
           "VirtualReactor", "exposure_warning", "serve"]
