"""Faults on demand (pbrlab.live.faults): FAULTS.toml, and what a raw asyncua client sees of each one.

The expected sensor values come from a fault-free PlantStepper under the same seed and D sequence (the plant of
simulate). Every wait is bounded in wall time, every loop in count.
"""

from __future__ import annotations

import asyncio

import pytest
from asyncua import Client, ua

from pbrlab import get_scenario
from pbrlab.live.faults import (
    BAD_SENSOR_FAILURE,
    UNCERTAIN_NOT_ACCURATE,
    BadStatus,
    Delay,
    Drift,
    Dropout,
    FaultPlan,
    Pump,
    Restart,
    Spike,
    Stuck,
    Uncertain,
    load_faults,
)
from pbrlab.live.server import ServerConfig, VirtualReactor
from pbrlab.simulate import PlantStepper
from tests.live.test_server import LOCAL, Probe, run, wait_for

GOOD_TOML = """
[[fault]]
kind = "spike"
start = 1.0
duration = 0.1
magnitude = 0.4
[[fault]]
kind = "pump"
start = 2.0
duration = 0.5
D = 0.1
[[fault]]
kind = "restart"
start = 3.0
wall = 2.5
"""


def test_load_faults_toml(tmp_path):
    p = tmp_path / "FAULTS.toml"
    p.write_text(GOOD_TOML, encoding="utf-8")
    assert load_faults(p) == (Spike(1.0, 0.1, magnitude=0.4), Pump(2.0, 0.5, D=0.1), Restart(3.0, wall=2.5))


@pytest.mark.parametrize("text, words", [
    ("[[fault]\nkind=", "not valid TOML"),
    ('[[fault]]\nkind = "flood"\nstart = 1.0\n', "kind must be one of dropout, bad"),
    ('[[fault]]\nkind = "spike"\nstart = 1.0\nsize = 2\n', "unknown key 'size'; allowed: start, duration, magnitude"),
    ('[[fault]]\nkind = "drift"\nduration = 1.0\n', "'start' (h of simulated time) is required"),
    ('[[fault]]\nkind = "stuck"\nstart = 1.0\nduration = -2\n', "duration must be finite and >= 0"),
    ('[[fault]]\nkind = "delay"\nstart = 1.0\nlag = 0\n', "lag must be finite and > 0"),
    ('[[fault]]\nkind = "pump"\nstart = "soon"\n', "start must be a real number >= 0"),
    # issue 16, items 13 and 15: a traceback (unhashable kind, an overflowing buffer) or nonsense accepted before
    ('[[fault]]\nkind = ["spike"]\nstart = 1.0\n', "kind must be one of dropout, bad"),
    ('[[fault]]\nkind = {a = 1}\nstart = 1.0\n', "kind must be one of dropout, bad"),
    ('[[fault]]\nkind = "delay"\nstart = 1.0\nlag = 1e300\n', "lag must be finite and > 0 and <= 10000 h"),
    ('[[fault]]\nkind = "bad"\nstart = 1.0\nstatus = 0\n', "status must be an OPC UA StatusCode of severity Bad"),
    ('[[fault]]\nkind = "uncertain"\nstart = 1.0\nstatus = 2156658688\n', "severity Uncertain (0x4...), got "
     "0x808C0000 (severity Bad)"),
    ('[[fault]]\nkind = "bad"\nstart = 1.0\nstatus = 1.5\n', "status must be an integer"),
    ('[faults]\nkind = "pump"\n', "unknown key 'faults'"),
])
def test_malformed_faults_file_is_one_line(tmp_path, text, words):
    p = tmp_path / "FAULTS.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(ValueError) as e:
        load_faults(p)
    assert words in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(ValueError, match="FAULTS.toml"):
        ServerConfig(faults=p)


