"""The control-design model: Haldane kinetics on Beer-Lambert mean light (eqs. 12-13, Table 2).

r_X(X) = [mu0 G_bar / (K_I + G_bar + G_bar^2/K_II) - mu_r] X
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import kernels
from .packed import PackedModel
from .params import SimplifiedParams

Array = NDArray[np.float64]


@dataclasses.dataclass(frozen=True, init=False)
class SimplifiedModel(PackedModel):
    """The simplified growth model the model-based controller is built on.

    Parameters
    ----------
    params : SimplifiedParams, optional
        Table 2 values by default.
    **overrides
        Fields of :class:`SimplifiedParams` to change, each in its field's unit [see the metadata],
        e.g. ``SimplifiedModel(mu0=0.21)``.
    """

    PARAMS = SimplifiedParams
    params: SimplifiedParams

    def __init__(self, params: SimplifiedParams | None = None, **overrides: float) -> None:
        super().__init__(params, **overrides)

    @property
    def k(self) -> float:
        """Extinction per unit biomass k = (1 + alpha_hat) Ea_hat / (2 alpha_hat) [m^2 kg^-1] of eq. (13)."""
        return float(self._packed[kernels.M_K])

    def mean_light(self, X: ArrayLike, q0: ArrayLike) -> Array:
        """G_bar of eq. (13) [µmol m^-2 s^-1], exact.

        Parameters
        ----------
        X : array_like
            Biomass concentration [kg m^-3], >= 0.
        q0 : array_like
            Incident light [µmol m^-2 s^-1], >= 0.
        """
        return self._evaluate(kernels.GBAR, X, q0)
