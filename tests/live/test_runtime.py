"""The live runtime (pbrlab.live.runtime) against the in-memory lockstep plant (pbrlab.live.memory).

Everything is asserted on what the runtime records in a real historian (pbrlab.live.historian). Every run
is bounded in ticks (``ticks=`` / ``until=``) and in wall time (:func:`go`).
"""

from __future__ import annotations

import asyncio
import logging
import math

import numpy as np
import pytest

from pbrlab import get_scenario, simulate
from pbrlab.control import Bounds, Sample, estimate_F
from pbrlab.live.config import GateConfig, RuntimeConfig, SafetyConfig, load_runtime_config
from pbrlab.live.historian import Historian
from pbrlab.live.memory import MemoryPlant, MemoryTransport
from pbrlab.live.runtime import OperatorAction, run
from pbrlab.live.transport import Reading, TransportError
from pbrlab.registry import KINDS, get_kind

TS = 0.1
SEED = 7
BAD, UNCERTAIN = 0x80000000, 0x40000000
FAST = dict(backoff=0.001, backoff_max=0.004)


def go(transport, controller, historian, config=None, **kw):
    """run(...) bounded to 300 s of wall time (a hang guard: a run takes a few seconds)."""
    return asyncio.run(asyncio.wait_for(run(transport, controller, historian, config or RuntimeConfig(), **kw), 300))


def setup(tmp_path, kind="pi", *, name="run.sqlite", tamper=None, names=None, **plant_kw):
    plant = MemoryPlant(get_scenario("light-step"), seed=SEED, **plant_kw)
    return plant, MemoryTransport(plant, tamper=tamper, names=names), get_kind(kind).make(), \
        Historian(tmp_path / name, meta={"controller": kind})


def rows_of(h):
    return {r.k: r for r in h.ticks()}


def codes(h):
    return [(a.k, a.code) for a in h.alarms()]


class Once:
    """A tamper hook that runs ``action(k)`` once per listed tick (on the first reading of it) and rewrites
    biomass readings with ``bio(k, reading)`` (faults)."""

    def __init__(self, at=None, bio=None):
        self.at, self.bio, self.done = dict(at or {}), bio, set()

    def __call__(self, k, name, r):
        if k in self.at and k not in self.done:
            self.done.add(k)
            self.at[k](k)
        if name == "biomass" and self.bio is not None:
            return self.bio(k, r)
        return r


class Recorder:
    """A user's controller: wraps a built-in one, records every sample, raises or returns nan on given ticks."""

    def __init__(self, inner, fail=(), nan=()):
        self.inner, self.fail, self.nan, self.samples = inner, set(fail), set(nan), []
        self.Ts = getattr(inner, "Ts", TS)

    def reset(self):
        self.inner.reset()

    def step(self, s):
        self.samples.append(s)
        k = round(s.t / TS)
        if k in self.fail:
            raise RuntimeError(f"boom at tick {k}")
        D = self.inner.step(s)
        return math.nan if k in self.nan else D


# -- the light-step run reproduces simulate -------------------------------------------------------------

@pytest.mark.parametrize("kind", sorted(KINDS))
def test_lockstep_light_step_reproduces_simulate(tmp_path, kind):
    ref = simulate(get_scenario("light-step"), get_kind(kind).make(), seed=SEED)
    plant, tr, c, h = setup(tmp_path, kind)
    s = go(tr, c, h, until=50.0)
    rows = h.ticks()
    assert (s.ticks, s.missed, s.stopped, s.alarms) == (501, 0, "until", 0)
    assert [r.k for r in rows] == list(range(501))
    assert {r.verdict for r in rows} == {"good"} and {r.response for r in rows} == {"control"}
    y, D = np.array([r.y for r in rows]), np.array([r.D_applied for r in rows])
    np.testing.assert_allclose(y, ref.y, rtol=0, atol=1e-9)
    np.testing.assert_allclose(D, ref.D, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array(plant.X), ref.X, rtol=0, atol=1e-9)
    assert all(r.D_written == r.D_applied == r.D_asked for r in rows)
    if kind == "model-free":
        np.testing.assert_allclose([r.diag["F_est"] for r in rows], ref.extras["F_est"], rtol=0, atol=1e-9,
                                   equal_nan=True)


