"""The plant: Takache et al. (2012) kinetics averaged over the reactor depth (eqs. 1-5).

J_O2(z) = rho_m K/(K + G) Phi Ea G - J_resp K_R/(K_R + G)               (eq. 4)
<J_O2>  = (1/L) int_0^L J_O2(z) dz                                       (eq. 3)
r_X     = <J_O2> M_x X / nu_O2-X  (x 3600 s/h)                           (eq. 2)

Closed form of the depth average
--------------------------------
Since K G/(K + G) = K - K^2/(K + G), both Monod-type terms reduce to the mean
I(c) = <1/(c + G)> for c = K and c = K_R:

    <J_O2> = rho_m Phi Ea K (1 - K I(K)) - J_resp K_R I(K_R).

With w = exp(-delta z) the two-flux profile is G = a w - b'/w, where
a = 2 q0 (1+alpha)/den, b' = 2 q0 (1-alpha) E^2/den, E = exp(-delta L) and
den = (1+alpha)^2 - (1-alpha)^2 E^2. Then dz = -dw/(delta w) and

    I(c) = 1/(delta L) int_E^1 dw / (a w^2 + c w - b')
         = log(1 + x) / (delta L s),   s = sqrt(c^2 + 4 a b'),

a logarithm of a rational function of E. It is evaluated without cancellation,
overflow or 0/0:

* the negative root of the quadratic enters only through sums of positive
  terms, m = c + s and R = (2aE + m)/((G_L + c)(2a + m)), with the back-face
  light G_L = 4 alpha q0 E/den computed directly (never as a difference);
* for delta L <= THIN (0.1, :data:`pbrlab.models.kernels.THIN`),
  I = log1p(x)/x * exprel(-delta L) * R/E with x = (1-E) s R/E, which has the
  exact limits X -> 0 (I = 1/(c + q0)) and q0 -> 0 (I = 1/c, respiration only, never nan);
* for delta L > THIN, I = (delta L + log(E + (1-E) s R))/(delta L s), which only
  uses E = exp(-delta L) and so survives any X (E may underflow to 0).

The closed form is compiled once, in :mod:`pbrlab.models.kernels`; the array methods below are
served by it (:func:`pbrlab.models.fill.evaluate`: the flattened broadcast of X and q0 in SIMD
lanes, on all numba threads for large inputs), with the bits of the scalar
:func:`pbrlab.models.kernels.mu` at every entry.
Gauss-Legendre and ``scipy.integrate.quad`` paths of the same average are kept as
independent cross-checks (:meth:`TakacheModel.mean_oxygen_rate_quadrature`): they integrate
the local rate of eq. (4) over the two-flux profile of eq. (5) numerically.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import kernels, light
from .domain import as_state
from .packed import PackedModel
from .params import PlantParams

Array = NDArray[np.float64]


@dataclasses.dataclass(frozen=True, init=False)
class TakacheModel(PackedModel):
    """The photobioreactor plant of Section II: two-flux light, Takache kinetics.

    Parameters
    ----------
    params : PlantParams, optional
        Table 1 values by default.
    **overrides
        Field values of :class:`PlantParams` to change, each in its field's unit [see the metadata],
        e.g. ``TakacheModel(K=100.0)``.

    Examples
    --------
    >>> m = TakacheModel()
    >>> round(float(m.growth_rate(0.38, 600.0)), 6)  # kg m^-3 h^-1
    0.019759
    >>> m.specific_growth_rate([0.1, 0.2], 600.0).shape
    (2,)
    """

    PARAMS = PlantParams
    params: PlantParams

    def __init__(self, params: PlantParams | None = None, **overrides: float) -> None:
        super().__init__(params, **overrides)

    # -- light -------------------------------------------------------------------------
    def irradiance(self, z: ArrayLike, X: ArrayLike, q0: ArrayLike) -> Array:
        """Local irradiance G(z) [µmol m^-2 s^-1] at depth z [m]; see :func:`light.irradiance`.

        Parameters
        ----------
        z : array_like
            Depth [m], in [0, L].
        X : array_like
            Biomass concentration [kg m^-3], >= 0.
        q0 : array_like
            Incident light [µmol m^-2 s^-1], >= 0.
        """
        X, q0 = as_state(X, q0)
        z = np.asarray(z, dtype=float)
        if not np.all((z >= 0.0) & (z <= self.params.L)):
            raise ValueError(f"z must lie in [0, L] = [0, {self.params.L:g}] m")
        return light.irradiance(z, X, q0, self.params)

    def local_oxygen_rate(self, G: ArrayLike, q0: ArrayLike) -> Array:
        """J_O2 of eq. (4) [mol kg^-1 s^-1] at a local irradiance.

        Parameters
        ----------
        G : array_like
            Local irradiance [µmol m^-2 s^-1].
        q0 : array_like
            Incident light [µmol m^-2 s^-1]; sets the acclimated absorption Ea(q0).
        """
        p = self.params
        G = np.asarray(G, dtype=float)
        Ea, _ = light.optical_properties(q0, p)
        return p.rho_m * p.K / (p.K + G) * p.Phi * Ea * G - p.J_resp * p.K_R / (p.K_R + G)

    # -- depth averages ----------------------------------------------------------------
    def mean_oxygen_rate(self, X: ArrayLike, q0: ArrayLike) -> Array:
        """Depth-averaged <J_O2> of eq. (3), exact closed form [mol kg^-1 s^-1].

        Parameters
        ----------
        X : array_like
            Biomass concentration [kg m^-3], >= 0.
        q0 : array_like
            Incident light [µmol m^-2 s^-1], >= 0 (0 gives the respiration-only rate).

        Returns
        -------
        ndarray
            Shape ``broadcast(X, q0)``.
        """
        return self._evaluate(kernels.JO2, X, q0)

    def mean_oxygen_rate_quadrature(self, X: ArrayLike, q0: ArrayLike, method: str = "gauss",
                                    n: int = 64) -> Array:
        """<J_O2> by numerical quadrature over z [mol kg^-1 s^-1], for cross-checks.

        Parameters
        ----------
        X : array_like
            Biomass concentration [kg m^-3], >= 0.
        q0 : array_like
            Incident light [µmol m^-2 s^-1], >= 0.
        method : {"gauss", "quad"}
            ``"gauss"``: n-point Gauss-Legendre on [0, L], vectorized (memory ~ 8 n
            bytes per pair). ``"quad"``: ``scipy.integrate.quad`` per pair at
            epsrel 1e-13, epsabs 0 (slow; a reference).
        n : int
            Number of Gauss-Legendre nodes (a count).
        """
        X, q0 = as_state(X, q0)
        p = self.params
        X, q0 = np.broadcast_arrays(X, q0)
        if method == "gauss":
            if int(n) < 1:
                raise ValueError(f"n must be a positive integer, got {n!r}")
            nodes, weights = np.polynomial.legendre.leggauss(int(n))
            z = 0.5 * p.L * (nodes + 1.0)
            G = light.irradiance(z, X[..., None], q0[..., None], p)
            J = self.local_oxygen_rate(G, q0[..., None])
            return 0.5 * (J @ weights)
        if method == "quad":
            from scipy import integrate  # here: a reference path, and scipy.integrate is slow to import

            out = np.empty(X.shape)
            for idx in np.ndindex(X.shape):
                x, q = float(X[idx]), float(q0[idx])
                # The light is confined to a layer of depth ~1/delta near z = 0: give quad
                # break points at multiples of that scale so that it resolves the layer and its tail.
                kappa = float(light.two_flux_constants(q, p)[0])
                scales = np.array([0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0])
                pts = [float(z) for z in scales / max(x * kappa, 1e-300) if 0.0 < z < p.L]
                val, _ = integrate.quad(self._local_rate_at, 0.0, p.L, args=(x, q), epsabs=0.0,
                                        epsrel=1e-13, limit=500, points=pts or None)
                out[idx] = val / p.L
            return out
        raise ValueError(f"method must be 'gauss' or 'quad', got {method!r}")

    def _local_rate_at(self, z: float, X: float, q0: float) -> float:
        return float(self.local_oxygen_rate(light.irradiance(z, X, q0, self.params), q0))
