"""The reference integration both simulators are held to: solve_ivp replaying a recorded ZOH input."""

import numpy as np
from scipy.integrate import solve_ivp

from pbrlab import TakacheModel
from pbrlab.scenarios import StepProfile


def replay_solve_ivp(sc, t: np.ndarray, D: np.ndarray, plant=None) -> np.ndarray:
    """X at the instants t of the plant under the held D[k] on [t_k, t_k+1), by DOP853 at rtol 1e-11.

    The light is taken from the profile directly: constant on each interval for a step profile
    (its value at the interval's midpoint, so the step at a sampling instant is seen after it),
    the continuous q0(t) otherwise.
    """
    plant = plant if plant is not None else TakacheModel()
    stepped = isinstance(sc.light, StepProfile)
    x, X = sc.X0, [sc.X0]
    for k in range(t.size - 1):
        t0, t1 = t[k], t[k + 1]
        q_mid = sc.light(0.5 * (t0 + t1))

        def f(s, x, d=D[k], q_mid=q_mid):
            return (plant.specific_growth_rate(x, q_mid if stepped else sc.light(s)) - d) * x

        x = solve_ivp(f, (t0, t1), [x], method="DOP853", rtol=1e-11, atol=1e-14).y[0, -1]
        X.append(x)
    return np.array(X)
