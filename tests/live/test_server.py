"""The virtual reactor (pbrlab.live.server) driven by a raw asyncua client over loopback, port 0.

Every wait is bounded in wall time (``run``'s limit, ``Probe.wait_tick``'s timeout) and every loop in count.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time

import numpy as np
import pytest
from asyncua import Client, ua

from pbrlab import LinearizingController, ModelFreeController, SimplifiedModel, get_scenario, simulate
from pbrlab.control import PIController, Sample
from pbrlab.live.server import ALARM_TYPE, NAMESPACE, PATHS, ServerConfig, VirtualReactor, exposure_warning
from pbrlab.scenarios import Scenario, StepProfile
from pbrlab.simulate import PlantStepper

D_, I64, S_ = ua.VariantType.Double, ua.VariantType.Int64, ua.VariantType.String
LOCAL = "opc.tcp://127.0.0.1:0"
BAD_INVALID_STATE, BAD_INVALID_TIMESTAMP = ua.StatusCodes.BadInvalidState, ua.StatusCodes.BadInvalidTimestamp
HORIZON_K = 500  # light-step: 50 h at Ts = 0.1 h


def run(coro, limit: float = 25.0):
    """Run one test body with a wall-time bound."""
    return asyncio.run(asyncio.wait_for(coro, limit))


class Events:
    """Subscription handler that keeps the reactor's events (Code, Message)."""

    def __init__(self) -> None:
        self.got: list[tuple[str, str]] = []

    def event_notification(self, event) -> None:
        self.got.append((event.Code, event.Message.Text))

    def codes(self) -> list[str]:
        return [c for c, _ in self.got]


class Probe:
    """A raw asyncua client on the reactor's nodes, resolved by browse path in the namespace looked up by URI."""

    def __init__(self, client: Client) -> None:
        self.c = client

    async def resolve(self) -> Probe:
        self.idx = await self.c.get_namespace_index(NAMESPACE)
        self.reactor = await self.c.nodes.objects.get_child(f"{self.idx}:Reactor")
        self.n = {k: await self.reactor.get_child([f"{self.idx}:{p}" for p in path]) for k, path in PATHS.items()}
        return self

    async def read(self, *names: str) -> dict[str, ua.DataValue]:
        dvs = await self.c.uaclient.read_attributes([self.n[k].nodeid for k in names], ua.AttributeIds.Value)
        return dict(zip(names, dvs))

    async def write(self, name: str, value, vtype=D_, source=None) -> int:
        dv = ua.DataValue(ua.Variant(value, vtype), SourceTimestamp=source)
        (st,) = await self.c.uaclient.write_attributes([self.n[name].nodeid], [dv], ua.AttributeIds.Value)
        return st.value

    async def wait_tick(self, k: int, timeout: float = 5.0) -> None:
        end = time.monotonic() + timeout
        for _ in range(100_000):
            if (await self.n["tick"].read_value()) >= k:
                return
            if time.monotonic() > end:
                break
            await asyncio.sleep(0.001)
        raise AssertionError(f"tick {k} not reached within {timeout} s")

    async def events(self) -> Events:
        h = Events()
        sub = await self.c.create_subscription(10, h)
        etype = await self.c.nodes.base_event_type.get_child(f"{self.idx}:{ALARM_TYPE}")
        await sub.subscribe_events(self.reactor, etype)
        return h


