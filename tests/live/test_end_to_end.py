"""End to end over real OPC UA on loopback: VirtualReactor (server) + OpcUaTransport + runtime.run + Historian.

Each test starts a virtual reactor on 127.0.0.1 port 0 in its own event loop, runs the runtime against it and
asserts on the historian's rows (read back with RunLog) and on the plant's side, captured by wrapping the
reactor's PlantStepper.advance (true X, the measurement before faults, the D the pump applied per interval).
Every run is bounded in ticks and in wall time (``LIMIT``); runtime waits are bounded by ``wait_timeout``.
"""

from __future__ import annotations

import asyncio
import math
import statistics
from dataclasses import dataclass, field, replace
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from pbrlab import get_scenario, run_metrics, simulate, simulate_many
from pbrlab.control import Sample
from pbrlab.live.config import GateConfig, RuntimeConfig
from pbrlab.live.export import export, read_trajectory
from pbrlab.live.faults import (
    BAD_SENSOR_FAILURE,
    UNCERTAIN_NOT_ACCURATE,
    BadStatus,
    Delay,
    Drift,
    Dropout,
    Pump,
    Restart,
    Spike,
    Stuck,
    Uncertain,
)
from pbrlab.live.historian import Historian, RunLog
from pbrlab.live.opcua import OpcUaTransport
from pbrlab.live.runtime import run
from pbrlab.live.server import ServerConfig, VirtualReactor
from pbrlab.registry import KINDS, get_kind

LOCAL = "opc.tcp://127.0.0.1:0"
LIMIT = 300.0  # wall seconds for one lockstep run: a hang guard (a run takes seconds), never the measurement
HANG_GUARD = 600.0  # wall seconds for the 50 h run at speed 3600 (50 s at the least): a hang guard, not a measurement
SEED = 3


@dataclass
class Plant:
    """What the reactor did, per sample k: true X, the measurement before faults, the D applied over [t_k, t_k+1]."""

    X: dict[int, float] = field(default_factory=dict)
    y: dict[int, float] = field(default_factory=dict)
    applied: dict[int, float] = field(default_factory=dict)
    alarms: list = field(default_factory=list)
    late: int = 0


@dataclass
class Live:
    rows: list
    alarms: list
    audit: list
    plant: Plant
    summary: object
    db: Path


def capture(reactor: VirtualReactor) -> Plant:
    """Wrap the reactor's stepper (this instance only) to record the plant side of each interval."""
    st, plant = reactor.stepper, Plant()
    advance = st.advance

    def spy(D):
        k = st.k
        plant.X[k], plant.y[k] = st.X, st.measurement()[0]
        out = advance(D)
        plant.applied[k] = float(out)
        return out

    st.advance = spy
    return plant


async def _live(db: Path, controller, ticks: int | None, *, until: float | None = None, faults=(), seed=SEED,
                deadline=10.0, speed=None, config: RuntimeConfig | None = None) -> Live:
    scfg = ServerConfig(endpoint=LOCAL, lockstep=speed is None, speed=speed, deadline=deadline, seed=seed,
                        faults=tuple(faults))
    async with VirtualReactor(scfg) as reactor:
        plant = capture(reactor)
        h = Historian(db, meta={"scenario": "light-step"})
        try:
            cfg = config or RuntimeConfig(wait_timeout=10.0)
            summary = await run(OpcUaTransport(reactor.endpoint), controller, h, cfg, ticks=ticks, until=until)
        finally:
            h.close()
        st = reactor.stepper
        plant.X[st.k], plant.y[st.k] = st.X, st.measurement()[0]
        plant.alarms, plant.late = list(reactor.alarms), reactor.late
    with RunLog(db) as log:
        return Live(log.ticks(), log.alarms(), log.audit(), plant, summary, db)


