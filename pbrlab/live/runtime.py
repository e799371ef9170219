"""The live runtime: any :mod:`pbrlab.control` controller against a reactor, through a transport.

:func:`run` ticks on the server's clock: tick k runs when the clock reaches k Ts, never twice, never
overlapping the next; a clock that jumps past ticks has them recorded as missed. Each tick:

1. read biomass, light, reference, reference_rate, d_current, mode, clock (and the plant's ``finished`` flag,
   when mapped) in one round trip;
2. :func:`pbrlab.live.tick.decide`, a pure function of the readings and the state carried from tick to tick
   (no I/O, no clock, no await): the quality gate (:mod:`pbrlab.live.gate`) judges the biomass sample; on a
   good sample the controller is stepped with ``Sample(t, y, y_ref, y_ref_dot, q0, u_prev)``, u_prev the D the
   pump reported over the last interval (None on the first tick of a run or after a restart from scratch);
   on a bad one it is not stepped and the gate's hold / safe D answers; the safety layer
   (:mod:`pbrlab.live.safety`) limits D;
3. one historian transaction, write-ahead: the tick row with the D as sent, ``pickle.dumps(controller)``,
   alarms and audit rows are committed *before* D is written (with the sample's source timestamp), so a kill
   between the write and the commit cannot lose a command the plant applied. The pump's answer settles the
   row (a refused write: D_applied is the D before; a command gone stale in an outage: the row becomes a
   missed one), and the next tick sets its D_applied from the pump's feedback (d_current).

The shell (:func:`run`) does only I/O: read, write, record, reconnect, wait on the clock.
It stops with ``stopped="plant-finished"`` (no alarm) when the plant publishes that its run ended.

The reference is the plant's reference node, or one the runtime computes itself (``RuntimeConfig.reference`` a
:class:`~pbrlab.live.references.ReferenceSpec`: a constant, a schedule, X*(q0) of the measured light, the
attainable reference, or an economic MPC that plans D itself); its state is part of the pure decision and of
the checkpoint (:class:`~pbrlab.live.references.Checkpoint`), so a resume goes on with it. So is the operator's
reference (the action ``reference`` with a number); ``reference`` with the value ``"auto"`` gives it up (back to
the computed or configured reference).

A controller that raises (or returns a non-finite D) is answered like a bad sample (hold, then safe D) with a
``controller-error`` alarm: the loop never dies of it. In ``manual`` mode the runtime writes nothing; the
controller keeps being stepped with u_prev = the applied D so that it tracks the operator (bumpless transfer,
see :func:`track`). A lost link is reconnected with exponential backoff (bounded); the ticks the outage cost
are recorded as missed. ``resume=True`` restores the last checkpoint when it is within ``resume_window`` of
the server's clock, and otherwise starts from scratch (``reset()``) and says so.
"""

from __future__ import annotations

import asyncio
import logging
import math
import pickle
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from datetime import datetime, timedelta
from typing import Any

from ..control import Controller
from ..control.law import bind_led
from .config import RuntimeConfig, _int, _num
from .gate import Notice
from .historian import MODES, Alarm, Audit, HistorianProtocol, TickRecord, check_request_id, utc_now
from .nodes import SENSORS
from .references import Checkpoint
from .tick import Decision, Readings, Settled, TickState, decide, settle, settle_led, track
from .transport import ConnectionLost, Reading, Transport, TransportError

__all__ = ["OperatorAction", "RunSummary", "run", "track"]  # settings: pbrlab.live.config (imported here too)

LOG = logging.getLogger("pbrlab.live")
READ = ("clock", "biomass", "light", "reference", "reference_rate", "d_current", "mode", "light_back", "oxygen_rate")
"""The names read at each tick (those the transport maps)."""
FORECAST = "light_forecast"
"""The logical name of the plant's light forecast (an array), read at each tick by a reference with
``forecast = "node"``."""
LED_TARGET, LED_APPLIED = "light_target", "light_applied"
"""The logical names of the LED's command and of its readback (a runtime with an LED writes the one, reads the
other when mapped)."""
BAD_NOT_SENT = 0x80050000
"""BadCommunicationError: the answer given to an LED write that could not be sent (the link failed)."""
FINISHED = "finished"
"""The logical name of the plant's "run ended" flag (a Boolean, True at its horizon), read when mapped."""
FINISHED_POLL = 1.0
"""How often the flag is read while the clock stands still [s of wall time]."""
ACTIONS = ("mode", "reference", "manual-D")
EPOCH_TOL = 0.5
"""Largest change of a clock's epoch (source time - clock) that is still the same plant run [s]."""


