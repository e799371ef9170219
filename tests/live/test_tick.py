"""The live tick as a pure decision (pbrlab.live.tick.decide / settle), over fault sequences, without any server.

Each test feeds :func:`decide` the readings of a few ticks, as a transport would have read them, and asserts
what the tick decides: the gate's verdict, whether the controller was stepped, the response and the D to write,
and the alarms. The expected values come from the rules in the docstrings of pbrlab.live.gate (verdicts, hold
then safe D), pbrlab.live.safety (pump check) and pbrlab.live.config (defaults: stuck_n 3, hold_max 1 h,
safe_D 0, stale_after 2 Ts).
"""

from __future__ import annotations

import math

import pytest

from pbrlab.live.config import GateConfig, RuntimeConfig, SafetyConfig
from pbrlab.live.tick import Readings, TickState, decide, settle

TS = 0.1
BAD = 0x80000000
D_CTRL = 0.2


class Fixed:
    """A controller that answers D_CTRL and remembers the samples it was stepped on."""

    diagnostics = ()

    def __init__(self):
        self.samples = []

    def reset(self):
        self.samples = []

    def step(self, sample):
        self.samples.append(sample)
        return D_CTRL


def state(**gate):
    return TickState(Fixed(), RuntimeConfig(Ts=TS, reference=0.38, gate=GateConfig(**gate)))


def rd(k, y=None, *, status=0, source=None, current=None):
    """Readings of tick k: a fresh sample stamped at the tick (y differs at every tick unless given)."""
    return Readings(k=k, t_clock=k * TS, y=0.30 + 1e-4 * k if y is None else y, status=status,
                    source=k * TS if source is None else source, q0=500.0, current=current)


def tick(s, r, code=0):
    """decide, then settle as the shell does after a write answered ``code``."""
    d = decide(r, s)
    out = settle(s, d, code)
    return d, out


def alarm_codes(d, out=None):
    return [n.code for n in (*d.notices, *(out.notices if out else ()))]


def test_a_clean_sequence_steps_the_controller_and_writes_its_d():
    s = state()
    for k in range(5):
        d, out = tick(s, rd(k, current=None if k == 0 else D_CTRL))
        assert (d.verdict.verdict, d.response, d.write, d.stepped) == ("good", "control", D_CTRL, True)
        assert alarm_codes(d, out) == [] and out.D_written == out.D_applied == D_CTRL
    assert len(s.controller.samples) == 5
    assert s.controller.samples[0].u_prev is None and s.controller.samples[1].u_prev == D_CTRL  # fresh, then pump's


def test_bad_status_holds_then_goes_safe_after_hold_max_and_recovers():
    s = state(hold_max=0.25)  # hold for 0.25 h after the last tick that controlled (k = 1): ticks 2..3, safe from 4
    out = [tick(s, rd(k, current=D_CTRL if k else None, status=BAD if 2 <= k <= 5 else 0)) for k in range(7)]
    assert [d.verdict.verdict for d, _ in out] == ["good", "good", *["bad-status"] * 4, "good"]
    assert [d.response for d, _ in out] == ["control", "control", "hold", "hold", "safe", "safe", "control"]
    assert [d.write for d, _ in out] == [D_CTRL, D_CTRL, D_CTRL, D_CTRL, 0.0, 0.0, D_CTRL]
    assert len(s.controller.samples) == 3  # never stepped on a rejected sample
    assert alarm_codes(*out[2]) == ["gate-bad-status"] and alarm_codes(*out[4]) == ["gate-safe"]
    assert "gate-recovered" in alarm_codes(*out[6])


def test_a_stale_sample_is_not_used():
    s = state()
    tick(s, rd(0))
    d, _ = tick(s, rd(1, source=1 * TS - 3 * TS))  # newer than the last one? no: older than the first, no-update
    assert d.verdict.verdict == "no-update"
    s = state()
    tick(s, rd(0, source=0.0))
    d, _ = tick(s, rd(5, source=5 * TS - 2.5 * TS, current=D_CTRL))  # newer, but 0.25 h old > 2 Ts
    assert d.verdict.verdict == "stale" and d.response == "hold" and not d.stepped


def test_a_sensor_frozen_for_three_samples_is_stuck_by_default():
    """Issue 16, item 2: the default gate takes 3 values equal bit for bit for a frozen sensor."""
    assert GateConfig().stuck_n == 3
    s = state()
    verdicts = [tick(s, rd(k, y=0.31 if k >= 2 else None, current=D_CTRL))[0].verdict.verdict for k in range(6)]
    assert verdicts == ["good", "good", "good", "good", "stuck", "stuck"]  # the 3rd identical value (k = 4) on