async def wait_for(cond, timeout: float = 3.0) -> bool:
    """Poll cond() until true (bounded)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        await asyncio.sleep(0.01)
    return cond()


async def drive(probe: Probe, controller, ticks: int) -> tuple[list[float], list[float]]:
    """Step ``controller`` on the reactor for ``ticks`` samples in lockstep; return y and D per sample."""
    ys, Ds = [], []
    controller.reset()
    for k in range(ticks):
        await probe.wait_tick(k)
        r = await probe.read("biomass", "light", "reference", "reference_rate", "d_current", "clock", "tick")
        assert r["tick"].Value.Value == k
        assert len({dv.SourceTimestamp for dv in r.values()}) == 1      # one sample, one stamp
        y = r["biomass"].Value.Value
        u = controller.step(Sample(r["clock"].Value.Value, y, r["reference"].Value.Value,
                                   r["reference_rate"].Value.Value, r["light"].Value.Value,
                                   r["d_current"].Value.Value if k > 0 else None))
        D = min(max(float(u), 0.0), 0.5)
        code = await probe.write("d_target", D, source=r["biomass"].SourceTimestamp)
        # the last sample of the scenario is its horizon: a command for it is refused (the plant has stopped)
        assert code == (BAD_INVALID_STATE if k == HORIZON_K else 0)
        ys.append(y)
        Ds.append(D)
    return ys, Ds


@pytest.mark.parametrize("make", [ModelFreeController, PIController,
                                  lambda: LinearizingController(SimplifiedModel(mu0=0.07))],
                         ids=["model-free", "pi", "model-based"])
def test_lockstep_reproduces_simulate(make):
    """Lockstep + the same controller and seed: y and D equal simulate()'s (the compiled loop) to 1e-9."""
    n, seed = 501, 7
    ref = simulate(get_scenario("light-step"), make(), seed=seed, noise=0.01)

    async def body():
        cfg = ServerConfig(endpoint=LOCAL, lockstep=True, deadline=60.0, seed=seed, noise=0.01)
        async with VirtualReactor(cfg) as r, Client(r.endpoint) as c:
            ys, Ds = await drive(await Probe(c).resolve(), make(), n)
            assert r.missed == 0 and r.late == 0
            return ys, Ds
    ys, Ds = run(body(), 240.0)   # a hang guard only: 501 ticks took 25 s on a loaded machine (2 s when idle)
    np.testing.assert_allclose(ys, ref.y[:n], rtol=0, atol=1e-9)
    np.testing.assert_allclose(Ds, ref.D[:n], rtol=0, atol=1e-9)
    assert np.ptp(Ds) > 1e-3     # the controller did act


def test_plant_stepper_is_simulates_plant():
    """PlantStepper under simulate's D sequence gives simulate's X and y exactly (same grid, RK4, noise)."""
    sc = get_scenario("light-step")
    ref = simulate(sc, ModelFreeController(), seed=3)
    p = PlantStepper(sc, seed=3)
    X, Y = [p.X], [p.measurement()[0]]
    for k in range(p.n):
        assert p.advance(ref.D[k]) == ref.D[k]
        X.append(p.X)
        Y.append(p.measurement()[0])
    assert p.done and p.t == pytest.approx(50.0)
    np.testing.assert_array_equal(X, ref.X)
    np.testing.assert_array_equal(Y, ref.y)
    with pytest.raises(RuntimeError):
        p.advance(0.1)


def test_address_space_types_ranges_and_stamps():
    async def body():
        async with VirtualReactor(ServerConfig(endpoint=LOCAL, lockstep=True, Ts=0.2)) as r, \
                Client(r.endpoint) as c:
            p = await Probe(c).resolve()
            assert p.idx != 2 or await c.get_namespace_array()   # looked up by URI, whatever the index
            r0 = await p.read(*PATHS)
            types = {k: dv.Value.VariantType for k, dv in r0.items()}
            assert types == {**{k: D_ for k in PATHS}, "mode": S_, "tick": I64, "finished": ua.VariantType.Boolean,
                             "light_forecast": ua.VariantType.Null,  # not published: BadNotSupported, no value
                             "light_target": ua.VariantType.Null, "light_applied": ua.VariantType.Null}  # no LED
            assert r0["light_forecast"].StatusCode.value == ua.StatusCodes.BadNotSupported
            assert r0["finished"].Value.Value is False
            assert r0["period"].Value.Value == 0.2 and r0["mode"].Value.Value == "auto"
            assert r0["light"].Value.Value == 600.0 and r0["reference"].Value.Value == 0.38
            assert {r0[k].SourceTimestamp for k in PATHS if k not in ("period", "mode", "d_target")} == {r.epoch}
            assert r0["light_back"].Value.Value > 0 and r0["oxygen_rate"].Value.Value > 0
            eu = await p.n["d_target"].get_child(f"{p.idx}:EURange")
            rng = await eu.read_value()
            assert (rng.Low, rng.High) == (0.0, 0.5)
            st = await p.write("clock", 3.0)          # read-only
            assert st == ua.StatusCodes.BadUserAccessDenied
            assert await p.write("d_target", 0.25) == 0    # no SourceTimestamp: counts for the current tick
            await p.wait_tick(1)
            r1 = await p.read(*PATHS)
            assert r1["clock"].Value.Value == pytest.approx(0.2) and r1["tick"].Value.Value == 1
            assert r1["d_current"].Value.Value == 0.25
            assert r1["biomass"].SourceTimestamp == r.stamp(1) == r.epoch + (r.stamp(1) - r.epoch)
            assert (r1["clock"].SourceTimestamp - r.epoch).total_seconds() == pytest.approx(720.0)
    run(body())