@dataclass(frozen=True)
class OperatorAction:
    """An operator's action handed to :func:`run` through its queue (the dashboard's way in).

    Parameters
    ----------
    action : {"mode", "reference", "manual-D"}
        What to change: the mode (``"auto"`` / ``"manual"``), the reference y_ref [kg m^-3], or D [h^-1]
        written by hand (manual mode only).
    value : float or str
        The new value: the mode's name, y_ref [kg m^-3] (``"auto"``: back to the computed or configured
        reference) or D [h^-1].
    who : str
        The operator's name (written to the audit log).
    request : int, optional
        The id of the dashboard request it comes from (:mod:`pbrlab.live.requests`), 1 to 2^63 - 1 [count]:
        the transaction that stores the action's audit row closes that request.
    """

    action: str
    value: float | str
    who: str
    request: int | None = None

    def __post_init__(self) -> None:
        if self.action not in ACTIONS:
            raise ValueError(f"action = {self.action!r} is not allowed; allowed: {', '.join(ACTIONS)}")
        if self.action == "mode" and self.value not in MODES:
            raise ValueError(f"mode = {self.value!r} is not allowed; allowed: {', '.join(MODES)}")
        if self.action == "reference" and self.value != "auto":
            _num("reference", self.value, lo=0.0, lo_open=True, unit="kg m^-3")
        if self.action == "manual-D":
            _num("manual-D", self.value, lo=0.0, unit="h^-1")
        if not isinstance(self.who, str) or not self.who.strip():
            raise ValueError(f"who = {self.who!r} is not allowed; allowed: a non-empty user name")
        if self.request is not None:
            check_request_id(self.request)


@dataclass(frozen=True)
class RunSummary:
    """What :func:`run` did.

    Attributes
    ----------
    ticks : int
        Ticks run [count].
    missed : int
        Ticks recorded as missed [count].
    first_k : int or None
        First tick run [count].
    last_k : int or None
        Last tick run [count].
    alarms : int
        Alarms recorded [count].
    reconnects : int
        Successful reconnects [count].
    resumed : str
        ``"no"``, ``"restored"`` (checkpoint restored) or ``"reset"`` (past the window, started from scratch).
    stopped : str
        ``"ticks"``, ``"until"``, ``"clock-stopped"`` (the server's clock stood still for wait_timeout, an
        alarm) or ``"plant-finished"`` (the plant published that its run ended: its ``finished`` node, a
        Boolean, read True; no alarm).
    verdicts : dict of str to int
        Count of each gate verdict.
    controller : Controller
        The controller that ran (the restored one on a resume).
    """

    ticks: int
    missed: int
    first_k: int | None
    last_k: int | None
    alarms: int
    reconnects: int
    resumed: str
    stopped: str
    verdicts: dict[str, int]
    controller: Any = field(repr=False, compare=False)


def _value(r: Reading | None) -> float:
    """The float value of a Good (or Uncertain) reading, nan otherwise."""
    if r is None or r.quality == "bad" or isinstance(r.value, str):
        return math.nan
    try:
        return float(r.value)
    except (TypeError, ValueError):
        return math.nan


def _finished(r: Reading | None) -> bool:
    """Whether a reading of the plant's ``finished`` flag says that its run ended (a Good True)."""
    return r is not None and r.quality == "good" and (r.value is True or r.value == 1)


def _good(r: Reading | None) -> float:
    """The float value of a Good reading, nan otherwise."""
    return _value(r) if r is not None and r.quality == "good" else math.nan


