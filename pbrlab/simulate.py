"""The sampled-data closed loop: plant between samples, ZOH, measurement noise, bounds.

At each sampling instant t_k = k Ts the controller receives y_k = X(t_k) (1 + s eps_k),
eps_k standard normal (s = ``noise``, the standard deviation as a fraction of X), the
measured light q0(t_k) and the reference; the D it returns is clipped to the actuator
bounds and held over [t_k, t_k+1), while the plant dX/dt = r_X(X, q0(t)) - D X is
integrated with the light a known function of continuous time.

Accuracy
--------
Between samples the plant is integrated with the classical 4th-order Runge-Kutta
scheme in the log coordinate xi = ln X (:func:`pbrlab.models.flow.advance`), on ``n_sub``
equal substeps of each interval (default, :func:`pbrlab.sampling.sampling_grid`: substeps of
at most H_MAX_STEP = 0.1 h under piecewise-constant light, and H_MAX = 0.05 h under light
that varies within an interval). In xi the balance reads
dxi/dt = mu(X, q0) - D: the held D is a constant term that RK4 integrates exactly, so
the step error comes from mu(X) alone, whose stiffness |X dmu/dX| is about 0.1 h^-1
whatever the pump does; X also stays positive by construction. The global error on X
is about 1e-10 relative for the paper's cases (2e-9 measured over the 50 h of the
attainable daylight reference); a test holds it to
``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-11) at 1e-8. The default substeps are
sized for growth rates of the Table 1 plant's order (mu up to ~0.2 h^-1); for much
faster kinetics (e.g. Phi five times larger) pass a larger ``n_sub``. Steps of the
light or of the reference must fall on sampling instants (checked): the light is
evaluated on the open sample interval, so such a step is seen exactly, and RK4 never
straddles a discontinuity.

One engine
----------
The built-in controllers (:class:`~pbrlab.control.LinearizingController` on a built-in
model, :class:`~pbrlab.control.ModelFreeController`, :class:`~pbrlab.control.PIController`)
run in the compiled loop of :mod:`pbrlab.loop`, as a batch of one (or of N for
:func:`simulate_many`): the very code of :func:`pbrlab.batch.simulate_batch`. Any other
controller (a user's own) is stepped from Python, while the plant advances with the same
compiled step; the two paths give identical trajectories.

Randomness
----------
Run i draws its whole noise sequence up front, ``numpy.random.default_rng(seed_i)
.standard_normal(n + 1)``: one seed always means one noise stream, whatever else runs
beside it, and the same seed gives identical arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from . import loop
from .control import Bounds, Controller, LinearizingController, ModelFreeController, PIController, Sample
from .control.base import clip
from .metrics import NFIG, NRUN, WASHOUT_X, make_plan
from .models import GrowthModel, SimplifiedModel, TakacheModel
from .models.flow import advance
from .registry import check_noise, check_seed
from .sampling import Grid, check_Ts, sampling_grid, stage_light
from .scenarios import Scenario
from .trajectory import UNITS, Trajectory

__all__ = ["UNITS", "Trajectory", "case_of", "describe", "simulate", "simulate_many"]


def _per_run(value, n: int, name: str) -> list:
    if isinstance(value, Sequence) and not isinstance(value, str):
        if len(value) != n:
            raise ValueError(f"{name} must have one entry per controller ({n}), got {len(value)}")
        return list(value)
    return [value] * n


def packed_plant(plant: GrowthModel | None) -> NDArray[np.float64]:
    """The packed parameters of a plant the compiled step can run (Table 1 by default); ValueError otherwise."""
    plant = plant if plant is not None else TakacheModel()
    if type(plant) not in (TakacheModel, SimplifiedModel):
        raise ValueError(f"plant must be a TakacheModel or a SimplifiedModel (the compiled plant step), "
                         f"got {type(plant).__name__}")
    return plant.packed


def case_of(scenario: Scenario, grid: Grid, bounds: Bounds) -> loop.Case:
    """The shared part of the runs of ``scenario`` on ``grid`` with the loop's ``bounds``."""
    t = grid.t
    return loop.Case(t=t, q0=np.asarray(scenario.light(t), dtype=float),
                     y_ref=np.asarray(scenario.reference(t), dtype=float),
                     y_ref_dot=np.asarray(scenario.reference.derivative(t), dtype=float),
                     q_stage=stage_light(scenario.light, t[:-1], grid.Ts, grid.n_sub), h=grid.h,
                     D_min=bounds.D_min, D_max=bounds.D_max,
                     plan=make_plan(t, scenario.reference(t), scenario.phases()), washout_x=WASHOUT_X)