def test_missing_optional_nodes_fall_back(tmp_path):
    """Only biomass, d_target and clock mapped: y_ref from the config, q0 nan, u_prev = the D written."""
    ref = simulate(get_scenario("light-step"), get_kind("pi").make(), seed=SEED)
    plant, tr, c, h = setup(tmp_path, names=("biomass", "d_target", "clock"))
    go(tr, c, h, RuntimeConfig(reference=0.38), ticks=300)  # y_ref = 0.38 in the scenario up to 30 h
    rows = h.ticks()
    assert all(math.isnan(r.q0) and r.y_ref == 0.38 for r in rows)
    np.testing.assert_allclose([r.D_applied for r in rows], ref.D[:300], rtol=0, atol=1e-9)


# -- configuration ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("make, where", [
    (lambda: GateConfig(stuck_n=1), "gate.stuck_n"),
    (lambda: GateConfig(hampel_window=2), "gate.hampel_window"),
    (lambda: GateConfig(y_range=(1.0, 0.5)), "gate.y_range"),
    (lambda: GateConfig(hold_max=-1.0), "gate.hold_max"),
    (lambda: GateConfig(stale_after=0.0), "gate.stale_after"),
    (lambda: SafetyConfig(max_rate=0.0), "safety.max_rate"),
    (lambda: SafetyConfig(pump_ticks=0), "safety.pump_ticks"),
    (lambda: RuntimeConfig(Ts=0.0), "Ts"),
    (lambda: RuntimeConfig(resume_window=math.nan), "resume_window"),
    (lambda: RuntimeConfig(backoff=1.0, backoff_max=0.5), "backoff_max"),
    (lambda: OperatorAction("mode", "auto-pilot", "alice"), "mode"),
    (lambda: OperatorAction("speed", 1.0, "alice"), "action"),
])
def test_bad_settings_name_the_value(make, where):
    with pytest.raises(ValueError, match=f"^{where} "):
        make()


@pytest.mark.parametrize("make, message", [
    # issue 15, item 6: the live settings say what pbrlab.checks says of the same value anywhere else
    (lambda: RuntimeConfig(Ts=0.0), "Ts must be finite and > 0 h, got 0.0"),
    (lambda: RuntimeConfig(Ts="0.1"), "Ts must be a real number > 0 h, got '0.1'"),
    (lambda: RuntimeConfig(reference=True), "reference must be a real number > 0 kg m^-3, got True (a bool)"),
    (lambda: RuntimeConfig(reconnect_tries=10**30), "reconnect_tries must be an integer >= 1 and <= 100000000, got"),
    (lambda: GateConfig(stuck_n=1), "gate.stuck_n must be an integer >= 2 or 0 (off), got 1"),
    (lambda: GateConfig(hampel_window=3.0), "gate.hampel_window must be an integer, got 3.0"),
    (lambda: GateConfig(y_range=(0.0, True)), "gate.y_range hi must be a real number >= 0 kg m^-3, got True"),
    (lambda: GateConfig(accept_uncertain=1), "gate.accept_uncertain must be True or False, got 1"),
    (lambda: SafetyConfig(pump_tol=math.inf), "safety.pump_tol must be finite and >= 0 h^-1, got inf"),
    (lambda: OperatorAction("reference", "0.3", "ann"), "reference must be a real number > 0 kg m^-3, got '0.3'"),
])
def test_settings_are_checked_by_the_one_checks_module(make, message):
    with pytest.raises(ValueError) as exc:  # a wrong type too: every bad setting is one ValueError line
        make()
    assert str(exc.value).startswith(message)


def test_settings_take_numpy_numbers():
    c = RuntimeConfig(Ts=np.float64(0.2), gate=GateConfig(stuck_n=np.int64(4)), reconnect_tries=np.int32(2))
    assert (c.Ts, c.gate.stuck_n, c.reconnect_tries) == (0.2, 4, 2)


