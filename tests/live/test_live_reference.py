"""References the live runtime computes itself (pbrlab.live.references): the config, the forecast, the decision.

The end-to-end runs are lockstep: over real OPC UA on loopback (a virtual reactor on port 0) or the in-memory
plant (pbrlab.live.memory); every run is bounded in ticks and in wall time.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import pickle
import subprocess
import sys

import numpy as np
import pytest

from pbrlab import TakacheModel, get_scenario, optimal_setpoint, simulate
from pbrlab.control import Bounds
from pbrlab.live.config import RuntimeConfig, load_runtime_config
from pbrlab.live.historian import Historian, RunLog
from pbrlab.live.memory import MemoryPlant, MemoryTransport
from pbrlab.live.nodes import DEFAULT_NODES, NodeMap
from pbrlab.live.opcua import OpcUaTransport
from pbrlab.live.references import Checkpoint, LightForecast, ReferenceSource, ReferenceSpec
from pbrlab.live.runtime import run
from pbrlab.live.server import ServerConfig, VirtualReactor
from pbrlab.live.tick import Readings, TickState, decide, settle
from pbrlab.models import X_MAX
from pbrlab.registry import get_kind
from pbrlab.scenarios import DaylightProfile

TS = 0.1
SEED = 3
LIMIT = 300.0  # wall seconds of one run: a hang guard, never a measurement
NO_REFERENCE = ("biomass", "d_target", "clock", "light", "d_current", "tick", "period", "finished")


def write(tmp_path, text, name="RUNTIME.toml"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# -- the config ---------------------------------------------------------------------------------------------------

def test_a_schedule_reads_from_the_runtime_toml(tmp_path):
    cfg = load_runtime_config(write(tmp_path, '[reference]\nkind = "schedule"\ntimes = [0, 30]\n'
                                              'values = [0.38, 0.17]\n'))
    ref = cfg.reference
    assert isinstance(ref, ReferenceSpec) and ref.kind == "schedule" and ref.shape == "steps"
    assert (ref.times, ref.values) == ((0.0, 30.0), (0.38, 0.17))
    assert load_runtime_config(write(tmp_path, "reference = 0.38\n")).reference == 0.38  # the number still reads


@pytest.mark.parametrize("text, message", [
    ('kind = "schedule"\ntimes = [0, 30, 20]\nvalues = [0.3, 0.2, 0.1]',
     "reference.times must be strictly increasing [h], got 30 then 20"),
    ('kind = "schedule"\ntimes = [-1, 30]\nvalues = [0.3, 0.2]', "reference.times must be finite and >= 0 h"),
    (f'kind = "schedule"\ntimes = [0, 30]\nvalues = [0.3, {2 * X_MAX}]', "reference.values must be finite and "),
    ('kind = "schedule"\ntimes = [0, 30]\nvalues = [0.3, 0.0]', "reference.values must be finite and > 0"),
    ('kind = "schedule"\ntimes = [0, 30]\nvalues = [0.3]', "one value per time, got 2 times and 1 values"),
    ('kind = "schedule"\ntimes = [0]\nvalues = [0.3]\nshape = "curves"', "reference.shape must be one of"),
    ('kind = "optimal"\nmodel = "nope.toml"', "reference.model: not a usable model file: "),
    ('kind = "optimal"\nmodel = "bad.toml"', "reference.model: not a usable model file: "),
    ('kind = "best"', "reference.kind must be one of constant, schedule, optimal, attainable, mpc, got 'best'"),
    ('kind = "optimal"\ntimes = [0]', "reference.times: unknown key for kind = 'optimal'"),
    ('kind = "constant"', "reference.value must be given"),
    ('kind = "mpc"\nhorizon = 0', "reference.horizon must be"),
    ('kind = "mpc"\nhorizon = 2.05', "reference.horizon must be a whole number of Ts = 0.1 h, got 2.05 h"),
    ('kind = "mpc"\nclear_sky = { q_night = 2000 }', "reference.clear_sky: "),
    ('kind = "attainable"\nclear_sky = { sunrise = 20 }', "reference.clear_sky: need 0 <= sunrise"),
    ('kind = "attainable"\nclear_sky = { period = 1e7 }', "reference.clear_sky.period must be"),
    ('kind = "attainable"\nclear_sky = { period = 0.05, sunrise = 0.01, sunset = 0.02 }',
     "reference.clear_sky.period must be in [Ts, 100000 Ts] = [0.1, 10000] h"),
    ('kind = "schedule"\ntimes = [[0.0]]\nvalues = [0.3]', "reference.times must be a list of numbers"),
])
def test_bad_references_are_one_line_naming_the_value(tmp_path, text, message):
    write(tmp_path, 'format = 1\nmodel = "takache"\n[params]\nK = "a lot"\n', "bad.toml")
    with pytest.raises(ValueError) as exc:
        load_runtime_config(write(tmp_path, f"[reference]\n{text}\n"))
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_the_cli_refuses_a_bad_schedule_with_exit_2(tmp_path):
    rt = write(tmp_path, '[reference]\nkind = "schedule"\ntimes = [10, 5]\nvalues = [0.3, 0.2]\n')
    p = subprocess.run([sys.executable, "-m", "pbrlab", "control", "--endpoint", "opc.tcp://127.0.0.1:9",
                        "--db", str(tmp_path / "run.sqlite"), "--runtime", str(rt)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "reference.times must be strictly increasing [h], got 10 then 5" in lines[0]
    assert not (tmp_path / "run.sqlite").exists()


# -- the reference at a tick --------------------------------------------------------------------------------------

def test_a_step_schedule_is_the_light_step_scenarios_reference():
    sc = get_scenario("light-step")
    src = ReferenceSource(ReferenceSpec("schedule", times=(0.0, 30.0), values=(0.38, 0.17)), TS, Bounds())
    t = TS * np.arange(501)
    got = np.array([src.at(v, math.nan, math.nan) for v in t])
    np.testing.assert_array_equal(got[:, 0], sc.reference(t))  # right-continuous steps, as StepProfile
    assert np.all(got[:, 1] == 0.0)


def test_a_ramp_schedule_interpolates_with_its_slope():
    src = ReferenceSource(ReferenceSpec("schedule", times=(10.0, 20.0), values=(0.2, 0.4), shape="ramps"), TS,
                          Bounds())
    assert src.at(5.0, math.nan, math.nan) == (0.2, 0.0)
    y, dy = src.at(12.5, math.nan, math.nan)
    assert y == pytest.approx(0.2 + 0.25 * 0.2, abs=1e-15) and dy == pytest.approx(0.02, abs=1e-15)
    assert src.at(25.0, math.nan, math.nan) == (0.4, 0.0)


def test_optimal_is_the_setpoint_map_of_the_measured_light():
    b = Bounds(0.0, 0.5)
    src = ReferenceSource(ReferenceSpec("optimal"), TS, b)
    for q in (100.0, 600.0, 1000.0):
        want = optimal_setpoint(TakacheModel(), np.array([q]), D_min=0.0, D_max=0.5).X[0]
        assert src.at(1.0, q, 0.2) == (want, 0.0)
    assert math.isnan(src.at(1.0, math.nan, 0.2)[0])  # no light: no reference


def test_the_forecast_is_clear_sky_until_a_day_then_yesterdays_light():
    sky = DaylightProfile()
    f = LightForecast(TS, sky)
    for k in range(121):  # 12 h of a constant measured light, not the clear-sky shape
        f.record(k, 300.0)
    assert not f.day_seen
    np.testing.assert_array_equal(f(np.array([0.0, 5.05, 12.0])), [300.0, 300.0, 300.0])  # the past: measured
    future = np.array([12.05, 15.0, 30.0])
    np.testing.assert_array_equal(f(future), sky(future))  # the future: a clear sky
    for k in range(121, 241):
        f.record(k, 200.0 + k)  # a ramp over the rest of the day
    assert f.day_seen
    # tomorrow is today: 24 h earlier, the measured light, linearly between the ticks
    # (t = 36.05 h: half-way between k = 120 at 300 and k = 121 at 200 + 121)
    np.testing.assert_allclose(f(np.array([24.5, 30.0, 36.05, 40.0])), [300.0, 300.0, 310.5, 200.0 + 160],
                               rtol=0, atol=1e-9)
    f.record(242, math.nan)  # a tick without light, one missed: holes the clear sky fills
    np.testing.assert_array_equal(f(np.array([24.1, 24.2])), sky(np.array([24.1, 24.2])))


# -- the decision: the MPC plans D, and a failed MPC holds a safe D with an alarm -----------------------------------

@pytest.mark.slow
def test_a_failing_mpc_holds_its_safe_D_and_raises_an_alarm():
    st = TickState(get_kind("model-free").make(), RuntimeConfig(reference=ReferenceSpec("mpc", horizon=2.0)))
    mpc = st.reference.mpc
    d = decide(Readings(k=0, t_clock=0.0, y=0.2, status=0, q0=600.0), st)
    settle(st, d, 0)
    assert d.response == "control" and d.stepped and d.diag["solve_failed"] == 0.0 and mpc.solves == 1
    assert not [n for n in d.notices if n.code == "mpc-failed"]
    mpc.light = lambda t: np.full(np.shape(t), np.nan)  # a forecast that is not finite: IPOPT is not called
    codes = []
    for k in (1, 2):
        d = decide(Readings(k=k, t_clock=k * TS, y=0.2 + 1e-3 * k, status=0, q0=600.0), st)  # not a stuck sensor
        settle(st, d, 0)
        codes.append([n.code for n in d.notices])
        assert d.diag["solve_failed"] == 1.0 and d.write == pytest.approx(mpc._planned(k * TS))  # the last plan's
    assert codes == [["mpc-failed"], []]  # once per streak


# -- end to end ----------------------------------------------------------------------------------------------------

async def _light_step_without_reference_node(db):
    nodes = NodeMap(DEFAULT_NODES.namespace, {n: DEFAULT_NODES.nodes[n] for n in NO_REFERENCE})
    cfg = RuntimeConfig(reference=ReferenceSpec("schedule", times=(0.0, 30.0), values=(0.38, 0.17)),
                        wait_timeout=10.0)
    async with VirtualReactor(ServerConfig(endpoint="opc.tcp://127.0.0.1:0", lockstep=True, deadline=10.0,
                                           seed=SEED)) as reactor:
        h = Historian(db, meta={"scenario": "light-step"})
        try:
            return await run(OpcUaTransport(reactor.endpoint, nodes), get_kind("model-free").make(), h, cfg)
        finally:
            h.close()


@pytest.mark.slow
def test_a_plant_without_reference_node_runs_the_light_step_case_on_a_schedule(tmp_path):
    """One runtime, no restart, the paper's 0.38 then 0.17 at 30 h: the same y_ref and D as simulate's."""
    off = simulate(get_scenario("light-step"), get_kind("model-free").make(), seed=SEED)
    db = tmp_path / "run.sqlite"
    summary = asyncio.run(asyncio.wait_for(_light_step_without_reference_node(db), LIMIT))
    with RunLog(db) as log:
        rows, audit = log.ticks(), log.audit()
    n = off.t.size
    assert summary.stopped == "plant-finished" and summary.resumed == "no" and len(rows) == n
    assert [a.action for a in audit] == ["start"]  # one runtime, no resume
    np.testing.assert_array_equal([r.y_ref for r in rows], off.y_ref)
    np.testing.assert_allclose([r.D_written for r in rows], off.D, rtol=0, atol=1e-9)


def _memory(tmp_path, spec, hours, *, noise=0.0, name="run.sqlite", controller=None, resume=False, plant=None,
            ticks=None):
    sc = dataclasses.replace(get_scenario("daylight"), duration=hours)
    plant = plant or MemoryPlant(sc, noise=noise, seed=SEED)
    tr = MemoryTransport(plant, names=("biomass", "d_target", "clock", "light", "d_current"))
    h = Historian(tmp_path / name, meta={}, resume=resume)
    try:
        s = asyncio.run(asyncio.wait_for(run(tr, controller or get_kind("model-free").make(), h,
                                             RuntimeConfig(reference=spec), ticks=ticks, until=hours - TS,
                                             resume=resume), LIMIT))
        return s, h.ticks(), plant
    finally:
        h.close()


@pytest.mark.slow
def test_attainable_is_the_offline_attainable_reference_on_the_first_day(tmp_path):
    """Noise-free: the first sample is X0, and the clear-sky forecast is the plant's light over day 1."""
    want = get_scenario("daylight-followed").reference
    s, rows, _ = _memory(tmp_path, ReferenceSpec("attainable"), 24.0)
    t = np.array([r.t for r in rows])
    # to what X*(q0) is known to: a maximum of r_X, flat to machine precision within sqrt(eps) = 1.5e-8 of X*, so
    # its bracket ends anywhere there (the live reference asks X* of one light at a time, the offline one of the
    # whole day at once)
    np.testing.assert_allclose([r.y_ref for r in rows], want(t), rtol=0, atol=1e-7)
    np.testing.assert_allclose([r.y_ref_dot for r in rows][:-1], want.derivative(t[:-1]), rtol=0, atol=1e-6)
    assert s.alarms == 0


