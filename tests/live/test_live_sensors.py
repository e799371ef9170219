"""The extra measurements (G(L), <J_O2> X) from the plants to the runtime's Sample, the historian and the export.

References: G(L) is the plant's profile :meth:`TakacheModel.irradiance` at z = L, <J_O2> the plant's own Gauss
quadrature over depth (:meth:`TakacheModel.mean_oxygen_rate_quadrature`), the noise
``default_rng(SeedSequence(seed, spawn_key=(1, j)))`` written here (the documented stream of :mod:`pbrlab.sensors`,
so the virtual reactor reads what ``simulate(..., sensors=...)`` reads). The runtime runs are bounded in ticks and
in wall time (``go``).
"""

from __future__ import annotations

import asyncio
import json
import math
import sqlite3
from contextlib import closing

import numpy as np
import pytest

from pbrlab import config, get_scenario
from pbrlab.control import Sample
from pbrlab.live.config import RuntimeConfig
from pbrlab.live.export import export, read_trajectory
from pbrlab.live.historian import SCHEMA_VERSION, Historian, RunLog, TickRecord, utc_now
from pbrlab.live.memory import MemoryPlant, MemoryTransport
from pbrlab.live.nodes import NAMES, SENSORS
from pbrlab.live.runtime import run
from pbrlab.live.sensors import PlantSensors
from pbrlab.live.transport import Reading
from pbrlab.models import SimplifiedModel, TakacheModel
from pbrlab.registry import get_kind
from pbrlab.simulate import PlantStepper

SEED = 3
BAD, UNCERTAIN = 0x80000000, 0x40000000


class Recorder:
    """The PI, recording every Sample it is stepped on."""

    def __init__(self):
        self.inner, self.samples, self.Ts = get_kind("pi").make(), [], 0.1

    def reset(self):
        self.inner.reset()

    def step(self, s: Sample) -> float:
        self.samples.append(s)
        return self.inner.step(s)


def go(transport, controller, historian, **kw):
    """run(...) bounded to 120 s of wall time (a hang guard)."""
    return asyncio.run(asyncio.wait_for(run(transport, controller, historian, RuntimeConfig(reference=0.3), **kw),
                                        120))


def test_the_sensors_measure_g_of_l_and_the_oxygen_rate_on_their_own_streams():
    scenario = get_scenario("light-step")
    n = 40
    s = PlantSensors(None, SEED, n)
    m = TakacheModel()
    for k, (X, q0) in enumerate([(0.17, 600.0), (0.4, 600.0), (0.9, 100.0)]):
        truth = s.truth(X, q0)
        G_L = float(m.irradiance(m.params.L, X, q0))
        J = float(m.mean_oxygen_rate_quadrature(X, q0, method="gauss", n=200))
        assert truth["light_back"] == pytest.approx(G_L, rel=1e-12)
        assert truth["oxygen_rate"] == pytest.approx(J * X, rel=1e-9)
        got = s.measure(k, X, q0)
        for i, name in enumerate(SENSORS):
            ss = np.random.SeedSequence(SEED, spawn_key=(1, i))
            eps = np.random.default_rng(ss).standard_normal(n + 1)[k]
            sd = config.get(f"sensor.{name}")
            assert got[name] == pytest.approx(truth[name] * (1 + sd * eps), rel=1e-14)
    # the biomass stream is untouched: the memory plant's y is the bare stepper's, bit for bit
    plant = MemoryPlant(scenario, seed=SEED)
    bare = PlantStepper(scenario, seed=SEED, noise=0.01, Ts=0.1)
    ys, ys0 = [], []
    for _ in range(5):
        r = plant.readings()
        ys.append(r["biomass"].value)
        ys0.append(bare.measurement()[0])
        assert r["light_back"].status == 0 and r["oxygen_rate"].status == 0
        plant.command(0.02, None)
        bare.advance(0.02)
    assert ys == ys0
    simple = MemoryPlant(scenario, seed=SEED, plant=SimplifiedModel()).readings()
    assert [simple[n].quality for n in SENSORS] == ["bad", "bad"]  # no light profile: BadNotSupported


def test_the_virtual_reactor_reads_what_simulate_reads():
    """The same seed, the same true state: the live plant's readings are simulate's, bit for bit."""
    from pbrlab import simulate
    from pbrlab.sensors import SENSORS as SIMULATED

    assert SENSORS == SIMULATED
    tr = simulate(get_scenario("light-step"), get_kind("pi").make(), seed=SEED, sensors=SENSORS)
    s = PlantSensors(None, SEED, len(tr.t) - 1)
    for k in range(len(tr.t)):
        got = s.measure(k, float(tr.X[k]), float(tr.q0[k]))
        assert got == {"light_back": float(tr.light_back[k]), "oxygen_rate": float(tr.oxygen_rate[k])}