def test_load_runtime_config(tmp_path):
    p = tmp_path / "rt.toml"
    p.write_text('Ts = 0.1\nresume_window = 0.5\nreference = 0.2\n[gate]\nhold_max = 0.3\nstuck_n = 4\n'
                 'y_range = [0.0, 5.0]\n[safety]\nD_max = 0.4\nmax_rate = 1.0\nwashout_X = 0.02\n')
    c = load_runtime_config(p)
    assert (c.Ts, c.resume_window, c.reference, c.stale_after) == (0.1, 0.5, 0.2, pytest.approx(0.2))
    assert (c.gate.hold_max, c.gate.stuck_n, c.gate.y_range) == (0.3, 4, (0.0, 5.0))
    assert (c.safety.bounds, c.safety.max_rate, c.safety.washout_X) == (Bounds(0.0, 0.4), 1.0, 0.02)
    for text, msg in (("[gate]\nfoo = 1\n", "gate.foo: unknown key"), ("Ts = [\n", "not valid TOML"),
                      ("[safety]\npump_ticks = 0\n", "safety.pump_ticks"), ("Tss = 0.1\n", "Tss: unknown key"),
                      ('Ts = "0.1"\n', "rt.toml: Ts must be a real number > 0 h, got '0.1'")):
        p.write_text(text)
        with pytest.raises(ValueError, match=msg):
            load_runtime_config(p)
    with pytest.raises(ValueError, match="cannot read"):
        load_runtime_config(tmp_path / "none.toml")


def test_run_refuses_inconsistent_setups(tmp_path):
    plant, tr, c, h = setup(tmp_path, "pi", names=("biomass", "d_target", "clock"))
    with pytest.raises(ValueError, match="reference"):
        go(tr, c, h, ticks=1)
    with pytest.raises(ValueError, match="Ts = 0.1 h, the runtime ticks at Ts = 0.2 h"):
        go(tr, c, h, RuntimeConfig(Ts=0.2), ticks=1)
    with pytest.raises(ValueError, match="samples every 0.1 h"):
        go(MemoryTransport(plant), get_kind("model-based").make(), h, RuntimeConfig(Ts=0.2), ticks=1)
    assert h.ticks() == []


# -- quality gate through the runtime -----------------------------------------------------------------------

def _bio(kind, keep):
    """Biomass fault of the given kind on ticks 100..104."""
    def f(k, r):
        if k == 99:
            keep["r"] = r
        if not 100 <= k <= 104:
            return r
        if kind == "bad-status":
            return Reading(math.nan, BAD, r.source_time, r.server_time)
        if kind == "uncertain":
            return Reading(r.value, UNCERTAIN, r.source_time, r.server_time)
        if kind == "no-update":
            return keep["r"]
        if kind == "range":
            return Reading(50.0, 0, r.source_time, r.server_time)
        if kind == "stuck":
            return Reading(0.4, 0, r.source_time, r.server_time)
        if kind == "outlier":
            return Reading(r.value * 1.3, 0, r.source_time, r.server_time) if k == 100 else r
        if kind == "stale":  # delayed by 3 samples
            return Reading(r.value, 0, r.source_time.replace() - (r.source_time - keep["r"].source_time) / (k - 99)
                           * 3, r.server_time)
        raise AssertionError(kind)
    return f


@pytest.mark.parametrize("fault, gate, expected", [
    ("bad-status", {}, ["bad-status"] * 5),
    ("uncertain", {}, ["bad-status"] * 5),  # Uncertain is rejected unless accept_uncertain
    ("no-update", {}, ["no-update"] * 5),
    ("range", {"y_range": (0.0, 10.0)}, ["range"] * 5),
    ("stuck", {"stuck_n": 3}, ["good", "good", "stuck", "stuck", "stuck"]),
    ("outlier", {"hampel_window": 9}, ["outlier"]),
    # a sensor 3 samples late: the first 3 are older than the last one seen (no update), then stale
    ("stale", {"stale_after": 0.25}, ["no-update"] * 3 + ["stale"] * 2),
])
def test_each_verdict_holds_d_and_skips_the_controller(tmp_path, fault, gate, expected):
    keep = {}
    plant, tr, c, h = setup(tmp_path, "pi", tamper=Once(bio=_bio(fault, keep)))
    go(tr, c, h, RuntimeConfig(gate=GateConfig(**gate)), ticks=120)
    rows = rows_of(h)
    got = [rows[k].verdict for k in range(100, 100 + len(expected))]
    assert got == expected
    for k, v in zip(range(100, 100 + len(expected)), expected):
        if v != "good":  # the D of the last tick that controlled holds; the controller is not stepped
            held = rows[max(j for j in range(k) if rows[j].response == "control")].D_applied
            assert rows[k].response == "hold" and rows[k].D_written == held and math.isnan(rows[k].D_asked)
    first_bad = 100 + next(i for i, v in enumerate(expected) if v != "good")
    assert (first_bad, f"gate-{expected[first_bad - 100]}") in codes(h)
    assert rows[110].verdict == "good" and rows[110].response == "control"


