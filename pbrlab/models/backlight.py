"""The compensation irradiance and the back-light rule of the plant (Cornet, Pruvost and Takache's gamma = 1).

The local rate of eq. (4), J_O2(G) = rho_m K/(K + G) Phi Ea G - J_resp K_R/(K_R + G), changes sign
once, at the *compensation irradiance* G_c: below it respiration beats photosynthesis. With
A = rho_m Phi Ea(q0) [mol kg^-1 s^-1 per µmol m^-2 s^-1] and B = J_resp, J_O2(G) = 0 reads

    A K G^2 + K_R (A K - B) G - B K K_R = 0,

whose positive root is G_c (computed without cancellation: 2 B K K_R / (a1 + sqrt(a1^2 + 4 A B K^2 K_R))
where a1 = K_R (A K - B) > 0, the usual form otherwise). G_c depends on q0 only through the
acclimated absorption Ea(q0) of Table 1.

The culture is said to be at gamma = 1 when the light reaching the back of the reactor, G(L), equals
G_c: no dark zone (where the culture respires) and no light transmitted unused. With the two-flux
profile of eq. (5), G(L) = 4 alpha q0 E / ((1 + alpha)^2 - (1 - alpha)^2 E^2), E = exp(-kappa X L);
G(L) = G_t is a quadratic in E whose root in (0, 1) is

    E = G_t (1 + alpha)^2 / (2 alpha q0 + sqrt(4 alpha^2 q0^2 + G_t^2 (1 - alpha^2)^2)),

so X_gamma = -ln(E) / (kappa L), in closed form (:func:`backlight_biomass`). A controller that holds
G(L) at G_c with a photodiode behind the reactor needs no kinetic model; the productivity it gives
is compared with the setpoint map in :mod:`pbrlab.light_value`.

Units: X [kg m^-3], q0 and every irradiance [µmol m^-2 s^-1].
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import checks
from .. import jit as nb
from . import kernels, light
from .domain import Q0_MAX, as_state
from .kernels import JIT, P_K, P_KR, P_L, PLANT_INDEX, light_constants, mean_oxygen_rate, optics
from .takache import TakacheModel

Array = NDArray[np.float64]


P_RHO, P_PHI, P_JRESP = (PLANT_INDEX[n] for n in ("rho_m", "Phi", "J_resp"))


@nb.njit(**JIT)
def compensation(q0, P):
    """G_c [µmol m^-2 s^-1] of the packed plant P (:func:`pbrlab.models.kernels.pack`) at the light q0: the one
    closed form (module docstring), used by :func:`compensation_irradiance` and by the compiled back-light laws."""
    Ea = optics(q0, P)[0]
    A = P[P_RHO] * P[P_PHI] * Ea
    B, K, KR = P[P_JRESP], P[P_K], P[P_KR]
    a1 = KR * (A * K - B)
    root = math.sqrt(a1 * a1 + 4.0 * A * B * K * K * KR)
    if a1 > 0.0:
        return 2.0 * B * K * KR / (a1 + root)  # no cancellation
    if A > 0.0:
        return (root - a1) / (2.0 * A * K)  # no cancellation either
    return math.inf


@nb.guvectorize(["void(float64, float64[:], float64[:])"], "(),(n)->()", cache=True)
def compensation_ufunc(q0, P, out):
    """G_c [µmol m^-2 s^-1] elementwise (ufunc)."""
    out[0] = compensation(q0, P)


def _plant(plant: object) -> TakacheModel:
    if plant is None:
        return TakacheModel()
    return checks.instance("plant", plant, TakacheModel, "a TakacheModel (the two-flux plant of Table 1)")


def _light(name: str, q0: ArrayLike) -> Array:
    return checks.reals(name, q0, "µmol m^-2 s^-1", low=0.0, high=Q0_MAX)


def compensation_irradiance(q0: ArrayLike, plant: TakacheModel | None = None) -> Array:
    """The local irradiance G_c where the local rate J_O2(G) of eq. (4) changes sign [µmol m^-2 s^-1].

    Parameters
    ----------
    q0 : array_like
        Incident light the culture is acclimated to [µmol m^-2 s^-1], in [0, Q0_MAX]; it sets Ea(q0)
        (held outside the fit range, see :class:`~pbrlab.models.PlantParams`). Any shape.
    plant : TakacheModel, optional
        The plant (Table 1 by default).

    Returns
    -------
    ndarray
        G_c, shape of ``q0``: 0 without respiration (J_resp = 0), inf without photosynthesis (rho_m = 0).

    Raises
    ------
    TypeError
        On a plant that is not a TakacheModel, or q0 that is not numbers.
    ValueError
        On q0 outside [0, Q0_MAX] or not finite.

    Examples
    --------
    >>> round(float(compensation_irradiance(600.0)), 3)  # µmol m^-2 s^-1
    9.448
    """
    m = _plant(plant)
    q0 = _light("q0", q0)
    G = compensation_ufunc(np.asarray(q0, dtype=float), kernels.pack(m.params))
    return G[()] if G.ndim == 0 else G


@nb.njit(**JIT)
def back_light(X, q0, P):
    """G(L) [µmol m^-2 s^-1] of the packed plant P at X [kg m^-3] under the incident q0 [µmol m^-2 s^-1]: eq. (5)
    at z = L, :func:`pbrlab.models.light.local_irradiance` (the one formula of G, that of
    :func:`pbrlab.models.light.irradiance` too). :func:`back_irradiance` and the compiled loop's sensor call it."""
    Ea, kappa, alpha = light_constants(q0, P)
    return light.local_irradiance(P[P_L], X, q0, kappa, alpha, P[P_L])