def _pack_controller(runs: loop.Runs, i: int, c: Controller) -> bool:
    """Row i of ``runs`` for a built-in controller; False for any other (it is stepped from Python)."""
    if type(c) is LinearizingController and c.packed is not None:
        runs.kind[i], runs.tune[i, loop.T_LAM], runs.model[i] = loop.MODEL_BASED, c.lam, c.packed
    elif type(c) is ModelFreeController:
        runs.kind[i] = loop.MODEL_FREE
        runs.tune[i, loop.T_A], runs.tune[i, loop.T_KP], runs.tune[i, loop.T_DINIT] = c.a, c.Kp, c.D_init
        runs.ints[i] = (c.n, c.quadrature == "trapezoid", c.estimator == "closed-loop")
    elif type(c) is PIController:
        runs.kind[i], runs.tune[i, loop.T_TAUC], runs.tune[i, loop.T_DINIT] = loop.PI, c.tau_c, c.D_init
    else:
        return False
    runs.tune[i, loop.T_DMIN], runs.tune[i, loop.T_DMAX] = c.bounds.D_min, c.bounds.D_max
    return True


def _python_loop(controllers: Sequence[Controller], runs: loop.Runs, case: loop.Case, eps: NDArray,
                 X: NDArray, Y: NDArray, D: NDArray, diag: list[dict[str, NDArray]]) -> None:
    """The loop with the controllers stepped from Python and the compiled plant step."""
    N, n = len(controllers), case.t.size - 1
    x = runs.X0.copy()
    lc = np.full((N, 4), math.nan)
    work = np.empty((4, N))
    applied: list[float | None] = [None] * N
    lo, hi = case.D_min, case.D_max
    for c in controllers:
        c.reset()
    for k in range(n + 1):
        X[:, k] = x
        Y[:, k] = x * (1.0 + runs.noise * eps[:, k])
        for i, c in enumerate(controllers):
            u = c.step(Sample(float(case.t[k]), float(Y[i, k]), float(case.y_ref[k]), float(case.y_ref_dot[k]),
                              float(case.q0[k]), applied[i]))
            D[i, k] = applied[i] = clip(float(u), lo, lo, hi)
            for name, arr in diag[i].items():
                arr[k] = getattr(c, name)
        if k < n:
            advance(x, D[:, k].copy(), case.q_stage[k], case.h, runs.plant, lc, work, N)