def live(tmp_path: Path, controller, ticks: int | None, limit: float = LIMIT, **kw) -> Live:
    return asyncio.run(asyncio.wait_for(_live(tmp_path / "run.sqlite", controller, ticks, **kw), limit))


def contiguous(rows) -> None:
    """Every k from the first to the last recorded exactly once (a tick or a missed row)."""
    ks = [r.k for r in rows]
    assert ks == list(range(ks[0], ks[-1] + 1)), "a tick is missing or recorded twice"


# -- 1. lockstep reproduces simulate; speed 3600 within noise ----------------------------------------------------


@pytest.mark.parametrize("kind", list(KINDS))
def test_lockstep_light_step_reproduces_simulate(tmp_path, kind):
    """Same seed, same noise stream: X (plant side), y and D (historian) equal simulate's to 1e-9."""
    off = simulate(get_scenario("light-step"), get_kind(kind).make(), seed=SEED)
    n = off.t.size
    res = live(tmp_path, get_kind(kind).make(), n)
    rows = res.rows
    assert [r.k for r in rows] == list(range(n)) and {r.verdict for r in rows} == {"good"}
    assert res.summary.missed == 0 and res.plant.late == 0
    X = np.array([res.plant.X[k] for k in range(n)])
    y, D = (np.array([getattr(r, f) for r in rows]) for f in ("y", "D_written"))
    np.testing.assert_allclose(X, off.X, rtol=0, atol=1e-9)
    np.testing.assert_allclose(y, off.y, rtol=0, atol=1e-9)
    np.testing.assert_allclose(D, off.D, rtol=0, atol=1e-9)
    # the D the pump applied over each interval is the D written for it, and the historian says so
    np.testing.assert_allclose([res.plant.applied[k] for k in range(n - 1)], D[:-1], rtol=0, atol=1e-9)
    # the last sample is the horizon: its command is refused (BadInvalidState), the pump keeps the D before it
    np.testing.assert_allclose([r.D_applied for r in rows], [*D[:-1], D[-2]], rtol=0, atol=1e-9)
    assert [a.code for a in res.alarms if a.k == n - 1] == ["write-refused"]
    np.testing.assert_allclose([r.t for r in rows], off.t, rtol=0, atol=1e-12)
    for name, arr in off.extras.items():  # the iP's F_est, as simulate reports it
        np.testing.assert_allclose([r.diag[name] for r in rows], arr, rtol=0, atol=1e-9)