@nb.njit(**JIT)
def oxygen_reading(X, q0, P):
    """The culture's oxygen production rate <J_O2> X [mol m^-3 s^-1] of the packed plant P at X [kg m^-3] under
    q0 [µmol m^-2 s^-1] (:func:`pbrlab.models.kernels.mean_oxygen_rate` times X): what the oxygen sensor reads."""
    Ea, kappa, alpha = light_constants(q0, P)
    return mean_oxygen_rate(X, q0, Ea, kappa, alpha, P) * X


@nb.njit(**JIT)
def _each(oxygen, X, q0, P, out):
    """out[i] = :func:`oxygen_reading` (``oxygen``) or :func:`back_light` of X[i], q0[i] (1-D arrays)."""
    for i in range(out.size):
        out[i] = oxygen_reading(X[i], q0[i], P) if oxygen else back_light(X[i], q0[i], P)


def _lanes(oxygen: bool, X: Array, q0: Array, plant: TakacheModel) -> Array:
    """:func:`oxygen_reading` (``oxygen``) or :func:`back_light` over ``broadcast(X, q0)``."""
    Xb, qb = np.broadcast_arrays(X, q0)
    out = np.empty(Xb.shape)
    _each(oxygen, np.array(Xb, dtype=float).reshape(-1), np.array(qb, dtype=float).reshape(-1), plant.packed,
          out.reshape(-1))  # copies: a broadcast view is read-only
    return out[()] if out.ndim == 0 else out


def oxygen_rate_of(X: ArrayLike, q0: ArrayLike, plant: TakacheModel | None = None) -> Array:
    """The culture's oxygen production rate <J_O2> X [mol m^-3 s^-1] (:func:`oxygen_reading` over arrays).

    Parameters
    ----------
    X : array_like
        Biomass concentration [kg m^-3], in [0, X_MAX].
    q0 : array_like
        Incident light [µmol m^-2 s^-1], in [0, Q0_MAX].
    plant : TakacheModel, optional
        The plant (Table 1 by default).

    Returns
    -------
    ndarray
        Shape ``broadcast(X, q0)``.
    """
    m = _plant(plant)
    X, q0 = as_state(X, q0)
    return _lanes(True, X, q0, m)


def back_irradiance(X: ArrayLike, q0: ArrayLike, plant: TakacheModel | None = None) -> Array:
    """The light transmitted at the back of the culture, G(L) of eq. (5) [µmol m^-2 s^-1].

    What a photodiode behind the reactor reads; :func:`pbrlab.models.light.irradiance` at z = L.

    Parameters
    ----------
    X : array_like
        Biomass concentration [kg m^-3], in [0, X_MAX].
    q0 : array_like
        Incident light [µmol m^-2 s^-1], in [0, Q0_MAX].
    plant : TakacheModel, optional
        The plant (Table 1 by default).

    Returns
    -------
    ndarray
        G(L), shape ``broadcast(X, q0)``; q0 at X = 0, falling in X.
    """
    m = _plant(plant)
    X, q0 = as_state(X, q0)
    return _lanes(False, X, q0, m)


def backlight_biomass(q0: ArrayLike, plant: TakacheModel | None = None,
                      G_back: ArrayLike | None = None) -> Array:
    """The biomass X_gamma at which the back light G(L) equals ``G_back`` (default G_c(q0): gamma = 1) [kg m^-3].

    Parameters
    ----------
    q0 : array_like
        Incident light [µmol m^-2 s^-1], in [0, Q0_MAX].
    plant : TakacheModel, optional
        The plant (Table 1 by default).
    G_back : array_like, optional
        The back light to hold [µmol m^-2 s^-1], >= 0, broadcastable with ``q0``; default
        :func:`compensation_irradiance` at q0.

    Returns
    -------
    ndarray
        X_gamma, shape ``broadcast(q0, G_back)``; nan where G_back >= q0 (no culture transmits that
        much), inf where G_back = 0 < q0.

    Examples
    --------
    >>> round(float(backlight_biomass(600.0)), 4)  # kg m^-3
    0.3786
    """
    m = _plant(plant)
    q0 = _light("q0", q0)
    p = m.params
    G = compensation_irradiance(q0, m) if G_back is None else checks.reals(
        "G_back", G_back, "µmol m^-2 s^-1", low=0.0)
    kappa, alpha = light.two_flux_constants(q0, p)
    s = 1.0 - alpha * alpha
    E = G * (1.0 + alpha) ** 2 / (2.0 * alpha * q0 + np.sqrt(4.0 * alpha * alpha * q0 * q0 + (G * s) ** 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        X = -np.log(E) / (kappa * p.L)
    X = np.where(G < q0, X, np.nan)
    return X[()] if X.ndim == 0 else X


__all__ = ["back_irradiance", "back_light", "backlight_biomass", "compensation_irradiance", "oxygen_rate_of",
           "oxygen_reading"]
