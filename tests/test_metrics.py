"""Metrics on trajectories whose figures are known in closed form."""

import math

import numpy as np
import pytest

from pbrlab.metrics import run_metrics
from pbrlab.simulate import Trajectory

Ts = 0.1
t = Ts * np.arange(501)


def traj(X, D, y_ref=0.2):
    r = np.full_like(t, y_ref) if np.isscalar(y_ref) else y_ref
    return Trajectory(t=t, q0=np.full_like(t, 600.0), X=X, y=X, y_ref=r, D=D, label="x", scenario="s",
                      settings={"D_min": 0.0, "D_max": 0.5})


def test_constant_error_figures():
    c = 0.003
    m = run_metrics(traj(np.full_like(t, 0.2 + c), np.full_like(t, 0.1)), [(0.0, 50.0)])
    p = m.phases[0]
    assert p.IAE == pytest.approx(c * 50) and p.ISE == pytest.approx(c * c * 50)
    assert p.offset == pytest.approx(c) and p.offset_pct == pytest.approx(1.5)
    assert p.harvested == pytest.approx(0.1 * 0.203 * 50)  # int D X dt
    assert p.productivity == pytest.approx(0.1 * 0.203)
    assert p.total_variation_D == 0.0 and p.time_at_bound == 0.0
    assert math.isnan(p.overshoot_pct)  # no step: within the band from the start
    assert p.settling_time == 0.0 and p.reach_time == 0.0


def test_exponential_approach_reach_and_settle():
    e0, r = -0.1, 0.2
    X = r + e0 * np.exp(-t)
    m = run_metrics(traj(X, np.zeros_like(t)), [(0.0, 50.0)])
    p = m.phases[0]
    expected = math.log(abs(e0) / (0.02 * r))  # |e0| exp(-t) = 2 % of y_ref
    assert abs(p.reach_time - expected) <= Ts and abs(p.settling_time - expected) <= Ts
    assert p.overshoot_pct == 0.0
    assert p.time_at_bound == pytest.approx(50.0)  # D = D_min throughout (the last D is not applied)
    assert m.batch_time == 50.0 and not m.washout


def test_overshoot_and_phases():
    # phase 2 starts 0.21 above its reference and rings: X - r = 0.21 exp(-s) cos(2 s), s = t - 30;
    # the deepest undershoot is at tan(2 s) = -1/2, i.e. s* = (pi - atan(1/2))/2
    r = np.where(t < 30, 0.38, 0.17)
    s = np.clip(t - 30, 0, None)
    X = np.where(t < 30, 0.38, 0.17 + 0.21 * np.exp(-s) * np.cos(2 * s))
    m = run_metrics(traj(X, np.where(t < 10, 0.0, 0.05), r), [(0.0, 30.0), (30.0, 50.0)])
    p1, p2 = m.phases
    assert p1.offset == 0.0 and m.batch_time == pytest.approx(10.0)
    assert p2.start == 30.0 and p2.y_ref == 0.17
    s_star = (math.pi - math.atan(0.5)) / 2
    assert p2.overshoot_pct == pytest.approx(-100 * math.exp(-s_star) * math.cos(2 * s_star), abs=0.3)
    assert p1.total_variation_D == pytest.approx(0.05) and p2.total_variation_D == 0.0


def test_washout_flag():
    X = 0.2 * np.exp(-0.3 * t)
    m = run_metrics(traj(X, np.full_like(t, 0.5)), [(0.0, 50.0)])
    assert m.washout and m.phases[0].washout


def test_phases_add_up_and_the_boundary_jump_belongs_to_the_new_phase():
    # X sits 0.005 above 0.38 then 0.01 below 0.17; D steps from 0.1 to 0.4 at the 30 h boundary
    r = np.where(t < 30, 0.38, 0.17)
    X = np.where(t < 30, 0.385, 0.16)
    X[t == 30.0] = 0.385  # the state is continuous: the step is in the reference only
    D = np.where(t < 30, 0.1, 0.4)
    m = run_metrics(traj(X, D, r), [(0.0, 30.0), (30.0, 50.0)])
    p1, p2 = m.phases
    assert p1.IAE == pytest.approx(0.005 * 30)  # up to 30 h with its own reference 0.38
    assert p2.IAE == pytest.approx(0.01 * 19.9 + 0.5 * 0.1 * (0.215 + 0.01))
    assert m.IAE == pytest.approx(p1.IAE + p2.IAE) and m.ISE == pytest.approx(p1.ISE + p2.ISE)
    assert p1.total_variation_D == 0.0 and p2.total_variation_D == pytest.approx(0.3)
    assert m.total_variation_D == pytest.approx(0.3)
    assert p1.harvested == pytest.approx(0.1 * 0.385 * 30)
    assert m.harvested == pytest.approx(p1.harvested + p2.harvested)
    assert p1.offset == pytest.approx(0.005) and p2.offset == pytest.approx(-0.01)
    assert p1.reach_time == 0.0 and math.isnan(p2.reach_time)  # 0.01 is outside 2 % of 0.17


def test_zero_reference_gives_nan_percentages():
    m = run_metrics(traj(np.full_like(t, 0.01), np.zeros_like(t), 0.0), [(0.0, 50.0)])
    assert math.isnan(m.phases[0].offset_pct) and m.phases[0].offset == pytest.approx(0.01)