@dataclass
class _Loop:
    """The state of one :func:`run` (its fields are what carries from one tick to the next)."""

    transport: Transport
    controller: Controller
    historian: HistorianProtocol
    cfg: RuntimeConfig
    log: logging.Logger
    operator: asyncio.Queue | None
    names: tuple[str, ...] = ()
    mapped: set[str] = field(default_factory=set)
    writable: set[str] = field(default_factory=set)
    s: TickState = field(init=False)  # what decide() and settle() carry from tick to tick
    k: int = 0
    clock_src: datetime | None = None
    clock_max: float = math.nan  # the largest clock seen [h]
    clock_wall: tuple[float, float] | None = None  # (event loop time [s], clock [h]) of the last update waited for
    pace: float | None = None  # wall time per clock time seen [s per h]
    epoch: datetime | None = None  # source time - clock of the plant run
    gap: str = "clock jump"  # why ticks the clock passed were missed
    reconnects: int = 0
    alarms: int = 0
    missed: int = 0
    pending_alarms: list[Alarm] = field(default_factory=list)
    pending_audit: list[Audit] = field(default_factory=list)
    unpicklable: bool = False
    finished: bool = False  # the plant published that its run ended

    def __post_init__(self) -> None:
        self.s = TickState(self.controller, self.cfg)
        mapped = getattr(self.transport, "nodes", None)
        led = () if self.cfg.safety.led is None else (LED_TARGET, LED_APPLIED)
        self.mapped = {n for n in (*READ, "period", FINISHED, *led) if mapped is None or n in mapped}
        self.names = tuple(n for n in (*READ, FINISHED, *led[1:]) if n in self.mapped)
        if self.s.reference is not None and self.s.reference.spec.forecast == "node":
            self.names = (*self.names, FORECAST) if mapped is None or FORECAST in mapped else self.names
        self.writable = {n for n in ("reference", "mode") if n in self.mapped}

    # -- helpers -----------------------------------------------------------------------------------------

    def alarm(self, k: int | None, t: float, n: Notice) -> None:
        self.pending_alarms.append(Alarm(k, t, utc_now(), n.code, n.severity, n.message))
        (self.log.warning if n.severity >= 500 else self.log.info)("alarm %s at t = %.6g h: %s", n.code, t, n.message)

    def audit(self, k: int | None, t: float, who: str, action: str, old: object, new: object,
              request: int | None = None) -> None:
        self.pending_audit.append(Audit(k, t, utc_now(), who, action, None if old is None else str(old),
                                        None if new is None else str(new), request))
        self.log.info("audit: %s set %s %s -> %s at t = %.6g h", who, action, old, new, t)

    async def reconnect(self, why: str, used: int = 0) -> int:
        """Reconnect with exponential backoff; return the attempts used so far in this outage.

        ``used`` attempts were already spent on this outage (by the same :meth:`call`): an outage gets
        ``reconnect_tries`` attempts in all, after which TransportError.
        """
        c = self.cfg
        self.gap = "connection lost"
        self.clock_wall = None  # the wall time of the outage says nothing of the clock's pace
        for i in range(used, c.reconnect_tries):
            delay = min(c.backoff_max, c.backoff * 2.0 ** i)
            self.log.warning("link lost (%s); reconnect %d of %d in %.3g s", why, i + 1, c.reconnect_tries, delay)
            await asyncio.sleep(delay)
            try:
                await self.transport.close()
            except Exception:  # noqa: BLE001 - a dead link may fail to close; connect() is what matters
                pass
            try:
                await self.transport.connect()
                if "clock" in self.mapped:  # the server may be a new one: its clock says (ValueError)
                    self.check_clock((await self.transport.read(["clock"])).get("clock"))
            except TransportError as exc:
                why = str(exc)
                continue
            self.reconnects += 1
            self.log.warning("reconnected after %d attempt(s)", i + 1)
            return i + 1
        raise TransportError(f"link lost ({why}); {c.reconnect_tries} reconnect attempts failed")

    async def call(self, op):
        """Await ``op()``, reconnecting on ConnectionLost; ``reconnect_tries`` attempts in all for one outage."""
        used = 0
        for _ in range(self.cfg.reconnect_tries + 1):
            try:
                return await op()
            except ConnectionLost as exc:
                used = await self.reconnect(str(exc), used)
        raise TransportError(f"link lost again after each of {self.cfg.reconnect_tries} reconnects")

    def still_limit(self) -> float:
        """How long the clock may go without an update [s of wall time] (see RuntimeConfig.wait_timeout)."""
        c = self.cfg
        base = 30.0 if c.wait_timeout is None else float(c.wait_timeout)
        if self.pace is None:
            return max(base, 3.0 * c.Ts * 3600.0) if c.wait_timeout is None else base
        return max(base, 3.0 * c.Ts * self.pace)

    def check_clock(self, r: Reading | None, wall: float | None = None) -> None:
        """Follow the clock: its pace, and a plant run that restarted (ValueError, after an alarm)."""
        v = _good(r)
        if r is None or not math.isfinite(v):
            return
        tol = 1e-6 * self.cfg.Ts
        epoch = None if r.source_time is None else r.source_time - timedelta(hours=v)
        why = None
        if math.isfinite(self.clock_max) and v < self.clock_max - tol:
            why = f"the server's clock went back from {self.clock_max:.6g} h to {v:.6g} h"
        elif epoch is not None and self.epoch is not None and abs((epoch - self.epoch).total_seconds()) > EPOCH_TOL:
            why = (f"the server's clock now counts from {epoch.isoformat()}, not {self.epoch.isoformat()} "
                   "(source time - clock changed)")
        if why is not None:
            msg = f"{why}: a new plant run (server restarted?); run stopped, start a new historian for it"
            self.pending_alarms.append(Alarm(None, math.nan, utc_now(), "plant-reset", 900, msg[:300]))
            self.log.error(msg)
            raise ValueError(msg)
        self.epoch = epoch if self.epoch is None else self.epoch
        if wall is not None and (self.clock_wall is None or v > self.clock_wall[1] + tol):
            if self.clock_wall is not None:
                self.pace = (wall - self.clock_wall[0]) / (v - self.clock_wall[1])  # wall s per h of the clock
            self.clock_wall = (wall, v)
        self.clock_max = max(self.clock_max, v) if math.isfinite(self.clock_max) else v

    async def wait_clock(self, target: float) -> Reading | None:
        """The first clock reading >= target [h]; None when the clock had no update for :meth:`still_limit`."""
        loop = asyncio.get_running_loop()
        tol = 1e-9 * self.cfg.Ts
        last = loop.time()  # wall time of the last update of the clock (or of the start of the wait)
        last_value = math.nan
        for _ in range(1_000_000):
            left = last + self.still_limit() - loop.time()
            if left <= 0:
                return None
            wait = min(left, FINISHED_POLL) if FINISHED in self.mapped else left
            r = await self.call(lambda wait=wait: self.transport.wait_update("clock", self.clock_src, wait))
            if r is None:
                if FINISHED in self.mapped and _finished((await self.call(
                        lambda: self.transport.read([FINISHED]))).get(FINISHED)):
                    self.finished = True
                    return None
                continue
            v = _good(r)
            if r.source_time is not None:
                newer = self.clock_src is None or r.source_time > self.clock_src
                self.clock_src = r.source_time if newer else self.clock_src
            else:  # no timestamp: a new value is an update
                newer = math.isfinite(v) and v != last_value
                await asyncio.sleep(min(0.05, max(left, 0.0)))
            if newer:
                last, last_value = loop.time(), v
            self.check_clock(r, last if newer else None)
            if v >= target - tol:
                return r
        return None

    def drain(self) -> list[OperatorAction]:
        out: list[OperatorAction] = []
        q = self.operator
        while q is not None and len(out) < 1000:
            try:
                a = q.get_nowait()
            except asyncio.QueueEmpty:
                break
            if isinstance(a, OperatorAction):
                out.append(a)
            else:
                self.log.warning("operator queue: %r is not an OperatorAction; ignored", a)
        return out


