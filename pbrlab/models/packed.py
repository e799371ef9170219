"""What the two growth models share: their parameters, the packed vector the compiled kernels take, the rates."""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import fill, kernels
from .params import PlantParams, SimplifiedParams

Array = NDArray[np.float64]


class PackedModel:
    """A growth model served by :mod:`pbrlab.models.kernels`: ``params``, their packed vector and mu, r_X.

    Subclasses are frozen dataclasses with one field, ``params``, of the type :attr:`PARAMS`.
    """

    PARAMS: ClassVar[type[PlantParams] | type[SimplifiedParams]]
    params: PlantParams | SimplifiedParams
    _packed: np.ndarray  # set by __init__ (not a dataclass field: this base is no dataclass)

    def __init__(self, params: PlantParams | SimplifiedParams | None = None, **overrides: float) -> None:
        p = params if params is not None else self.PARAMS()
        if overrides:
            p = dataclasses.replace(cast(Any, p), **overrides)  # either dataclass: its own fields
        object.__setattr__(self, "params", p)
        object.__setattr__(self, "_packed", kernels.pack(p))

    @property
    def packed(self) -> np.ndarray:
        """The parameters as the compiled kernels take them (:func:`pbrlab.models.kernels.pack`)."""
        return self._packed

    def _evaluate(self, what: int, X: ArrayLike, q0: ArrayLike) -> Array:
        return fill.evaluate(what, X, q0, self._packed)  # checks the domain as it goes (as_state's errors)

    def specific_growth_rate(self, X: ArrayLike, q0: ArrayLike) -> Array:
        """mu = r_X / X [h^-1], finite at X = 0 (the limit of a thin culture).

        Parameters
        ----------
        X : array_like
            Biomass concentration [kg m^-3], >= 0.
        q0 : array_like
            Incident light [µmol m^-2 s^-1], >= 0.

        Returns
        -------
        ndarray
            mu, shape ``broadcast(X, q0)``.
        """
        return self._evaluate(kernels.MU, X, q0)

    def growth_rate(self, X: ArrayLike, q0: ArrayLike) -> Array:
        """Volumetric growth rate r_X [kg m^-3 h^-1] (eq. 2 of the plant, eq. 12 of the simplified model).

        Parameters
        ----------
        X : array_like
            Biomass concentration [kg m^-3], >= 0.
        q0 : array_like
            Incident light [µmol m^-2 s^-1], >= 0.

        Returns
        -------
        ndarray
            r_X, shape ``broadcast(X, q0)``. Negative where respiration wins.
        """
        return self._evaluate(kernels.RATE, X, q0)
