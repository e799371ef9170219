"""A reference that follows the optimal setpoint X*(q0(t)) as closely as the culture can.

Under a changing light the productivity-optimal concentration X*(q0) of
:func:`pbrlab.optimal_setpoint` moves (at noon it is some three times its night value),
but the culture cannot jump: with the pump at D_min it grows at most at its own
rate, with the pump at D_max it is diluted at most at D_max. The attainable
reference is the trajectory of the plant under the pump sequence that, on each sample
interval, brings X(t_k+1) as close as the bounds allow to X*(q0(t_k+1)):

    D_k = argmin over D_min <= D <= D_max of |X(t_k+1; X_k, D) - X*(q0(t_k+1))|.

X(t_k+1; X_k, D) is the plant's flow over the interval (the simulator's RK4 in ln X,
the same light), decreasing in D, so D_k is a bound or the root of a monotone
function (``scipy.optimize.brentq``). It is the closest tracking of X*(q0(t)) a
controller with perfect knowledge and no noise achieves, interval by interval (a
greedy choice, not the optimum of productivity over the day); a closed loop tracking
it is judged against it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import checks, config
from .control.base import Bounds
from .models import Q0_MAX, GrowthModel, TakacheModel
from .models.flow import flow
from .sampling import check_case, check_Ts, sampling_grid, stage_light
from .setpoint import optimal_setpoint

Array = NDArray[np.float64]


def check_bounds(bounds: object, name: str = "bounds") -> Bounds:
    """``bounds``, or the default pump bounds (``config`` ``loop.D_min``, ``loop.D_max``) for None;
    TypeError unless it is a :class:`~pbrlab.control.Bounds` (a tuple is refused: Bounds(D_min, D_max)).

    Parameters
    ----------
    bounds : Bounds, optional
        Pump bounds [h^-1].
    name : str
        The argument's name in the message.
    """
    if bounds is None:
        return Bounds(config.get("loop.D_min"), config.get("loop.D_max"))
    return checks.instance(name, bounds, Bounds, "a pbrlab.control.Bounds, e.g. Bounds(0.0, 0.5)")


def check_plant(plant: object, name: str = "plant") -> tuple[GrowthModel, NDArray[np.float64]]:
    """(plant, its packed parameters): Table 1 for None; TypeError unless a built-in model (the compiled step).

    Parameters
    ----------
    plant : TakacheModel or SimplifiedModel, optional
        The model.
    name : str
        The argument's name in the message.
    """
    plant = plant if plant is not None else TakacheModel()
    P = getattr(plant, "packed", None)
    if P is None:
        raise TypeError(f"{name} must be a TakacheModel or a SimplifiedModel (the compiled plant step), "
                        f"got {checks.show(plant)}")
    return plant, np.asarray(P, dtype=float)  # type: ignore[return-value]


def check_stages(q: ArrayLike, name: str = "light") -> NDArray[np.float64]:
    """The light at the RK4 stages [µmol m^-2 s^-1]; ValueError unless every value is finite, 0 to Q0_MAX.

    Parameters
    ----------
    q : array_like
        Stage lights, as :func:`pbrlab.sampling.stage_light` returns them.
    name : str
        Whose light it is, in the message.
    """
    return checks.reals(f"the light q0(t) of {name} (at its RK4 stages)", q, "µmol m^-2 s^-1", low=0.0, high=Q0_MAX)


@dataclass(frozen=True)
class AttainableReference:
    """The attainable reference of a scenario's light.

    Attributes
    ----------
    t : ndarray, shape (n+1,)
        Sampling instants [h].
    target : ndarray, shape (n+1,)
        X*(q0(t_k)) [kg m^-3].
    X : ndarray, shape (n+1,)
        The attainable trajectory [kg m^-3] (X[0] = the scenario's X0).
    D : ndarray, shape (n,)
        The pump sequence that produces it [h^-1].
    """

    t: Array
    target: Array
    X: Array
    D: Array

    @property
    def harvested(self) -> float:
        """Biomass taken out over the horizon, int D X dt [kg m^-3] (trapezoid, as the metrics)."""
        return float(np.sum(self.D * 0.5 * (self.X[1:] + self.X[:-1]) * np.diff(self.t)))


def attainable_reference(case: Any, plant: GrowthModel | None = None, Ts: float | None = None,
                         bounds: Bounds | None = None, n_sub: int | None = None) -> AttainableReference:
    """The trajectory closest to X*(q0(t)) the culture can follow (see the module docstring).

    Parameters
    ----------
    case : Scenario
        Its light, X0, horizon and steps are used (any reference is ignored); see :mod:`pbrlab.sampling`.
    plant : TakacheModel or SimplifiedModel, optional
        Default :class:`~pbrlab.TakacheModel` (Table 1); also gives X*(q0).
    Ts : float, optional
        Sampling period [h] (default ``config`` ``loop.Ts``).
    bounds : Bounds, optional
        Pump bounds [h^-1] (default ``config`` ``loop.D_min`` <= D <= ``loop.D_max``, 0 and 0.5).
    n_sub : int, optional
        RK4 substeps per interval (default as :func:`pbrlab.simulate.simulate`).

    Returns
    -------
    AttainableReference

    Raises
    ------
    TypeError
        On an argument of the wrong type (a string Ts, a tuple for bounds, ...).
    ValueError
        On a bad value, a light that is not finite or negative among them.
    """
    from scipy.optimize import brentq  # here: scipy.optimize costs 0.5-1 s to import (kept off simulate's start-up)

    check_case(case)
    plant, P = check_plant(plant)
    Ts = check_Ts(Ts)
    bounds = check_bounds(bounds)
    grid = sampling_grid(case, Ts, n_sub)
    t = grid.t
    stages = check_stages(stage_light(case.light, t[:-1], grid.Ts, grid.n_sub), "case")
    target = optimal_setpoint(plant, check_stages(np.asarray(case.light(t), dtype=float), "case"),
                              D_min=bounds.D_min, D_max=bounds.D_max).X
    X = np.empty(grid.n + 1)
    D = np.empty(grid.n)
    X[0] = case.X0
    for k in range(grid.n):
        q = stages[k]

        def miss(d: float, q=q, x0=X[k], goal=target[k + 1]) -> float:  # X(t_k+1; D) - X*(t_k+1)
            return flow(x0, d, q, grid.h, P) - goal

        if miss(bounds.D_min) <= 0.0:
            d = bounds.D_min
        elif miss(bounds.D_max) >= 0.0:
            d = bounds.D_max
        else:
            d = brentq(miss, bounds.D_min, bounds.D_max, xtol=1e-14, rtol=1e-13)
        D[k] = d
        X[k + 1] = flow(X[k], d, q, grid.h, P)
    return AttainableReference(t=t, target=target, X=X, D=D)