def test_refusals_are_per_item_and_emit_events():
    """One Write request: each bad item gets its own status, the good ones go through; an operator reference holds."""
    async def body():
        async with VirtualReactor(ServerConfig(endpoint=LOCAL, lockstep=True)) as r, Client(r.endpoint) as c:
            p = await Probe(c).resolve()
            ev = await p.events()
            items = [("d_target", 0.9, D_), ("d_target", -0.1, D_), ("d_target", 1, I64), ("d_target", "0.2", S_),
                     ("d_target", math.nan, D_), ("mode", "sideways", S_), ("mode", 1.0, D_),
                     ("reference", -1.0, D_), ("reference", 0.3, ua.VariantType.Float), ("mode", "manual", S_),
                     ("d_target", 0.2, D_)]
            dvs = [ua.DataValue(ua.Variant(v, t)) for _, v, t in items]
            st = await c.uaclient.write_attributes([p.n[k].nodeid for k, _, _ in items], dvs, ua.AttributeIds.Value)
            S = ua.StatusCodes
            assert [s.value for s in st] == [S.BadOutOfRange, S.BadOutOfRange, S.BadTypeMismatch, S.BadTypeMismatch,
                                             S.BadOutOfRange, S.BadOutOfRange, S.BadTypeMismatch, S.BadOutOfRange,
                                             S.BadTypeMismatch, 0, 0]
            got = await p.read("d_target", "mode")
            assert got["d_target"].Value.Value == 0.2 and got["mode"].Value.Value == "manual"
            assert await wait_for(lambda: ev.codes().count("refused-write") == 9)
            assert "mode" in ev.codes()
            assert r.D == 0.2
            await p.wait_tick(1)                                    # the good D was tick 0's command
            assert await p.write("reference", 0.3) == 0           # an operator's reference holds, rate 0
            assert await p.write("d_target", 0.2) == 0
            await p.wait_tick(2)
            got = await p.read("reference", "reference_rate")
            assert (got["reference"].Value.Value, got["reference_rate"].Value.Value) == (0.3, 0.0)
            assert got["reference"].SourceTimestamp == r.stamp(2)
    run(body())


def test_watchdog_puts_the_pump_to_safe_D():
    """One command at t = 0, then silence: from the sample at t >= watchdog the pump runs at safe_D."""
    async def body():
        cfg = ServerConfig(endpoint=LOCAL, lockstep=True, deadline=0.05, watchdog=0.3, safe_D=0.05)
        async with VirtualReactor(cfg) as r, Client(r.endpoint) as c:
            p = await Probe(c).resolve()
            ev = await p.events()
            assert await p.write("d_target", 0.3) == 0
            k0, cur = round(r.last_command / 0.1), []      # its tick (the 0.05 s deadline may have passed 0)
            for k in range(k0 + 1, k0 + 7):
                await p.wait_tick(k)
                cur.append((await p.read("d_current"))["d_current"].Value.Value)
            assert cur[:3] == [0.3, 0.3, 0.3] and cur[3:] == [0.05, 0.05, 0.05]
            assert await wait_for(lambda: "watchdog" in ev.codes())
            assert r.missed >= 5 + k0
            assert await p.write("d_target", 0.2) == 0     # a command clears it
            assert await wait_for(lambda: "watchdog-clear" in ev.codes())
    run(body())


def test_late_command_is_logged_not_applied(caplog):
    async def body():
        async with VirtualReactor(ServerConfig(endpoint=LOCAL, lockstep=True)) as r, Client(r.endpoint) as c:
            p = await Probe(c).resolve()
            ev = await p.events()
            assert await p.write("d_target", 0.2, source=r.stamp(0)) == 0
            await p.wait_tick(1)
            assert await p.write("d_target", 0.4, source=r.stamp(0)) == BAD_INVALID_TIMESTAMP  # tick 0, at 1
            assert r.late == 1 and r.D == 0.2
            assert (await p.read("d_target"))["d_target"].Value.Value == 0.2
            assert await wait_for(lambda: "late-command" in ev.codes())
            assert r.k == 1      # a late command does not advance the plant
    with caplog.at_level(logging.WARNING, logger="pbrlab.live"):
        run(body())
    assert any("late-command" in m for m in caplog.messages)


