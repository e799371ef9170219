"""The LED as the live runtime's second actuator (issue 19 item 3): historian schema 3, the safety layer's LED
rules, the tick's decision and its writes, the memory plant's LED."""

from __future__ import annotations

import asyncio
import json
import math
import sqlite3
from contextlib import closing

import numpy as np
import pytest

from pbrlab import config, get_scenario, simulate
from pbrlab.control import LightBounds, Move
from pbrlab.live.config import RuntimeConfig, SafetyConfig, _from_mapping
from pbrlab.live.export import export
from pbrlab.live.historian import SCHEMA_VERSION, Historian, RunLog, TickRecord, utc_now
from pbrlab.live.memory import MemoryPlant, MemoryTransport
from pbrlab.live.runtime import run
from pbrlab.live.safety import Safety
from pbrlab.live.tick import Readings, TickState, decide, settle, settle_led

LED_COLUMNS = ("q_led_asked", "q_led_applied")
TS = 0.1


def _as_schema_2(path):
    """Rewrite a historian as pbrlab wrote it with schema 2 (before the LED columns)."""
    with closing(sqlite3.connect(path)) as conn:
        for c in LED_COLUMNS:
            conn.execute(f"ALTER TABLE ticks DROP COLUMN {c}")
        conn.execute("PRAGMA user_version = 2")
        conn.commit()


def test_a_historian_of_schema_2_is_read_exported_and_upgraded_on_resume(tmp_path):
    path = tmp_path / "v2.sqlite"
    with Historian(path, meta={"controller": "pi"}) as h:
        h.record(TickRecord(k=0, t=0.0, wall=utc_now(), y=0.2, light_back=5.0), state=b"s0")
    _as_schema_2(path)
    with RunLog(path) as log:
        (row,) = log.ticks()
        assert log.schema_version == 2 and row.light_back == 5.0
        assert math.isnan(row.q_led_asked) and math.isnan(row.q_led_applied)
    out = export(path, tmp_path / "out")
    assert json.loads((out / "settings.json").read_text())["schema_version"] == 2
    assert not set(LED_COLUMNS) & set((out / "ticks.csv").read_text().splitlines()[0].split(","))
    with Historian(path, resume=True, meta={"controller": "pi"}) as h:
        h.record(TickRecord(k=1, t=0.1, wall=utc_now(), y=0.21, q_led_asked=420.0, q_led_applied=400.0),
                 state=b"s1")
        assert [(a.action, a.old, a.new) for a in h.audit()][-1:] == [("schema", 2, SCHEMA_VERSION)]
        rows = h.ticks()
    assert SCHEMA_VERSION == 3
    assert math.isnan(rows[0].q_led_applied) and (rows[1].q_led_asked, rows[1].q_led_applied) == (420.0, 400.0)
    header = (export(path, tmp_path / "out2") / "ticks.csv").read_text().splitlines()
    cols = header[0].split(",")
    assert [header[2].split(",")[cols.index(c)] for c in LED_COLUMNS] == ["420.0", "400.0"]


def test_the_led_light_is_corrected_by_the_next_tick_and_a_refused_write_settled(tmp_path):
    """Like D: the LED's readback at tick k+1 (led_before) corrects row k; a refused LED write settles row k to
    the light before; a run without an LED stores NULL."""
    with Historian(tmp_path / "run.sqlite") as h:
        h.record(TickRecord(k=0, t=0.0, wall=utc_now(), q_led_asked=500.0, q_led_applied=500.0), state=None)
        h.record(TickRecord(k=1, t=0.1, wall=utc_now(), q_led_asked=550.0, q_led_applied=550.0), state=None,
                 led_before=498.0)
        h.settle(1, q_led_applied=498.0)
        h.record(TickRecord(k=2, t=0.2, wall=utc_now()), state=None)
        got = [(r.q_led_asked, r.q_led_applied) for r in h.ticks()]
        raw = h._conn.execute("SELECT q_led_asked, q_led_applied FROM ticks WHERE k = 2").fetchone()
    assert got[:2] == [(500.0, 498.0), (550.0, 498.0)] and all(math.isnan(v) for v in got[2])
    assert tuple(raw) == (None, None)