async def run(transport: Transport, controller: Controller,
              historian: HistorianProtocol | Callable[[], HistorianProtocol], config: RuntimeConfig, *,
              ticks: int | None = None, until: float | None = None, resume: bool = False,
              operator: asyncio.Queue | None = None, log: logging.Logger = LOG) -> RunSummary:
    """Run ``controller`` against the plant behind ``transport``, recording every tick in ``historian``.

    Parameters
    ----------
    transport : Transport
        The plant (connected here; closed on return).
    controller : Controller
        Any controller of the :mod:`pbrlab.control` protocol (``reset()``, ``step(sample)``).
    historian : HistorianProtocol or callable
        Where ticks, checkpoints, alarms and audit rows go (:class:`pbrlab.live.historian.Historian`, or any
        object of :class:`pbrlab.live.historian.HistorianProtocol`); or a function of no argument that opens
        it, called once the transport connected, so that a run whose connect fails has written nothing to it
        (``pbrlab control --resume``: the settings a resume changes are audited only then). The caller closes
        what it opened.
    config : RuntimeConfig
        Settings.
    ticks : int, optional
        Stop after this many ticks run (missed ones not counted) [count].
    until : float, optional
        Stop after the last tick with t_k <= until [h].
    resume : bool
        Go on from the historian's last tick (see the module docstring).
    operator : asyncio.Queue of OperatorAction, optional
        Operator actions (mode, reference, manual D, with a user name), applied at the next tick.
    log : logging.Logger
        Where the runtime logs.

    Returns
    -------
    RunSummary

    Raises
    ------
    ValueError
        Bad arguments (one line), a server period other than Ts, a checkpoint of another controller type, a
        new plant run behind the endpoint (a clock that went back or changed epoch; on resume, a clock before
        the historian's last tick): a ``plant-reset`` alarm is recorded first.
    TransportError
        The plant could not be reached, or the link was lost and every reconnect attempt failed.
    """
    if not isinstance(config, RuntimeConfig):
        raise ValueError(f"config = {config!r} is not allowed; allowed: a RuntimeConfig")
    if not isinstance(controller, Controller):
        raise ValueError(f"controller {type(controller).__name__} has no reset() and step(sample)")
    if not (isinstance(historian, HistorianProtocol) or callable(historian)):
        raise ValueError(f"historian {type(historian).__name__} is neither a HistorianProtocol nor a function "
                         "that opens one")
    cTs = getattr(controller, "Ts", None)
    if isinstance(cTs, int | float) and abs(cTs - config.Ts) > 1e-12 * config.Ts:
        raise ValueError(f"{type(controller).__name__} was built for Ts = {cTs:g} h, the runtime ticks at "
                         f"Ts = {config.Ts:g} h")
    bind_led([controller], config.safety.led)  # the LED's bounds: the [safety] LED's (ValueError: another one)
    if ticks is not None:
        _int("ticks", ticks, 0)
    _num("until", until, lo=0.0, unit="h", none=True)
    if ticks is None and until is None:
        log.debug("no ticks or until given: running until the plant's clock stops")
    await transport.connect()
    try:
        if not isinstance(historian, HistorianProtocol):
            historian = historian()  # only now: nothing is written to it before the plant answered
        L = _Loop(transport, controller, historian, config, log, operator)
        if config.reference is None and "reference" not in L.names:
            raise ValueError("the transport maps no reference node; give the reference y_ref [kg m^-3] in the "
                             "runtime config (RUNTIME.toml: reference = 0.38; Python: RuntimeConfig(reference=...))")
        src = L.s.reference
        if src is not None and src.kind in ("optimal", "attainable", "mpc") and "light" not in L.names:
            raise ValueError(f"the transport maps no light node; the {src.kind} reference needs the measured light "
                             "(map `light` in NODES.toml, or give a schedule or a constant reference)")
        if src is not None and src.spec.forecast == "node" and FORECAST not in L.names:
            raise ValueError(f"the transport maps no {FORECAST} node; the {src.kind} reference has forecast = "
                             f"\"node\" (map {FORECAST} in NODES.toml, or use forecast = \"measured\")")
        if config.safety.led is not None and LED_TARGET not in L.mapped:
            raise ValueError(f"the transport maps no {LED_TARGET} node; the runtime config has an LED ([safety] led = "
                             f"true): map {LED_TARGET} in NODES.toml, or drop the LED")
        return await _main(L, ticks, until, resume)
    finally:
        try:
            await transport.close()
        except Exception:  # noqa: BLE001
            log.warning("closing the transport failed", exc_info=True)