def test_the_sample_the_historian_and_the_export_carry_them(tmp_path):
    plant = MemoryPlant(get_scenario("light-step"), seed=SEED)
    truth = []

    def spy(k, name, r):
        if name == "light_back" and (not truth or truth[-1][0] != k):
            truth.append((k, plant.sensors.measure(k, plant.stepper.X, plant.stepper.measurement()[1])))
        return r

    c = Recorder()
    with Historian(tmp_path / "run.sqlite", meta={"controller": "pi"}) as h:
        go(MemoryTransport(plant, tamper=spy), c, h, ticks=6)
        rows = h.ticks()
    assert len(c.samples) == 6
    for s, row, (k, want) in zip(c.samples, rows, truth):
        assert row.k == k
        assert s.light_back == want["light_back"] and s.oxygen_rate == want["oxygen_rate"]
        assert row.light_back == want["light_back"] and row.oxygen_rate == want["oxygen_rate"]
        assert s.light_back > 0 and s.oxygen_rate > 0
    out = export(tmp_path / "run.sqlite", tmp_path / "out")
    tr = read_trajectory(out)
    assert np.array_equal(tr.extras["light_back"], [r.light_back for r in rows])
    assert np.array_equal(tr.extras["oxygen_rate"], [r.oxygen_rate for r in rows])
    assert "light_back" in (out / "ticks.csv").read_text().splitlines()[0].split(",")


def test_an_unmapped_sensor_is_none_and_not_a_column_of_the_trajectory(tmp_path):
    plant = MemoryPlant(get_scenario("light-step"), seed=SEED)
    c = Recorder()
    names = [n for n in NAMES if n not in SENSORS]
    with Historian(tmp_path / "run.sqlite", meta={}) as h:
        go(MemoryTransport(plant, names=names), c, h, ticks=3)
        rows = h.ticks()
        assert not h.alarms() or all(not a.code.endswith("-bad") for a in h.alarms())
    assert [(s.light_back, s.oxygen_rate) for s in c.samples] == [(None, None)] * 3
    assert all(math.isnan(r.light_back) and math.isnan(r.oxygen_rate) for r in rows)
    tr = read_trajectory(export(tmp_path / "run.sqlite", tmp_path / "out"))
    assert not set(SENSORS) & set(tr.extras)


@pytest.mark.parametrize("fault", ["bad", "uncertain", "inf", "stale"])
def test_a_rejected_reading_is_nan_never_good_with_one_alarm_a_streak(tmp_path, fault):
    plant = MemoryPlant(get_scenario("light-step"), seed=SEED)
    from datetime import timedelta

    def tamper(k, name, r):
        if name not in SENSORS or k not in (1, 2, 4):
            return r
        if fault == "bad":
            return Reading(r.value, BAD, r.source_time, r.server_time)  # a value under a Bad status
        if fault == "uncertain":
            return Reading(r.value, UNCERTAIN, r.source_time, r.server_time)
        if fault == "inf":
            return Reading(math.inf, 0, r.source_time, r.server_time)
        return Reading(r.value, 0, r.source_time - timedelta(hours=1.0), r.server_time)

    c = Recorder()
    with Historian(tmp_path / "run.sqlite", meta={}) as h:
        go(MemoryTransport(plant, tamper=tamper), c, h, ticks=6)
        alarms = [(a.k, a.code) for a in h.alarms() if a.code.endswith("-bad")]
        rows = h.ticks()
    for name in SENSORS:
        got = [getattr(s, name) for s in c.samples]
        assert [math.isnan(v) for v in got] == [False, True, True, False, True, False]
        assert [math.isnan(getattr(r, name)) for r in rows] == [False, True, True, False, True, False]
        assert [k for k, code in alarms if code == f"{name}-bad"] == [1, 4]  # once per streak
    assert all(math.isfinite(s.y) for s in c.samples)  # the biomass is not touched by the sensors' faults


def test_a_historian_of_schema_1_is_read_and_upgraded_on_resume(tmp_path):
    path = tmp_path / "old.sqlite"
    with Historian(path, meta={"controller": "pi"}) as h:
        h.record(TickRecord(k=0, t=0.0, wall=utc_now(), y=0.2, light_back=5.0), state=b"s0")
    with closing(sqlite3.connect(path)) as conn:  # the file as pbrlab wrote it before the sensor (and LED) columns
        for c in (*SENSORS, "q_led_asked", "q_led_applied"):
            conn.execute(f"ALTER TABLE ticks DROP COLUMN {c}")
        conn.execute("PRAGMA user_version = 1")
        conn.commit()
    with RunLog(path) as log:
        (row,) = log.ticks()
        assert row.y == 0.2 and math.isnan(row.light_back) and math.isnan(row.oxygen_rate)
        assert log.schema_version == 1
    out = export(path, tmp_path / "out")
    assert json.loads((out / "settings.json").read_text())["schema_version"] == 1
    assert "light_back" not in (out / "ticks.csv").read_text().splitlines()[0].split(",")
    with Historian(path, resume=True, meta={"controller": "pi"}) as h:
        h.record(TickRecord(k=1, t=0.1, wall=utc_now(), y=0.21, light_back=6.0, oxygen_rate=1e-4), state=b"s1")
        assert [(a.action, a.old, a.new) for a in h.audit()][-1:] == [("schema", 1, SCHEMA_VERSION)]
        rows = h.ticks()
    assert math.isnan(rows[0].light_back) and (rows[1].light_back, rows[1].oxygen_rate) == (6.0, 1e-4)
    with closing(sqlite3.connect(path)) as conn:
        assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