# -- the runtime config and the safety layer -------------------------------------------------------------------



def test_the_led_keys_of_safety_default_to_pbrlab_config_and_are_checked():
    assert _from_mapping({}).safety.led is None  # no LED unless asked: today's runs unchanged
    led = _from_mapping({"safety": {"led": True}}).safety.led
    assert (led.q_min, led.q_max, led.rate, led.q_init) == (config.get("light.q0_min"), config.get("light.q0_max"),
                                                            config.get("light.q0_rate"), config.get("light.q0_min"))
    led = _from_mapping({"safety": {"led": True, "q_led_min": 0, "q_led_max": 800, "q_led_rate": 50,
                                    "q_led_init": 200}}).safety.led
    assert (led.q_min, led.q_max, led.rate, led.q_init) == (0.0, 800.0, 50.0, 200.0)
    for table, where in (({"q_led_max": 900}, "needs safety.led = true"),
                         ({"led": "yes"}, "safety.led"),
                         ({"led": True, "q_led_min": -1}, "safety.q_led_min"),
                         ({"led": True, "q_led_min": 500, "q_led_max": 400}, "safety.q_led_max"),
                         ({"led": True, "q_led_rate": 0}, "safety.q_led_rate"),
                         ({"led": True, "q_led_init": 2000}, "safety.q_led_init"),
                         ({"led": True, "q_led_max": True}, "safety.q_led_max")):
        with pytest.raises(ValueError, match=where.replace(".", r"\.")):
            _from_mapping({"safety": table})


def test_the_led_rules_of_the_safety_layer():
    """clip_light's rule (rate limit rate*Ts around the light before, then the range), one alarm per episode; a
    bad LED light holds the last good one (led-hold, once per streak)."""
    b = LightBounds(q_min=100.0, q_max=1000.0, rate=500.0)  # at most 50 per tick of 0.1 h
    s = Safety(SafetyConfig().bounds, TS, led=b)
    out = [s.light(q, prev=p, asked=True) for q, p in ((420.0, 400.0), (600.0, 400.0), (700.0, 450.0),
                                                       (math.nan, 500.0), (math.inf, 500.0), (480.0, 500.0),
                                                       (50.0, 120.0))]
    assert [o.D for o in out] == [420.0, 450.0, 500.0, 500.0, 500.0, 480.0, 100.0]
    assert [[a.code for a in o.alarms] for o in out] == [[], ["led-limit"], [], ["led-hold"], [], [], ["led-limit"]]
    assert [o.rules for o in out] == [(), ("led-limit",), ("led-limit",), ("led-hold",), ("led-hold",), (),
                                      ("led-limit",)]
    held = s.light(math.nan, prev=300.0, asked=False)  # no LED light asked (a plain D, a hold): no alarm
    assert (held.D, held.alarms) == (300.0, ())


# -- the tick ----------------------------------------------------------------------------------------------------

class Mover:
    """A controller of an LED reactor: D 0.2 and the LED lights of ``q`` in turn (or a plain D for None)."""

    diagnostics = ()

    def __init__(self, q):
        self.q, self.samples = list(q), []

    def reset(self):
        self.samples = []

    def step(self, sample):
        self.samples.append(sample)
        q = self.q[len(self.samples) - 1]
        return 0.2 if q is None else Move(0.2, q)


def _rd(k, **kw):
    return Readings(k=k, t_clock=k * TS, y=0.30 + 1e-4 * k, status=0, source=k * TS, q0=500.0, **kw)