async def _start(L: _Loop, resume: bool) -> tuple[str, float]:
    """Where the run starts: sets L.k and restores or resets the controller; returns (resumed, clock [h])."""
    cfg = L.cfg
    names = [n for n in ("clock", "period") if n in L.mapped]
    rd = await L.call(lambda: L.transport.read(names))
    period = _good(rd.get("period"))
    if math.isfinite(period) and abs(period - cfg.Ts) > 1e-9 * cfg.Ts:
        raise ValueError(f"the server samples every {period:g} h, the runtime was configured with Ts = {cfg.Ts:g} h")
    L.check_clock(rd.get("clock"))
    clock = _good(rd.get("clock"))
    if not math.isfinite(clock):
        clock = 0.0
    k_now = max(0, math.ceil(clock / cfg.Ts - 1e-9))
    name = type(L.s.controller).__name__
    last = L.historian.last() if resume else None
    if last is None:
        L.s.controller.reset()
        if L.s.reference is not None:
            L.s.reference.reset()
        L.k = k_now
        L.audit(None, math.nan, "pbrlab", "start", None, name)
        return "no", clock
    rec = last[0]
    if math.isfinite(_good(rd.get("clock"))) and clock < rec.t - 1e-6 * cfg.Ts:
        raise ValueError(f"the server's clock reads {clock:.6g} h, before the historian's last tick k={rec.k} "
                         f"(t = {rec.t:.6g} h): a new plant run, not this one; start a new historian (--db)")
    L.k, L.gap = rec.k + 1, "runtime down"
    ck = L.historian.checkpoint()
    if ck is not None and ck[1] is not None and clock - ck[0].t <= cfg.resume_window + 1e-9 * cfg.Ts:
        restored = pickle.loads(ck[1])  # our own historian's checkpoint (pickle.dumps of the controller)
        source = None
        override = None
        if isinstance(restored, Checkpoint):  # the controller with the state of a computed reference
            restored, source, override = restored.controller, restored.reference, restored.ref_override
        if type(restored) is not type(L.s.controller):
            raise ValueError(f"the historian's checkpoint is a {type(restored).__name__}, not a {name}; "
                             "resume with the controller that wrote it")
        bind_led([restored], cfg.safety.led)
        L.controller = L.s.controller = restored
        _resume_reference(L, source)
        L.s.ref_override = override
        if override is not None:
            L.log.info("resume: the operator's reference %.6g kg m^-3 holds", override)
        L.s.applied = None if math.isnan(rec.D_applied) else float(rec.D_applied)
        L.s.led_applied = None if math.isnan(rec.q_led_applied) else float(rec.q_led_applied)
        L.s.fresh = False
        L.s.mode = rec.mode if rec.mode in MODES else "auto"
        L.audit(None, math.nan, "pbrlab", "resume", f"k={rec.k}", f"restored checkpoint of k={ck[0].k}")
        L.log.info("resume: restored the checkpoint of tick %d (t = %.6g h, clock %.6g h)", ck[0].k, ck[0].t, clock)
        return "restored", clock
    age = clock - ck[0].t if ck is not None else math.inf
    L.s.controller.reset()
    if L.s.reference is not None:
        L.s.reference.reset()
    why = "no checkpoint" if ck is None else f"checkpoint {age:.4g} h old > resume_window {cfg.resume_window:g} h"
    L.audit(None, math.nan, "pbrlab", "resume", f"k={rec.k}", f"reset ({why})")
    L.log.warning("resume: %s; starting %s from scratch", why, name)
    return "reset", clock