def test_uncertain_accepted_when_configured(tmp_path):
    plant, tr, c, h = setup(tmp_path, "pi", tamper=Once(bio=_bio("uncertain", {})))
    go(tr, c, h, RuntimeConfig(gate=GateConfig(accept_uncertain=True)), ticks=110)
    rows = rows_of(h)
    assert all(rows[k].verdict == "good" and rows[k].response == "control" for k in range(100, 105))
    assert [k for k, code in codes(h) if code == "uncertain"] == list(range(100, 105))


def test_hold_then_safe_d_then_recovery(tmp_path):
    def bio(k, r):
        return Reading(math.nan, BAD, r.source_time, r.server_time) if 100 <= k <= 124 else r
    plant, tr, c, h = setup(tmp_path, "model-free", tamper=Once(bio=bio))
    go(tr, c, h, RuntimeConfig(gate=GateConfig(hold_max=1.0, safe_D=0.05)), ticks=140)
    rows = rows_of(h)
    held = rows[99].D_applied
    assert [rows[k].response for k in range(100, 125)] == ["hold"] * 10 + ["safe"] * 15  # 1 h = 10 ticks
    assert all(rows[k].D_written == held for k in range(100, 110))
    assert all(rows[k].D_written == 0.05 for k in range(110, 125))
    assert [x for x in codes(h) if x[1].startswith("gate")] == \
        [(100, "gate-bad-status"), (110, "gate-safe"), (125, "gate-recovered")]
    # the iP saw a gap of 2.6 h: window restarted, its own last D for two samples, no estimate
    assert rows[125].D_asked == rows[126].D_asked == rows[99].D_asked
    assert math.isnan(rows[125].diag["F_est"]) and math.isfinite(rows[128].diag["F_est"])


# -- safety layer through the runtime ---------------------------------------------------------------------

class Const:
    """A user's controller that always asks the same D [h^-1]."""

    def __init__(self, D):
        self.D = D

    def reset(self):
        pass

    def step(self, s):
        return self.D


def test_washout_guard(tmp_path):
    def bio(k, r):
        # a noisy low reading (three equal values would be a stuck sensor for the default gate)
        return Reading(0.005 + 1e-4 * (k - 100), 0, r.source_time, r.server_time) if 100 <= k <= 102 else r
    plant, tr, c, h = setup(tmp_path, "pi", tamper=Once(bio=bio))
    go(tr, Const(0.2), h, ticks=110)
    rows = rows_of(h)
    assert all(rows[k].verdict == "good" and rows[k].D_written == 0.0 for k in range(100, 103))
    assert all(rows[k].D_asked == 0.2 for k in range(100, 103))  # what was asked was not written
    assert rows[99].D_written == rows[103].D_written == 0.2
    assert [x for x in codes(h) if "washout" in x[1]] == [(100, "washout"), (103, "washout-cleared")]


def test_rate_limit(tmp_path):
    plant, tr, c, h = setup(tmp_path, "model-free")
    go(tr, c, h, RuntimeConfig(safety=SafetyConfig(max_rate=0.2)), ticks=200)
    rows = h.ticks()
    steps = np.abs(np.diff([r.D_written for r in rows]))
    assert steps.max() <= 0.2 * TS + 1e-12
    assert any(abs(r.D_written - r.D_asked) > 1e-9 for r in rows)  # it did bite
    assert "rate-limit" in {code for _, code in codes(h)}


def test_pump_failure_alarm_and_u_prev_is_the_applied_d(tmp_path):
    plant, tr, _, h = setup(tmp_path)
    plant.pump = lambda k, D: 0.5 * D if k >= 100 else D  # from the interval of tick 100 on
    c = Recorder(Const(0.2))
    go(tr, c, h, ticks=120)
    assert [k for k, code in codes(h) if code == "pump-failure"] == [103]  # 3 disagreeing ticks: 101, 102, 103
    us = [s.u_prev for s in c.samples]
    assert us[0] is None and us[1:101] == [0.2] * 100 and us[101:] == [0.1] * 19  # what the pump did