def test_speed_3600_fifty_hours_within_noise_of_offline(tmp_path):
    """A 50 h run at 3600x wall time: metrics within 3 seed-to-seed standard deviations of the offline run.

    Tolerance: at speed 3600 a tick has Ts / 3600 = 0.1 s of wall time; a command that arrives after the plant
    advanced applies one interval late (and a tick the clock passed is missed), so the run is not the lockstep
    one. Its IAE, ISE and productivity (on the plant's true X, and IAE on the exported y) must lie within 3
    standard deviations of the spread over 20 seeds of the offline run, around the offline run of the same seed.

    The wall time is no part of the verdict (the run lasts 50 s at the least, more on a loaded machine, whose
    slower ticks the plant's clock follows): the 600 s limit is a hang guard only, and the wall time is printed.
    Ticks missed on a loaded machine (43 of 500 at a load of 9 on 2 cores, 80 s of wall time) are allowed up to
    a quarter of the run: each is recorded (contiguous rows), and the metrics are the verdict on what they cost.
    """
    kind = "model-free"
    sc = get_scenario("light-step")
    seeds = list(range(20))
    spread = [run_metrics(tr, sc.phases()) for tr in simulate_many(sc, [get_kind(kind).make() for _ in seeds],
                                                                    seed=seeds)]
    sd = {m: statistics.stdev(getattr(r, m) for r in spread) for m in ("IAE", "ISE", "productivity")}
    off = simulate(sc, get_kind(kind).make(), seed=SEED)
    m_off = run_metrics(off, sc.phases())
    loop = asyncio.new_event_loop()
    try:
        t0 = loop.time()
        res = loop.run_until_complete(asyncio.wait_for(
            _live(tmp_path / "run.sqlite", get_kind(kind).make(), None, until=50.0, speed=3600.0), HANG_GUARD))
        wall = loop.time() - t0
    finally:
        loop.close()
    print(f"speed 3600, 50 h: {wall:.1f} s of wall time, {res.summary.missed} ticks missed")
    n = off.t.size
    contiguous(res.rows)
    assert res.rows[0].k <= 1 and res.rows[-1].k == n - 1
    assert res.summary.missed <= n // 4, f"{res.summary.missed} ticks missed at speed 3600"
    # the plant's side: true X and the D the pump applied, on the full grid
    X = np.array([res.plant.X[k] for k in range(n)])
    Dp = np.array([res.plant.applied.get(k, math.nan) for k in range(n - 1)] + [res.rows[-1].D_written])
    m_live = run_metrics(replace(off, X=X, D=Dp), sc.phases())
    for m in ("IAE", "ISE", "productivity"):
        assert abs(getattr(m_live, m) - getattr(m_off, m)) <= 3 * sd[m], (m, getattr(m_live, m), getattr(m_off, m),
                                                                          sd[m])
    # the exported trajectory, X := y (the measurement), against the offline run with X := y
    tr = read_trajectory(export(res.db, tmp_path / "export"))
    assert tr.y.size == len(res.rows)
    if res.summary.missed == 0 and res.rows[0].k == 0:
        a = run_metrics(replace(tr, X=tr.y), sc.phases()).IAE
        b = run_metrics(replace(off, X=off.y), sc.phases()).IAE
        assert abs(a - b) <= 3 * sd["IAE"], (a, b, sd["IAE"])


# -- 2. each fault gives its documented response -----------------------------------------------------------------


class Ramp:
    """A picklable test controller: D = 0.05 + 0.002 k [h^-1], recording the u_prev of every sample it sees."""

    Ts = 0.1

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.seen: list[tuple[int, float | None]] = []

    def step(self, s: Sample) -> float:
        k = round(s.t / self.Ts)
        self.seen.append((k, s.u_prev))
        return 0.05 + 0.002 * k


def by_k(res: Live) -> dict:
    return {r.k: r for r in res.rows}


def alarm_ks(res: Live, code: str) -> list[int]:
    return [a.k for a in res.alarms if a.code == code]


SAFE_D = 0.02
W = range(20, 25)  # the ticks of a fault over [2.0, 2.5) h


def fault_run(tmp_path, faults, ticks=40, **gate) -> Live:
    cfg = RuntimeConfig(gate=GateConfig(safe_D=SAFE_D, **gate), wait_timeout=10.0)
    res = live(tmp_path, Ramp(), ticks, faults=faults, config=cfg)
    assert [r.k for r in res.rows] == list(range(ticks))  # lockstep, a long deadline: nothing missed
    return res


def assert_held(res: Live, window, verdict: str) -> None:
    """The gate's hold: verdict in the window, controller not stepped, D of the last interval held, then recovery."""
    r = by_k(res)
    k0, k1 = window[0], window[-1]
    assert all(r[k].verdict == verdict and r[k].response == "hold" for k in window), [
        (k, r[k].verdict, r[k].response) for k in window]
    assert all(math.isnan(r[k].D_asked) for k in window)
    assert all(r[k].D_written == r[k0 - 1].D_written for k in window)  # D held: that of the last good tick
    assert [k for k, _ in res.summary.controller.seen if k0 <= k <= k1] == []
    assert r[k1 + 1].verdict == "good" and r[k1 + 1].response == "control"
    assert alarm_ks(res, f"gate-{verdict}") == [k0] and alarm_ks(res, "gate-recovered") == [k1 + 1]


