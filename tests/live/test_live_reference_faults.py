"""The live references under faults: bad light readings, a reference that raises, clock gaps, resume and override.

Decisions are called alone (pbrlab.live.tick.decide), without a server; the runs are the in-memory plant.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pbrlab import TakacheModel, optimal_setpoint
from pbrlab.control import Bounds
from pbrlab.live.config import RuntimeConfig
from pbrlab.live.references import CATCH_UP, LightForecast, ReferenceSource, ReferenceSpec, gate_light
from pbrlab.live.tick import Readings, TickState, decide, settle
from pbrlab.models import Q0_MAX
from pbrlab.registry import get_kind
from pbrlab.scenarios import DaylightProfile

TS = 0.1


def _ticks(st, lights, y0=0.2):
    """decide + settle over the lights (a biomass that moves, not a stuck sensor); the decisions."""
    out = []
    for k, q in enumerate(lights):
        d = decide(Readings(k=k, t_clock=k * TS, y=y0 + 1e-3 * k, status=0, q0=q), st)
        settle(st, d, 0)
        out.append(d)
    return out


def test_the_light_gate_clamps_the_dark_and_drops_what_is_not_light():
    assert gate_light(-0.5) == (0.0, False) and gate_light(600.0) == (600.0, False)
    assert gate_light(Q0_MAX) == (Q0_MAX, False)
    for bad in (-50.0, 1e9, math.inf, -math.inf):
        q, is_bad = gate_light(bad)
        assert math.isnan(q) and is_bad
    q, is_bad = gate_light(math.nan)
    assert math.isnan(q) and not is_bad  # no reading is not a bad one


def test_a_slightly_negative_light_does_not_stop_the_optimal_reference():
    st = TickState(get_kind("model-free").make(), RuntimeConfig(reference=ReferenceSpec("optimal")))
    ds = _ticks(st, [600.0, -0.5, -0.5, 600.0])
    b = st.cfg.safety.bounds
    dark = optimal_setpoint(TakacheModel(), np.array([0.0]), D_min=b.D_min, D_max=b.D_max).X[0]
    assert [d.sample.y_ref for d in ds][1:3] == [dark, dark]  # read as darkness, X*(0)
    assert not [n for d in ds for n in d.notices if n.code in ("light-bad", "no-reference")]


@pytest.mark.parametrize("kind", ["optimal", "attainable"])
def test_a_bad_light_holds_with_one_alarm_and_is_not_remembered(kind):
    st = TickState(get_kind("model-free").make(), RuntimeConfig(reference=ReferenceSpec(kind)))
    bad = [1e9, -5000.0, math.inf]
    ds = _ticks(st, [600.0, *bad, 600.0, 600.0])
    codes = [[n.code for n in d.notices] for d in ds]
    assert codes[1][0] == "light-bad" and sum(c.count("light-bad") for c in codes) == 1  # once per streak
    assert [d.response for d in ds][-1] == "control" and all(math.isnan(d.sample.q0) for d in ds[1:4])
    if kind == "optimal":  # no light: no reference, the controller's hold
        assert [d.response for d in ds[1:4]] == ["hold"] * 3 and sum(c.count("no-reference") for c in codes) == 1
    else:  # the forecast's memory holds no bad value
        f = st.reference.forecast
        assert f.k_last == 5 and np.all(np.isnan(f._buf) | (f._buf == 600.0))


def test_a_reference_that_raises_holds_then_goes_safe_with_one_alarm(monkeypatch):
    st = TickState(get_kind("model-free").make(), RuntimeConfig(reference=ReferenceSpec("optimal")))

    def fails(t, q0, y):
        raise ValueError("no X* today")

    ds = _ticks(st, [600.0])
    monkeypatch.setattr(st.reference, "at", fails)
    n = int(math.ceil(st.cfg.gate.hold_max / TS)) + 3
    ds += [decide(Readings(k=k, t_clock=k * TS, y=0.2 + 1e-3 * k, status=0, q0=600.0), st) for k in range(1, n)]
    notes = [n for d in ds for n in d.notices if n.code == "no-reference"]
    assert len(notes) == 1 and "ValueError: no X* today" in notes[0].message
    responses = [d.response for d in ds[1:]]
    assert responses[0] == "hold" and responses[-1] == "safe"


def test_the_forecast_uses_the_light_of_tick_0():
    f = LightForecast(TS, DaylightProfile())
    f.record(0, 333.0)
    np.testing.assert_array_equal(f(np.array([0.0])), [333.0])  # the measurement, not the clear sky's 100


def test_the_attainable_catch_up_after_a_gap_is_bounded(monkeypatch):
    src = ReferenceSource(ReferenceSpec("attainable"), TS, Bounds(0.0, 0.5))
    src.observe(0, 600.0)
    src.at(0.0, 600.0, 0.2)
    calls = []
    real = src._attain
    monkeypatch.setattr(src, "_attain", lambda t: calls.append(t) or real(t))
    k = 2 * CATCH_UP  # a gap of more than CATCH_UP intervals: it starts again from the culture's sample
    assert src.at(k * TS, 600.0, 0.25)[0] == 0.25 and len(calls) == 1
    calls.clear()
    X, _ = src.at((k + 5) * TS, 600.0, 0.3)  # a short gap (4 ticks missed) is replayed, then one interval
    assert len(calls) == 4 + 1 and X != 0.3


# -- resume and the operator's reference, through the runtime (the in-memory plant) --------------------------------

def _run(tmp_path, spec, *, ticks, resume=False, plant=None, operator=None, hours=2.0):
    import asyncio
    import dataclasses

    from pbrlab import get_scenario
    from pbrlab.live.historian import Historian
    from pbrlab.live.memory import MemoryPlant, MemoryTransport
    from pbrlab.live.runtime import run

    sc = dataclasses.replace(get_scenario("daylight"), duration=hours)
    plant = plant or MemoryPlant(sc, noise=0.0, seed=3)
    tr = MemoryTransport(plant, names=("biomass", "d_target", "clock", "light", "d_current"))
    h = Historian(tmp_path / "run.sqlite", meta={}, resume=resume)
    try:
        s = asyncio.run(asyncio.wait_for(run(tr, get_kind("model-free").make(), h, RuntimeConfig(reference=spec),
                                             ticks=ticks, resume=resume, operator=operator), 300.0))
        return s, h, plant
    finally:
        h.close()


def test_a_resume_after_the_model_file_changed_starts_the_reference_again(tmp_path):
    from pathlib import Path

    from pbrlab.live.historian import RunLog

    text = (Path(__file__).parents[2] / "examples" / "model-k130.toml").read_text(encoding="utf-8")
    m = tmp_path / "m.toml"
    m.write_text(text, encoding="utf-8")
    spec = ReferenceSpec("attainable", model=str(m))
    assert spec == ReferenceSpec("attainable", model=str(m))  # the same file: the same spec (a resume goes on)
    _, _, plant = _run(tmp_path, spec, ticks=3)  # then K 156 -> 160 µmol m^-2 s^-1 (within its interval)
    m.write_text(text.replace("K = 156.0", "K = 160.0"), encoding="utf-8")
    spec2 = ReferenceSpec("attainable", model=str(m))
    assert spec2 != spec
    s, _, _ = _run(tmp_path, spec2, ticks=2, resume=True, plant=plant)
    with RunLog(tmp_path / "run.sqlite") as log:
        audit = log.audit()
    assert s.resumed == "restored"
    assert [a.new for a in audit if a.action == "reference"] == ["attainable reference started from scratch"]


def _queue(*actions):
    import asyncio

    q: asyncio.Queue = asyncio.Queue()
    for a in actions:
        q.put_nowait(a)
    return q


def test_the_operators_reference_holds_across_a_resume_and_auto_gives_it_back(tmp_path):
    from pbrlab.live.historian import RunLog
    from pbrlab.live.requests import check_request
    from pbrlab.live.runtime import OperatorAction

    spec = ReferenceSpec("optimal")
    _, _, plant = _run(tmp_path, spec, ticks=3, operator=_queue(OperatorAction("reference", 0.3, "ann")))
    _run(tmp_path, spec, ticks=2, resume=True, plant=plant)  # a restart: the operator's reference holds
    assert check_request("ann", "reference", "auto") == ("ann", "reference", "auto")  # the dashboard's request
    _run(tmp_path, spec, ticks=2, resume=True, plant=plant, operator=_queue(OperatorAction("reference", "auto", "ann")))
    with RunLog(tmp_path / "run.sqlite") as log:
        rows, audit = log.ticks(), log.audit()
    b = RuntimeConfig().safety.bounds
    want = [optimal_setpoint(TakacheModel(), np.array([r.q0]), D_min=b.D_min, D_max=b.D_max).X[0] for r in rows]
    assert [r.y_ref for r in rows][:5] == [0.3] * 5  # three ticks, then two after the restart
    np.testing.assert_array_equal([r.y_ref for r in rows][5:], want[5:])  # X*(q0) again
    ops = [(a.old, a.new) for a in audit if a.action == "reference" and a.who == "ann"]
    assert ops[-1][0] == "0.3" and ops[-1][1].startswith("auto (optimal: X*(q0)")


@pytest.mark.slow
def test_the_mpc_does_not_take_a_light_of_1e9():
    st = TickState(get_kind("model-free").make(), RuntimeConfig(reference=ReferenceSpec("mpc", horizon=2.0)))
    ds = _ticks(st, [600.0, 1e9, 600.0])
    assert [n.code for n in ds[1].notices][:1] == ["light-bad"]
    f = st.reference.forecast
    assert f.k_last == 2 and np.all(np.isnan(f._buf) | (f._buf == 600.0))  # the MPC's forecast never saw it
    assert all(d.diag["solve_failed"] == 0.0 for d in ds)
