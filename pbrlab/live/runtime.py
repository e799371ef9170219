"""The live runtime: any :mod:`pbrlab.control` controller against a reactor, through a transport.

:func:`run` ticks on the server's clock: tick k runs when the clock reaches k Ts, never twice, never
overlapping the next; a clock that jumps past ticks has them recorded as missed. Each tick:

1. read biomass, light, reference, reference_rate, d_current, mode and clock in one round trip;
2. the quality gate (:mod:`pbrlab.live.gate`) judges the biomass sample;
3. on a good sample the controller is stepped with ``Sample(t, y, y_ref, y_ref_dot, q0, u_prev)``, u_prev the D
   the pump reported over the last interval (None on the first tick of a run or after a restart from scratch);
   on a bad one it is not stepped and the gate's hold / safe D answers;
4. the safety layer (:mod:`pbrlab.live.safety`) limits D; D is written with the sample's source timestamp;
5. one historian transaction: the tick row, ``pickle.dumps(controller)``, alarms and audit rows.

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
from dataclasses import dataclass, field, replace
from datetime import datetime, timedelta
from typing import Any

from ..control import Controller, Sample
from .config import RuntimeConfig, _int, _num
from .gate import Gate, Hold, Notice, Verdict
from .historian import MODES, Alarm, Audit, TickRecord, check_request_id, utc_now
from .safety import Safety
from .transport import ConnectionLost, Reading, Transport, TransportError

__all__ = ["OperatorAction", "RunSummary", "run", "track"]  # settings: pbrlab.live.config (imported here too)

LOG = logging.getLogger("pbrlab.live")
READ = ("clock", "biomass", "light", "reference", "reference_rate", "d_current", "mode")
"""The names read at each tick (those the transport maps)."""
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
        The new value: the mode's name, y_ref [kg m^-3] or D [h^-1].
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
        if self.action == "reference":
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
        ``"ticks"``, ``"until"`` or ``"clock-stopped"`` (the server's clock stood still for wait_timeout).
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


def _value(r: Reading | None) -> float:
    """The float value of a Good (or Uncertain) reading, nan otherwise."""
    if r is None or r.quality == "bad" or isinstance(r.value, str):
        return math.nan
    try:
        return float(r.value)
    except (TypeError, ValueError):
        return math.nan


def _good(r: Reading | None) -> float:
    """The float value of a Good reading, nan otherwise."""
    return _value(r) if r is not None and r.quality == "good" else math.nan


@dataclass
class _Loop:
    """The state of one :func:`run` (its fields are what carries from one tick to the next)."""

    transport: Transport
    controller: Controller
    historian: Any
    cfg: RuntimeConfig
    log: logging.Logger
    operator: asyncio.Queue | None
    names: tuple[str, ...] = ()
    mapped: set[str] = field(default_factory=set)
    writable: set[str] = field(default_factory=set)
    gate: Gate = field(init=False)
    hold: Hold = field(init=False)
    safety: Safety = field(init=False)
    k: int = 0
    applied: float | None = None  # D applied over the last interval [h^-1] (None: unknown / first tick)
    fresh: bool = True  # first tick of a run or after a restart from scratch: u_prev None
    written: float | None = None  # D written for the last interval (pump check)
    mode: str = "auto"
    mode_seen: str | None = None
    ref_seen: float = math.nan
    ref_override: float | None = None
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
    verdicts: dict[str, int] = field(default_factory=dict)
    error_streak: bool = False
    manual_D: OperatorAction | None = None  # a manual-D action to write at this tick
    unpicklable: bool = False

    def __post_init__(self) -> None:
        c, g, s = self.cfg, self.cfg.gate, self.cfg.safety
        self.gate = Gate(c.stale_after, g.stuck_n, g.hampel_window, g.hampel_k, g.y_range, g.accept_uncertain)
        self.hold = Hold(g.hold_max, s.bounds.clip(g.safe_D, s.bounds.D_min))
        self.safety = Safety(s.bounds, c.Ts, s.max_rate, s.washout_X, s.washout_D, s.pump_tol, s.pump_ticks)
        mapped = getattr(self.transport, "nodes", None)
        self.mapped = {n for n in (*READ, "period") if mapped is None or n in mapped}
        self.names = tuple(n for n in READ if n in self.mapped)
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
            r = await self.call(lambda left=left: self.transport.wait_update("clock", self.clock_src, left))
            if r is None:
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


async def run(transport: Transport, controller: Controller, historian: Any, config: RuntimeConfig, *,
              ticks: int | None = None, until: float | None = None, resume: bool = False,
              operator: asyncio.Queue | None = None, log: logging.Logger = LOG) -> RunSummary:
    """Run ``controller`` against the plant behind ``transport``, recording every tick in ``historian``.

    Parameters
    ----------
    transport : Transport
        The plant (connected here; closed on return).
    controller : Controller
        Any controller of the :mod:`pbrlab.control` protocol (``reset()``, ``step(sample)``).
    historian : Historian
        Where ticks, checkpoints, alarms and audit rows go (:class:`pbrlab.live.historian.Historian`).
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
    cTs = getattr(controller, "Ts", None)
    if isinstance(cTs, int | float) and abs(cTs - config.Ts) > 1e-12 * config.Ts:
        raise ValueError(f"{type(controller).__name__} was built for Ts = {cTs:g} h, the runtime ticks at "
                         f"Ts = {config.Ts:g} h")
    if ticks is not None:
        _int("ticks", ticks, 0)
    _num("until", until, lo=0.0, unit="h", none=True)
    if ticks is None and until is None:
        log.debug("no ticks or until given: running until the plant's clock stops")
    await transport.connect()
    try:
        L = _Loop(transport, controller, historian, config, log, operator)
        if config.reference is None and "reference" not in L.names:
            raise ValueError("the transport maps no reference node; give RuntimeConfig.reference [kg m^-3]")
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
    name = type(L.controller).__name__
    last = L.historian.last() if resume else None
    if last is None:
        L.controller.reset()
        L.k = k_now
        L.audit(None, math.nan, "pbrlab", "start", None, name)
        return "no", clock
    rec = last[0]
    if math.isfinite(_good(rd.get("clock"))) and clock < rec.t - 1e-6 * cfg.Ts:
        raise ValueError(f"the server's clock reads {clock:.6g} h, before the historian's last tick k={rec.k} "
                         f"(t = {rec.t:.6g} h): a new plant run, not this one; start a new historian (--db)")
    L.k, L.gap = rec.k + 1, "runtime down"
    ck = L.historian.checkpoint() if hasattr(L.historian, "checkpoint") else (last if last[1] else None)
    if ck is not None and ck[1] is not None and clock - ck[0].t <= cfg.resume_window + 1e-9 * cfg.Ts:
        restored = pickle.loads(ck[1])  # our own historian's checkpoint (pickle.dumps of the controller)
        if type(restored) is not type(L.controller):
            raise ValueError(f"the historian's checkpoint is a {type(restored).__name__}, not a {name}; "
                             "resume with the controller that wrote it")
        L.controller = restored
        L.applied = None if math.isnan(rec.D_applied) else float(rec.D_applied)
        L.fresh = False
        L.mode = rec.mode if rec.mode in MODES else "auto"
        L.audit(None, math.nan, "pbrlab", "resume", f"k={rec.k}", f"restored checkpoint of k={ck[0].k}")
        L.log.info("resume: restored the checkpoint of tick %d (t = %.6g h, clock %.6g h)", ck[0].k, ck[0].t, clock)
        return "restored", clock
    age = clock - ck[0].t if ck is not None else math.inf
    L.controller.reset()
    why = "no checkpoint" if ck is None else f"checkpoint {age:.4g} h old > resume_window {cfg.resume_window:g} h"
    L.audit(None, math.nan, "pbrlab", "resume", f"k={rec.k}", f"reset ({why})")
    L.log.warning("resume: %s; starting %s from scratch", why, name)
    return "reset", clock


