"""The reference integration the simulators are held to: solve_ivp replaying a recorded ZOH input."""

import numpy as np
from scipy.integrate import solve_ivp

from pbrlab import TakacheModel
from pbrlab.models import SECONDS_PER_HOUR
from pbrlab.scenarios import StepProfile


class QuadratureRate:
    """The plant's mu [h^-1] from Gauss-Legendre quadrature of eq. (4) over depth, not the closed form.

    ``TakacheModel.mean_oxygen_rate_quadrature`` (n nodes over [0, L] of the two-flux light and
    the local rate J_O2) times M_x / nu_O2-X per hour, eq. (2): within 1e-12 of the exact depth
    average for the cultures of the scenarios (X up to a few kg m^-3).
    """

    def __init__(self, plant: TakacheModel | None = None, n: int = 64) -> None:
        self.plant = plant if plant is not None else TakacheModel()
        self.n = n

    def specific_growth_rate(self, X, q0) -> np.ndarray:
        p = self.plant.params
        J = self.plant.mean_oxygen_rate_quadrature(X, q0, method="gauss", n=self.n)
        return J * (p.M_x / p.nu_O2X * SECONDS_PER_HOUR)


def replay_interval(sc, x0: float, t0: float, t1: float, D: float, plant=None) -> float:
    """X(t1) [kg m^-3] from X(t0) = x0 under the held D [h^-1], by DOP853 at rtol 1e-11.

    The light is taken from the profile directly: constant on the interval for a step profile
    (its value at the midpoint, so a step at a sampling instant is seen after it), the
    continuous q0(t) otherwise. ``plant`` is anything with ``specific_growth_rate(X, q0)``
    (default :class:`~pbrlab.TakacheModel`).
    """
    plant = plant if plant is not None else TakacheModel()
    stepped = isinstance(sc.light, StepProfile)
    q_mid = sc.light(0.5 * (t0 + t1))

    def f(s, x):
        return (plant.specific_growth_rate(x, q_mid if stepped else sc.light(s)) - D) * x

    return float(solve_ivp(f, (t0, t1), [x0], method="DOP853", rtol=1e-11, atol=1e-14).y[0, -1])


def replay_solve_ivp(sc, t: np.ndarray, D: np.ndarray, plant=None) -> np.ndarray:
    """X at the instants t of the plant from sc.X0 under the held D[k] on [t_k, t_k+1) (see replay_interval)."""
    x, X = sc.X0, [sc.X0]
    for k in range(t.size - 1):
        x = replay_interval(sc, x, t[k], t[k + 1], D[k], plant)
        X.append(x)
    return np.array(X)