@pytest.mark.slow
def test_a_resume_goes_on_with_the_attainable_reference(tmp_path):
    spec = ReferenceSpec("attainable")
    _, whole, _ = _memory(tmp_path, spec, 6.0, noise=0.01, name="whole.sqlite")
    sc = dataclasses.replace(get_scenario("daylight"), duration=6.0)
    plant = MemoryPlant(sc, noise=0.01, seed=SEED)
    _memory(tmp_path, spec, 6.0, noise=0.01, plant=plant, ticks=30)
    with RunLog(tmp_path / "run.sqlite") as log:
        blob = log.checkpoint()[1]
    ck = pickle.loads(blob)
    assert isinstance(ck, Checkpoint) and ck.reference.kind == "attainable" and ck.reference.forecast.k_last == 29
    s, rows, _ = _memory(tmp_path, spec, 6.0, noise=0.01, plant=plant, resume=True)
    assert s.resumed == "restored"
    np.testing.assert_array_equal([r.y_ref for r in rows], [r.y_ref for r in whole])
    np.testing.assert_array_equal([r.D_applied for r in rows], [r.D_applied for r in whole])


@pytest.mark.parametrize("name, kind", [("runtime-light-step.toml", "schedule"), ("runtime-mpc.toml", "mpc")])
def test_the_examples_load(name, kind):
    from pathlib import Path

    cfg = load_runtime_config(Path(__file__).parents[2] / "examples" / name)
    assert cfg.reference.kind == kind and cfg.reference.clear_sky == DaylightProfile()


