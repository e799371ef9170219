"""Simulated experiments: what the simulator's plant records under given inputs (for tests, benchmarks, designs).

The plant is :class:`pbrlab.simulate.PlantStepper`: the simulator's grid, RK4 step and noise stream
(y = X (1 + noise eps), eps from the seed), run open loop with D and q0 held over each interval.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .. import checks, config
from ..control import Bounds
from ..models import GrowthModel
from ..scenarios import Scenario, StepProfile
from ..simulate import PlantStepper
from .experiment import MAX_SAMPLES, Experiment


def held_light(q0: ArrayLike, Ts: float) -> StepProfile:
    """The light q0_k held over [k Ts, (k+1) Ts) as a step profile (steps only where it changes).

    Parameters
    ----------
    q0 : array_like, shape (n,)
        Light of each interval [µmol m^-2 s^-1].
    Ts : float
        Sampling period [h], > 0.
    """
    q0 = checks.reals("q0", q0, "µmol m^-2 s^-1", low=0.0, max_size=MAX_SAMPLES)
    Ts = checks.positive("Ts", Ts, "h")
    change = np.flatnonzero(np.diff(q0) != 0.0) + 1
    return StepProfile(tuple(q0[np.concatenate([[0], change])]), tuple(change * Ts))


def simulated_experiment(D: ArrayLike, q0: ArrayLike, X0: float, *, plant: GrowthModel | None = None,
                         Ts: float | None = None, noise: float | None = None, seed: int | None = None,
                         n_sub: int | None = None, name: str = "simulated") -> Experiment:
    """The experiment the simulator's plant gives under D and q0 held over each interval, open loop.

    Parameters
    ----------
    D : array_like, shape (n,)
        Dilution rate of each interval [h^-1], >= 0.
    q0 : array_like, shape (n,)
        Light of each interval [µmol m^-2 s^-1].
    X0 : float
        Initial biomass [kg m^-3], > 0.
    plant : TakacheModel or SimplifiedModel, optional
        The plant (default Table 1).
    Ts : float, optional
        Sampling period [h] (default ``config`` ``loop.Ts``).
    noise : float, optional
        Measurement noise, a fraction of X (default ``config`` ``loop.noise``).
    seed : int, optional
        Seed of the noise stream, dimensionless (default ``config`` ``loop.seed``).
    n_sub : int, optional
        RK4 substeps per interval (a count; default the simulator's).
    name : str
        The experiment's name.

    Returns
    -------
    Experiment
        y, the inputs, and the true X.
    """
    Ts = checks.positive("Ts", config.get("loop.Ts", Ts), "h")
    D = checks.reals("D", D, "h^-1", low=0.0, max_size=MAX_SAMPLES)
    q0 = checks.reals("q0", q0, "µmol m^-2 s^-1", low=0.0, shape=D.shape)
    if D.ndim != 1 or D.size < 1:
        raise ValueError(f"D must be a 1-d array of at least one interval, got shape {D.shape}")
    X0 = checks.positive("X0", X0, "kg m^-3")
    n = D.size
    case = Scenario("experiment", 1, held_light(q0, Ts), StepProfile((X0,)), X0=X0, duration=n * Ts)
    plant_ = PlantStepper(case, plant=plant, noise=noise, seed=seed, Ts=Ts, n_sub=n_sub,
                          bounds=Bounds(0.0, max(float(D.max()), 0.0) + 1.0))
    X, y = np.empty(n + 1), np.empty(n + 1)
    for k in range(n + 1):
        X[k], y[k] = plant_.X, float(plant_.y[0])
        if k < n:
            plant_.advance(float(D[k]))
    return Experiment(0.0, Ts, y, D, q0, name=name, X=X)


__all__ = ["held_light", "simulated_experiment"]