async def _main(L: _Loop, ticks: int | None, until: float | None, resume: bool) -> RunSummary:
    resumed, _ = await _start(L, resume)
    try:
        return await _ticks(L, ticks, until, resumed)
    except TransportError as exc:
        L.pending_alarms.append(Alarm(None, math.nan, utc_now(), "link-lost", 1000, str(exc)[:300]))
        raise
    finally:  # what no tick recorded (an operator action before the clock stopped, the reason of a stop)
        if (L.pending_alarms or L.pending_audit) and hasattr(L.historian, "add_events"):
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
        r = await L.wait_clock(L.k * Ts)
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
    return RunSummary(done, L.missed, first, last_k, L.alarms, L.reconnects, resumed, stopped, dict(L.verdicts),
                      L.controller)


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
        L.k, L.written = kc, None
    return k_until is not None and L.k > k_until


async def _operator(L: _Loop, k: int, t: float) -> None:
    """Apply the operator actions queued since the last tick (each one audited)."""
    for a in L.drain():
        if a.action == "mode":
            code = await L.call(lambda a=a: L.transport.write("mode", a.value)) if "mode" in L.writable else 0
            if code != 0:
                L.audit(k, t, a.who, "mode", L.mode, f"refused 0x{code:08X} ({a.value})", a.request)
                continue
            old, L.mode = L.mode, str(a.value)
            L.mode_seen = L.mode
            L.audit(k, t, a.who, "mode", old, L.mode, a.request)
        elif a.action == "reference":
            old = L.ref_seen if math.isfinite(L.ref_seen) else (L.ref_override or L.cfg.reference)
            code = 0
            if "reference" in L.writable:
                code = await L.call(lambda a=a: L.transport.write("reference", float(a.value)))
            if code != 0:
                L.audit(k, t, a.who, "reference", old, f"refused 0x{code:08X} ({a.value})", a.request)
                continue
            if "reference" in L.writable:
                L.ref_seen = float(a.value)
            L.ref_override = float(a.value)
            L.audit(k, t, a.who, "reference", old, a.value, a.request)
        elif L.mode != "manual":
            L.log.warning("manual-D %s by %s refused: the runtime is in auto mode", a.value, a.who)
            L.audit(k, t, a.who, "manual-D", None, f"refused in auto ({a.value})", a.request)
        else:
            _drop_manual_D(L, k, t, f"superseded by {a.value} of {a.who}")
            L.manual_D = a  # written at this tick, answering its sample