def test_a_reference_of_the_light_needs_a_light_node(tmp_path):
    plant = MemoryPlant(get_scenario("daylight"), seed=SEED)
    tr = MemoryTransport(plant, names=("biomass", "d_target", "clock"))
    h = Historian(tmp_path / "run.sqlite", meta={})
    try:
        with pytest.raises(ValueError, match="^the transport maps no light node; the optimal reference needs"):
            asyncio.run(asyncio.wait_for(run(tr, get_kind("pi").make(), h,
                                             RuntimeConfig(reference=ReferenceSpec("optimal")), ticks=3), LIMIT))
        assert h.last() is None
    finally:
        h.close()


class Untouched:
    """A controller that records whether it was ever stepped (the MPC plans D instead)."""

    Ts = TS

    def __init__(self):
        self.steps = 0

    def reset(self):
        pass

    def step(self, sample):
        self.steps += 1
        return 0.1


@pytest.mark.slow
def test_the_mpc_plans_D_and_a_resume_goes_on_with_its_plan(tmp_path):
    spec = ReferenceSpec("mpc", horizon=2.0)
    _, whole, _ = _memory(tmp_path, spec, 2.0, noise=0.01, name="whole.sqlite", controller=Untouched())
    sc = dataclasses.replace(get_scenario("daylight"), duration=2.0)
    plant, c = MemoryPlant(sc, noise=0.01, seed=SEED), Untouched()
    s1, _, _ = _memory(tmp_path, spec, 2.0, noise=0.01, plant=plant, ticks=8, controller=c)
    with RunLog(tmp_path / "run.sqlite") as log:
        ck = pickle.loads(log.checkpoint()[1])
    assert isinstance(ck, Checkpoint) and ck.reference.mpc.solves == 8
    assert ck.reference.mpc.light is ck.reference.forecast  # one forecast, pickled once
    s2, rows, _ = _memory(tmp_path, spec, 2.0, noise=0.01, plant=plant, resume=True, controller=c)
    assert (s1.alarms, s2.alarms, s2.resumed, c.steps) == (0, 0, "restored", 0)
    assert all(math.isnan(r.y_ref) and r.diag["solve_failed"] == 0.0 for r in rows)
    np.testing.assert_array_equal([r.D_applied for r in rows], [r.D_applied for r in whole])
    np.testing.assert_array_equal([r.diag["X_est"] for r in rows], [r.diag["X_est"] for r in whole])