def test_the_ip_is_fed_the_d_the_pump_applied(tmp_path):
    plant, tr, _, h = setup(tmp_path, "model-free")
    plant.pump = lambda k, D: 0.5 * D if k >= 200 else D
    c = Recorder(get_kind("model-free").make())
    go(tr, c, h, ticks=230)
    rows = rows_of(h)
    assert all(s.u_prev == plant.applied[round(s.t / TS) - 1] for s in c.samples[1:])
    assert sum(rows[k].D_written != plant.applied[k] for k in range(200, 229)) > 10  # the two differed


# -- the schedule: missed ticks, reconnects -------------------------------------------------------------------

def test_clock_jump_records_missed_ticks_never_twice(tmp_path):
    holder = {}
    plant, tr, c, h = setup(tmp_path, "model-free", tamper=Once(at={50: lambda k: holder["p"].jump(5)}))
    holder["p"] = plant
    s = go(tr, c, h, ticks=80)
    rows = h.ticks()
    ks = [r.k for r in rows]
    assert ks == sorted(set(ks)) == list(range(85))  # 80 run + 5 missed, each once
    missed = [r for r in rows if r.verdict == "missed"]
    assert [r.k for r in missed] == [51, 52, 53, 54, 55] and {r.reason for r in missed} == {"clock jump"}
    assert (s.ticks, s.missed) == (80, 5)
    assert math.isnan(rows[56].diag["F_est"]) and math.isnan(rows[57].diag["F_est"])  # window restarted


def test_reconnect_with_backoff_loses_nothing_in_lockstep(tmp_path, caplog):
    ref = simulate(get_scenario("light-step"), get_kind("model-free").make(), seed=SEED)
    holder = {}
    hooks = {30: lambda k: holder["t"].drop(1, refuse_connects=2), 60: lambda k: holder["t"].drop(1)}
    plant, tr, c, h = setup(tmp_path, "model-free", tamper=Once(at=hooks))
    holder["t"] = tr
    with caplog.at_level(logging.WARNING, logger="pbrlab.live"):
        s = go(tr, c, h, RuntimeConfig(**FAST), ticks=100)
    assert (s.reconnects, s.missed, s.ticks) == (2, 0, 100)
    assert sum("reconnect 1 of" in m for m in caplog.messages) == 2
    assert sum("reconnect 3 of" in m for m in caplog.messages) == 1  # two refused connects before the third
    delays = [m.split(" in ")[-1] for m in caplog.messages if "reconnect" in m and " in " in m]
    assert delays == ["0.001 s", "0.002 s", "0.004 s", "0.001 s"]  # doubled, capped at backoff_max; then anew
    np.testing.assert_allclose([r.D_applied for r in h.ticks()], ref.D[:100], rtol=0, atol=1e-9)


def test_a_clock_that_stops_ends_the_run(tmp_path):
    from pbrlab.live.memory import NAMES

    # a plant that does not publish that it finished (no 'finished' node, as a PLC may have none)
    plant, tr, c, h = setup(tmp_path, names=[n for n in NAMES if n != "finished"])
    s = go(tr, c, h, RuntimeConfig(wait_timeout=0.2))  # no ticks, no until: the horizon (50 h) ends it
    assert (s.stopped, s.ticks, s.last_k) == ("clock-stopped", 501, 500)
    assert codes(h) == [(None, "clock-stopped")]


def test_a_plant_that_publishes_its_end_stops_the_run_without_an_alarm(tmp_path):
    plant, tr, c, h = setup(tmp_path)  # the memory plant maps 'finished' (1.0 at its horizon)
    s = go(tr, c, h, RuntimeConfig(wait_timeout=0.2))
    assert (s.stopped, s.ticks, s.last_k) == ("plant-finished", 501, 500)
    assert codes(h) == []


def test_reconnect_gives_up_after_the_bounded_tries(tmp_path):
    holder = {}
    plant, tr, c, h = setup(tmp_path, "pi", tamper=Once(at={30: lambda k: holder["t"].drop(1, refuse_connects=99)}))
    holder["t"] = tr
    with pytest.raises(TransportError, match="3 reconnect attempts failed"):
        go(tr, c, h, RuntimeConfig(reconnect_tries=3, **FAST), ticks=100)
    assert [r.k for r in h.ticks()] == list(range(30))  # tick 30 was never completed: not recorded
    assert codes(h)[-1] == (None, "link-lost")