def test_decide_writes_the_led_light_and_a_refused_write_holds_it():
    led = LightBounds(q_min=100.0, q_max=1000.0, rate=500.0, q_init=300.0)
    c = Mover([320.0, 400.0, None, math.nan, 360.0])
    s = TickState(c, RuntimeConfig(Ts=TS, reference=0.38, safety=SafetyConfig(led=led)))
    d0 = decide(_rd(0), s)  # no readback: the LED's q_init before the first write
    assert (c.samples[0].q_led, d0.q_led_asked, d0.q_led_write, d0.q_led_prior) == (300.0, 320.0, 320.0, 300.0)
    assert settle(s, d0, 0).q_led_applied == 320.0 and settle_led(s, d0, 0) == (320.0, ())
    d1 = decide(_rd(1), s)  # the LED moves at most 50 per tick
    assert (c.samples[1].q_led, d1.q_led_write) == (320.0, 370.0) and "led-limit" in [n.code for n in d1.notices]
    settle(s, d1, 0)
    q, notes = settle_led(s, d1, 0x803C0000)  # refused: the LED holds 320, an alarm, the next tick writes again
    assert q == 320.0 and [n.code for n in notes] == ["led-write-refused"] and s.led_applied == 320.0
    d2 = decide(_rd(2), s)  # a plain D: the LED holds, no alarm
    assert (c.samples[2].q_led, d2.q_led_write) == (320.0, 320.0)
    assert math.isnan(d2.q_led_asked) and not [n for n in d2.notices if n.code.startswith("led")]
    settle(s, d2, 0)
    d3 = decide(_rd(3, q_led_applied=318.0), s)  # nan asked: led-hold; the readback is the light before
    assert (c.samples[3].q_led, d3.q_led_write, d3.response) == (318.0, 318.0, "control")
    assert [n.code for n in d3.notices] == ["led-hold"]


def test_a_move_without_an_led_is_a_controller_error_and_a_run_without_an_led_is_unchanged():
    s = TickState(Mover([400.0, None]), RuntimeConfig(Ts=TS, reference=0.38))
    d = decide(_rd(0), s)
    assert d.response == "safe" and "controller-error" in [n.code for n in d.notices] and "no LED" in str(d.error)
    assert (d.q_led_write, d.q_led_prior, s.controller.samples[0].q_led) == (None, None, None)
    d = decide(_rd(1), s)
    assert (d.write, d.q_led_write) == (0.2, None) and math.isnan(settle(s, d, 0).q_led_applied)


# -- the runtime against the memory plant's LED -------------------------------------------------------------------

class Sweep:
    """A Python controller of an LED reactor: a fixed D and an LED light that sweeps (a triangle); it keeps the
    samples it was stepped on."""

    diagnostics = ()
    Ts = TS

    def __init__(self):
        self.samples = []

    def reset(self):
        self.samples = []

    def step(self, s):
        self.samples.append(s)
        k = round(s.t / TS)
        return Move(0.03 + 0.0001 * (k % 40), 100.0 + 45.0 * abs((k % 40) - 20))


def _go(plant, controller, h, cfg, **kw):
    return asyncio.run(asyncio.wait_for(run(MemoryTransport(plant), controller, h, cfg, **kw), 300))


def test_a_live_led_run_reproduces_simulate_with_the_led(tmp_path):
    """The lockstep run of an LED controller on the memory plant is simulate(..., led=) of the same controller: the
    samples it sees (y, the incident light, u_prev, the LED light before), the D and the LED light applied."""
    led = LightBounds(q_min=100.0, q_max=1000.0, rate=500.0)
    sc = get_scenario("light-step")
    ref_c, live_c = Sweep(), Sweep()
    ref = simulate(sc, ref_c, seed=7, led=led)
    plant = MemoryPlant(sc, seed=7, led=led)
    with Historian(tmp_path / "run.sqlite") as h:
        summary = _go(plant, live_c, h, RuntimeConfig(Ts=TS, reference=0.38, safety=SafetyConfig(led=led)), ticks=80)
        rows = h.ticks()
    assert (summary.ticks, summary.alarms) == (80, 1)  # the led-limit alarm: the sweep outruns 50 per tick once
    n = len(rows)
    for name in ("t", "y", "q0", "q_led"):
        np.testing.assert_allclose([getattr(x, name) for x in live_c.samples],
                                   [getattr(x, name) for x in ref_c.samples[:n]], rtol=0, atol=1e-9, err_msg=name)
    assert live_c.samples[0].u_prev is None and ref_c.samples[0].u_prev is None
    np.testing.assert_allclose([x.u_prev for x in live_c.samples[1:]], [x.u_prev for x in ref_c.samples[1:n]],
                               rtol=0, atol=1e-9)
    for got, want in ((np.array([r.y for r in rows]), ref.y[:n]), (np.array([r.D_applied for r in rows]), ref.D[:n]),
                      (np.array([r.q_led_applied for r in rows]), ref.q_led[:n])):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert [r.q_led_asked for r in rows] == [100.0 + 45.0 * abs((k % 40) - 20) for k in range(n)]