def test_the_reference_mode_is_recorded_in_words_for_the_dashboard(tmp_path):
    from pbrlab.cli_live import reference_mode
    from pbrlab.dashboard.app import STATIC
    from pbrlab.dashboard.data import check_historian

    assert reference_mode(None) == "the plant's reference node"
    assert reference_mode(0.38) == "the plant's reference node, else constant 0.38 kg m^-3"
    assert reference_mode(ReferenceSpec("constant", value=0.2)) == ("the plant's reference node, else constant "
                                                                    "0.2 kg m^-3")
    assert reference_mode(ReferenceSpec("schedule", times=(0.0, 30.0), values=(0.38, 0.17))) == \
        "schedule (steps): 0.38 from 0 h, 0.17 from 30 h"
    assert reference_mode(ReferenceSpec("mpc")).startswith("mpc: economic MPC plans D, horizon 24 h, model Table 1; "
                                                           "forecast: yesterday's measured light")
    # the page shows the historian's meta "reference" (pbrlab control writes it) beside the run
    assert 'id="reference-mode"' in (STATIC / "index.html").read_text(encoding="utf-8")
    words = reference_mode(ReferenceSpec("optimal"))
    Historian(tmp_path / "h.sqlite", meta={"reference": words}).close()
    assert check_historian(tmp_path / "h.sqlite")["reference"] == words  # the meta of the dashboard's /api/info