def test_speed_runs_the_clock_at_K_times_wall_time():
    async def body():
        async with VirtualReactor(ServerConfig(endpoint=LOCAL, speed=36_000.0)) as r, Client(r.endpoint) as c:
            p = await Probe(c).resolve()
            assert await p.write("d_target", 0.1) == 0     # the clock holds t = 0 until a first command
            # timed from a tick seen, not from the start: connecting and resolving took 0.14 s of the 0.3 s on a
            # loaded CI machine, and the wall time came out 0.16 s
            k0 = (await p.read("tick"))["tick"].Value.Value
            t0 = time.monotonic()
            await p.wait_tick(k0 + 30)
            wall = time.monotonic() - t0
            got = await p.read("clock", "tick", "biomass")
            assert got["tick"].Value.Value == round(got["clock"].Value.Value / 0.1)
            assert got["biomass"].SourceTimestamp == r.stamp(got["tick"].Value.Value)
            return wall
    wall = run(body())
    # 30 samples of 0.1 h at 36000x: 0.3 s (0.29 s at least from a tick seen). The lower bound is the check (never
    # faster than told); the upper one only tells the speed from real time (3 h), generous for a loaded machine
    assert 0.25 < wall < 30


def test_horizon_stops_the_plant_and_ignores_commands():
    sc = Scenario("short", 1, StepProfile((600.0,)), StepProfile((0.38,)), X0=0.17, duration=0.5)

    async def body():
        cfg = ServerConfig(endpoint=LOCAL, scenario=sc, lockstep=True, deadline=0.02)
        async with VirtualReactor(cfg) as r, Client(r.endpoint) as c:
            p = await Probe(c).resolve()
            await asyncio.wait_for(r.finished.wait(), 3.0)
            got = await p.read("tick", "finished")
            assert got["tick"].Value.Value == 5
            assert got["finished"].Value.Value is True and got["finished"].SourceTimestamp == r.stamp(5)
            assert await p.write("d_target", 0.3) == BAD_INVALID_STATE   # after the horizon: refused
            await asyncio.sleep(0.1)
            assert r.k == 5 and r.D == 0.0 and r.alarms[-1].code == "horizon"
    run(body())


def test_config_is_checked_up_front():
    for kw, word in [({"endpoint": "http://x:1"}, "endpoint"), ({"endpoint": "opc.tcp://h"}, "endpoint"),
                     ({"scenario": "nope"}, "nope"), ({"speed": 2.0, "lockstep": True}, "speed"),
                     ({"speed": -1.0}, "speed"), ({"deadline": 0}, "deadline"), ({"noise": 2.0}, "noise"),
                     ({"Ts": 0.07}, "Ts"), ({"safe_D": 0.9}, "safe_D"), ({"watchdog": -1.0}, "watchdog"),
                     ({"seed": -1}, "seed"), ({"start_wait": -1.0}, "start_wait"),
                     ({"faults": "/nonexistent/FAULTS.toml"}, "FAULTS.toml")]:
        with pytest.raises(ValueError, match=word) as e:
            ServerConfig(**kw)
        assert "\n" not in str(e.value)


def test_non_loopback_must_be_explicit_and_warns_without_security():
    assert ServerConfig().loopback and ServerConfig(endpoint="opc.tcp://localhost:4840").loopback
    assert "127.0.0.1" in ServerConfig().endpoint
    lan = ServerConfig(endpoint="opc.tcp://0.0.0.0:4840")
    assert not lan.loopback
    assert "without security" in exposure_warning(lan)
    assert exposure_warning(ServerConfig()) is None


