"""The dynamic optimum of productivity: optimal pump policies on a scenario's light (CasADi, IPOPT).

:func:`make_problem` states one of three problems (net production, harvest with X(T) >= X(0), the
periodic 24 h regime) on the simulator's grid and RK4 scheme; :func:`solve` solves it by direct
multiple shooting with IPOPT and exact derivatives, :func:`solve_adjoint` by an independent single
shooting with an adjoint gradient and L-BFGS-B; :func:`compare` sets the optimum beside the
bound int P*(q0(t)) dt, the greedy follower of X*(q0(t)) and constant setpoints. :class:`Playback`
replays a policy through :func:`pbrlab.simulate`. :class:`EconomicMPC` re-solves the net-production
problem over a receding horizon from the state and growth bias estimated by :class:`BiasEKF`.
:func:`solve_light` finds the optimum of net value over the pump and the LED's light (:mod:`.light`), and
``EconomicMPC(..., led=...)`` is the MPC over both (:class:`LightMPC`).
"""

from .adjoint import solve as solve_adjoint
from .compare import Comparison, compare, evaluate, hold
from .estimator import BiasEKF
from .light import LightPlan, solve_light
from .light_mpc import LightMPC
from .mpc import EconomicMPC
from .problem import OBJECTIVES, Optimum, Playback, Problem, make_problem
from .shooting import solve

__all__ = ["OBJECTIVES", "BiasEKF", "Comparison", "EconomicMPC", "LightMPC", "LightPlan", "Optimum", "Playback",
           "Problem", "compare", "evaluate", "hold", "make_problem", "solve", "solve_adjoint", "solve_light"]