def _drop_manual_D(L: _Loop, k: int, t: float, why: str) -> None:
    """Audit a manual D that will not be written (and close its request) as refused, and forget it."""
    if L.manual_D is not None:
        a, L.manual_D = L.manual_D, None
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


async def _tick(L: _Loop, rd: dict[str, Reading], clock: Reading, t_c: float) -> bool:
    """Run tick L.k; False when it was recorded as missed instead (its command went stale in an outage)."""
    cfg, k = L.cfg, L.k
    t = k * cfg.Ts
    yb = rd.get("biomass")
    y = _value(yb)
    status = int(yb.status) if yb is not None else 0x80000000
    source = math.nan
    if yb is not None and yb.source_time is not None and clock.source_time is not None:
        source = t_c + (yb.source_time - clock.source_time).total_seconds() / 3600.0
    v: Verdict = L.gate.step(y, status, source, t_c)
    # mode and reference as the plant shows them (changes there are audited as "opcua")
    m = rd.get("mode")
    if m is not None and m.quality == "good" and m.value in MODES:
        if L.mode_seen is not None and m.value != L.mode_seen:
            L.audit(k, t, cfg.who, "mode", L.mode, m.value)
            L.mode = str(m.value)
        elif L.mode_seen is None:
            L.mode = str(m.value)
        L.mode_seen = str(m.value)
    y_ref, y_ref_dot = _good(rd.get("reference")), _good(rd.get("reference_rate"))
    if math.isfinite(y_ref):
        if math.isfinite(L.ref_seen) and y_ref != L.ref_seen:
            L.audit(k, t, cfg.who, "reference", L.ref_seen, y_ref)
        L.ref_seen = y_ref
    else:  # no (good) reference node: the operator's, the config's, or the last one the node showed
        y_ref = next((r for r in (L.ref_override, cfg.reference, L.ref_seen) if r is not None and math.isfinite(r)),
                     math.nan)
        y_ref_dot = 0.0
    if not math.isfinite(y_ref_dot):
        y_ref_dot = 0.0
    q0 = _good(rd.get("light"))
    current = _good(rd.get("d_current"))
    current_D = current if math.isfinite(current) else None
    prior = current_D if current_D is not None else L.applied  # D applied over the last interval
    u_prev = None if L.fresh else prior
    D_asked, diag, ok, why = math.nan, {}, False, v.verdict
    sample = Sample(t, y, y_ref, y_ref_dot, q0, u_prev)
    if v.usable and not math.isfinite(y_ref):
        why = "no reference"
        if not L.error_streak:
            L.alarm(k, t, Notice("no-reference", 700, "the reference node reads Bad and no fallback is known"))
        L.error_streak = True
    elif v.usable:
        try:
            D_asked = float(L.controller.step(sample))
            if not math.isfinite(D_asked):
                raise ValueError(f"step returned D = {D_asked!r}")
            ok, L.error_streak = True, False
        except Exception as exc:  # noqa: BLE001 - a live loop never dies of a controller's error
            L.log.exception("controller %s failed at t = %.6g h", type(L.controller).__name__, t)
            if not L.error_streak:
                L.alarm(k, t, Notice("controller-error", 700, f"{type(exc).__name__}: {exc}"[:300]))
            L.error_streak, why = True, "controller error"
        for name in getattr(L.controller, "diagnostics", ()):
            try:
                diag[name] = float(getattr(L.controller, name))
            except Exception:  # noqa: BLE001
                diag[name] = math.nan
    for n in v.alarms:
        L.alarm(k, t, n)
    D_written = math.nan
    if L.mode == "manual":
        response = "manual"
        for n in L.hold.step(t, True, prior)[2]:
            L.alarm(k, t, n)
        D_applied = prior if prior is not None else math.nan
        if L.manual_D is not None:
            a, L.manual_D = L.manual_D, None
            D_m = float(a.value)
            code = await L.call(lambda: L.transport.write("d_target", D_m, clock.source_time))
            L.audit(k, t, a.who, "manual-D", prior, D_m if code == 0 else f"refused 0x{code:08X} ({D_m})", a.request)
            if code == 0:
                D_written = D_applied = D_m
        if ok and math.isfinite(D_applied):
            try:
                track(L.controller, sample, D_applied)
            except Exception:  # noqa: BLE001 - a user's track() must not stop the loop either
                L.log.exception("controller %s failed to track D = %.6g h^-1", type(L.controller).__name__, D_applied)
        L.written = None
    else:
        _drop_manual_D(L, k, t, "the mode is auto at this tick")  # never applied later, stale, on a next manual
        response, D_hold, notices = L.hold.step(t, ok, prior, why)
        lim = L.safety.step(D_asked if response == "control" else D_hold, y=y if v.usable else math.nan,
                            D_prev=prior, written_prev=L.written, current=current_D)
        for n in (*notices, *lim.alarms):
            L.alarm(k, t, n)
        D_written = lim.D
        try:
            code = await _write_D(L, D_written, clock, t)
        except _Late as exc:
            L.log.warning("tick %d missed: the link came back at %s, past its interval; D = %.6g h^-1 not sent",
                          k, exc, D_written)
            L.historian.record_missed([k], [t], "connection lost", alarms=L.pending_alarms)
            L.alarms += len(L.pending_alarms)
            L.pending_alarms = []
            L.applied, L.written, L.missed = prior, None, L.missed + 1
            return False
        if code == 0:
            D_applied, L.written = D_written, D_written
        else:
            L.alarm(k, t, Notice("write-refused", 700, f"d_target = {D_written:.6g} h^-1 refused (0x{code:08X})"))
            D_applied, L.written = (prior if prior is not None else math.nan), None
    L.applied = None if math.isnan(D_applied) else D_applied
    L.fresh = False
    L.verdicts[v.verdict] = L.verdicts.get(v.verdict, 0) + 1
    try:
        state = pickle.dumps(L.controller)
    except Exception as exc:  # noqa: BLE001 - a user's controller that cannot be pickled runs without checkpoints
        state = None
        if not L.unpicklable:
            L.log.warning("controller %s cannot be pickled (%s): no checkpoints", type(L.controller).__name__, exc)
            L.alarm(k, t, Notice("no-checkpoint", 400, f"controller cannot be pickled ({type(exc).__name__})"))
        L.unpicklable = True
    rec = TickRecord(k=k, t=t, wall=utc_now(), y=y, y_status=status,
                     y_source=None if yb is None or yb.source_time is None else yb.source_time.isoformat(),
                     q0=q0, y_ref=y_ref, y_ref_dot=y_ref_dot, verdict=v.verdict, D_asked=D_asked,
                     D_applied=D_applied, D_written=D_written, mode=L.mode, response=response, diag=diag)
    audit = [a if a.k is not None else replace(a, k=k, t=t) for a in L.pending_audit]  # start/resume: first tick
    L.historian.record(rec, state=state, alarms=L.pending_alarms, audit=audit, applied_before=current_D)
    L.alarms += len(L.pending_alarms)
    L.pending_alarms, L.pending_audit = [], []
    return True

