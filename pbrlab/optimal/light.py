"""The dynamic optimum of net value over the pump and the LED: two inputs, one NLP (CasADi, IPOPT).

On the grid of a :class:`~pbrlab.optimal.problem.Problem` (the simulator's samples, RK4 substeps and stage
lights of the scenario, which is now the *ambient* light q_amb), the decisions are D_k [h^-1] and the LED's
light q_led,k [µmol m^-2 s^-1], both held over [t_k, t_k+1) (zero-order hold, as the engine applies them).
The culture sees q0 = q_amb + q_led at every RK4 stage of the interval, and the plant advances by the
simulator's RK4 in ln X (:func:`pbrlab.optimal.shooting.interval_function`, the rate of
:mod:`pbrlab.optimal.rate` with the stage light as an input). The value, per m^2 of lit face [cu m^-2], is

    V = p_X L J - sum_k c(q_led,k) Ts

with J [kg m^-3] the problem's objective (``"net"``: H + X(T) - X(0); ``"harvest"``: H with X(T) >= X(0);
``"periodic"``: H over one period with X(T) = X(0)), L the depth [m], p_X the biomass price and
c(q) = :meth:`pbrlab.light_value.Prices.light_cost` [cu m^-2 h^-1] (linear in q: the NLP uses its slope,
``light_cost(1)``). Constraints: the LED's range q_min <= q_led,k <= q_max and its rate limit
|q_led,k - q_led,k-1| <= rate Ts (from ``q_init`` before the first sample; cyclic on ``"periodic"``) of a
:class:`pbrlab.control.LightBounds`. Without light control (``hold``): the LED held at a given constant
(0: no LED), or at its best constant (one decision for the whole run, set before it starts: no rate
limit).

Its steady-state limit is :func:`pbrlab.light_value.optimal_light` (a test holds the periodic optimum on a
constant ambient light to it).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import checks
from ..control import LightBounds
from ..light_value import Prices
from ..models import Q0_MAX
from ..sampling import MAX_SAMPLES
from .problem import MAX_ITER, Problem, check_guess, check_policy, check_problem
from .shooting import forward, interval_function, run_ipopt, xi_bounds
from .shooting import solve as solve_D

Array = NDArray[np.float64]
BEST = "best"
"""``hold=BEST``: the LED held at its best constant light."""


def check_led(led: object) -> LightBounds:
    """``led`` itself, or ``LightBounds()`` (the ``config`` defaults) for None; TypeError otherwise."""
    return LightBounds() if led is None else checks.instance("led", led, LightBounds, "a pbrlab.control.LightBounds")


def check_prices(prices: object) -> Prices:
    """``prices`` itself, or ``Prices()`` (the ``config`` defaults) for None; TypeError otherwise."""
    return Prices() if prices is None else checks.instance("prices", prices, Prices, "a pbrlab.light_value.Prices")


def depth_of(P: np.ndarray) -> float:
    """The reactor's depth L [m] of a packed model (the m^3 of culture behind one m^2 of lit face).

    Parameters
    ----------
    P : ndarray
        Packed plant or simplified model (:func:`pbrlab.models.kernels.pack`).
    """
    from ..models import kernels as K

    return float(P[K.P_L] if P[0] == K.TAKACHE else P[K.M_L])


@dataclass(frozen=True)
class LightPlan:
    """The optimum of a :class:`Problem` over (D, q_led), or over D with the LED held.

    Attributes
    ----------
    objective : str
        The problem's objective.
    hold : str
        ``"free"`` (light control), ``"best"`` (the best constant), ``"fixed"`` (the given constant) or
        ``"replay"`` (a given policy, :func:`value_of`).
    t : ndarray, shape (n+1,)
        Sampling instants [h].
    D : ndarray, shape (n,)
        Dilution rate held over [t_k, t_k+1) [h^-1].
    q_led : ndarray, shape (n,)
        LED light held over [t_k, t_k+1) [µmol m^-2 s^-1].
    X : ndarray, shape (n+1,)
        Biomass at the samples [kg m^-3].
    harvested : float
        H = int D X dt by the RK4 quadrature [kg m^-3].
    production : float
        The problem's J [kg m^-3] (net production, harvest, or the harvest of one period).
    biomass_value, light_cost, value : float
        p_X L J, sum_k c(q_led,k) Ts and their difference [cu m^-2 of lit face].
    energy : float
        The LEDs' electricity [kWh m^-2].
    status, method : str
        IPOPT's return status; what solved it.
    iterations : int
        Solver iterations (a count).
    solve_time : float
        Wall-clock time of the solve [s].
    """

    objective: str
    hold: str
    t: Array
    D: Array
    q_led: Array
    X: Array
    harvested: float
    production: float
    biomass_value: float
    light_cost: float
    value: float
    energy: float
    status: str
    method: str
    iterations: int
    solve_time: float

    @property
    def horizon(self) -> float:
        """Length of the horizon [h]."""
        return float(self.t[-1] - self.t[0])

    @property
    def per_hour(self) -> float:
        """Net value per hour [cu m^-2 h^-1] (on ``"periodic"``, that of the regime)."""
        return self.value / self.horizon

    @property
    def q_led_mean(self) -> float:
        """Mean LED light over the horizon [µmol m^-2 s^-1]."""
        return float(np.mean(self.q_led))


def check_lit(problem: Problem, name: str, q_max: float) -> None:
    """ValueError (naming ``name``) unless the ambient light of ``problem`` plus an LED light up to ``q_max``
    [µmol m^-2 s^-1] stays within the model's range, <= :data:`pbrlab.models.Q0_MAX` at every RK4 stage.

    Parameters
    ----------
    problem : Problem
        Grid, ambient light and plant.
    name : str
        The argument's name in the message.
    q_max : float
        The most LED light [µmol m^-2 s^-1].
    """
    amb = float(np.max(problem.q_stage))
    if not amb + q_max <= Q0_MAX:
        raise ValueError(f"{name} = {q_max:g} µmol m^-2 s^-1 is not allowed: the ambient light (up to {amb:g}) plus "
                         f"the LED's must stay <= Q0_MAX = {Q0_MAX:g} µmol m^-2 s^-1 (the model's range), i.e. "
                         f"{name} <= {Q0_MAX - amb:g}")


def lit(problem: Problem, q_led: ArrayLike) -> Problem:
    """``problem`` with the LED's light added to every RK4 stage of each interval (q0 = q_amb + q_led).

    Parameters
    ----------
    problem : Problem
        Grid, ambient light and plant.
    q_led : float or array_like, shape (n,)
        LED light held over each interval [µmol m^-2 s^-1], >= 0, the ambient plus it <= ``Q0_MAX``
        (:func:`check_lit`; a number: the same on every interval).
    """
    check_problem(problem)
    q = checks.reals("q_led", q_led, "µmol m^-2 s^-1", low=0.0, max_size=MAX_SAMPLES).ravel()
    if q.size:
        check_lit(problem, "q_led", float(q.max()))
    if q.size not in (1, problem.n):
        raise ValueError(f"q_led must be one LED light or one per interval, shape ({problem.n},) "
                         f"[µmol m^-2 s^-1], got {q.size} values")
    q = np.broadcast_to(q, (problem.n,))
    return dataclasses.replace(problem, q_stage=problem.q_stage + q[:, None])


def replay(problem: Problem, D: ArrayLike, q_led: ArrayLike, X0: float | None = None) -> Array:
    """X at the samples [kg m^-3] under the held D [h^-1] and q_led [µmol m^-2 s^-1], by the compiled flow.

    The simulator's step (:func:`pbrlab.models.flow.flow`) on the summed stage light q_amb + q_led.

    Parameters
    ----------
    problem : Problem
        Grid, ambient light and plant.
    D : array_like, shape (n,)
        Dilution rates [h^-1].
    q_led : array_like, shape (n,)
        LED light [µmol m^-2 s^-1], >= 0.
    X0 : float, optional
        Initial biomass [kg m^-3] (default the problem's).
    """
    return forward(lit(problem, q_led), D, X0)


def value_of(problem: Problem, D: ArrayLike, q_led: ArrayLike, prices: Prices | None = None,
             X0: float | None = None) -> LightPlan:
    """The value of a policy (D_k, q_led,k) on ``problem``: its states and harvest by the RK4 replay.

    The harvest is the RK4 quadrature of :func:`pbrlab.optimal.evaluate` on the summed stage light, as the
    optimum's; e.g. the inputs a closed loop applied (its ``Trajectory.D``, ``Trajectory.q_led``).

    Parameters
    ----------
    problem : Problem
        Grid, ambient light and plant.
    D : array_like, shape (n,)
        Dilution rates [h^-1], within the problem's bounds.
    q_led : array_like, shape (n,)
        LED light [µmol m^-2 s^-1], >= 0.
    prices : Prices, optional
        Prices and LED efficiency (default ``Prices()``).
    X0 : float, optional
        Initial biomass [kg m^-3] (default the problem's).

    Returns
    -------
    LightPlan
        ``hold`` and ``status`` ``"replay"``.
    """
    from .compare import evaluate

    prices = check_prices(prices)
    D = check_policy(problem, D)
    shone = lit(problem, q_led)  # checks q_led
    q = np.broadcast_to(np.asarray(q_led, dtype=float).ravel(), (problem.n,)).copy()
    X, H = evaluate(shone, D, X0)
    return _plan(problem, "replay", D, q, X, H, prices, status="replay",
                 method="RK4 replay", iterations=0, solve_time=0.0)


def _settings(tol: float, constr_tol: float, max_iter: int) -> dict[str, Any]:
    tol = checks.positive("tol", tol)
    constr_tol = checks.positive("constr_tol", constr_tol, "ln kg m^-3")
    max_iter = checks.integer("max_iter", max_iter, low=1, high=MAX_ITER)
    return {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": tol,
            "ipopt.acceptable_tol": 10.0 * tol, "ipopt.constr_viol_tol": constr_tol,
            "ipopt.acceptable_constr_viol_tol": constr_tol, "ipopt.max_iter": max_iter,
            "ipopt.hessian_approximation": "exact"}


def _plan(problem: Problem, hold: str, D: Array, q: Array, X: Array, H: float, prices: Prices,
          **info: Any) -> LightPlan:
    """The :class:`LightPlan` of a policy and its states: the value from J, the depth and the light cost."""
    J = H + float(X[-1] - X[0]) if problem.objective == "net" else H
    gain = prices.biomass * depth_of(problem.P) * J
    cost = float(np.sum(prices.light_cost(q))) * problem.Ts
    energy = float(np.sum(prices.power(q))) * problem.Ts * 1e-3
    return LightPlan(objective=problem.objective, hold=hold, t=problem.t.copy(), D=D.copy(), q_led=q.copy(),
                     X=X.copy(), harvested=float(H), production=float(J), biomass_value=float(gain),
                     light_cost=cost, value=float(gain - cost), energy=energy, **info)


def solve_light(problem: Problem, led: LightBounds | None = None, prices: Prices | None = None, *,
                hold: float | str | None = None, D0: ArrayLike | None = None, q_led0: ArrayLike | None = None,
                tol: float = 1e-10, constr_tol: float = 1e-13, max_iter: int = 3000) -> LightPlan:
    """The optimum of net value over (D_k, q_led,k) on ``problem``'s ambient light (module docstring).

    Parameters
    ----------
    problem : Problem
        From :func:`pbrlab.optimal.make_problem` on the scenario of the *ambient* light (``led``: none).
    led : LightBounds, optional
        The LED's range [µmol m^-2 s^-1], rate limit [µmol m^-2 s^-1 h^-1] and light before the first
        sample (default ``LightBounds()``: ``config`` ``light.*``).
    prices : Prices, optional
        Biomass and electricity prices and the LEDs' efficiency (default ``Prices()``).
    hold : float or "best", optional
        None: light control. A number [µmol m^-2 s^-1], >= 0: the LED held there (0: no LED; it need not lie
        in the LED's range). ``"best"``: held at its best constant within the range.
    D0 : array_like, optional
        First guess of D, shape (n,) [h^-1] (default D_min + 0.2 (D_max - D_min)).
    q_led0 : array_like, optional
        First guess of q_led, shape (n,) [µmol m^-2 s^-1] (default the middle of the range).
    tol : float
        IPOPT's optimality tolerance (dimensionless, > 0), as :func:`pbrlab.optimal.solve`.
    constr_tol : float
        IPOPT's tolerance on the defects of ln X [ln kg m^-3], > 0.
    max_iter : int
        Most IPOPT iterations (a count).

    Returns
    -------
    LightPlan

    Raises
    ------
    TypeError
        On an argument of the wrong type.
    ValueError
        On a bad setting or guess; where the ambient light plus the LED's q_max (or the held number) exceeds
        ``Q0_MAX`` (:func:`check_lit`); with a held number, as :func:`pbrlab.optimal.solve`.
    RuntimeError
        When IPOPT does not converge (one line with its status).
    """
    check_problem(problem)
    led, prices = check_led(led), check_prices(prices)
    opts = _settings(tol, constr_tol, max_iter)
    if hold is not None and not isinstance(hold, str):
        q_fixed = checks.real("hold", hold, "µmol m^-2 s^-1", low=0.0)
        check_lit(problem, "hold", q_fixed)
        o = solve_D(lit(problem, q_fixed), D0, tol=tol, constr_tol=constr_tol, max_iter=max_iter)
        return _plan(problem, "fixed", o.D, np.full(problem.n, q_fixed), o.X, o.harvested, prices, status=o.status,
                     method=o.method, iterations=o.iterations, solve_time=o.solve_time)
    if hold is not None:
        checks.choice("hold", hold, (BEST,))
    check_lit(problem, "led.q_max", led.q_max)
    return _solve(problem, led, prices, hold or "free", check_guess(problem, D0), q_led0, opts)


def _guess_light(problem: Problem, led: LightBounds, q_led0: ArrayLike | None) -> Array:
    if q_led0 is None:
        return np.full(problem.n, 0.5 * (led.q_min + led.q_max))
    q = checks.reals("q_led0", q_led0, "µmol m^-2 s^-1", max_size=MAX_SAMPLES).ravel()
    if q.size != problem.n:
        raise ValueError(f"q_led0 must hold {problem.n} finite LED lights [µmol m^-2 s^-1], got {q.size}")
    return np.clip(q, led.q_min, led.q_max)


def _solve(problem: Problem, led: LightBounds, prices: Prices, hold: str, D0: Array, q_led0: ArrayLike | None,
           opts: dict[str, Any]) -> LightPlan:
    n, obj = problem.n, problem.objective
    n_sub = (problem.q_stage.shape[1] - 1) // 2
    nq = 2 * n_sub + 1
    Phi = interval_function(problem.P, n_sub, problem.h).map(n)
    qg = _guess_light(problem, led, q_led0)
    m = n if hold == "free" else 1
    xi, D, q = ca.MX.sym("xi", n + 1), ca.MX.sym("D", n), ca.MX.sym("q", m)
    q_row = q.T if m == n else ca.repmat(q, 1, n)
    Q = ca.DM(problem.q_stage.T) + ca.repmat(q_row, nq, 1)
    ends, area = Phi(xi[:n].T, D.T, Q)
    X = ca.exp(xi)
    H = ca.dot(D, area.T)
    J = H + X[n] - X[0] if obj == "net" else H
    scale = prices.biomass * depth_of(problem.P)
    slope = float(prices.light_cost(1.0)) * problem.Ts * (n / m)  # cu m^-2 per µmol m^-2 s^-1 of each decision
    V = J - ca.sum1(q) * (slope / scale) if scale > 0 else scale * J - ca.sum1(q) * slope
    g, lbg, ubg = [xi[1:] - ends.T], [0.0] * n, [0.0] * n
    if obj == "harvest":
        g.append(xi[n] - math.log(problem.X0))
        lbg, ubg = [*lbg, 0.0], [*ubg, math.inf]
    elif obj == "periodic":
        g.append(xi[n] - xi[0])
        lbg, ubg = [*lbg, 0.0], [*ubg, 0.0]
    step = led.rate * problem.Ts
    if hold == "free":
        first = q[0] - (q[n - 1] if obj == "periodic" else led.q_init)
        g.append(ca.vertcat(first, q[1:] - q[: n - 1]))
        lbg, ubg = [*lbg, *([-step] * n)], [*ubg, *([step] * n)]
        qg = np.clip(qg, *_reachable(led, step, n, obj))
    else:
        qg = qg[:1]
    solver = ca.nlpsol("optimum_light", "ipopt", {"x": ca.vertcat(xi, D, q), "f": -V, "g": ca.vertcat(*g)}, opts)
    lo_xi, hi_xi = xi_bounds(problem, obj)
    Xg = np.maximum(replay(problem, D0, np.broadcast_to(qg, (n,)) if m == 1 else qg), 1e-6)
    w0 = np.concatenate([np.clip(np.log(Xg), lo_xi, hi_xi), D0, qg])
    lbx = np.concatenate([lo_xi, np.full(n, problem.D_min), np.full(m, led.q_min)])
    ubx = np.concatenate([hi_xi, np.full(n, problem.D_max), np.full(m, led.q_max)])
    w, status, iterations, elapsed = run_ipopt(solver, w0, lbx, ubx, lbg, ubg, f"the {obj} problem over (D, q_led) "
                                               f"on {problem.scenario or 'this light'}")
    Xo = np.exp(w[: n + 1])
    Do = np.clip(w[n + 1: 2 * n + 1], problem.D_min, problem.D_max)
    qo = np.broadcast_to(np.clip(w[2 * n + 1:], led.q_min, led.q_max), (n,)).copy()
    Qo = problem.q_stage.T + qo[None, :]
    Hq = float(np.dot(Do, np.array(Phi(np.log(Xo[:n])[None, :], Do[None, :], Qo)[1]).ravel()))
    return _plan(problem, hold, Do, qo, Xo, Hq, prices, status=status, method="multiple shooting, IPOPT",
                 iterations=iterations, solve_time=elapsed)


def _reachable(led: LightBounds, step: float, n: int, objective: str) -> tuple[Array, Array]:
    """The lights the LED can reach at each sample from q_init under its rate limit [µmol m^-2 s^-1]."""
    if objective == "periodic":
        return np.full(n, led.q_min), np.full(n, led.q_max)
    k = np.arange(1, n + 1)
    return (np.maximum(led.q_min, led.q_init - step * k), np.minimum(led.q_max, led.q_init + step * k))


__all__ = ["BEST", "LightPlan", "check_led", "check_lit", "check_prices", "depth_of", "lit", "replay", "solve_light",
           "value_of"]
