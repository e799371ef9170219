"""What the reactor does: light, kinetics and parameters (no control, no I/O)."""

from typing import Protocol

from numpy.typing import ArrayLike, NDArray

from .domain import Q0_MAX, X_MAX
from .params import SECONDS_PER_HOUR, PlantParams, SimplifiedParams
from .simplified import SimplifiedModel
from .takache import TakacheModel


class GrowthModel(Protocol):
    """Anything with a specific and a volumetric growth rate of (X, q0)."""

    def specific_growth_rate(self, X: ArrayLike, q0: ArrayLike) -> NDArray:
        """mu [h^-1] at (X, q0).

        Parameters
        ----------
        X : array_like
            Biomass concentration [kg m^-3], >= 0.
        q0 : array_like
            Incident light [µmol m^-2 s^-1], >= 0.
        """

    def growth_rate(self, X: ArrayLike, q0: ArrayLike) -> NDArray:
        """r_X [kg m^-3 h^-1] at (X, q0).

        Parameters
        ----------
        X : array_like
            Biomass concentration [kg m^-3], >= 0.
        q0 : array_like
            Incident light [µmol m^-2 s^-1], >= 0.
        """


__all__ = ["GrowthModel", "PlantParams", "SimplifiedModel", "SimplifiedParams", "TakacheModel",
           "SECONDS_PER_HOUR", "Q0_MAX", "X_MAX"]