def test_dropout_is_no_update_and_holds_d(tmp_path):
    res = fault_run(tmp_path, [Dropout(2.0, 0.5)])
    assert_held(res, W, "no-update")
    r = by_k(res)
    assert all(r[k].y_source == r[19].y_source and r[k].y == r[19].y for k in W)  # the same sample read again


def test_long_dropout_holds_for_hold_max_then_safe_d(tmp_path):
    res = fault_run(tmp_path, [Dropout(2.0, 2.0)], ticks=45)
    r = by_k(res)
    assert [r[k].response for k in range(20, 40)] == ["hold"] * 10 + ["safe"] * 10  # hold_max 1 h after t = 1.9 h
    assert all(r[k].D_written == r[19].D_written for k in range(20, 30))
    assert all(r[k].D_written == SAFE_D for k in range(30, 40))
    assert alarm_ks(res, "gate-safe") == [30] and alarm_ks(res, "gate-recovered") == [40]
    # the plant ran on the safe D, and the controller's next sample says so (u_prev = the D applied)
    assert res.plant.applied[39] == SAFE_D and (40, SAFE_D) in res.summary.controller.seen


def test_bad_status_is_rejected_and_holds_d(tmp_path):
    res = fault_run(tmp_path, [BadStatus(2.0, 0.5)])
    assert_held(res, W, "bad-status")
    r = by_k(res)
    assert all(math.isnan(r[k].y) and r[k].y_status == BAD_SENSOR_FAILURE for k in W)


def test_uncertain_is_rejected_by_default(tmp_path):
    res = fault_run(tmp_path, [Uncertain(2.0, 0.5)])
    assert_held(res, W, "bad-status")
    r = by_k(res)
    assert all(r[k].y_status == UNCERTAIN_NOT_ACCURATE and r[k].y == res.plant.y[k] for k in W)


def test_uncertain_is_used_with_an_alarm_when_accepted(tmp_path):
    res = fault_run(tmp_path, [Uncertain(2.0, 0.5)], accept_uncertain=True)
    r = by_k(res)
    assert all(r[k].verdict == "good" and r[k].response == "control" and r[k].D_asked == 0.05 + 0.002 * k
               for k in W)
    assert alarm_ks(res, "uncertain") == list(W)


def test_stuck_value_is_caught_after_stuck_n(tmp_path):
    res = fault_run(tmp_path, [Stuck(2.0, 0.5)], stuck_n=3)
    r = by_k(res)
    assert all(r[k].y == res.plant.y[20] for k in W)  # the first sample of the window, repeated
    assert [r[k].verdict for k in W] == ["good", "good", "stuck", "stuck", "stuck"]  # 3 identical: stuck
    assert [r[k].response for k in W] == ["control", "control", "hold", "hold", "hold"]
    assert all(r[k].D_written == r[21].D_written for k in (22, 23, 24))
    assert alarm_ks(res, "gate-stuck") == [22] and alarm_ks(res, "gate-recovered") == [25]


def test_spike_is_an_outlier_with_hampel(tmp_path):
    res = fault_run(tmp_path, [Spike(2.0, 0.1, magnitude=0.5)], hampel_window=10, hampel_k=8.0)
    r = by_k(res)
    assert r[20].y == pytest.approx(1.5 * res.plant.y[20], rel=1e-12)
    assert r[20].verdict == "outlier" and r[20].response == "hold" and r[20].D_written == r[19].D_written
    assert r[21].verdict == "good" and alarm_ks(res, "gate-outlier") == [20]


def test_large_spike_is_out_of_range(tmp_path):
    res = fault_run(tmp_path, [Spike(2.0, 0.5, magnitude=9.0)], y_range=(0.0, 1.0))
    assert_held(res, W, "range")