def _resume_reference(L: _Loop, source: Any) -> None:
    """Go on with the checkpointed state of the computed reference, when the config still asks for that one."""
    now = L.s.reference
    if now is None or not now.stateful:
        return
    try:  # the spec and the model file's hash (a checkpoint of an older pbrlab has none: a new start)
        same = source is not None and source.spec == now.spec
    except AttributeError:
        same = False
    if same:
        L.s.reference = source
        return
    why = "the checkpoint has none" if source is None else f"the checkpoint's is {source.spec.describe()}"
    L.log.warning("resume: the %s reference starts from scratch (%s)", now.kind, why)
    L.audit(None, math.nan, "pbrlab", "reference", why, f"{now.kind} reference started from scratch")


async def _main(L: _Loop, ticks: int | None, until: float | None, resume: bool) -> RunSummary:
    resumed, _ = await _start(L, resume)
    try:
        return await _ticks(L, ticks, until, resumed)
    except TransportError as exc:
        L.pending_alarms.append(Alarm(None, math.nan, utc_now(), "link-lost", 1000, str(exc)[:300]))
        raise
    finally:  # what no tick recorded (an operator action before the clock stopped, the reason of a stop)
        if L.pending_alarms or L.pending_audit:
            L.historian.add_events(alarms=L.pending_alarms, audit=L.pending_audit)


async def _ticks(L: _Loop, ticks: int | None, until: float | None, resumed: str) -> RunSummary:
    cfg = L.cfg
    Ts = cfg.Ts
    done, first, last_k, stopped = 0, None, None, "ticks"
    k_until = None if until is None else math.floor(until / Ts + 1e-9)
    for _ in range(10**9):
        if ticks is not None and done >= ticks:
            stopped = "ticks"
            break
        if k_until is not None and L.k > k_until:
            stopped = "until"
            break
        if L.finished:  # published with the last tick's read (a bound the run reached there is named first)
            L.log.info("the plant published that its run ended (at tick %d); run stopped", L.k - 1)
            stopped = "plant-finished"
            break
        r = await L.wait_clock(L.k * Ts)
        if r is None and L.finished:
            L.log.info("the plant published that its run ended (before tick %d); run stopped", L.k)
            stopped = "plant-finished"
            break
        if r is None:
            msg = f"the server's clock stood still for {L.still_limit():g} s before tick {L.k}; run stopped"
            L.log.warning(msg)
            L.pending_alarms.append(Alarm(None, math.nan, utc_now(), "clock-stopped", 500, msg))
            stopped = "clock-stopped"
            break
        if _skip(L, _good(r), k_until):
            stopped = "until"
            break
        await _operator(L, L.k, L.k * Ts)
        rd = await L.call(lambda: L.transport.read(L.names))
        clock = rd.get("clock", r)
        L.check_clock(clock)
        t_c = _good(clock)
        if not math.isfinite(t_c):
            clock, t_c = r, _good(r)
        if _skip(L, t_c, k_until):
            stopped = "until"
            break
        L.gap = "clock jump"
        if await _tick(L, rd, clock, t_c):
            first = L.k if first is None else first
            last_k = L.k
            done += 1
        L.k += 1
        L.finished = L.finished or _finished(rd.get(FINISHED))
    return RunSummary(done, L.missed, first, last_k, L.alarms, L.reconnects, resumed, stopped, dict(L.s.verdicts),
                      L.s.controller)


def _skip(L: _Loop, t_c: float, k_until: int | None) -> bool:
    """Record the ticks the clock t_c [h] has passed as missed; True when that passed ``until`` too."""
    Ts = L.cfg.Ts
    kc = math.floor(t_c / Ts + 1e-6)
    if k_until is not None:
        kc = min(kc, k_until + 1)
    if kc > L.k:
        ks = list(range(L.k, kc))
        reason = L.gap
        L.historian.record_missed(ks, [j * Ts for j in ks], reason)
        L.log.warning("ticks %d..%d missed (%s)", ks[0], ks[-1], reason)
        L.missed += len(ks)
        L.k, L.s.written = kc, None
    return k_until is not None and L.k > k_until