def test_a_bad_reference_falls_back_or_holds(tmp_path):
    def bad_from(k0):
        def tamper(k, name, r):
            return Reading(math.nan, BAD, r.source_time, r.server_time) if name == "reference" and k >= k0 else r
        return tamper
    plant, tr, c, h = setup(tmp_path, "pi", tamper=bad_from(100))
    go(tr, c, h, ticks=110)  # the last reference the node showed holds
    assert all(r.response == "control" and r.y_ref == 0.38 for r in h.ticks())
    plant, tr, c, h = setup(tmp_path, "pi", tamper=bad_from(0), name="never.sqlite")
    go(tr, c, h, ticks=10)  # never a good one, no fallback: the controller is not stepped
    assert all(r.response in ("hold", "safe") and math.isnan(r.D_asked) for r in h.ticks())
    assert [x for x in codes(h) if x[1] == "no-reference"] == [(0, "no-reference")]
    plant, tr, c, h = setup(tmp_path, "pi", tamper=bad_from(0), name="fallback.sqlite")
    go(tr, c, h, RuntimeConfig(reference=0.3), ticks=10)
    assert all(r.response == "control" and r.y_ref == 0.3 for r in h.ticks())


# -- a controller that fails ----------------------------------------------------------------------------------

def test_controller_that_raises_does_not_stop_the_loop(tmp_path):
    plant, tr, _, h = setup(tmp_path, "pi")
    c = Recorder(get_kind("pi").make(), fail=(100, 101, 102), nan=(50,))
    s = go(tr, c, h, ticks=150)
    rows = rows_of(h)
    assert s.ticks == 150 and max(rows) == 149
    assert all(rows[k].response == "hold" and rows[k].D_written == rows[99].D_applied for k in (100, 101, 102))
    assert rows[50].response == "hold" and rows[50].D_written == rows[49].D_applied
    assert [k for k, code in codes(h) if code == "controller-error"] == [50, 100]  # once per episode
    assert rows[103].response == "control" and (103, "gate-recovered") in codes(h)


# -- manual and auto --------------------------------------------------------------------------------------------

def _manual(tr, q):
    return Once(at={200: lambda k: (q.put_nowait(OperatorAction("mode", "manual", "alice")),
                                    q.put_nowait(OperatorAction("manual-D", 0.08, "alice"))),
                    230: lambda k: q.put_nowait(OperatorAction("mode", "auto", "alice"))})


@pytest.mark.parametrize("kind", ["pi", "model-free"])
def test_manual_then_auto_is_bumpless(tmp_path, kind):
    q: asyncio.Queue = asyncio.Queue()
    plant, tr, c, h = setup(tmp_path, kind)
    tr.tamper = _manual(tr, q)
    go(tr, c, h, ticks=260, operator=q)
    rows = rows_of(h)
    assert all(rows[k].mode == "manual" and rows[k].response == "manual" for k in range(200, 230))
    assert [w[0] for w in tr.writes if 200 <= w[0] < 230] == [200]  # only the operator's D, nothing else
    assert all(rows[k].D_applied == 0.08 for k in range(200, 230))
    audit = [(a.k, a.who, a.action, a.old, a.new) for a in h.audit() if a.action != "start"]
    assert audit[:3] == [(200, "alice", "mode", "auto", "manual"),
                         (200, "alice", "manual-D", str(rows[199].D_applied), "0.08"),
                         (230, "alice", "mode", "manual", "auto")]
    ks = 230
    e0, e1 = rows[ks - 1].y - rows[ks - 1].y_ref, rows[ks].y - rows[ks].y_ref
    c2 = get_kind(kind).make()
    if kind == "pi":  # integral set back to 0.08 - Kc e: the switch moves D only by Kc (e1 - e0) + Kc Ts / Ti e1
        Kc = c2.gain(rows[ks].y_ref)
        assert 0.0 < 0.08 - Kc * e0 < 0.5  # the integral was not clamped to the bounds
        expected = 0.08 + Kc * (e1 - e0) + Kc * TS / c2.Ti * e1
    else:  # the iP's estimate used the D the operator applied: recompute it from the recorded rows
        n = c2.n
        y = [rows[k].y for k in range(ks - n, ks + 1)]
        u = [rows[k].D_applied for k in range(ks - n, ks)]
        F = estimate_F(y, u, c2.a, TS)
        expected = min(max(-(F - rows[ks].y_ref_dot + c2.Kp * e1) / c2.a, 0.0), 0.5)
        assert rows[ks].diag["F_est"] == pytest.approx(F, abs=1e-9)
    assert rows[ks].D_asked == pytest.approx(expected, abs=1e-9)
    assert rows[ks].D_written == rows[ks].D_asked and rows[ks].response == "control"