def test_a_command_with_a_bad_or_uncertain_status_is_refused_and_logged(caplog):
    """Issue 16, item 1: a D (or mode, reference) written with a non-Good status is refused with
    BadWriteNotSupported and logged; the last good D holds (before: answered Good and applied)."""
    S = ua.StatusCodes

    async def body():
        async with VirtualReactor(ServerConfig(endpoint=LOCAL, lockstep=True)) as r, Client(r.endpoint) as c:
            p = await Probe(c).resolve()
            assert await p.write("d_target", 0.2) == 0
            await p.wait_tick(1)
            items = [("d_target", 0.3, D_, S.BadSensorFailure), ("d_target", 0.4, D_, S.UncertainSensorNotAccurate),
                     ("reference", 0.3, D_, S.BadSensorFailure), ("mode", "manual", S_, S.UncertainInitialValue)]
            dvs = [ua.DataValue(ua.Variant(v, t), StatusCode=ua.StatusCode(code)) for _, v, t, code in items]
            st = await c.uaclient.write_attributes([p.n[k].nodeid for k, *_ in items], dvs, ua.AttributeIds.Value)
            assert [s.value for s in st] == [S.BadWriteNotSupported] * 4
            got = await p.read("d_target", "reference", "mode")
            assert got["d_target"].StatusCode.is_good() and got["d_target"].Value.Value == 0.2
            assert got["reference"].Value.Value == 0.38 and got["mode"].Value.Value == "auto"
            assert r.D == 0.2 and r.k == 1             # refused commands do not advance the plant either
            assert [a.code for a in r.alarms].count("refused-write") == 4
    with caplog.at_level(logging.INFO, logger="pbrlab.live"):
        run(body())
    assert any("BadSensorFailure" in m and "DilutionRate/TargetValue" in m for m in caplog.messages)


def test_speed_holds_t0_until_a_first_command():
    """Issue 16, item 4: at a speed the clock holds t = 0 until the first command (before: it ran from the start,
    and a controller started later met a culture left uncontrolled); the watchdog does not fire meanwhile."""
    async def body():
        cfg = ServerConfig(endpoint=LOCAL, speed=3600.0, watchdog=0.3, start_wait=60.0)
        async with VirtualReactor(cfg) as r, Client(r.endpoint) as c:
            p = await Probe(c).resolve()
            await asyncio.sleep(0.6)                  # 6 samples' worth of wall time at 3600x, past the watchdog
            got = await p.read("tick", "clock")
            assert (got["tick"].Value.Value, got["clock"].Value.Value) == (0, 0.0) and r.k == 0
            assert "watchdog" not in [a.code for a in r.alarms]
            assert await p.write("d_target", 0.25) == 0
            await p.wait_tick(1)
            assert (await p.read("d_current"))["d_current"].Value.Value == 0.25   # the first interval ran with it
    run(body())


def test_speed_start_wait_bounds_the_hold_and_the_watchdog_waits_for_a_client():
    """The hold ends after start_wait (a ``start`` event); with no client ever, the watchdog stays silent."""
    async def body():
        cfg = ServerConfig(endpoint=LOCAL, speed=36_000.0, watchdog=0.2, start_wait=0.2)
        async with VirtualReactor(cfg) as r, Client(r.endpoint) as c:
            p = await Probe(c).resolve()
            await p.wait_tick(20)
            codes = [a.code for a in r.alarms]
            assert codes.count("start") == 1 and "watchdog" not in codes
    run(body())


def test_lockstep_watchdog_is_armed_by_the_first_command():
    """No command yet: the deadlines pass, the pump stays at safe_D, and no watchdog alarm (no client came)."""
    async def body():
        cfg = ServerConfig(endpoint=LOCAL, lockstep=True, deadline=0.01, watchdog=0.3, safe_D=0.05)
        async with VirtualReactor(cfg) as r, Client(r.endpoint) as c:
            p = await Probe(c).resolve()
            await p.wait_tick(8)
            assert "watchdog" not in [a.code for a in r.alarms]
            assert (await p.read("d_current"))["d_current"].Value.Value == 0.05
    run(body())


SHORT = Scenario("short", 1, StepProfile((600.0,)), StepProfile((0.38,)), X0=0.17, duration=0.5)


def test_finished_node_through_the_runtime_transports():
    """Issue 16, item 5 (plant half): Reactor/Finished reads False, then True at the horizon, through pbrlab's
    OPC UA transport with the default mapping (a Boolean node it must accept) and through the in-memory plant."""
    from pbrlab.live.memory import MemoryPlant, MemoryTransport
    from pbrlab.live.nodes import DEFAULT_NODES, OPTIONAL
    from pbrlab.live.opcua import OpcUaTransport

    assert "finished" in OPTIONAL and "finished" in DEFAULT_NODES and PATHS["finished"] == ("Finished",)

    async def body():
        cfg = ServerConfig(endpoint=LOCAL, scenario=SHORT, lockstep=True, deadline=60.0, watchdog=None)
        async with VirtualReactor(cfg) as r:
            tr = OpcUaTransport(r.endpoint, timeout=5.0)
            await tr.connect()
            try:
                first = (await tr.read(["finished", "clock"]))
                assert first["finished"].value == 0.0 and first["finished"].quality == "good"
                for k in range(5):
                    clock = (await tr.read(["clock"]))["clock"]
                    assert await tr.write("d_target", 0.1, source_time=clock.source_time) == 0
                    await asyncio.wait_for(_until(lambda k=k: r.k > k), 5.0)
                await asyncio.wait_for(r.finished.wait(), 5.0)
                last = await tr.read(["finished", "tick"])
                assert last["finished"].value == 1.0 and last["tick"].value == 5.0
            finally:
                await tr.close()
        mt = MemoryTransport(MemoryPlant(SHORT, seed=0))
        await mt.connect()
        assert (await mt.read(["finished"]))["finished"].value == 0.0
        for _ in range(5):
            assert await mt.write("d_target", 0.1) == 0
        assert (await mt.read(["finished"]))["finished"].value == 1.0
    run(body())