def test_a_refused_led_write_raises_an_alarm_and_is_retried_at_the_next_tick(tmp_path):
    """The reactor's LED is narrower than the runtime's: a light above 600 is refused (BadOutOfRange); the loop
    goes on, the row says the light before, the next tick writes again."""
    plant = MemoryPlant(get_scenario("light-step"), seed=7, led=LightBounds(q_min=100.0, q_max=600.0, rate=1e5))
    cfg = RuntimeConfig(Ts=TS, reference=0.38, safety=SafetyConfig(led=LightBounds(q_min=100.0, q_max=1000.0,
                                                                                    rate=1e5)))
    with Historian(tmp_path / "run.sqlite") as h:
        s = _go(plant, Sweep(), h, cfg, ticks=12)
        rows, alarms = h.ticks(), [(a.k, a.code) for a in h.alarms()]
    asked = [r.q_led_asked for r in rows]  # 1000, 955, ..., 640 are above the reactor's 600: refused
    refused = [k for k, q in enumerate(asked) if q > 600.0]
    assert s.ticks == 12 and refused == list(range(9))
    assert [k for k, c in alarms if c == "led-write-refused"] == refused  # one per refused write: each a retry
    assert [r.q_led_applied for r in rows[:9]] == [100.0] * 9  # the LED's light before (its q_init)
    assert [r.q_led_applied for r in rows[9:]] == asked[9:] and plant.q_led == asked[-1]
    assert all(r.response == "control" and r.D_applied == r.D_asked for r in rows)  # D goes on regardless


# -- the virtual reactor's LED, over OPC UA -------------------------------------------------------------------------

@pytest.mark.slow
def test_the_virtual_reactor_s_led_through_the_runtime_reproduces_simulate(tmp_path):
    """serve-plant --led in lockstep, the runtime through pbrlab's OPC UA transport with the default mapping: the
    samples, D and the LED light equal simulate(..., led=)'s; a reactor without an LED refuses Light/Target
    (BadNotSupported) and reads Light/Applied BadNotSupported."""
    from asyncua import ua

    from pbrlab.live.opcua import OpcUaTransport
    from pbrlab.live.server import ServerConfig, VirtualReactor

    led, n = LightBounds(), 25
    ref_c, live_c = Sweep(), Sweep()
    ref = simulate(get_scenario("light-step"), ref_c, seed=7, led=led)

    async def body():
        scfg = ServerConfig(endpoint="opc.tcp://127.0.0.1:0", lockstep=True, deadline=60.0, seed=7, led=led)
        async with VirtualReactor(scfg) as reactor:
            with Historian(tmp_path / "run.sqlite") as h:
                cfg = RuntimeConfig(Ts=TS, reference=0.38, wait_timeout=30.0, safety=SafetyConfig(led=led))
                await run(OpcUaTransport(reactor.endpoint), live_c, h, cfg, ticks=n)
                rows = h.ticks()
        async with VirtualReactor(ServerConfig(endpoint="opc.tcp://127.0.0.1:0", lockstep=True)) as plain:
            tr = OpcUaTransport(plain.endpoint)
            await tr.connect()
            try:
                got = (await tr.read(["light_applied"]))["light_applied"]
                code = await tr.write("light_target", 500.0)
            finally:
                await tr.close()
        return rows, got, code

    rows, got, code = asyncio.run(asyncio.wait_for(body(), 240.0))  # a hang guard: 25 ticks take seconds
    assert code == ua.StatusCodes.BadNotSupported and got.status == ua.StatusCodes.BadNotSupported
    assert len(rows) == n
    for name in ("y", "q0", "q_led"):
        np.testing.assert_allclose([getattr(x, name) for x in live_c.samples],
                                   [getattr(x, name) for x in ref_c.samples[:n]], rtol=0, atol=1e-9, err_msg=name)
    np.testing.assert_allclose([r.D_applied for r in rows], ref.D[:n], rtol=0, atol=1e-9)
    np.testing.assert_allclose([r.q_led_applied for r in rows], ref.q_led[:n], rtol=0, atol=1e-9)