async def _operator(L: _Loop, k: int, t: float) -> None:
    """Apply the operator actions queued since the last tick (each one audited)."""
    for a in L.drain():
        if a.action == "mode":
            code = await L.call(lambda a=a: L.transport.write("mode", a.value)) if "mode" in L.writable else 0
            if code != 0:
                L.audit(k, t, a.who, "mode", L.s.mode, f"refused 0x{code:08X} ({a.value})", a.request)
                continue
            old, L.s.mode = L.s.mode, str(a.value)
            L.s.mode_seen = L.s.mode
            L.audit(k, t, a.who, "mode", old, L.s.mode, a.request)
        elif a.action == "reference" and a.value == "auto":
            old, L.s.ref_override = L.s.ref_override, None
            L.audit(k, t, a.who, "reference", old, f"auto ({_named(L) or L.s.fallback or 'the reference node'})",
                    a.request)
        elif a.action == "reference":
            old = L.s.ref_seen if math.isfinite(L.s.ref_seen) else (L.s.ref_override or L.s.fallback or _named(L))
            code = 0
            if "reference" in L.writable:
                code = await L.call(lambda a=a: L.transport.write("reference", float(a.value)))
            if code != 0:
                L.audit(k, t, a.who, "reference", old, f"refused 0x{code:08X} ({a.value})", a.request)
                continue
            if "reference" in L.writable:
                L.s.ref_seen = float(a.value)
            L.s.ref_override = float(a.value)
            L.audit(k, t, a.who, "reference", old, a.value, a.request)
        elif L.s.mode != "manual":
            L.log.warning("manual-D %s by %s refused: the runtime is in auto mode", a.value, a.who)
            L.audit(k, t, a.who, "manual-D", None, f"refused in auto ({a.value})", a.request)
        else:
            _drop_manual_D(L, k, t, f"superseded by {a.value} of {a.who}")
            L.s.manual_D = a  # written at this tick, answering its sample


def _named(L: _Loop) -> str | None:
    """The computed reference in words (None: none)."""
    return None if L.s.reference is None else L.s.reference.spec.describe()


def _drop_manual_D(L: _Loop, k: int, t: float, why: str) -> None:
    """Audit a manual D that will not be written (and close its request) as refused, and forget it."""
    if L.s.manual_D is not None:
        a, L.s.manual_D = L.s.manual_D, None
        L.log.warning("manual-D %s by %s not written: %s", a.value, a.who, why)
        L.audit(k, t, a.who, "manual-D", None, f"refused: {why} ({float(a.value)})", a.request)


class _Late(Exception):
    """The link came back after the interval a command was for had ended (the command is not sent)."""


async def _write_D(L: _Loop, D: float, clock: Reading, t: float) -> int:
    """Write d_target for the sample at t [h]; _Late when a reconnect took past t + Ts (a stale command)."""
    before = L.reconnects

    async def op() -> int:
        if L.reconnects != before and "clock" in L.mapped:
            now = _good((await L.transport.read(["clock"])).get("clock"))
            if math.isfinite(now) and now >= t + L.cfg.Ts - 1e-9 * L.cfg.Ts:
                raise _Late(f"clock {now:.6g} h")
        return await L.transport.write("d_target", D, clock.source_time)

    return await L.call(op)


def _readings(L: _Loop, rd: dict[str, Reading], clock: Reading, t_c: float) -> Readings:
    """The plain values of one tick's read (what :func:`pbrlab.live.tick.decide` takes)."""
    yb = rd.get("biomass")
    source = math.nan
    if yb is not None and yb.source_time is not None and clock.source_time is not None:
        source = t_c + (yb.source_time - clock.source_time).total_seconds() / 3600.0
    m = rd.get("mode")
    current = _good(rd.get("d_current"))
    extra: dict[str, Any] = {}

    def on_clock(r: Reading) -> float:  # a source time on the run's clock [h] (nan: unknown)
        if r.source_time is None or clock.source_time is None:
            return math.nan
        return t_c + (r.source_time - clock.source_time).total_seconds() / 3600.0

    for name in SENSORS:
        rs = rd.get(name)
        if rs is not None:
            extra[name] = (_value(rs), int(rs.status), on_clock(rs))
    fc = rd.get(FORECAST)
    if fc is not None:
        extra.update(light_forecast=fc.value, forecast_status=int(fc.status), forecast_source=on_clock(fc))
    return Readings(k=L.k, t_clock=t_c, y=_value(yb), status=int(yb.status) if yb is not None else 0x80000000,
                    source=source, q0=_good(rd.get("light")), reference=_good(rd.get("reference")),
                    reference_rate=_good(rd.get("reference_rate")),
                    current=current if math.isfinite(current) else None,
                    mode=str(m.value) if m is not None and m.quality == "good" and m.value in MODES else None,
                    q_led_applied=_good(rd.get(LED_APPLIED)), **extra)


def _notify(L: _Loop, k: int, t: float, notices: tuple[Notice, ...],
            audits: tuple[tuple[Any, ...], ...] = ()) -> None:
    for n in notices:
        L.alarm(k, t, n)
    for a in audits:
        L.audit(k, t, *a)