def test_mode_and_reference_changes_are_audited(tmp_path):
    q: asyncio.Queue = asyncio.Queue()
    holder = {}
    hooks = {20: lambda k: holder["p"].operate(mode="manual"), 25: lambda k: holder["p"].operate(mode="auto"),
             40: lambda k: q.put_nowait(OperatorAction("reference", 0.3, "bob"))}
    plant, tr, c, h = setup(tmp_path, "pi", tamper=Once(at=hooks))
    holder["p"] = plant
    go(tr, c, h, ticks=50, operator=q)
    rows = rows_of(h)
    audit = [(a.k, a.who, a.action, a.old, a.new) for a in h.audit()]
    assert audit == [(0, "pbrlab", "start", None, "PIController"), (20, "opcua", "mode", "auto", "manual"),
                     (25, "opcua", "mode", "manual", "auto"), (40, "bob", "reference", "0.38", "0.3")]
    assert [w[0] for w in tr.writes if 20 <= w[0] < 25] == []  # the plant's operator is in charge
    assert plant.reference == 0.3 and rows[40].y_ref == 0.3 and rows[39].y_ref == 0.38 and rows[41].y_ref_dot == 0


# -- resume ------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", sorted(KINDS))
def test_resume_within_the_window_restores_the_controller(tmp_path, kind):
    ref = simulate(get_scenario("light-step"), get_kind(kind).make(), seed=SEED)
    plant, tr, c, h = setup(tmp_path, kind)
    go(tr, c, h, ticks=200)
    h.close()
    h2 = Historian(tmp_path / "run.sqlite", resume=True, meta={"controller": kind})
    s = go(tr, get_kind(kind).make(), h2, resume=True, until=50.0)  # a fresh controller: the checkpoint wins
    rows = h2.ticks()
    assert s.resumed == "restored" and s.first_k == 200 and [r.k for r in rows] == list(range(501))
    np.testing.assert_allclose([r.D_applied for r in rows], ref.D, rtol=0, atol=1e-9)
    np.testing.assert_allclose([r.y for r in rows], ref.y, rtol=0, atol=1e-9)
    # the scenario's reference step at 30 h is seen on the plant: who made it, the transport cannot tell
    assert [(a.k, a.who, a.action) for a in h2.audit()] == [(0, "pbrlab", "start"), (200, "pbrlab", "resume"),
                                                            (300, "opcua", "reference")]


def test_resume_after_an_outage_records_missed_ticks(tmp_path):
    plant, tr, c, h = setup(tmp_path, "model-free")
    go(tr, c, h, ticks=200)
    h.close()
    for _ in range(3):  # the runtime is down; the plant's deadline passes three times, D held
        plant.advance()
    h2 = Historian(tmp_path / "run.sqlite", resume=True)
    s = go(tr, get_kind("model-free").make(), h2, resume=True, ticks=10)
    rows = rows_of(h2)
    assert s.resumed == "restored" and s.missed == 3
    assert [(k, rows[k].verdict, rows[k].reason) for k in (200, 201, 202)] == [(k, "missed", "runtime down")
                                                                             for k in (200, 201, 202)]
    assert rows[203].D_asked == rows[204].D_asked == rows[199].D_asked  # restored iP: gap -> its own last D


def test_resume_past_the_window_starts_from_scratch(tmp_path, caplog):
    plant, tr, c, h = setup(tmp_path, "model-free")
    go(tr, c, h, ticks=200)
    h.close()
    for _ in range(5):
        plant.advance()
    h2 = Historian(tmp_path / "run.sqlite", resume=True)
    c2 = Recorder(get_kind("model-free").make())
    with caplog.at_level(logging.WARNING, logger="pbrlab.live"):
        s = go(tr, c2, h2, RuntimeConfig(resume_window=0.5), resume=True, ticks=5)  # checkpoint 0.6 h old
    rows = rows_of(h2)
    assert s.resumed == "reset" and s.first_k == 205
    assert c2.samples[0].u_prev is None  # start-up, as at t = 0
    assert rows[205].D_asked == rows[206].D_asked == 0.0  # the iP's D_init during start-up
    last = h2.audit()[-1]
    assert (last.k, last.action) == (205, "resume") and "reset" in last.new and "0.6 h old" in last.new
    assert any("from scratch" in m for m in caplog.messages)