def test_optimal_reads_its_model_file_relative_to_the_runtime_toml(tmp_path):
    from pathlib import Path

    from pbrlab.modelfile import read_model

    src_file = Path(__file__).parents[2] / "examples" / "model-k130.toml"
    (tmp_path / "m.toml").write_text(src_file.read_text(encoding="utf-8"), encoding="utf-8")
    cfg = load_runtime_config(write(tmp_path, '[reference]\nkind = "optimal"\nmodel = "m.toml"\n'))
    model = read_model(src_file).growth_model()
    src = ReferenceSource(cfg.reference, TS, cfg.safety.bounds)
    want = optimal_setpoint(model, np.array([700.0]), D_min=0.0, D_max=0.5).X[0]
    table1 = optimal_setpoint(TakacheModel(), np.array([700.0]), D_min=0.0, D_max=0.5).X[0]
    assert src.at(3.0, 700.0, math.nan) == (want, 0.0) and want != table1


@pytest.mark.slow
def test_an_operators_reference_takes_over_from_the_mpc():
    c = Untouched()
    st = TickState(c, RuntimeConfig(reference=ReferenceSpec("mpc", horizon=2.0)))
    d = decide(Readings(k=0, t_clock=0.0, y=0.2, status=0, q0=600.0), st)
    settle(st, d, 0)
    assert c.steps == 0 and "X_est" in d.diag and math.isnan(d.sample.y_ref)
    st.ref_override = 0.3  # what the runtime sets for the operator's OperatorAction("reference", 0.3, ...)
    d = decide(Readings(k=1, t_clock=TS, y=0.201, status=0, q0=600.0), st)
    assert c.steps == 1 and d.D_asked == 0.1 and d.sample.y_ref == 0.3 and "X_est" not in d.diag