def test_a_hampel_outlier_is_rejected_and_the_controller_not_stepped():
    s = state(hampel_window=5, hampel_k=3.0)
    ys = [0.300, 0.302, 0.299, 0.301, 0.303, 0.600, 0.300]
    out = [tick(s, rd(k, y=y, current=D_CTRL))[0] for k, y in enumerate(ys)]
    assert [d.verdict.verdict for d in out] == ["good"] * 5 + ["outlier", "good"]
    assert out[5].response == "hold" and out[5].write == D_CTRL and len(s.controller.samples) == 6


def test_pump_failure_is_raised_after_pump_ticks_disagreeing_ticks():
    s = state()
    codes = []
    for k in range(6):
        d, out = tick(s, rd(k, current=None if k == 0 else 0.5 * D_CTRL))  # the pump applies half of D
        codes.append(alarm_codes(d, out))
        assert d.sample.u_prev == (None if k == 0 else 0.5 * D_CTRL)  # fed what the pump did
    assert codes == [[], [], [], ["pump-failure"], [], []]


class Switching(Fixed):
    """A controller whose D is D_CTRL, cut to 0 on every ``every``-th sample (a washout guard biting, say)."""

    def __init__(self, every):
        super().__init__()
        self.every = every

    def step(self, sample):
        self.samples.append(sample)
        return 0.0 if len(self.samples) % self.every == 0 else D_CTRL


@pytest.mark.parametrize("every", [2, 5])  # 5: before, failure, "recovered" at each D = 0, failure ... (flapping)
def test_pump_failure_does_not_flap_on_ticks_where_d_is_zero(every):
    """Issue 16, item 3: a pump applying half of the command agrees with a command of 0; that is no recovery."""
    s = TickState(Switching(every), RuntimeConfig(Ts=TS, reference=0.38))
    codes = []
    written = None
    for k in range(40):
        current = None if written is None else (0.5 * written if k < 30 else written)  # the fault ends at k = 30
        d, out = tick(s, rd(k, current=current))
        written = d.write
        codes += [(k, c) for c in alarm_codes(d, out) if c.startswith("pump")]
    assert [c for _, c in codes] == ["pump-failure", "pump-recovered"]  # one episode, not several
    assert codes[1][0] >= 30


def test_a_stuck_pump_agreeing_on_its_own_value_is_no_recovery():
    s = state()
    seq = []
    for k in range(10):  # the pump is stuck at 0.1; the controller asks D_CTRL
        d, out = tick(s, rd(k, current=None if k == 0 else 0.1))
        seq += alarm_codes(d, out)
    assert seq.count("pump-failure") == 1 and "pump-recovered" not in seq


def test_a_refused_write_settles_the_applied_d_to_the_one_before():
    s = state()
    tick(s, rd(0))
    d = decide(rd(1, current=D_CTRL), s)
    out = settle(s, d, 0x803C0000)
    assert [n.code for n in out.notices] == ["write-refused"]
    assert (out.D_written, out.D_applied, s.written) == (D_CTRL, D_CTRL, None)  # the D before (k = 0's)


def test_decide_is_deterministic_for_the_same_readings():
    seq = [rd(k, status=BAD if k in (3, 4) else 0, current=None if k == 0 else D_CTRL) for k in range(8)]
    a, b = state(), state()
    da = [(d.verdict.verdict, d.response, d.write) for d in (tick(a, r)[0] for r in seq)]
    db = [(d.verdict.verdict, d.response, d.write) for d in (tick(b, r)[0] for r in seq)]
    assert da == db


def test_no_reference_holds_and_alarms_once():
    s = TickState(Fixed(), RuntimeConfig(Ts=TS))  # no reference node, no fallback
    out = [tick(s, rd(k, current=None if k == 0 else 0.0)) for k in range(3)]
    assert [alarm_codes(d) for d, _ in out] == [["no-reference", "gate-safe"], [], []]  # nothing to hold: safe
    assert all(not d.stepped and math.isnan(d.sample.y_ref) for d, _ in out)


@pytest.mark.parametrize("safety", [SafetyConfig(washout_X=0.02)])
def test_the_washout_guard_cuts_d_on_a_good_low_sample(safety):
    s = TickState(Fixed(), RuntimeConfig(Ts=TS, reference=0.38, safety=safety))
    d, _ = tick(s, rd(0, y=0.015))
    assert d.write == 0.0 and "washout" in alarm_codes(d)
