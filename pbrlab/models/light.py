"""Radiative transfer in the rectangular reactor.

The Pottier et al. (2005) two-flux profile G(z) of the plant (eq. 5), with the optical
properties of Table 1, broadcasting over numpy arrays (the optics are served by the compiled
functions of :mod:`pbrlab.models.kernels`). The Beer-Lambert mean light G_bar of the simplified
model (eq. 13) is :meth:`pbrlab.models.SimplifiedModel.mean_light`.

Depth z is in m (0 at the lit surface, L at the back), X in kg m^-3, the incident
light q0 and every irradiance in µmol m^-2 s^-1.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import jit as nb
from . import kernels
from .params import PlantParams

Array = NDArray[np.float64]


def optical_properties(q0: ArrayLike, p: PlantParams) -> tuple[Array, Array]:
    """Mass absorption and scattering coefficients Ea(q0), Es(q0) of Table 1.

    Parameters
    ----------
    q0 : array_like
        Incident light [µmol m^-2 s^-1], >= 0.
    p : PlantParams
        Plant parameters; the fits use the natural logarithm and are evaluated at
        q0 clipped to [p.q0_fit_min, p.q0_fit_max] (see :class:`PlantParams`).

    Returns
    -------
    Ea, Es : ndarray
        [m^2 kg^-1], shape of ``q0``.
    """
    return kernels.optics_ufunc(np.asarray(q0, dtype=float), kernels.pack(p))


def two_flux_constants(q0: ArrayLike, p: PlantParams) -> tuple[Array, Array]:
    """Extinction per unit biomass kappa and linear scattering modulus alpha.

    The two-flux extinction coefficient of eq. (5) is delta = X * kappa.

    Returns
    -------
    kappa : ndarray
        sqrt(Ea (Ea + 2 b Es)) [m^2 kg^-1].
    alpha : ndarray
        sqrt(Ea / (Ea + 2 b Es)) [-], in (0, 1].
    """
    _, kappa, alpha = kernels.light_constants_ufunc(np.asarray(q0, dtype=float), kernels.pack(p))
    return kappa, alpha


def irradiance(z: ArrayLike, X: ArrayLike, q0: ArrayLike, p: PlantParams) -> Array:
    """Two-flux local irradiance G(z) of eq. (5) [µmol m^-2 s^-1].

    Written with exp(-delta z) and exp(-delta (2L - z)) only, which is the printed
    formula multiplied above and below by exp(-delta L): it cannot overflow, and
    it stays positive and decreasing in z for any X >= 0.

    Parameters
    ----------
    z : array_like
        Depth [m], in [0, L].
    X : array_like
        Biomass concentration [kg m^-3], >= 0.
    q0 : array_like
        Incident light [µmol m^-2 s^-1], >= 0.
    p : PlantParams

    Returns
    -------
    ndarray
        G(z), shape of ``broadcast(z, X, q0)``.
    """
    G = irradiance_ufunc(np.asarray(z, dtype=float), np.asarray(X, dtype=float), np.asarray(q0, dtype=float),
                         kernels.pack(p))
    return G


@nb.njit(**kernels.JIT)
def local_irradiance(z, X, q0, kappa, alpha, L):
    """G(z) [µmol m^-2 s^-1] of eq. (5) at depth z [m] of a culture of depth L [m], X [kg m^-3], under q0
    [µmol m^-2 s^-1], with the two-flux constants kappa [m^2 kg^-1] and alpha [-]: the one formula of G
    (:func:`irradiance`, and :func:`pbrlab.models.backlight.back_light` at z = L)."""
    delta = X * kappa
    ap, am = 1.0 + alpha, 1.0 - alpha
    den = ap * ap - am * am * math.exp(-2.0 * delta * L)
    num = ap * math.exp(-delta * z) - am * math.exp(-delta * (2.0 * L - z))
    return 2.0 * q0 * num / den


@nb.guvectorize(["void(float64, float64, float64, float64[:], float64[:])"], "(),(),(),(n)->()", cache=True)
def irradiance_ufunc(z, X, q0, P, out):
    """G(z) [µmol m^-2 s^-1] elementwise (ufunc) of the packed plant P (:func:`local_irradiance`)."""
    Ea, kappa, alpha = kernels.light_constants(q0, P)
    out[0] = local_irradiance(z, X, q0, kappa, alpha, P[kernels.P_L])

