"""Fixes of the third outside review (live parts): each test failed before its fix."""

from __future__ import annotations

import asyncio
import dataclasses
import logging

import pytest

from pbrlab.live.nodes import DEFAULT_NODES, NodeMap
from pbrlab.live.opcua import OpcUaTransport
from pbrlab.live.transport import TransportError
from tests.live.interop.tiny_reactor import LAYOUT, NS, TinyReactor, free_port

NEW = ("light_back", "oxygen_rate", "light_forecast", "finished")
"""Nodes an older virtual reactor does not have."""


def run(coro, limit: float = 30.0):
    """Run one test body with a wall-time bound."""
    return asyncio.run(asyncio.wait_for(coro, limit))


# -- finding 7: the default map against a server without the optional nodes ---------------------------------


def test_default_map_leaves_out_the_optional_nodes_an_older_server_lacks(caplog):
    async def body():
        srv = await TinyReactor(free_port(), tuple(n for n in LAYOUT if n not in NEW)).start()
        tr = OpcUaTransport(srv.endpoint, timeout=3.0)
        try:
            with caplog.at_level(logging.WARNING, logger="pbrlab.live.opcua"):
                await tr.connect()
            assert DEFAULT_NODES is not tr.nodes and all(n in DEFAULT_NODES for n in NEW)
            assert not any(n in tr.nodes for n in NEW)
            assert all(n in tr.nodes for n in LAYOUT if n not in NEW)
            assert all(n in caplog.text for n in NEW) and "optional" in caplog.text
            got = await tr.read(["biomass", "clock"])
            assert got["biomass"].value == LAYOUT["biomass"][2]
            with pytest.raises(ValueError, match="not mapped"):
                await tr.read(["light_back"])
            await tr.close()
            await tr.connect()  # a reconnect resolves what the first connect found
            assert not any(n in tr.nodes for n in NEW)
        finally:
            await tr.close()
            await srv.stop()
    run(body())


def test_a_node_mapped_explicitly_and_missing_stays_fatal():
    async def body():
        srv = await TinyReactor(free_port(), tuple(n for n in LAYOUT if n not in NEW)).start()
        try:
            explicit = NodeMap(NS, {n: LAYOUT[n][0] for n in ("biomass", "d_target", "clock", "light_back")})
            with pytest.raises(TransportError, match="light_back"):
                await OpcUaTransport(srv.endpoint, explicit, timeout=3.0).connect()
            full = NodeMap(DEFAULT_NODES.namespace, dict(DEFAULT_NODES.nodes))  # equal to the default, not it
            with pytest.raises(TransportError, match="oxygen_rate"):
                await OpcUaTransport(srv.endpoint, full, timeout=3.0).connect()
            with pytest.raises(TransportError, match="light_back"):
                await OpcUaTransport(srv.endpoint, optional=()).connect()
        finally:
            await srv.stop()
    run(body())


def test_optional_argument_is_checked():
    for bad in ("light_back", ("biomass",), 3):
        with pytest.raises(ValueError, match="optional"):
            OpcUaTransport("opc.tcp://127.0.0.1:4840", optional=bad)


# -- finding 4: a repeated extra-sensor sample is no-update ------------------------------------------------


def test_a_repeated_sensor_sample_is_not_used_again():
    from pbrlab.live.gate import gate_sensors

    streak: dict[str, bool] = {}
    last: dict[str, tuple[float, float]] = {}
    seen = []
    for k in range(3):  # the same source time (0.0 h) read at three ticks: only the first is a sample
        out, notes = gate_sensors({"oxygen_rate": (2e-4, 0, 0.0)}, 0.1 * k, 0.2, streak, last)
        seen.append(out["oxygen_rate"])
        assert [n.code for n in notes] == ([] if k != 1 else ["oxygen_rate-bad"])
    assert seen[0] == 2e-4 and all(v != v for v in seen[1:])
    out, notes = gate_sensors({"oxygen_rate": (2.1e-4, 0, 0.3)}, 0.3, 0.2, streak, last)  # a newer one
    assert out["oxygen_rate"] == 2.1e-4 and not notes
    # no source time (nan): the same value again is a frozen sensor; a different one is a new sample
    values = [gate_sensors({"light_back": (v, 0, float("nan"))}, 1.0 + k, 0.2, streak, last)[0]["light_back"]
              for k, v in enumerate((5.0, 5.0, 5.0, 6.0))]
    assert values[0] == 5.0 and values[3] == 6.0 and all(v != v for v in values[1:3])
    # without the memory (last=None) the old behaviour: nothing to compare with
    assert gate_sensors({"oxygen_rate": (2e-4, 0, 0.0)}, 0.1, 0.2, {})[0]["oxygen_rate"] == 2e-4


