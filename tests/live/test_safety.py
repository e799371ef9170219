"""The safety layer (pbrlab.live.safety): bounds, rate limit, washout guard, pump-failure detection."""

from __future__ import annotations

import pytest

from pbrlab.control import Bounds
from pbrlab.live.safety import Safety

TS = 0.1


def test_defaults_leave_d_alone():
    s = Safety(Bounds(), TS)
    for D, prev in ((0.0, None), (0.17, 0.0), (0.5, 0.17), (0.0, 0.5)):
        out = s.step(D, y=0.3, D_prev=prev, written_prev=prev, current=prev)
        assert (out.D, out.rules, out.alarms) == (D, (), ())


def test_bounds_clip_and_non_finite():
    s = Safety(Bounds(0.0, 0.5), TS)
    assert s.step(0.7, y=0.3, D_prev=0.2).D == 0.5
    assert s.step(-0.1, y=0.3, D_prev=0.2).rules == ("bounds",)
    assert s.step(float("nan"), y=0.3, D_prev=0.2).D == 0.2
    assert s.step(float("inf"), y=0.3, D_prev=None).D == 0.0  # nothing to hold: D_min


def test_rate_limit_and_its_alarm_once():
    s = Safety(Bounds(), TS, max_rate=0.5)  # 0.05 h^-1 per sample
    a = s.step(0.30, y=0.3, D_prev=0.10)
    b = s.step(0.30, y=0.3, D_prev=0.15)
    c = s.step(0.30, y=0.3, D_prev=0.20)
    assert (a.D, b.D, c.D) == (pytest.approx(0.15), pytest.approx(0.20), pytest.approx(0.25))
    assert [x.code for x in a.alarms] == ["rate-limit"] and b.alarms == () and a.rules == ("rate",)
    assert s.step(0.27, y=0.3, D_prev=0.25).rules == ()  # within the limit
    assert s.step(0.0, y=0.3, D_prev=0.27).D == pytest.approx(0.22)  # downwards too


def test_washout_guard_cuts_d_overrides_rate_and_clears():
    s = Safety(Bounds(), TS, max_rate=0.5, washout_X=0.02, washout_D=0.0)
    low = s.step(0.3, y=0.015, D_prev=0.3)
    assert low.D == 0.0 and "washout" in low.rules and [a.code for a in low.alarms] == ["washout"]
    assert s.step(0.3, y=float("nan"), D_prev=0.0).D == 0.0  # a rejected sample keeps the guard on
    high = s.step(0.04, y=0.025, D_prev=0.0)
    assert high.D == pytest.approx(0.04) and [a.code for a in high.alarms] == ["washout-cleared"]


def test_pump_failure_after_n_ticks_and_recovery():
    s = Safety(Bounds(), TS, pump_tol=1e-6, pump_ticks=3)
    codes = [[a.code for a in s.step(0.2, y=0.3, D_prev=0.1, written_prev=0.2, current=0.1).alarms]
             for _ in range(4)]
    assert codes == [[], [], ["pump-failure"], []]
    ok = s.step(0.2, y=0.3, D_prev=0.2, written_prev=0.2, current=0.2 + 5e-7)  # within tolerance
    assert [a.code for a in ok.alarms] == ["pump-recovered"]
    assert s.step(0.2, y=0.3, D_prev=0.2, written_prev=0.2, current=float("nan")).alarms == ()  # 1 of 3
    assert s.step(0.2, y=0.3, D_prev=0.2, written_prev=None, current=0.0).alarms == ()  # nothing written