def test_a_delay_of_zero_samples_is_refused_up_front(tmp_path):
    """Issue 16, item 15: a lag that rounds to 0 samples was accepted (no delay at all); now ServerConfig refuses it
    (one line), and the CLI answers with status 2."""
    from pbrlab.cli import main

    with pytest.raises(ValueError, match=r"lag = 0.04 h rounds to 0 samples of Ts = 0.1 h"):
        FaultPlan([Delay(1.0, 1.0, lag=0.04)], 0.1)
    with pytest.raises(ValueError, match="rounds to 0 samples"):
        ServerConfig(faults=(Delay(1.0, 1.0, lag=0.04),))
    assert FaultPlan([Delay(1.0, 1.0, lag=0.06)], 0.1)._lag == {0: 1}             # rounds to one sample
    ServerConfig(faults=(Delay(1.0, 1.0, lag=0.1),))                             # one sample: accepted
    p = tmp_path / "FAULTS.toml"
    p.write_text('[[fault]]\nkind = "delay"\nstart = 1.0\nlag = 0.01\n', encoding="utf-8")
    assert main(["serve-plant", "--faults", str(p)]) == 2


@pytest.mark.parametrize("text", ['[[fault]]\nkind = ["spike"]\nstart = 1.0\n',
                                  '[[fault]]\nkind = "delay"\nstart = 1.0\nlag = 1e300\n'])
