"""The control-design model: Haldane kinetics on Beer-Lambert mean light (eqs. 12-13, Table 2).

r_X(X) = [mu0 G_bar / (K_I + G_bar + G_bar^2/K_II) - mu_r] X
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import light
from .domain import as_state
from .params import SimplifiedParams

Array = NDArray[np.float64]


@dataclasses.dataclass(frozen=True, init=False)
class SimplifiedModel:
    """The simplified growth model the model-based controller is built on.

    Parameters
    ----------
    params : SimplifiedParams, optional
        Table 2 values by default.
    **overrides
        Fields of :class:`SimplifiedParams` to change, e.g. ``SimplifiedModel(mu0=0.21)``.
    """

    params: SimplifiedParams

    def __init__(self, params: SimplifiedParams | None = None, **overrides: float) -> None:
        p = params if params is not None else SimplifiedParams()
        if overrides:
            p = dataclasses.replace(p, **overrides)
        object.__setattr__(self, "params", p)

    def mean_light(self, X: ArrayLike, q0: ArrayLike) -> Array:
        """G_bar of eq. (13) [µmol m^-2 s^-1], exact; X [kg m^-3], q0 [µmol m^-2 s^-1]."""
        X, q0 = as_state(X, q0)
        return light.mean_light_beer_lambert(X, q0, self.params)

    def specific_growth_rate(self, X: ArrayLike, q0: ArrayLike) -> Array:
        """mu = r_X / X [h^-1] for X [kg m^-3] >= 0 and q0 [µmol m^-2 s^-1] >= 0."""
        p = self.params
        G = self.mean_light(X, q0)
        return p.mu0 * G / (p.K_I + G + G * G / p.K_II) - p.mu_r

    def growth_rate(self, X: ArrayLike, q0: ArrayLike) -> Array:
        """Volumetric growth rate r_X of eq. (12) [kg m^-3 h^-1], broadcasting over X and q0."""
        X, q0 = as_state(X, q0)
        return self.specific_growth_rate(X, q0) * X