async def _until(cond) -> None:
    while not cond():
        await asyncio.sleep(0.005)


def test_serve_returns_after_the_horizon_and_the_linger():
    """serve() (the backend of serve-plant) ends after the horizon plus ``linger`` instead of serving forever."""
    from pbrlab.live.server import serve

    lines: list[str] = []
    cfg = ServerConfig(endpoint=LOCAL, scenario=SHORT, lockstep=True, deadline=0.01, linger=0.1, watchdog=None)
    assert run(serve(cfg, announce=lines.append)) == pytest.approx(0.5)
    assert len(lines) == 2 and lines[0].startswith("pbrlab virtual reactor at opc.tcp://127.0.0.1:")
    assert "horizon t = 0.5 h reached" in lines[1] and "Finished" in lines[1]
    assert ServerConfig().linger == 60.0 and ServerConfig().start_wait == 600.0   # config.get("live.*")


def test_serve_plant_exits_0_after_its_horizon():
    """``pbrlab serve-plant`` exits with status 0 once its horizon and --linger passed (before: it never exited)."""
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "pbrlab", "serve-plant", "--endpoint", LOCAL, "--lockstep",
                        "--deadline", "0.002", "--watchdog", "0", "--linger", "0"], capture_output=True, text=True,
                       timeout=240, stdin=subprocess.DEVNULL)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "horizon t = 50 h reached" in p.stdout and "reached its horizon t = 50 h; stopped" in p.stderr


def test_a_double_array_is_refused_with_a_message_that_names_the_array(caplog):
    """Issue 16, item 7: the log said "a Double, not a Double" for a Double array."""
    async def body():
        async with VirtualReactor(ServerConfig(endpoint=LOCAL, lockstep=True)) as r, Client(r.endpoint) as c:
            p = await Probe(c).resolve()
            assert await p.write("d_target", [0.1, 0.2]) == ua.StatusCodes.BadTypeMismatch
            assert r.D == 0.0
            return [a.message for a in r.alarms if a.code == "refused-write"]
    with caplog.at_level(logging.INFO, logger="pbrlab.live"):
        (msg,) = run(body())
    assert "an array of Double, not a single Double" in msg


@pytest.mark.parametrize("args, words", [
    (["--speed", "1e308"], "speed must be finite and >= 0.001 and <= 100000"),   # the horizon came in 0.2 s
    (["--speed", "1e-308"], "speed must be finite and >= 0.001 and <= 100000"),  # never ticked
    (["--endpoint", f"opc.tcp://{'a' * 64}.example:0"], "the endpoint's HOST must be a DNS name"),  # idna traceback
    (["--endpoint", "opc.tcp://a b:0"], "the endpoint's HOST must be a DNS name"),
    (["--lockstep", "--deadline", "1e300"], "deadline must be finite and > 0 and <= 1e+06 s"),
    (["--start-wait", "-1"], "start_wait must be finite and >= 0"),
    (["--linger", "nan"], "linger must be finite"),
    (["--forecast", "0.01"], "forecast must be finite and >= 0.1"),  # shorter than one sample
    (["--forecast", "1e5"], "forecast must be finite and >= 0.1 and <= 9999.9 h"),  # 99999 points of Ts
])
def test_serve_plant_refuses_nonsense_in_one_line(capsys, args, words):
    """Issue 16, items 13 and 15: one line, exit status 2 (before: accepted, or a UnicodeError traceback)."""
    from pbrlab.cli import main

    assert main(["serve-plant", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pbrlab: error: ") and words in err and err.count("\n") == 1, err