def test_log_export_carries_the_led(tmp_path):
    """``pbrlab log export`` of an LED run: ticks.csv has q_led_asked and q_led_applied, trajectory.csv the column
    q_led (the light applied, as D), read back as Trajectory.q_led; the settings name the LED's bounds."""
    from pbrlab.live.export import read_trajectory, trajectory

    led = LightBounds(q_min=100.0, q_max=1000.0, rate=500.0)
    meta = {"controller": "sweep", "Ts": repr(TS), "led": {f: getattr(led, f) for f in ("q_min", "q_max", "rate",
                                                                                        "q_init")}}
    with Historian(tmp_path / "run.sqlite", meta=meta) as h:
        _go(MemoryPlant(get_scenario("light-step"), seed=7, led=led), Sweep(), h,
            RuntimeConfig(Ts=TS, reference=0.38, safety=SafetyConfig(led=led)), ticks=6)
        rows = h.ticks()
    out = export(tmp_path / "run.sqlite", tmp_path / "out")
    back = read_trajectory(out)
    assert back.q_led.tolist() == [r.q_led_applied for r in rows] and "q_led" not in back.extras
    assert json.loads((out / "settings.json").read_text())["settings"]["led"] == meta["led"]
    with RunLog(tmp_path / "run.sqlite") as log:
        assert trajectory(log).settings.led == led
    with Historian(tmp_path / "plain.sqlite") as h:  # a run without an LED: no q_led column, as before
        h.record(TickRecord(k=0, t=0.0, wall=utc_now(), y=0.2), state=None)
    assert read_trajectory(export(tmp_path / "plain.sqlite", tmp_path / "out2")).q_led is None


def test_a_two_input_law_runs_live_as_simulate_runs_it_compiled(tmp_path):
    """A registered two-input law (tests/laws/toy_led_law.py: the LED on the back-light reading) through the
    runtime on the memory plant with an LED: its D, its LED light and the back light it read equal simulate(...,
    led=, sensors=("light_back",))'s compiled run of the same kind."""
    from pbrlab import registry

    from ..laws import toy_led_law

    led = LightBounds(q_min=50.0, q_max=900.0, rate=400.0, q_init=300.0)
    sc, n = get_scenario("light-step"), 40
    registry.register(toy_led_law.LAW)
    try:
        ref = simulate(sc, toy_led_law.LedController(), seed=4, led=led, sensors=("light_back",))
        with Historian(tmp_path / "run.sqlite") as h:
            _go(MemoryPlant(sc, seed=4, led=led), toy_led_law.LedController(), h,
                RuntimeConfig(Ts=TS, reference=0.38, safety=SafetyConfig(led=led)), ticks=n)
            rows = h.ticks()
    finally:
        registry.unregister(toy_led_law.NAME)
    assert np.ptp([r.q_led_applied for r in rows]) > 1.0  # the LED did move
    for got, want in (([r.D_applied for r in rows], ref.D[:n]), ([r.q_led_applied for r in rows], ref.q_led[:n]),
                      ([r.light_back for r in rows], ref.sensors["light_back"][:n]), ([r.y for r in rows], ref.y[:n])):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_the_led_keys_of_safety_stop_at_the_models_largest_light():
    """Review 4 finding 2: safety.q_led_max above Q0_MAX was accepted; LightBounds' one check refuses it."""
    for table in ({"led": True, "q_led_max": 1e300}, {"led": True, "q_led_max": 1e300, "q_led_init": 1e300}):
        with pytest.raises(ValueError, match=r"safety\.q_led_max .*<= 1e\+06"):
            _from_mapping({"safety": table})