def test_decide_does_not_feed_a_repeated_oxygen_reading():
    from tests.live.test_tick import rd, state, tick

    s = state()
    for k in range(3):  # a fresh biomass sample each tick, the oxygen reading stamped at 0 h each time
        tick(s, dataclasses.replace(rd(k), oxygen_rate=(2e-4, 0, 0.0)))
    got = [x.oxygen_rate for x in s.controller.samples]
    assert got[0] == 2e-4 and len(got) == 3 and all(v != v for v in got[1:])


# -- finding 5: a forecast of the past, a nan tick time, a forecast no longer published -----------------------


def test_a_forecast_entirely_in_the_past_is_refused():
    from pbrlab.live.forecast import check_forecast

    why = check_forecast([0.0, 1.0, 500.0, 400.0], 50.0)
    assert isinstance(why, str) and "past" in why
    assert isinstance(check_forecast([0.0, 1.0, 500.0, 400.0], 1.0), str)  # ends at the tick: nothing ahead
    times, light = check_forecast([0.0, 1.0, 500.0, 400.0], 0.5)
    assert list(times) == [0.0, 1.0] and list(light) == [500.0, 400.0]
    for bad in (float("nan"), float("inf"), True, "0"):
        with pytest.raises((TypeError, ValueError), match="^t "):
            check_forecast([0.0, 1.0, 500.0, 400.0], bad)


def test_a_forecast_published_long_ago_is_stale():
    from pbrlab.live.forecast import read_forecast

    value = [0.0, 9.0, 500.0, 400.0]
    assert not isinstance(read_forecast(value, 0, 1.0, source=0.9, stale_after=0.2), str)
    why = read_forecast(value, 0, 1.0, source=0.5, stale_after=0.2)
    assert isinstance(why, str) and "older than 0.2 h" in why
    assert not isinstance(read_forecast(value, 0, 1.0), str)  # no source time: age not judged
    with pytest.raises(ValueError, match="stale_after"):
        read_forecast(value, 0, 1.0, source=0.5, stale_after=0.0)


def test_the_tick_does_not_use_a_frozen_forecast_node():
    from pbrlab.live.config import RuntimeConfig
    from pbrlab.live.references import ReferenceSpec
    from pbrlab.live.tick import TickState, decide
    from tests.live.test_tick import Fixed, rd

    s = TickState(Fixed(), RuntimeConfig(Ts=0.1, reference=ReferenceSpec("attainable", forecast="node")))
    value = tuple([0.0 + 0.1 * i for i in range(100)] + [500.0] * 100)
    fresh = decide(dataclasses.replace(rd(1), light_forecast=value, forecast_source=0.1), s)
    assert "forecast-bad" not in [n.code for n in fresh.notices]
    old = decide(dataclasses.replace(rd(5), light_forecast=value, forecast_source=0.1), s)  # 0.4 h > 2 Ts
    assert "forecast-bad" in [n.code for n in old.notices]


# -- findings 10 and 11: light_forecast's arguments, PlantSensors.measure's k, the memory plant's forecast -----