def simulate_many(scenario: Scenario, controllers: Sequence[Controller], *,
                  plant: GrowthModel | None = None, noise: float | Sequence[float] = 0.01,
                  seed: int | Sequence[int] = 0, Ts: float = 0.1, bounds: Bounds | None = None,
                  n_sub: int | None = None, labels: Sequence[str] | None = None) -> list[Trajectory]:
    """Run several closed loops of one scenario side by side.

    Parameters
    ----------
    scenario : Scenario
        Light, reference, X0 and horizon.
    controllers : sequence of Controller
        One per run; each is ``reset()`` first (the built-in ones run compiled and are left as they
        were).
    plant : TakacheModel or SimplifiedModel, optional
        Default :class:`~pbrlab.TakacheModel` (Table 1).
    noise : float or sequence of float
        Standard deviation of the measurement noise as a fraction of X (0.01 = 1 %), in [0, 1).
    seed : int or sequence of int
        Seed of each run's noise stream, an integer in [0, 2**63 - 1] (dimensionless).
    Ts : float
        Sampling period [h] (paper: 0.1 h = 6 min); the horizon must be a whole number of Ts.
    bounds : Bounds, optional
        Actuator bounds on D [h^-1] (default 0 <= D <= 0.5).
    n_sub : int, optional
        RK4 substeps per sample interval (a count), >= 1; default ceil(Ts / H_MAX_STEP) under
        piecewise-constant light, ceil(Ts / H_MAX) otherwise.
    labels : sequence of str, optional
        Names of the runs.

    Returns
    -------
    list of Trajectory
    """
    grid = sampling_grid(scenario, check_Ts(Ts), n_sub)
    N = len(controllers)
    noises = [check_noise(s) for s in _per_run(noise, N, "noise")]
    seeds = [check_seed(s) for s in _per_run(seed, N, "seed")]
    labels = list(labels) if labels is not None else [type(c).__name__ for c in controllers]
    for c in controllers:
        cTs = getattr(c, "Ts", None)
        if cTs is not None and abs(cTs - grid.Ts) > 1e-12 * grid.Ts:
            raise ValueError(f"{type(c).__name__} was built for Ts = {cTs:g} h, the loop samples at {grid.Ts:g} h")
    P = packed_plant(plant)
    bounds = bounds if bounds is not None else Bounds()
    case = case_of(scenario, grid, bounds)
    runs = loop.empty_runs(N)
    runs.plant[:], runs.X0[:] = P, float(scenario.X0)
    runs.noise[:], runs.seed[:] = noises, seeds
    compiled = all([_pack_controller(runs, i, c) for i, c in enumerate(controllers)])
    n = grid.n
    eps = loop.noise_draws(runs, n)
    X, Y, D, F = (np.full((N, n + 1), np.nan) for _ in range(4))
    diag = [{name: np.full(n + 1, np.nan) for name in getattr(c, "diagnostics", ())} for c in controllers]
    if compiled:
        loop.run_loops(runs, case, eps, True, np.empty((N, case.plan.n_phases, NFIG)), np.empty((N, NRUN)),
                       (X, Y, D, F))
        diag = [{"F_est": F[i]} if runs.kind[i] == loop.MODEL_FREE else {} for i in range(N)]
    else:
        _python_loop(controllers, runs, case, eps, X, Y, D, diag)
    name = f"{scenario.name}/v{scenario.version}"
    plant_params = dict(vars((plant or TakacheModel()).params))
    return [Trajectory(t=case.t, q0=case.q0, X=X[i], y=Y[i], y_ref=case.y_ref, D=D[i], extras=diag[i],
                       scenario=name, label=labels[i],
                       settings={"noise": noises[i], "seed": seeds[i], "Ts": grid.Ts, "n_sub": grid.n_sub,
                                 "D_min": bounds.D_min, "D_max": bounds.D_max, "X0": scenario.X0,
                                 "controller": describe(controllers[i]), "plant": plant_params})
            for i in range(N)]


def simulate(scenario: Scenario, controller: Controller, *, plant: GrowthModel | None = None,
             noise: float = 0.01, seed: int = 0, Ts: float = 0.1, bounds: Bounds | None = None,
             n_sub: int | None = None, label: str | None = None) -> Trajectory:
    """Run one closed loop; see :func:`simulate_many` for the parameters.

    Parameters
    ----------
    scenario : Scenario
        Light, reference, X0 and horizon.
    controller : Controller
        The controller (``reset()`` first).
    plant : TakacheModel or SimplifiedModel, optional
        Default Table 1.
    noise : float
        Measurement noise, a fraction of X in [0, 1).
    seed : int
        Seed of the noise stream (an integer, dimensionless).
    Ts : float
        Sampling period [h].
    bounds : Bounds, optional
        Actuator bounds [h^-1].
    n_sub : int, optional
        RK4 substeps per interval (a count).
    label : str, optional
        Name of the run.

    Returns
    -------
    Trajectory

    Examples
    --------
    >>> from pbrlab import ModelFreeController, get_scenario
    >>> tr = simulate(get_scenario("light-step"), ModelFreeController(), seed=0)
    >>> tr.X.shape, round(float(tr.X[-1]), 4)  # 501 samples; X [kg m^-3] at 50 h
    ((501,), 0.1699)
    """
    return simulate_many(scenario, [controller], plant=plant, noise=noise, seed=seed, Ts=Ts,
                         bounds=bounds, n_sub=n_sub, labels=None if label is None else [label])[0]


def describe(controller: Controller) -> dict[str, object]:
    """The controller's kind and its scalar settings, for the record."""
    out: dict[str, object] = {"kind": type(controller).__name__}
    for key, value in vars(controller).items():
        if key.startswith("_") or key in ("F_est", "integral", "packed"):
            continue
        if isinstance(value, bool | int | float | str):
            out[key] = value
        elif isinstance(value, Bounds):
            out.update(D_min=value.D_min, D_max=value.D_max)
        elif hasattr(value, "params"):
            out["model"] = type(value).__name__
            out.update({f"model.{k}": v for k, v in vars(value.params).items()})
    return out