def test_drift_is_added_and_caught_by_range_only(tmp_path):
    """A slow drift looks like growth to the gate: good until it leaves y_range (hi 0.25 kg m^-3)."""
    res = fault_run(tmp_path, [Drift(2.0, 1.0, rate=0.1)], y_range=(0.0, 0.25))
    r = by_k(res)
    win = range(20, 30)
    for k in win:
        assert r[k].y == pytest.approx(res.plant.y[k] + 0.1 * (k * 0.1 - 2.0), abs=1e-12)
        assert r[k].verdict == ("range" if r[k].y > 0.25 else "good")
    assert {r[k].verdict for k in win} == {"good", "range"}
    assert r[30].y == res.plant.y[30] and r[30].verdict == "good"


@pytest.mark.parametrize("fault, pumped", [(Pump(2.0, 1.0, D=0.3), lambda D: 0.3),
                                           (Pump(2.0, 1.0, factor=0.0), lambda D: 0.0)])
def test_pump_fault_alarm_and_u_prev_is_what_the_pump_did(tmp_path, fault, pumped):
    res = fault_run(tmp_path, [fault])
    r = by_k(res)
    win = range(20, 30)
    assert all(res.plant.applied[k] == pumped(r[k].D_written) for k in win)
    seen = dict(res.summary.controller.seen)
    assert all(seen[k + 1] == res.plant.applied[k] for k in range(0, 39))  # u_prev: applied, never asked
    assert alarm_ks(res, "pump-failure") == [23] and alarm_ks(res, "pump-recovered") == [31]


def test_historian_d_applied_is_what_the_pump_applied(tmp_path):
    """TickRecord.D_applied is documented as the D the pump applied; export's trajectory D uses it."""
    res = fault_run(tmp_path, [Pump(2.0, 1.0, D=0.3)])
    r = by_k(res)
    assert [r[k].D_applied for k in range(20, 30)] == [res.plant.applied[k] for k in range(20, 30)]


def test_delayed_updates_are_no_update_then_stale(tmp_path):
    res = fault_run(tmp_path, [Delay(2.0, 1.0, lag=0.3)])
    r = by_k(res)
    win = range(20, 30)
    t0 = datetime.fromisoformat(r[0].y_source)  # the SourceTimestamp of sample 0 (epoch)
    for k in win:  # the measurement of t_k - 0.3 h, with that sample's timestamp
        assert r[k].y == res.plant.y[k - 3]
        assert abs(datetime.fromisoformat(r[k].y_source) - t0 - timedelta(hours=(k - 3) * 0.1)) <= timedelta(
            microseconds=1)
    # the first three repeat timestamps already seen (no-update), then 0.3 h old > stale_after 2 Ts
    assert [r[k].verdict for k in win] == ["no-update"] * 3 + ["stale"] * 7
    assert all(r[k].response == "hold" and r[k].D_written == r[19].D_written for k in win)
    assert alarm_ks(res, "gate-no-update") == [20] and alarm_ks(res, "gate-stale") == [23]
    assert r[30].verdict == "good" and alarm_ks(res, "gate-recovered") == [30]


def test_server_restart_is_survived(tmp_path):
    """The server stops listening for 2 s at 2 h; its lockstep deadline (0.3 s) advances the plant meanwhile."""
    cfg = RuntimeConfig(wait_timeout=10.0, backoff=0.2, backoff_max=1.0)
    res = live(tmp_path, Ramp(), 60, faults=[Restart(2.0, wall=2.0)], deadline=0.3, config=cfg)
    contiguous(res.rows)
    ran = [r for r in res.rows if r.verdict != "missed"]
    missed = [r for r in res.rows if r.verdict == "missed"]
    assert len(ran) == 60 and res.summary.ticks == 60 and res.summary.reconnects >= 1
    assert missed and {r.reason for r in missed} == {"connection lost"}
    assert missed[0].k >= 20 and len(missed) == res.summary.missed
    assert "fault-end" in [a.code for a in res.plant.alarms]  # listening again
    assert all(r.verdict == "good" for r in ran[-10:])
