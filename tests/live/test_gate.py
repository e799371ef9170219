"""The quality gate and the hold (pbrlab.live.gate): each verdict, its alarm, and what the controllers do with a gap."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pbrlab.control import ModelFreeController, PIController, Sample
from pbrlab.live.gate import HAMPEL_SCALE, Gate, Hold

TS = 0.1
BAD, UNCERTAIN = 0x80000000, 0x40000000


def feed(g: Gate, ys, start: int = 0, status: int = 0):
    """Fresh samples (source time = tick time) at ticks start, start+1, ...; their verdicts."""
    return [g.step(y, status, (start + i) * TS, (start + i) * TS) for i, y in enumerate(ys)]


def test_good_sample_and_bad_status_alarm_once():
    g = Gate(stale_after=2 * TS)
    assert feed(g, [0.2])[0].verdict == "good"
    v = [g.step(0.2, BAD, k * TS, k * TS) for k in (1, 2)]
    assert [x.verdict for x in v] == ["bad-status", "bad-status"]
    assert [a.code for a in v[0].alarms] == ["gate-bad-status"] and v[1].alarms == ()  # one alarm per episode
    assert not v[0].usable


def test_uncertain_rejected_by_default_accepted_when_configured():
    assert Gate(2 * TS).step(0.2, UNCERTAIN, 0.0, 0.0).verdict == "bad-status"
    v = Gate(2 * TS, accept_uncertain=True).step(0.2, UNCERTAIN, 0.0, 0.0)
    assert v.verdict == "good" and [a.code for a in v.alarms] == ["uncertain"]
    # accepted, it still goes through the other checks
    assert Gate(2 * TS, y_range=(0.0, 1.0), accept_uncertain=True).step(5.0, UNCERTAIN, 0.0, 0.0).verdict == "range"


def test_no_update_nan_value_or_same_source_time():
    g = Gate(2 * TS)
    assert g.step(math.nan, 0, 0.0, 0.0).verdict == "no-update"
    assert g.step(0.2, 0, 0.1, 0.1).verdict == "good"
    assert g.step(0.2, 0, 0.1, 0.2).verdict == "no-update"  # the same sample read again
    assert g.step(0.21, 0, 0.3, 0.3).verdict == "good"


def test_stale_boundary():
    g = Gate(stale_after=2 * TS)
    assert g.step(0.2, 0, 1.0 - 2 * TS, 1.0).verdict == "good"  # age exactly stale_after passes
    assert g.step(0.2, 0, 1.1 - 2 * TS - 1e-6, 1.1).verdict == "stale"
    assert g.step(0.2, 0, math.nan, 1.2).verdict == "good"  # no source time: not judged


def test_range_inclusive():
    g = Gate(2 * TS, y_range=(0.01, 1.0))
    assert [v.verdict for v in feed(g, [0.01, 1.0, 1.0001, 0.0])] == ["good", "good", "range", "range"]


def test_stuck_after_n_identical_values():
    g = Gate(2 * TS, stuck_n=3)
    assert [v.verdict for v in feed(g, [0.2, 0.3, 0.3, 0.3, 0.3, 0.31])] == \
        ["good", "good", "good", "stuck", "stuck", "good"]


def test_hampel_spike_rejected_level_shift_accepted():
    rng = np.random.default_rng(1)
    base = list(0.3 * (1 + 0.01 * rng.standard_normal(7)))
    g = Gate(2 * TS, hampel_window=7, hampel_k=3.0)
    assert all(v.verdict == "good" for v in feed(g, base))
    med = float(np.median(base))
    mad = float(np.median(np.abs(np.array(base) - med)))
    thr = 3.0 * HAMPEL_SCALE * mad
    assert g.step(med + 1.01 * thr, 0, 7 * TS, 7 * TS).verdict == "outlier"
    g2 = Gate(2 * TS, hampel_window=7)
    feed(g2, base)
    assert g2.step(med + 0.99 * thr, 0, 7 * TS, 7 * TS).verdict == "good"
    # a true shift of the level to 0.6: rejected first, accepted once it is most of the window (4 of 7)
    verdicts = [v.verdict for v in feed(g2, [0.6, 0.6 * 1.001, 0.6 * 0.999, 0.6 * 1.002, 0.6 * 0.998], start=8)]
    assert verdicts[0] == "outlier" and verdicts[-1] == "good"


def test_hampel_off_when_mad_zero_and_reset_forgets():
    g = Gate(2 * TS, hampel_window=3)
    feed(g, [0.3, 0.3, 0.3])
    assert g.step(0.9, 0, 0.3, 0.3).verdict == "good"  # MAD = 0: no decision
    g = Gate(2 * TS, stuck_n=2)
    feed(g, [0.3])
    g.reset()
    assert g.step(0.3, 0, 0.0, 0.0).verdict == "good"  # the run of identical values was forgotten


def test_hold_then_safe_then_recovered():
    h = Hold(hold_max=0.3, safe_D=0.05)
    assert h.step(1.0, True, 0.2) == ("control", pytest.approx(math.nan, nan_ok=True), ())
    out = [h.step(1.0 + j * TS, False, 0.2, "stale") for j in range(1, 6)]
    assert [o[0] for o in out] == ["hold", "hold", "hold", "safe", "safe"]  # 0.1, 0.2, 0.3 h held; then safe
    assert [o[1] for o in out] == [0.2, 0.2, 0.2, 0.05, 0.05]
    assert [[a.code for a in o[2]] for o in out] == [[], [], [], ["gate-safe"], []]
    r = h.step(1.6, True, 0.05)
    assert r[0] == "control" and [a.code for a in r[2]] == ["gate-recovered"]


def test_hold_with_nothing_to_hold_is_safe_at_once():
    assert Hold(1.0, 0.0).step(0.0, False, None)[:2] == ("safe", 0.0)


def test_ip_restarts_its_window_after_a_gap():
    """The controller is not stepped on rejected samples: the iP sees the time gap and restarts (model_free.py)."""
    c = ModelFreeController(Ts=TS)
    for k in range(20):
        D = c.step(Sample(k * TS, 0.30 + 0.001 * k, 0.3))
    assert math.isfinite(c.F_est)
    held = D
    # ticks 20..22 rejected by the gate; next good sample at tick 23
    outs = [c.step(Sample(k * TS, 0.32, 0.3)) for k in (23, 24)]
    assert outs == [held, held] and math.isnan(c.F_est)  # two samples of its own last D, no estimate
    c.step(Sample(25 * TS, 0.32, 0.3))
    assert math.isfinite(c.F_est)  # estimates again on the short window (2 intervals)


def test_pi_integral_frozen_over_a_gap():
    c = PIController(Ts=TS)
    for k in range(10):
        c.step(Sample(k * TS, 0.35, 0.3))
    before = c.integral
    c.step(Sample(15 * TS, 0.35, 0.3))  # not stepped on ticks 10..14: one update only
    Kc = c.gain(0.3)
    assert c.integral == pytest.approx(before + Kc * TS / c.Ti * 0.05, rel=1e-12)
