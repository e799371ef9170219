"""The plant's forecast node and the extra sensors over loopback OPC UA; the forecast's checks and fallback.

The loopback runs are bounded in ticks and in wall time (``asyncio.wait_for``), on a random free port.
"""

from __future__ import annotations

import asyncio
import math
import pickle
from dataclasses import replace

import numpy as np
import pytest

from pbrlab import config, get_scenario
from pbrlab.live.config import RuntimeConfig
from pbrlab.live.forecast import LightForecast, check_forecast
from pbrlab.live.historian import Historian
from pbrlab.live.memory import MemoryPlant, MemoryTransport
from pbrlab.live.nodes import SENSORS
from pbrlab.live.opcua import OpcUaTransport
from pbrlab.live.references import ReferenceSpec
from pbrlab.live.runtime import run
from pbrlab.live.sensors import PlantSensors, light_forecast
from pbrlab.live.server import ServerConfig, VirtualReactor
from pbrlab.live.transport import Reading
from pbrlab.registry import get_kind
from pbrlab.scenarios import DaylightProfile

LOCAL = "opc.tcp://127.0.0.1:0"
SEED = 5


@pytest.mark.parametrize("value, why", [
    ([0.0, 1.0, 500.0], "3 numbers"),
    ([0.0, 500.0], "2 numbers"),
    ("0 1 2 3", "not an array"),
    ([0.0, True, 1.0, 2.0], "not an array of numbers"),
    ([0.0, math.nan, 1.0, 2.0], "not finite"),
    ([0.0, 0.0, 1.0, 2.0], "not strictly increasing"),
    ([0.5, 1.0, 1.0, 2.0], "do not start by the tick"),
    ([0.0, 2e4, 1.0, 2.0], "reach past"),
    ([0.0, 1.0, -20.0, 2.0], "a light outside"),
    ([0.0, 1.0, 1.0, 2e6], "a light outside"),
])
def test_check_forecast_refuses_each_bad_shape(value, why):
    got = check_forecast(value, 0.0)
    assert isinstance(got, str) and why in got


def test_the_node_replaces_the_measured_forecast_ahead_and_only_over_its_span():
    f = LightForecast(0.1, DaylightProfile())
    f.record(0, 300.0)
    t = np.array([0.0, 0.5, 1.0, 3.0])
    before = f(t)
    f.use_node(check_forecast([0.0, 1.0, 2.0, 800.0, 600.0, 400.0], 0.0))
    got = f(t)
    assert got[0] == 300.0  # measured at the last tick: the measurement
    assert got[1] == pytest.approx(700.0) and got[2] == pytest.approx(600.0)  # linear between the node's points
    assert got[3] == before[3]  # past its span: the measured-light forecast (here the clear sky)
    f.use_node(None)
    assert np.array_equal(f(t), before)


def go(transport, controller, historian, cfg, **kw):
    return asyncio.run(asyncio.wait_for(run(transport, controller, historian, cfg, **kw), 120))


def attainable_cfg() -> RuntimeConfig:
    return RuntimeConfig(reference=ReferenceSpec("attainable", forecast="node"))


def test_a_bad_forecast_falls_back_with_one_alarm(tmp_path):
    scenario = replace(get_scenario("daylight"), duration=4.0)
    plant = MemoryPlant(scenario, seed=SEED, forecast=2.0)

    def tamper(k, name, r):
        if name == "light_forecast" and k in (2, 3):
            v = list(r.value)
            v[0], v[1] = v[1], v[0]  # the first two times swapped
            return Reading(tuple(v), 0, r.source_time, r.server_time)
        return r

    with Historian(tmp_path / "run.sqlite", meta={}) as h:
        go(MemoryTransport(plant, tamper=tamper), get_kind("pi").make(), h, attainable_cfg(), ticks=5)
        bad = [a for a in h.alarms() if a.code == "forecast-bad"]
        assert [a.k for a in bad] == [2] and "not strictly increasing" in bad[0].message
    without = MemoryPlant(scenario, seed=SEED)  # no forecast published: BadNotSupported
    with Historian(tmp_path / "run2.sqlite", meta={}) as h:
        go(MemoryTransport(without), get_kind("pi").make(), h, attainable_cfg(), ticks=3)
        assert [(a.k, a.code) for a in h.alarms() if a.code == "forecast-bad"] == [(0, "forecast-bad")]
        ck = pickle.loads(h.checkpoint()[1])
        assert ck.reference.forecast.node is None  # the measured-light forecast in use