def test_resume_with_another_controller_type_is_refused(tmp_path):
    plant, tr, c, h = setup(tmp_path, "model-free")
    go(tr, c, h, ticks=5)
    h.close()
    h2 = Historian(tmp_path / "run.sqlite", resume=True)
    with pytest.raises(ValueError, match="checkpoint is a ModelFreeController, not a PIController"):
        go(tr, get_kind("pi").make(), h2, resume=True, ticks=5)
    assert len(h2.ticks()) == 5


def test_track_leaves_pi_settings_alone():
    from pbrlab.live.runtime import track
    c = get_kind("pi").make()
    before = c.bounds, c.D_init
    track(c, Sample(1.0, 0.4, 0.38), 0.3)
    assert (c.bounds, c.D_init) == before
    assert c.integral == pytest.approx(0.3 - c.gain(0.38) * 0.02, abs=1e-15)


# -- issue 16: write-ahead, plant-finished, no reference node ------------------------------------------------------


class Killed(Exception):
    """Stands for a kill -9 of the runtime right after the plant took a command (nothing after it runs)."""


class KilledAfterWrite(MemoryTransport):
    """The plant takes the d_target write of tick ``at``, then the runtime dies."""

    def __init__(self, plant, at):
        super().__init__(plant)
        self.at = at

    async def write(self, name, value, source_time=None):
        k = self.plant.k
        code = await super().write(name, value, source_time)
        if name == "d_target" and k == self.at and not getattr(self, "_done", False):
            self._done = True
            raise Killed(f"killed after the write of tick {k}")
        return code


def test_a_kill_between_the_write_and_the_commit_keeps_the_command(tmp_path):
    """Issue 16, item 6: the command is recorded (write-ahead) before it is written; the next tick settles
    D_applied from the pump's feedback. Before, tick K was lost and a resume recorded it as missed with no D."""
    plant = MemoryPlant(get_scenario("light-step"), seed=SEED)
    K = 150
    tr = KilledAfterWrite(plant, at=K)
    with Historian(tmp_path / "run.sqlite") as h:
        with pytest.raises(Killed):
            go(tr, get_kind("pi").make(), h, ticks=200)
        row = rows_of(h)[K]
        assert row.verdict == "good" and row.D_written == plant.applied[K] > 0  # the D the plant took, on record
        plant.applied[K] = 0.5 * plant.applied[K]  # the pump applied another D: only its feedback says so
        s = go(tr, get_kind("pi").make(), h, RuntimeConfig(resume_window=10.0), ticks=3, resume=True)
        rows = rows_of(h)
    assert s.resumed == "restored" and s.first_k == K + 1
    assert rows[K].D_applied == plant.applied[K] != rows[K].D_written  # settled from d_current at tick K + 1
    assert [k for k, r in rows.items() if r.verdict == "missed"] == []


class Finishing(MemoryTransport):
    """A plant that publishes ``finished`` (True once its stepper reached the horizon)."""

    def __init__(self, plant):
        super().__init__(plant)
        self.nodes = self.nodes | {"finished"}

    async def read(self, names):
        out = await super().read([n for n in names if n != "finished"])
        if "finished" in names:
            out["finished"] = Reading(bool(self.plant.stepper.done), 0, None, None)
        return out


def test_the_runtime_stops_when_the_plant_publishes_that_it_finished(tmp_path):
    """Issue 16, item 5: at the horizon the run stops as plant-finished, with no alarm (before: clock-stopped
    after the wait, and an alarm)."""
    plant = MemoryPlant(get_scenario("light-step"), seed=SEED)
    with Historian(tmp_path / "run.sqlite") as h:
        s = go(Finishing(plant), get_kind("pi").make(), h, RuntimeConfig(wait_timeout=30.0))
        alarms = h.alarms()
    assert s.stopped == "plant-finished" and alarms == [] and s.alarms == 0
    assert s.last_k == round(get_scenario("light-step").duration / TS)


def test_no_reference_node_names_the_runtime_toml_key(tmp_path):
    """Issue 16, item 8: the refusal says how to give the reference in RUNTIME.toml."""
    plant, tr, c, h = setup(tmp_path, names=("biomass", "d_target", "clock"))
    with h, pytest.raises(ValueError, match=r"RUNTIME\.toml: reference = "):
        go(tr, c, h, ticks=3)