def test_serve_plant_with_a_bad_faults_file_is_one_line_exit_2(tmp_path, capsys, text):
    """Issue 16, item 13: these were tracebacks (TypeError: unhashable type; OverflowError in deque)."""
    from pbrlab.cli import main

    p = tmp_path / "FAULTS.toml"
    p.write_text(text, encoding="utf-8")
    assert main(["serve-plant", "--endpoint", "opc.tcp://127.0.0.1:0", "--faults", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pbrlab: error: FAULTS.toml: fault 1") and err.count("\n") == 1, err


def test_fault_plan_sensor_rules():
    """Each rule of the module docstring on a hand-made measurement series (y_k = k)."""
    plan = FaultPlan([Delay(1.0, 0.3, lag=0.2), Stuck(2.0, 0.3), Drift(3.0, 0.3, rate=0.5), Spike(4.0, 0.1),
                      Uncertain(5.0, 0.1), BadStatus(6.0, 0.1), Dropout(7.0, 0.2)], 0.1)
    out = {k: plan.sensor(k, 0.1 * k, float(k)) for k in range(80)}
    assert out[9].value == 9 and out[9].k_source == 9 and out[9].status == 0
    assert (out[10].value, out[10].k_source) == (8.0, 8) and (out[12].value, out[12].k_source) == (10.0, 10)
    assert out[13].value == 13
    assert [out[k].value for k in (20, 21, 22, 23)] == [20.0, 20.0, 20.0, 23.0]
    assert out[21].k_source == 21                           # stuck: fresh timestamps
    assert out[32].value == pytest.approx(32 + 0.5 * 0.2)
    assert out[40].value == pytest.approx(60.0) and out[41].value == 41
    assert (out[50].value, out[50].status) == (50.0, UNCERTAIN_NOT_ACCURATE)
    assert (out[60].value, out[60].status) == (None, BAD_SENSOR_FAILURE)
    assert out[70] is None and out[71] is None and out[72].value == 72
    assert plan.pump(0.0, 0.3) == 0.3
    pp = FaultPlan([Pump(1.0, 0.5), Pump(2.0, 0.5, factor=0.5), Pump(3.0, 0.5, D=0.12)], 0.1)
    assert (pp.pump(1.2, 0.3), pp.pump(2.2, 0.3), pp.pump(3.2, 0.3), pp.pump(3.5, 0.3)) == (0.0, 0.15, 0.12, 0.3)


FAULTS = (Dropout(0.3, 0.3), BadStatus(0.8, 0.2), Uncertain(1.2, 0.2), Stuck(1.6, 0.3), Spike(2.1, 0.1),
          Drift(2.4, 0.3, rate=0.05), Delay(2.9, 0.3, lag=0.2), Pump(3.4, 0.2, factor=0.5))
D_CMD, N = 0.2, 40


def test_each_fault_is_seen_by_a_client():
    """Lockstep with a constant D: the client's readings of each window against the fault-free plant."""
    ref = PlantStepper(get_scenario("light-step"), seed=5)
    y = []
    for k in range(N + 1):
        y.append(ref.measurement()[0])
        if k < N:
            ref.advance(0.5 * D_CMD if 3.4 - 1e-9 <= ref.t < 3.6 - 1e-9 else D_CMD)   # the pump fault's window

    async def body():
        cfg = ServerConfig(endpoint=LOCAL, lockstep=True, seed=5, faults=FAULTS)
        async with VirtualReactor(cfg) as r, Client(r.endpoint) as c:
            p = await Probe(c).resolve()
            ev = await p.events()
            seen = {}
            for k in range(N + 1):
                await p.wait_tick(k)
                seen[k] = await p.read("biomass", "d_current")
                assert await p.write("d_target", D_CMD) == 0
            assert await wait_for(lambda: ev.codes().count("fault-end") == len(FAULTS))
            return r, seen, ev

    r, seen, ev = run(body())
    bio = {k: (v["biomass"].Value.Value, v["biomass"].StatusCode.value, v["biomass"].SourceTimestamp)
           for k, v in seen.items()}
    assert bio[2] == (y[2], 0, r.stamp(2))
    assert bio[3] == bio[4] == bio[5] == bio[2]                  # dropout: no update at all
    assert bio[6] == (y[6], 0, r.stamp(6))
    assert bio[8][:2] == bio[9][:2] == (None, BAD_SENSOR_FAILURE) and bio[8][2] == r.stamp(8)
    assert bio[12] == (y[12], UNCERTAIN_NOT_ACCURATE, r.stamp(12))
    assert bio[16] == bio[16] and [bio[k][0] for k in (16, 17, 18, 19)] == [y[16]] * 3 + [y[19]]
    assert bio[17][2] == r.stamp(17)                               # stuck: the value, not the clock
    assert bio[21][0] == pytest.approx(y[21] * 1.5, rel=1e-15) and bio[22][0] == y[22]
    assert bio[26][0] == pytest.approx(y[26] + 0.05 * 0.2, rel=1e-15)
    assert bio[30] == (y[28], 0, r.stamp(28))                     # delay: an old sample with its stamp
    assert bio[32] == (y[32], 0, r.stamp(32))
    cur = {k: v["d_current"].Value.Value for k, v in seen.items()}
    assert (cur[34], cur[35], cur[36], cur[37]) == (D_CMD, 0.1, 0.1, D_CMD)   # pump applies half over [3.4, 3.6)
    starts = [m for c, m in ev.got if c == "fault-start"]
    assert [m.split()[0] for m in starts] == [f.kind for f in FAULTS]


def test_server_restart_keeps_address_space_and_plant():
    """At t = 0.3 h the server stops listening for 1.5 s; a client reconnects to the same nodes and plant."""
    async def body():
        cfg = ServerConfig(endpoint=LOCAL, lockstep=True, deadline=0.05, watchdog=None, seed=2,
                           faults=(Restart(0.3, wall=1.5),))
        async with VirtualReactor(cfg) as r:
            async with Client(r.endpoint, timeout=2) as c:
                p = await Probe(c).resolve()
                before = {k: n.nodeid for k, n in p.n.items()}
                assert await p.write("d_target", 0.3) == 0
            assert await wait_for(lambda: any(a.code == "fault-start" for a in r.alarms), 5.0)
            await asyncio.sleep(0.2)
            with pytest.raises((OSError, asyncio.TimeoutError, ua.UaError)):
                async with Client(r.endpoint, timeout=0.5) as c:
                    await c.nodes.objects.read_browse_name()
            assert await wait_for(lambda: r.alarms and any(a.code == "fault-end" for a in r.alarms), 5.0)
            async with Client(r.endpoint, timeout=2) as c:
                p = await Probe(c).resolve()
                assert {k: n.nodeid for k, n in p.n.items()} == before
                got = await p.read("biomass", "tick")
                return r, got

    r, got = run(body())
    k = got["tick"].Value.Value
    assert k >= 3                                                   # the plant went on meanwhile
    ref = PlantStepper(get_scenario("light-step"), seed=2)
    D0 = round(r.last_command / 0.1)
    for j in range(k):
        ref.advance(0.3 if j >= D0 else 0.0)
    assert got["biomass"].Value.Value == ref.measurement()[0]      # same plant state as without a restart
