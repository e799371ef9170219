"""Light as an actuator at steady state: the back-light rule against X*(q0), and the net value of light.

The back-light rule
-------------------
:func:`backlight_setpoint` puts the steady state at gamma = 1 (the back light G(L) at the
compensation irradiance G_c, :mod:`pbrlab.models.backlight`) beside the productivity-optimal
steady state X*(q0) of :mod:`pbrlab.setpoint`: at each light, X_gamma, the dilution rate that holds it
D_gamma = mu(X_gamma, q0), its productivity P_gamma = D_gamma X_gamma = r_X(X_gamma, q0), and the ratio
P_gamma / P*. On the plant of Table 1 the ratio is 0.9974 at q0 = 100, 0.9985 at 600 and 1000.

The net value of light
----------------------
The reactor is a flat panel of depth L lit on one face; everything is per m^2 of lit face and per
hour (``basis="area"``), or per m^3 of culture (``basis="volume"``, the former divided by L). With
the LEDs' photon efficiency eta [µmol J^-1] the lamps draw q0 / eta [W m^-2], i.e. q0 / (1000 eta)
kWh per m^2 and hour, and the steady-state net value is

    v(X, q0) = p_X L r_X(X, q0) - p_E q0 / (1000 eta)   [cu m^-2 h^-1]

(p_X the biomass price [cu kg^-1], p_E the electricity price [cu kWh^-1], r_X [kg m^-3 h^-1]; cu is any
currency unit; the pump, CO2 and the other costs are left out). The light cost does not depend on X,
so at a given q0 the best steady state is X*(q0) of the setpoint map (which keeps D_min <= D <=
D_max) and the optimum over (X, q0) is the 1-D maximum over q0 in the LED range of
v*(q0) = p_X L P*(q0) - p_E q0 / (1000 eta), found by ``scipy.optimize.minimize_scalar`` (bounded
Brent) and compared with both ends of the range. The defaults are those of :mod:`pbrlab.config`
(``light.*``, ``price.*``). The rate limit ``light.q0_rate`` plays no part at steady state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import checks, config
from .models import Q0_MAX, GrowthModel, TakacheModel
from .models.backlight import backlight_biomass, compensation_irradiance
from .setpoint import check_D_bounds, check_model, optimal_setpoint

Array = NDArray[np.float64]
BASES = ("area", "volume")
"""Bases of a net value: per m^2 of lit face (``area``) or per m^3 of culture (``volume``)."""
KWH_PER_WATT_HOUR = 1e-3
"""kWh in one watt-hour."""


@dataclass(frozen=True)
class BacklightSetpoint:
    """The steady state at gamma = 1 beside the productivity-optimal one, at each q0.

    Attributes
    ----------
    q0 : ndarray
        Incident light [µmol m^-2 s^-1].
    G_c : ndarray
        Compensation irradiance [µmol m^-2 s^-1].
    X : ndarray
        X_gamma, the biomass with G(L) = G_c [kg m^-3].
    D : ndarray
        D_gamma = mu(X_gamma, q0) [h^-1], the dilution rate that holds it.
    P : ndarray
        P_gamma = r_X(X_gamma, q0) [kg m^-3 h^-1].
    X_opt, D_opt, P_opt : ndarray
        X*(q0) [kg m^-3], D* [h^-1] and P* [kg m^-3 h^-1] of :func:`pbrlab.setpoint.optimal_setpoint`.
    ratio : ndarray
        P_gamma / P* [-].
    attainable : ndarray of bool
        D_min <= D_gamma <= D_max (the pump can hold X_gamma).
    """

    q0: Array
    G_c: Array
    X: Array
    D: Array
    P: Array
    X_opt: Array
    D_opt: Array
    P_opt: Array
    ratio: Array
    attainable: NDArray[np.bool_]


def backlight_setpoint(q0: ArrayLike, plant: TakacheModel | None = None, *, D_min: float | None = None,
                       D_max: float | None = None) -> BacklightSetpoint:
    """The back-light rule's steady state (gamma = 1) and the setpoint map X*(q0), side by side.

    Parameters
    ----------
    q0 : array_like
        Incident light [µmol m^-2 s^-1], in (0, Q0_MAX]; any shape.
    plant : TakacheModel, optional
        The plant (Table 1 by default).
    D_min, D_max : float, optional
        Pump bounds [h^-1] of the setpoint map (default ``config`` ``loop.D_min``, ``loop.D_max``).

    Returns
    -------
    BacklightSetpoint
        Arrays of the shape of ``q0``.

    Examples
    --------
    >>> s = backlight_setpoint([100.0, 600.0])
    >>> [round(float(r), 4) for r in s.ratio]  # P_gamma / P*
    [0.9974, 0.9985]
    """
    plant = TakacheModel() if plant is None else checks.instance("plant", plant, TakacheModel, "a TakacheModel")
    q0 = checks.reals("q0", q0, "µmol m^-2 s^-1", low=0.0, low_open=True, high=Q0_MAX)
    lo, hi = check_D_bounds(D_min, D_max)
    G_c = compensation_irradiance(q0, plant)
    X = backlight_biomass(q0, plant, G_back=G_c)
    ok = np.isfinite(X)
    Xs = np.where(ok, X, 0.0)
    D = np.where(ok, plant.specific_growth_rate(Xs, q0), np.nan)
    P = D * X
    s = optimal_setpoint(plant, q0, D_min=lo, D_max=hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = P / s.P
    return BacklightSetpoint(q0=q0, G_c=G_c, X=X, D=D, P=P, X_opt=s.X, D_opt=s.D, P_opt=s.P, ratio=ratio,
                             attainable=ok & (D >= lo) & (D <= hi))


@dataclass(frozen=True)
class Prices:
    """The economics of light: LED efficiency and the two prices (defaults ``config`` ``light.*``, ``price.*``).

    Parameters
    ----------
    electricity : float, optional
        Electricity price [cu kWh^-1], >= 0 (default ``price.electricity``, 0.15).
    biomass : float, optional
        Dry biomass price [cu kg^-1], >= 0 (default ``price.biomass``, 100).
    efficiency : float, optional
        Photon efficiency of the LEDs [µmol J^-1], > 0 (default ``light.efficiency``, 2.5).
    """

    electricity: float = None  # type: ignore[assignment]  # None: the config's default, set in __post_init__
    biomass: float = None  # type: ignore[assignment]  # None: the config's default, set in __post_init__
    efficiency: float = None  # type: ignore[assignment]  # None: the config's default, set in __post_init__

    def __post_init__(self) -> None:
        for name, key, check, unit in (("electricity", "price.electricity", checks.nonnegative, "cu kWh^-1"),
                                       ("biomass", "price.biomass", checks.nonnegative, "cu kg^-1"),
                                       ("efficiency", "light.efficiency", checks.positive, "µmol J^-1")):
            object.__setattr__(self, name, check(name, config.get(key, getattr(self, name)), unit))

    def power(self, q0: ArrayLike) -> Array:
        """Electrical power of the LEDs q0 / eta [W m^-2 of lit face].

        Parameters
        ----------
        q0 : array_like
            Incident light [µmol m^-2 s^-1], >= 0.
        """
        return checks.reals("q0", q0, "µmol m^-2 s^-1", low=0.0) / self.efficiency

    def light_cost(self, q0: ArrayLike) -> Array:
        """Cost of the light p_E q0 / (1000 eta) [cu m^-2 h^-1 of lit face].

        Parameters
        ----------
        q0 : array_like
            Incident light [µmol m^-2 s^-1], >= 0.
        """
        return self.electricity * self.power(q0) * KWH_PER_WATT_HOUR  # W m^-2 over one hour, in kWh


def _depth(model: GrowthModel) -> float:
    L = getattr(getattr(model, "params", None), "L", None)
    return checks.positive("model.params.L", L, "m")


def net_value(X: ArrayLike, q0: ArrayLike, prices: Prices | None = None, model: GrowthModel | None = None,
              basis: str = "area") -> Array:
    """Steady-state net value v = p_X L r_X(X, q0) - p_E q0 / (1000 eta) (module docstring).

    Parameters
    ----------
    X : array_like
        Biomass concentration [kg m^-3], >= 0.
    q0 : array_like
        Incident light [µmol m^-2 s^-1], >= 0.
    prices : Prices, optional
        Prices and LED efficiency (the ``config`` defaults).
    model : GrowthModel, optional
        The growth model, with a depth ``params.L`` [m] (the plant of Table 1 by default).
    basis : {"area", "volume"}
        Per m^2 of lit face [cu m^-2 h^-1] or per m^3 of culture [cu m^-3 h^-1].

    Returns
    -------
    ndarray
        v, shape ``broadcast(X, q0)``.
    """
    model = TakacheModel() if model is None else check_model(model)
    prices = Prices() if prices is None else checks.instance("prices", prices, Prices, "a pbrlab.light_value.Prices")
    basis = checks.choice("basis", basis, BASES)
    L = _depth(model)
    v = prices.biomass * L * model.growth_rate(X, q0) - prices.light_cost(q0)
    return v if basis == "area" else v / L


@dataclass(frozen=True)
class LightOptimum:
    """A steady state of the light and the pump and its economics.

    Attributes
    ----------
    q0 : float
        Incident light [µmol m^-2 s^-1].
    X, D, P : float
        X*(q0) [kg m^-3], D* [h^-1], P* [kg m^-3 h^-1].
    power : float
        LED power [W m^-2 of lit face].
    value : float
        Net value [cu m^-2 h^-1 of lit face].
    value_volume : float
        Net value [cu m^-3 h^-1 of culture].
    biomass_value, light_cost : float
        The two terms of ``value`` [cu m^-2 h^-1].
    """

    q0: float
    X: float
    D: float
    P: float
    power: float
    value: float
    value_volume: float
    biomass_value: float
    light_cost: float


def _at(model: GrowthModel, q0: float, prices: Prices, lo: float, hi: float) -> LightOptimum:
    s = optimal_setpoint(model, q0, D_min=lo, D_max=hi)
    L = _depth(model)
    gain = prices.biomass * L * float(s.P)
    cost = float(prices.light_cost(q0))
    return LightOptimum(q0=float(q0), X=float(s.X), D=float(s.D), P=float(s.P), power=float(prices.power(q0)),
                        value=gain - cost, value_volume=(gain - cost) / L, biomass_value=gain, light_cost=cost)


def fixed_light(q0: float, prices: Prices | None = None, model: GrowthModel | None = None, *,
                D_min: float | None = None, D_max: float | None = None) -> LightOptimum:
    """The best steady state at a light that is not controlled: X*(q0) and its net value.

    Parameters
    ----------
    q0 : float
        Incident light [µmol m^-2 s^-1], in [0, Q0_MAX].
    prices : Prices, optional
        Prices and LED efficiency (the ``config`` defaults).
    model : GrowthModel, optional
        The growth model with a depth ``params.L`` [m] (the plant of Table 1 by default).
    D_min, D_max : float, optional
        Pump bounds [h^-1] (default ``config`` ``loop.D_min``, ``loop.D_max``).
    """
    model = TakacheModel() if model is None else check_model(model)
    prices = Prices() if prices is None else checks.instance("prices", prices, Prices, "a pbrlab.light_value.Prices")
    q0 = checks.real("q0", q0, "µmol m^-2 s^-1", low=0.0, high=Q0_MAX)
    lo, hi = check_D_bounds(D_min, D_max)
    return _at(model, q0, prices, lo, hi)


def optimal_light(prices: Prices | None = None, model: GrowthModel | None = None, *, q0_min: float | None = None,
                  q0_max: float | None = None, D_min: float | None = None, D_max: float | None = None,
                  xatol: float = 1e-3) -> LightOptimum:
    """The steady state of largest net value over (X, q0) within the pump and LED bounds.

    Parameters
    ----------
    prices : Prices, optional
        Prices and LED efficiency (the ``config`` defaults).
    model : GrowthModel, optional
        The growth model with a depth ``params.L`` [m] (the plant of Table 1 by default).
    q0_min, q0_max : float, optional
        LED range [µmol m^-2 s^-1], 0 <= q0_min < q0_max <= Q0_MAX (default ``config`` ``light.q0_min``,
        ``light.q0_max``: 100 and 1000).
    D_min, D_max : float, optional
        Pump bounds [h^-1] (default ``config`` ``loop.D_min``, ``loop.D_max``).
    xatol : float
        Absolute tolerance on q0 of the bounded Brent search [µmol m^-2 s^-1], > 0.

    Returns
    -------
    LightOptimum
        The optimum; the better end of the LED range where the search ends there.

    Examples
    --------
    >>> o = optimal_light(Prices(electricity=0.15))
    >>> round(o.q0), round(o.value, 4)  # µmol m^-2 s^-1, cu m^-2 h^-1
    (727, 0.0637)
    """
    from scipy.optimize import minimize_scalar  # here: scipy.optimize is slow to import

    model = TakacheModel() if model is None else check_model(model)
    prices = Prices() if prices is None else checks.instance("prices", prices, Prices, "a pbrlab.light_value.Prices")
    a = checks.real("q0_min", config.get("light.q0_min", q0_min), "µmol m^-2 s^-1", low=0.0, high=Q0_MAX)
    b = checks.real("q0_max", config.get("light.q0_max", q0_max), "µmol m^-2 s^-1", low=0.0, high=Q0_MAX)
    if not a < b:
        raise ValueError(f"need q0_min < q0_max (µmol m^-2 s^-1), got q0_min={a!r}, q0_max={b!r}")
    lo, hi = check_D_bounds(D_min, D_max)
    xatol = checks.positive("xatol", xatol, "µmol m^-2 s^-1")
    res = minimize_scalar(lambda q: -_at(model, q, prices, lo, hi).value, bounds=(a, b), method="bounded",
                          options={"xatol": xatol})
    candidates = [_at(model, q, prices, lo, hi) for q in (a, float(res.x), b)]
    return max(candidates, key=lambda o: o.value)


__all__ = ["BASES", "BacklightSetpoint", "LightOptimum", "Prices", "backlight_setpoint", "fixed_light",
           "net_value", "optimal_light"]
