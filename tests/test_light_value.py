"""The net value of light at steady state and its optimum over (X, q0), at three electricity prices.

References: the value is written here from its definition (biomass price x L x r_X minus the LEDs'
energy, q0 / eta W m^-2 over 3600 s, in kWh, times the electricity price); the optimum is found
here by a 2-D search over (X, q0) (a grid, then scipy's L-BFGS-B from its best point), independently of
the 1-D reduction over q0 through X*(q0) that the code uses.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from pbrlab import TakacheModel, config
from pbrlab.light_value import Prices, fixed_light, net_value, optimal_light

PLANT = TakacheModel()
L = PLANT.params.L
PRICES = (0.05, 0.15, 0.30)  # cu kWh^-1


def value_ref(X, q0, pe, pb=100.0, eta=2.5):  # cu m^-2 h^-1
    joules_per_hour = q0 / eta * 3600.0  # W m^-2 over an hour
    return pb * L * PLANT.growth_rate(X, q0) - pe * joules_per_hour / 3.6e6


def optimum_ref(pe):
    X, q = np.meshgrid(np.linspace(0.1, 0.8, 141), np.linspace(100.0, 1000.0, 181))
    v = value_ref(X, q, pe)
    i = np.unravel_index(np.argmax(v), v.shape)
    res = minimize(lambda z: -float(value_ref(z[0], z[1] * 1000.0, pe)), [X[i], q[i] / 1000.0],
                   method="L-BFGS-B", bounds=[(0.05, 2.0), (0.1, 1.0)], options={"ftol": 1e-15, "gtol": 1e-12})
    return res.x[0], res.x[1] * 1000.0, -res.fun


def test_the_defaults_come_from_config():
    p = Prices()
    assert (p.electricity, p.biomass, p.efficiency) == (config.get("price.electricity"), config.get("price.biomass"),
                                                        config.get("light.efficiency"))
    assert (config.get("light.q0_min"), config.get("light.q0_max")) == (100.0, 1000.0)
    config.set_defaults(price__electricity=0.3)
    try:
        assert Prices().electricity == 0.3
    finally:
        config.reset_defaults()


def test_net_value_per_area_and_per_volume():
    X, q0 = np.array([0.2, 0.4]), np.array([300.0, 600.0])
    v = net_value(X, q0, Prices(electricity=0.15))
    np.testing.assert_allclose(v, value_ref(X, q0, 0.15), rtol=1e-13)
    np.testing.assert_allclose(net_value(X, q0, Prices(electricity=0.15), basis="volume"), v / L, rtol=1e-13)
    assert float(Prices().power(600.0)) == pytest.approx(240.0)  # W m^-2 at 2.5 µmol J^-1


@pytest.mark.parametrize("pe", PRICES)
def test_the_optimum_over_X_and_q0(pe):
    o = optimal_light(Prices(electricity=pe))
    X, q0, v = optimum_ref(pe)
    assert o.value == pytest.approx(v, rel=1e-7)
    assert o.value >= v - 1e-12  # the reference search finds nothing better
    assert o.q0 == pytest.approx(q0, abs=5.0)  # a flat optimum: q0 to a few µmol m^-2 s^-1
    assert o.X == pytest.approx(X, rel=1e-2)
    assert o.value_volume == pytest.approx(o.value / L, rel=1e-13)
    assert o.value == pytest.approx(o.biomass_value - o.light_cost, rel=1e-13)
    assert float(PLANT.specific_growth_rate(o.X, o.q0)) == pytest.approx(o.D, rel=1e-12)  # a steady state
    for q in (100.0, 600.0, 1000.0):  # light control beats any fixed light
        assert o.value >= fixed_light(q, Prices(electricity=pe)).value - 1e-12


@pytest.mark.slow
def test_dearer_electricity_dims_the_lamps():
    q = [optimal_light(Prices(electricity=pe)).q0 for pe in PRICES]
    assert q[0] == 1000.0 and q[0] > q[1] > q[2] > 100.0  # cheap power: the LEDs at full range
    free = optimal_light(Prices(electricity=0.0))
    assert free.q0 == 1000.0 and free.light_cost == 0.0
    narrow = optimal_light(Prices(electricity=0.15), q0_min=100.0, q0_max=400.0)
    assert narrow.q0 == 400.0  # the optimum (~730) lies beyond the LEDs' range: its upper end


def test_bad_arguments_are_refused_by_name():
    with pytest.raises(ValueError, match="electricity"):
        Prices(electricity=-0.1)
    with pytest.raises(ValueError, match="efficiency"):
        Prices(efficiency=0.0)
    with pytest.raises(TypeError, match="biomass"):
        Prices(biomass=True)
    with pytest.raises(ValueError, match="q0_min < q0_max"):
        optimal_light(q0_min=500.0, q0_max=400.0)
    with pytest.raises(ValueError, match="basis"):
        net_value(0.3, 600.0, basis="mass")
    with pytest.raises(TypeError, match="prices"):
        fixed_light(600.0, prices=0.15)
    with pytest.raises(TypeError, match="model"):
        optimal_light(model="plant")
    with pytest.raises(ValueError, match="xatol"):
        optimal_light(xatol=0.0)
