"""The live tick as a pure decision: what one tick's readings make the runtime do.

:func:`decide` takes the plain values one tick read (:class:`Readings`) and the state that carries from
tick to tick (:class:`TickState`: the controller, the quality gate, the hold, the safety layer and the
few values the loop remembers) and returns a :class:`Decision`: the gate's verdict, the controller's D,
the response (control, hold, safe, manual), the D to write after the safety layer, and the alarms and audit
rows the tick raised. :func:`settle` then says what the tick did once the write was answered (or presumed
accepted, for the write-ahead record of :mod:`pbrlab.live.runtime`).

Neither does any I/O, reads a clock or awaits: the async shell (:func:`pbrlab.live.runtime.run`) reads the
plant, calls them, writes D and records. They update ``state`` in place (the controller is stepped, the
gate's history grows), so that the same readings from the same state give the same decisions: the tests of
the gate, hold and safety logic over fault sequences (bad status, stale, stuck, outliers, pump failure)
call :func:`decide` alone, without a server.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from .. import checks
from ..control import Controller, Move, Sample
from .config import RuntimeConfig
from .forecast import read_forecast
from .gate import Gate, Hold, Notice, Verdict, gate_sensors, track
from .historian import MODES
from .led import settle_led
from .nodes import SENSORS
from .readings import Readings
from .references import ReferenceSource, ReferenceSpec, gate_light
from .safety import Safety

__all__ = ["Readings", "TickState", "Decision", "Settled", "decide", "settle", "settle_led", "track"]


@dataclass
class TickState:
    """What carries from one tick to the next (updated in place by :func:`decide` and :func:`settle`).

    Parameters
    ----------
    controller : Controller
        The controller (stepped by :func:`decide`).
    cfg : RuntimeConfig
        The runtime's settings (the gate, hold and safety layer are built from it).

    Attributes
    ----------
    gate, hold, safety : Gate, Hold, Safety
        The quality gate, the hold and the safety layer, built from ``cfg``.
    applied : float or None
        D applied over the last interval [h^-1] (None: unknown, or the first tick).
    fresh : bool
        First tick of a run or after a restart from scratch (u_prev None).
    written : float or None
        D written for the last interval [h^-1] (None: none; no pump check).
    mode : str
        ``"auto"`` or ``"manual"``.
    mode_seen, ref_seen : str or None, float
        The mode and reference [kg m^-3] the plant showed last (changes are audited).
    ref_override : float or None
        The operator's reference [kg m^-3] when the plant has no reference node (it wins over a computed one,
        and over the MPC, which then no longer plans D).
    reference : ReferenceSource or None
        The reference the runtime computes (``cfg.reference`` a :class:`~pbrlab.live.references.ReferenceSpec`),
        with its state (the measured light, the attainable trajectory, the MPC); None for a plain number.
    error_streak : bool
        The controller (or the reference) failed on the last usable tick (its alarm was raised).
    light_streak : bool
        The last tick's light reading was bad (its ``light-bad`` alarm was raised).
    sensor_streak, sensor_last : dict of str to bool, dict of str to tuple of (float, float)
        The last tick's reading of that extra sensor was rejected (its ``<name>-bad`` alarm was raised); the source
        time [h] and value of its last reading used (a repeat is ``no-update``, :func:`~pbrlab.live.gate.gate_sensors`).
    forecast_streak : bool
        The last tick's forecast node was unusable (its ``forecast-bad`` alarm was raised).
    manual_D : OperatorAction or None
        An operator's manual D (:class:`pbrlab.live.runtime.OperatorAction`) to write at this tick.
    verdicts : dict of str to int
        Count of each gate verdict [count].
    led_applied : float or None
        The LED light in force over the last interval as the runtime knows it [µmol m^-2 s^-1] (the one written and
        accepted; None: none yet, or the run has no LED).
    """

    controller: Controller
    cfg: RuntimeConfig
    gate: Gate = field(init=False)
    hold: Hold = field(init=False)
    safety: Safety = field(init=False)
    applied: float | None = field(default=None, init=False)
    fresh: bool = field(default=True, init=False)
    written: float | None = field(default=None, init=False)
    mode: str = field(default="auto", init=False)
    mode_seen: str | None = field(default=None, init=False)
    ref_seen: float = field(default=math.nan, init=False)
    ref_override: float | None = field(default=None, init=False)
    reference: ReferenceSource | None = field(default=None, init=False)
    error_streak: bool = field(default=False, init=False)
    light_streak: bool = field(default=False, init=False)
    sensor_streak: dict[str, bool] = field(default_factory=dict, init=False)
    sensor_last: dict[str, tuple[float, float]] = field(default_factory=dict, init=False)
    forecast_streak: bool = field(default=False, init=False)
    manual_D: Any = field(default=None, init=False)
    verdicts: dict[str, int] = field(default_factory=dict, init=False)
    led_applied: float | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        c, g, s = self.cfg, self.cfg.gate, self.cfg.safety
        self.gate = Gate(c.stale_after, g.stuck_n, g.hampel_window, g.hampel_k, g.y_range, g.accept_uncertain)
        self.hold = Hold(g.hold_max, s.bounds.clip(g.safe_D, s.bounds.D_min))
        self.safety = Safety(s.bounds, c.Ts, s.max_rate, s.washout_X, s.washout_D, s.pump_tol, s.pump_ticks, s.led)
        if isinstance(c.reference, ReferenceSpec):
            self.reference = ReferenceSource(c.reference, c.Ts, s.bounds)

    @property
    def fallback(self) -> float | None:
        """The constant y_ref [kg m^-3] of the config (a number, or a constant reference), else None."""
        ref = self.cfg.reference
        if isinstance(ref, ReferenceSpec):
            return ref.value if ref.kind == "constant" else None
        return ref

    @property
    def mpc_plans(self) -> bool:
        """Whether the MPC of the reference plans D at this tick (no operator's reference overrides it)."""
        return self.reference is not None and self.reference.plans_D and self.ref_override is None

@dataclass(frozen=True)
class Decision:
    """What :func:`decide` made of one tick.

    Attributes
    ----------
    k : int
        Tick index [count].
    t : float
        Tick time k Ts [h].
    verdict : Verdict
        The gate's verdict on the biomass sample.
    sample : Sample
        The sample the controller was (or would have been) stepped on.
    D_asked : float
        The controller's D [h^-1] (nan when it was not stepped or failed).
    diag : dict of str to float
        The controller's diagnostics after the step.
    response : str
        ``control``, ``hold``, ``safe`` or ``manual``.
    mode : str
        The mode at this tick (``auto`` / ``manual``).
    write : float or None
        The D to write to the pump for [t_k, t_k+1) [h^-1], after the safety layer; None: nothing to write
        (manual mode without an operator's D).
    manual : object
        The operator's manual-D action that ``write`` answers (manual mode), else None.
    prior : float or None
        The D applied over the last interval [h^-1] (None: unknown).
    stepped : bool
        True when the controller gave a usable D.
    notices : tuple of Notice
        Alarms raised by the tick.
    audits : tuple of tuple
        Audit rows ``(who, action, old, new, request)`` raised by the tick (changes seen on the plant, a manual D
        refused in auto mode).
    error : BaseException or None
        What the controller raised (for the shell's log).
    q_led_asked : float
        The LED light the controller asked [µmol m^-2 s^-1] (nan: a run without an LED, a plain D, not stepped).
    q_led_write : float or None
        The LED light to write to ``light_target`` for [t_k, t_k+1) [µmol m^-2 s^-1], after the safety layer; None:
        nothing to write (no LED, or manual mode: the LED holds).
    q_led_prior : float or None
        The LED light applied over the last interval [µmol m^-2 s^-1] (the Sample's q_led; None: no LED).
    """

    k: int
    t: float
    verdict: Verdict
    sample: Sample
    D_asked: float
    diag: dict[str, float]
    response: str
    mode: str
    write: float | None
    manual: Any
    prior: float | None
    stepped: bool
    notices: tuple[Notice, ...] = ()
    audits: tuple[tuple[str, str, object, object, int | None], ...] = ()
    error: BaseException | None = None
    q_led_asked: float = math.nan
    q_led_write: float | None = None
    q_led_prior: float | None = None


@dataclass(frozen=True)
class Settled:
    """What one tick did, once its write was answered (see :func:`settle`).

    Attributes
    ----------
    D_applied : float
        The D applied over [t_k, t_k+1) as known now [h^-1] (nan: unknown); the next tick corrects it from
        the pump's feedback.
    D_written : float
        The D sent to the pump [h^-1] (nan: none).
    notices : tuple of Notice
        Alarms raised by the answer (a refused write).
    audits : tuple of tuple
        Audit rows ``(who, action, old, new, request)`` (the operator's manual D).
    error : BaseException or None
        What the controller's ``track`` raised (for the shell's log).
    q_led_applied : float
        The LED light in force over [t_k, t_k+1) as known now [µmol m^-2 s^-1] (nan: the run has no LED).
    """

    D_applied: float
    D_written: float
    notices: tuple[Notice, ...] = ()
    audits: tuple[tuple[str, str, object, object, int | None], ...] = ()
    error: BaseException | None = None
    q_led_applied: float = math.nan


def _finite(x: float | None) -> float | None:
    return x if x is not None and math.isfinite(x) else None


def _use_forecast(r: Readings, s: TickState, src: ReferenceSource, t: float) -> tuple[Notice, ...]:
    """Give the plant's forecast node to a reference with ``forecast = "node"`` (one alarm a streak of bad ones)."""
    if src.forecast is None or src.spec.forecast != "node":
        return ()
    got = read_forecast(r.light_forecast, r.forecast_status, t, r.forecast_source, s.cfg.stale_after)
    bad = isinstance(got, str)
    src.forecast.use_node(None if isinstance(got, str) else got)
    first, s.forecast_streak = bad and not s.forecast_streak, bad
    if not first:
        return ()
    return (Notice("forecast-bad", 500, f"the light_forecast node is not used ({got}); the forecast is the "
                                        "measured light until a good one"[:300]),)


def decide(readings: Readings, state: TickState) -> Decision:
    """The decision of one tick: quality gate, controller step, hold, safety layer (no I/O, no clock, no await).

    Parameters
    ----------
    readings : Readings
        What the tick read.
    state : TickState
        What carries from tick to tick; updated in place (the controller stepped, the gate, hold and safety
        layer advanced, the mode and reference as the plant shows them).

    Returns
    -------
    Decision
    """
    cfg, s, k = state.cfg, state, readings.k
    t = k * cfg.Ts
    r = readings
    notices: list[Notice] = []
    audits: list[tuple[str, str, object, object, int | None]] = []
    v: Verdict = s.gate.step(r.y, r.status, r.source, r.t_clock)
    # mode and reference as the plant shows them (changes there are audited under cfg.who)
    if r.mode in MODES:
        if s.mode_seen is not None and r.mode != s.mode_seen:
            audits.append((cfg.who, "mode", s.mode, r.mode, None))
            s.mode = str(r.mode)
        elif s.mode_seen is None:
            s.mode = str(r.mode)
        s.mode_seen = str(r.mode)
    src = s.reference
    q0, bad_light = gate_light(r.q0)  # the light the reference and the controller see (nan: none, or bad)
    if bad_light and not s.light_streak:
        notices.append(Notice("light-bad", 500, f"the light reads {r.q0!r} µmol m^-2 s^-1: not used, not "
                                                 "remembered (until a good reading)"[:300]))
    s.light_streak = bad_light
    if src is not None:
        notices.extend(_use_forecast(r, s, src, t))
        src.observe(k, q0)
    extra, sensor_notices = gate_sensors({n: getattr(r, n) for n in SENSORS}, r.t_clock, cfg.stale_after,
                                         s.sensor_streak, s.sensor_last)
    notices.extend(sensor_notices)
    ref_error: Exception | None = None
    y_ref, y_ref_dot = r.reference, r.reference_rate
    if math.isfinite(y_ref):
        if math.isfinite(s.ref_seen) and y_ref != s.ref_seen:
            audits.append((cfg.who, "reference", s.ref_seen, y_ref, None))
        s.ref_seen = y_ref
    if math.isfinite(y_ref) and (src is None or src.follows_node):
        pass  # the plant's reference node
    elif src is not None and not src.follows_node and s.ref_override is None:  # computed here
        try:
            y_ref, y_ref_dot = src.at(t, q0, r.y if v.usable else math.nan)
        except Exception as exc:  # noqa: BLE001 - a live loop never dies of a reference it cannot compute
            y_ref, y_ref_dot, ref_error = math.nan, 0.0, exc
    else:  # no (good) reference node: the operator's, the config's, or the last one the node showed
        y_ref = next((x for x in (s.ref_override, s.fallback, s.ref_seen) if x is not None and math.isfinite(x)),
                     math.nan)
        y_ref_dot = 0.0
    if not math.isfinite(y_ref_dot):
        y_ref_dot = 0.0
    current = _finite(r.current)
    prior = current if current is not None else s.applied  # D applied over the last interval
    led = cfg.safety.led
    q_prior = None if led is None else next(x for x in (_finite(r.q_led_applied), s.led_applied, led.q_init)
                                            if x is not None)  # the LED applied over the last interval
    if q_prior is not None:
        extra["q_led"] = q_prior
    sample = Sample(t, r.y, y_ref, y_ref_dot, q0, None if s.fresh else prior, **extra)
    D_asked, diag, ok, why, error = math.nan, {}, False, v.verdict, None
    q_asked, moved = math.nan, False
    planner = src.mpc if src is not None and s.mpc_plans else None  # the MPC plans D: the controller is not stepped
    if v.usable and planner is None and not math.isfinite(y_ref):
        why = "no reference"
        if not s.error_streak:
            notices.append(Notice("no-reference", 700, "the reference node reads Bad and no fallback is known"
                                  if src is None or src.follows_node else
                                  f"the {src.kind} reference cannot be computed at this tick (no light or biomass)"
                                  if ref_error is None else f"the {src.kind} reference cannot be computed at this "
                                  f"tick: {type(ref_error).__name__}: {ref_error}"[:300]))
        s.error_streak = True
    elif v.usable:
        stepper = s.controller if planner is None else planner
        try:
            out: Any = stepper.step(sample)  # a D, or a Move (D, q_led) in a run with an LED
            if isinstance(out, Move):
                if led is None:
                    raise ValueError(f"{type(stepper).__name__} returned a Move (D and q_led), but the run has no LED "
                                     "(set led = true in the runtime config's [safety]; Python: "
                                     "SafetyConfig(led=LightBounds(...)))")
                out, q_asked, moved = out.D, checks.reading("q_led", out.q_led), True
            D_asked = float(out)
            if not math.isfinite(D_asked):
                raise ValueError(f"step returned D = {D_asked!r}")
            ok, s.error_streak = True, False
        except Exception as exc:  # noqa: BLE001 - a live loop never dies of a controller's error
            error, q_asked, moved = exc, math.nan, False
            if not s.error_streak:
                notices.append(Notice("controller-error", 700, f"{type(exc).__name__}: {exc}"[:300]))
            s.error_streak, why = True, "controller error"
        for name in getattr(stepper, "diagnostics", ()):
            try:
                diag[name] = float(getattr(stepper, name))
            except Exception:  # noqa: BLE001
                diag[name] = math.nan
        if planner is not None and src is not None:
            notices.extend(src.mpc_notice(D_asked))
    notices.extend(v.alarms)
    manual, write, q_write = None, None, None
    if s.mode == "manual":
        response = "manual"
        notices.extend(s.hold.step(t, True, prior)[2])
        if s.manual_D is not None:
            manual, s.manual_D = s.manual_D, None
            write = float(manual.value)
    else:
        if s.manual_D is not None:  # never applied later, stale, on a next manual
            a, s.manual_D = s.manual_D, None
            audits.append((a.who, "manual-D", None, f"refused: the mode is auto at this tick ({float(a.value)})",
                           a.request))
        response, D_hold, held = s.hold.step(t, ok, prior, why)
        lim = s.safety.step(D_asked if response == "control" else D_hold, y=r.y if v.usable else math.nan,
                            D_prev=prior, written_prev=s.written, current=current)
        notices.extend((*held, *lim.alarms))
        write = lim.D
        if q_prior is not None:  # the LED: the controller's light on a controlled tick, else the last one holds
            ctl = response == "control"
            lit = s.safety.light(q_asked if ctl else math.nan, prev=q_prior, asked=ctl and moved)
            notices.extend(lit.alarms)
            q_write = lit.D
    s.verdicts[v.verdict] = s.verdicts.get(v.verdict, 0) + 1
    return Decision(k, t, v, sample, D_asked, diag, response, s.mode, write, manual, prior, ok, tuple(notices),
                    tuple(audits), error, q_asked, q_write, q_prior)


def settle(state: TickState, d: Decision, code: int | None) -> Settled:
    """What the tick did once its write was answered; updates ``state`` (the D applied, the D written).

    Parameters
    ----------
    state : TickState
        The state :func:`decide` updated for ``d``.
    d : Decision
        The tick's decision.
    code : int or None
        The pump's answer to the write of ``d.write`` [count: an OPC UA status code] (0 accepted; presumed 0
        for the write-ahead record); None when nothing was written.

    Returns
    -------
    Settled
    """
    s = state
    prior = d.prior if d.prior is not None else math.nan
    notices: list[Notice] = []
    audits: list[tuple[str, str, object, object, int | None]] = []
    D_written, error = math.nan, None
    if d.mode == "manual":
        D_applied = prior
        if d.manual is not None and d.write is not None:
            a = d.manual
            audits.append((a.who, "manual-D", d.prior, d.write if code == 0 else f"refused 0x{code:08X} ({d.write})",
                           a.request))
            if code == 0:
                D_written = D_applied = d.write
        if d.stepped and math.isfinite(D_applied):
            try:
                track(s.controller, d.sample, D_applied)
            except Exception as exc:  # noqa: BLE001 - a user's track() must not stop the loop either
                error = exc
        s.written = None
    elif code == 0 and d.write is not None:
        D_written = D_applied = d.write
        s.written = d.write
    else:
        D_written = math.nan if d.write is None else d.write
        if d.write is not None:
            notices.append(Notice("write-refused", 700, f"d_target = {d.write:.6g} h^-1 refused (0x{code or 0:08X})"))
        D_applied, s.written = prior, None
    s.applied = None if math.isnan(D_applied) else D_applied
    s.fresh = False
    q_applied, _ = settle_led(s, d, None if d.q_led_write is None else 0)  # presumed accepted (write-ahead)
    return Settled(D_applied, D_written, tuple(notices), tuple(audits), error, q_applied)