def test_light_forecast_checks_its_arguments():
    from pbrlab.live.forecast import MAX_FORECAST
    from pbrlab.live.sensors import light_forecast
    from pbrlab.scenarios import get_scenario

    sc = get_scenario("daylight")
    for kw, name in ((dict(hours=-1.0), "hours"), (dict(hours=float("nan")), "hours"), (dict(Ts=0.0), "Ts"),
                     (dict(hours=True), "hours"), (dict(t=float("nan")), "t"), (dict(hours=1e4), "hours")):
        args = {"t": 0.0, "hours": 1.0, "Ts": 0.1, **kw}
        with pytest.raises((TypeError, ValueError), match=f"^{name} "):
            light_forecast(sc, **args)
    with pytest.raises(TypeError, match="^scenario "):
        light_forecast("daylight", 0.0, 1.0, 0.1)
    longest = light_forecast(sc, 0.0, (MAX_FORECAST - 1) * 0.05, 0.05)  # the largest reach allowed at Ts
    assert len(longest) == 2 * MAX_FORECAST


def test_memory_plant_caps_its_forecast_as_the_server_does():
    from pbrlab.live.forecast import MAX_FORECAST, check_forecast
    from pbrlab.live.memory import MemoryPlant
    from pbrlab.live.server import ServerConfig
    from pbrlab.scenarios import get_scenario

    sc = get_scenario("daylight")
    with pytest.raises(ValueError, match="^forecast "):  # 1e4 h of 0.1 h: 100001 points, more than MAX_FORECAST
        MemoryPlant(sc, forecast=1e4)
    with pytest.raises(ValueError, match="^forecast "):
        ServerConfig(scenario="daylight", forecast=1e4)
    with pytest.raises(TypeError, match="^forecast "):
        MemoryPlant(sc, forecast=True)
    hours = (MAX_FORECAST - 1) * 0.1
    plant = MemoryPlant(sc, forecast=hours)
    value = plant.readings()["light_forecast"].value
    assert len(value) == 2 * MAX_FORECAST and not isinstance(check_forecast(value, 0.0), str)


def test_plant_sensors_refuse_a_sample_index_out_of_range():
    from pbrlab.live.sensors import PlantSensors

    ps = PlantSensors(None, 0, 10)
    assert set(ps.measure(10, 0.5, 600.0)) == {"light_back", "oxygen_rate"}
    for k in (-1, 11, 1.5, True):
        with pytest.raises((TypeError, ValueError), match="^k "):
            ps.measure(k, 0.5, 600.0)


# -- finding 13: one constant, one noise rule, one list of sensors ---------------------------------------------


def test_one_forecast_size_and_one_noise_rule():
    import pbrlab.live.server as server
    import pbrlab.sensors as sensors
    from pbrlab.live.sensors import PlantSensors

    assert not hasattr(server, "FORECAST_MAX")
    for bad in (1.0, -0.1, float("nan")):  # the rule of pbrlab.sensors.check_sensor_noise: [0, NOISE_MAX)
        with pytest.raises(ValueError, match="sensor_noise"):
            PlantSensors(None, 0, 3, light_back=bad)
    assert PlantSensors(None, 0, 3).noise == sensors.check_sensor_noise(sensors.SENSORS, None)


# -- finding 8: a refused resume leaves the historian as it was ----------------------------------------------


def _schema_1_file(path):
    import sqlite3
    from contextlib import closing

    from pbrlab.live.historian import Historian, TickRecord, utc_now
    from pbrlab.sensors import SENSORS

    with Historian(path, meta={"controller": "pi"}) as h:
        h.record(TickRecord(k=0, t=0.0, wall=utc_now(), y=0.2), state=b"s0")
    with closing(sqlite3.connect(path)) as conn:  # the file as pbrlab wrote it before the sensor (and LED) columns
        for c in (*SENSORS, "q_led_asked", "q_led_applied"):
            conn.execute(f"ALTER TABLE ticks DROP COLUMN {c}")
        conn.execute("PRAGMA user_version = 1")
        conn.commit()