async def _tick(L: _Loop, rd: dict[str, Reading], clock: Reading, t_c: float) -> bool:
    """Run tick L.k (read done: decide, record, write); False when it was recorded as missed instead.

    In auto mode the tick is recorded write-ahead: its row (the D as sent, presumed applied), checkpoint,
    alarms and audit rows are committed before D is written, so a kill between the two never loses the
    command; the answer settles the row (a refused write, a command gone stale in an outage) and the next
    tick settles its D_applied from the pump's feedback.
    """
    s = L.s
    rds = _readings(L, rd, clock, t_c)
    d = decide(rds, s)
    k, t = d.k, d.t
    if d.error is not None:
        L.log.error("controller %s failed at t = %.6g h: %s: %s", type(s.controller).__name__, t,
                    type(d.error).__name__, d.error)
    _notify(L, k, t, d.notices, d.audits)
    yb = rd.get("biomass")
    y_source = None if yb is None or yb.source_time is None else yb.source_time.isoformat()
    if d.mode == "manual":
        code = None
        if d.write is not None:
            D_m = d.write
            code = await L.call(lambda: L.transport.write("d_target", D_m, clock.source_time))
        out = settle(s, d, code)
        if out.error is not None:
            L.log.error("controller %s failed to track D = %.6g h^-1: %s", type(s.controller).__name__,
                        out.D_applied, out.error)
        _notify(L, k, t, out.notices, out.audits)
        _record(L, d, out, rds, y_source)
        return True
    out = settle(s, d, 0)  # write-ahead: recorded as sent, settled below by the pump's and the LED's answers
    _record(L, d, out, rds, y_source)
    led_code = None if d.q_led_write is None else await _write_led(L, d.q_led_write, clock)  # before D: lockstep
    try:
        code = await _write_D(L, d.write, clock, t)
    except _Late as exc:
        L.log.warning("tick %d missed: the link came back at %s, past its interval; D = %.6g h^-1 not sent",
                      k, exc, d.write)
        s.applied = d.prior
        s.written = None
        s.verdicts[d.verdict.verdict] -= 1
        L.missed += 1
        L.historian.settle(k, missed="connection lost", alarms=_take_alarms(L))
        return False
    fix: dict[str, float] = {}
    if code != 0:
        refused = settle(s, d, code)
        _notify(L, k, t, refused.notices)
        fix["D_applied"] = refused.D_applied
    q_led, led_notices = settle_led(s, d, led_code)  # after settle(): the LED's own answer has the last word
    if led_notices:
        _notify(L, k, t, led_notices)
        fix["q_led_applied"] = q_led
    if fix:
        L.historian.settle(k, alarms=_take_alarms(L), **fix)
    return True


async def _write_led(L: _Loop, q: float, clock: Reading) -> int:
    """Write light_target [µmol m^-2 s^-1]; the answer's status code. A write the link could not carry (after its
    reconnects) is answered :data:`BAD_NOT_SENT` and logged: the LED is the second actuator, its failure never
    ends the loop (the tick's D is written next, which meets a dead link itself)."""
    try:
        return await L.call(lambda: L.transport.write(LED_TARGET, q, clock.source_time))
    except TransportError as exc:
        L.log.error("LED write of %.6g µmol m^-2 s^-1 not sent: %s", q, exc)
        return BAD_NOT_SENT


def _take_alarms(L: _Loop) -> list[Alarm]:
    """The pending alarms, counted as recorded (the caller records them)."""
    out, L.pending_alarms = L.pending_alarms, []
    L.alarms += len(out)
    return out


def _record(L: _Loop, d: Decision, out: Settled, rds: Readings, y_source: str | None) -> None:
    """One historian transaction for the tick: its row, the checkpoint, alarms and audit rows."""
    s = L.s
    try:
        ref = s.reference
        keep = ref if ref is not None and ref.stateful else None
        state = pickle.dumps(Checkpoint(s.controller, keep, s.ref_override)
                             if keep is not None or s.ref_override is not None else s.controller)
    except Exception as exc:  # noqa: BLE001 - a user's controller that cannot be pickled runs without checkpoints
        state = None
        if not L.unpicklable:
            L.log.warning("controller %s cannot be pickled (%s): no checkpoints", type(s.controller).__name__, exc)
            L.alarm(d.k, d.t, Notice("no-checkpoint", 400, f"controller cannot be pickled ({type(exc).__name__})"))
        L.unpicklable = True
    sm = d.sample
    rec = TickRecord(k=d.k, t=d.t, wall=utc_now(), y=rds.y, y_status=rds.status, y_source=y_source, q0=rds.q0,
                     y_ref=sm.y_ref, y_ref_dot=sm.y_ref_dot, verdict=d.verdict.verdict, D_asked=d.D_asked,
                     D_applied=out.D_applied, D_written=out.D_written, mode=d.mode, response=d.response, diag=d.diag,
                     q_led_asked=d.q_led_asked, q_led_applied=out.q_led_applied,
                     **{n: math.nan if getattr(sm, n) is None else getattr(sm, n) for n in SENSORS})
    audit = [a if a.k is not None else replace(a, k=d.k, t=d.t) for a in L.pending_audit]  # start/resume: first tick
    led_before = rds.q_led_applied if math.isfinite(rds.q_led_applied) else None
    L.historian.record(rec, state=state, alarms=L.pending_alarms, audit=audit, applied_before=rds.current,
                       **({} if led_before is None else {"led_before": led_before}))
    L.alarms += len(L.pending_alarms)
    L.pending_alarms, L.pending_audit = [], []
