"""The PI baseline: SIMC tuning and conditional integration."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pbrlab.control import Bounds, PIController, Sample
from pbrlab.metrics import run_metrics
from pbrlab.scenarios import get_scenario
from pbrlab.simulate import simulate


def test_simc_gains():
    pi = PIController(tau_c=1.0, Ts=0.1)
    assert pi.gain(0.38) == pytest.approx(1 / (0.38 * 1.05))
    assert pi.Ti == pytest.approx(4 * 1.05)


def test_no_windup_during_batch_phase():
    pi = PIController()
    for k in range(100):  # 10 h far below the reference: output pinned at D_min
        assert pi.step(Sample(k * 0.1, 0.17, 0.38)) == 0.0
    assert pi.integral == 0.0
    # the first positive error acts at once (a wound-up integral would hold D at 0)
    assert pi.step(Sample(10.0, 0.39, 0.38)) > 0.0


def test_offset_free_on_light_step_without_noise():
    sc = get_scenario("light-step")
    m = run_metrics(simulate(sc, PIController(), noise=0.0), sc.phases())
    assert all(abs(p.offset_pct) < 0.5 for p in m.phases)


@given(y=st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=30),
       r=st.floats(-1.0, 2.0))
def test_output_within_bounds(y, r):
    pi = PIController(bounds=Bounds(0.0, 0.5))
    for k, v in enumerate(y):
        D = pi.step(Sample(k * 0.1, v, r))
        assert math.isfinite(D) and 0.0 <= D <= 0.5
    assert np.isfinite(pi.integral)