def _state(path):
    import sqlite3
    from contextlib import closing

    with closing(sqlite3.connect(path)) as conn:
        return (conn.execute("PRAGMA user_version").fetchone()[0], conn.execute("SELECT * FROM audit").fetchall(),
                sorted(conn.execute("SELECT * FROM meta").fetchall()))


def test_a_resume_refused_before_its_first_write_keeps_the_file_s_schema(tmp_path):
    from pbrlab.live.historian import SCHEMA_VERSION, DuplicateTickError, Historian, TickRecord, utc_now

    path = tmp_path / "old.sqlite"
    _schema_1_file(path)
    before = _state(path)
    assert before[0] == 1
    with Historian(path, resume=True, meta={"controller": "ip"}) as h:  # opened, then refused: no upgrade
        assert h.schema_version == 1 and h.last()[0].k == 0
    before = _state(path)  # the changed setting is audited at the open (as before); the schema is still 1
    assert before[0] == 1 and len(before[1]) == 1 and "setting:controller" in before[1][0]
    with Historian(path, resume=True, meta={"controller": "ip"}) as h:  # a write that fails: rolled back whole
        with pytest.raises(DuplicateTickError):
            h.record(TickRecord(k=0, t=0.0, wall=utc_now(), y=0.2), state=None)
    assert _state(path) == before
    with Historian(path, resume=True, meta={"controller": "ip"}) as h:  # the first write: all in one transaction
        h.record(TickRecord(k=1, t=0.1, wall=utc_now(), y=0.21, light_back=6.0), state=b"s1")
        assert [(a.action, a.old, a.new) for a in h.audit()] == [("setting:controller", '"pi"', '"ip"'),
                                                                   ("schema", 1, SCHEMA_VERSION)]
        h.record(TickRecord(k=2, t=0.2, wall=utc_now(), y=0.22), state=b"s2")
        assert len(h.audit()) == 2  # done once
    version, audit, meta = _state(path)
    assert version == SCHEMA_VERSION and len(audit) == 2 and ("controller", '"ip"') in meta


def test_the_live_sensor_names_are_pbrlab_sensors_names():
    # pbrlab.live.nodes may not import pbrlab.sensors (the runtime never imports the plant's model: .importlinter)
    import pbrlab.live.nodes as nodes
    import pbrlab.sensors as sensors

    assert nodes.SENSORS == sensors.SENSORS
    assert set(nodes.SENSORS) <= set(nodes.OPTIONAL)


def test_the_runtime_runs_against_a_server_without_the_optional_nodes(tmp_path):
    from pbrlab.control import PIController
    from pbrlab.live.config import RuntimeConfig
    from pbrlab.live.historian import Historian
    from pbrlab.live.runtime import run as run_live

    ts = 0.1

    async def body():
        names = tuple(n for n in LAYOUT if n not in NEW)
        srv = await TinyReactor(free_port(), names).start()
        tr = OpcUaTransport(srv.endpoint, timeout=3.0)

        async def plant():  # one sample a tick, the next once the runtime wrote its D (bounded waits)
            for k in range(6):
                for name, value in (("biomass", 0.4 + 1e-3 * k), ("tick", k), ("clock", k * ts)):
                    await srv.publish(name, value, k * ts)
                for _ in range(200):  # at most 10 s
                    if sum(n == "d_target" for n, _ in srv.written) > k:
                        break
                    await asyncio.sleep(0.05)

        feeder = asyncio.create_task(plant())
        try:
            with Historian(tmp_path / "run.sqlite", meta={}) as h:
                summary = await run_live(tr, PIController(), h, RuntimeConfig(Ts=ts, reference=0.4), ticks=3)
                rows = h.ticks()
        finally:
            feeder.cancel()
            await tr.close()
            await srv.stop()
        return summary, rows

    summary, rows = run(body(), 60.0)
    assert summary.ticks == 3 and [r.verdict for r in rows] == ["good"] * 3
    assert all(r.light_back != r.light_back and r.oxygen_rate != r.oxygen_rate for r in rows)  # not mapped: NULL