def test_a_forecast_reference_needs_the_node_mapped(tmp_path):
    plant = MemoryPlant(replace(get_scenario("daylight"), duration=2.0), seed=SEED)
    names = [n for n in MemoryTransport(plant).nodes if n != "light_forecast"]
    with Historian(tmp_path / "run.sqlite", meta={}) as h, pytest.raises(ValueError, match="maps no light_forecast"):
        go(MemoryTransport(plant, names=names), get_kind("pi").make(), h, attainable_cfg(), ticks=2)


@pytest.mark.slow
def test_serve_plant_publishes_the_sensors_and_the_forecast_over_opcua(tmp_path):
    scenario = replace(get_scenario("daylight"), duration=3.0)
    Ts, noise, ticks = 0.1, 0.01, 4
    db = tmp_path / "run.sqlite"

    async def body():
        cfg = ServerConfig(endpoint=LOCAL, scenario=scenario, lockstep=True, Ts=Ts, seed=SEED, noise=noise,
                           forecast=2.0, deadline=30.0)
        async with VirtualReactor(cfg) as reactor:
            with Historian(db, meta={}) as h:
                await run(OpcUaTransport(reactor.endpoint), get_kind("pi").make(), h, attainable_cfg(), ticks=ticks)
                rows, alarms, ck = h.ticks(), h.alarms(), h.checkpoint()
            probe = OpcUaTransport(reactor.endpoint)
            await probe.connect()
            try:
                r = (await probe.read(["light_forecast", "clock"]))
            finally:
                await probe.close()
            return rows, alarms, ck, r

    rows, alarms, ck, r = asyncio.run(asyncio.wait_for(body(), 120))
    assert len(rows) == ticks and not [a for a in alarms if a.code.endswith("-bad")]
    t_now = r["clock"].value
    assert r["light_forecast"].value == tuple(light_forecast(scenario, t_now, 2.0, Ts))
    node = pickle.loads(ck[1]).reference.forecast.node  # the forecast the reference used at the last tick
    want = check_forecast(light_forecast(scenario, rows[-1].t, 2.0, Ts), rows[-1].t)
    assert np.array_equal(node[0], want[0]) and np.array_equal(node[1], want[1])
    # each recorded sensor reading is G(L), <J_O2> X of the plant's X (from y and the biomass's own noise draw)
    sensors = PlantSensors(None, SEED, 30)
    eps_y = np.random.default_rng(SEED).standard_normal(31)
    for row in rows:
        k = row.k
        X = row.y / (1.0 + noise * eps_y[k])
        truth = sensors.truth(X, row.q0)  # the light as published
        for i, name in enumerate(SENSORS):
            eps = np.random.default_rng(np.random.SeedSequence(SEED, spawn_key=(1, i))).standard_normal(31)[k]
            want_v = truth[name] * (1.0 + config.get(f"sensor.{name}") * eps)
            assert getattr(row, name) == pytest.approx(want_v, rel=1e-9)


@pytest.mark.slow
def test_the_opcua_transport_reads_an_array_node_as_a_tuple_and_a_bad_one_as_nan():
    from tests.live.interop.tiny_reactor import TinyReactor, free_port

    async def body():
        srv = await TinyReactor(free_port()).start()
        tr = OpcUaTransport(srv.endpoint, timeout=3.0)
        try:
            await tr.connect()
            await srv.publish("light_forecast", [0.5, 1.0, 1.5, 600.0, 550.0, 500.0], 0.5)
            good = (await tr.read(["light_forecast"]))["light_forecast"]
            await srv.publish("light_forecast", [0.5, 1.0, 600.0, 550.0], 0.6, status=0x80000000)
            bad = (await tr.read(["light_forecast"]))["light_forecast"]
            return good, bad
        finally:
            await tr.close()
            await srv.stop()

    good, bad = asyncio.run(asyncio.wait_for(body(), 30))
    assert good.value == (0.5, 1.0, 1.5, 600.0, 550.0, 500.0) and good.quality == "good"
    assert check_forecast(good.value, 0.5)[1].tolist() == [600.0, 550.0, 500.0]
    assert math.isnan(bad.value) and bad.quality == "bad"


def test_the_runtime_config_takes_forecast_node_and_refuses_the_rest(tmp_path):
    from pbrlab.live.config import load_runtime_config

    f = tmp_path / "RUNTIME.toml"
    f.write_text('[reference]\nkind = "attainable"\nforecast = "node"\n')
    assert load_runtime_config(f).reference.forecast == "node"
    for text, words in (('kind = "attainable"\nforecast = "nodes"', "reference.forecast"),
                        ('kind = "optimal"\nforecast = "node"', "unknown key for kind = 'optimal'")):
        f.write_text(f"[reference]\n{text}\n")
        with pytest.raises(ValueError, match=words):
            load_runtime_config(f)
    with pytest.raises(ValueError, match="is for kind = 'attainable' or 'mpc'"):
        ReferenceSpec("optimal", forecast="node")
