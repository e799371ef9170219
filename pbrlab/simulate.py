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
A controller whose class is that of a registered law (:data:`pbrlab.registry.LAWS`: the
built-in :class:`~pbrlab.control.LinearizingController` on a built-in model,
:class:`~pbrlab.control.ModelFreeController`, :class:`~pbrlab.control.PIController`, and any
law added with :func:`pbrlab.registry.register`) is packed by its law and runs in the compiled
loop of :mod:`pbrlab.loop`, as a batch of one (or of N for :func:`simulate_many`): the very code
of :func:`pbrlab.batch.simulate_batch`. Any other controller (a user's own) is stepped from
Python on the same core (:mod:`pbrlab.core`: the pump's clip, the plant step, the measurement;
:class:`PlantStepper` is its :class:`~pbrlab.core.Core` for one run); the two paths give identical
trajectories. Every run records what produced it as a :class:`~pbrlab.trajectory.RunSettings`
(``Trajectory.settings``), the record ``simulate_batch`` gives the same run.

Randomness
----------
Run i draws its whole noise sequence up front, ``numpy.random.default_rng(seed_i)
.standard_normal(n + 1)``: one seed always means one noise stream, whatever else runs
beside it, and the same seed gives identical arrays. The sensors besides y (``sensors=``, :mod:`pbrlab.sensors`)
draw from streams of their own (``SeedSequence(seed_i, spawn_key=(1, j))``), so asking for them changes no other
number of a run.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from . import config, loop
from .control import Bounds, Controller, LightBounds
from .metrics import NFIG, NRUN
from .models import GrowthModel, TakacheModel
from .registry import LAWS, check_noise, check_seed
from .sampling import check_Ts, sampling_grid
from .scenarios import Scenario
from .sensors import SENSORS, check_sensor_noise, check_sensors, loop_draws, sensor_draws
from .stepper import (
    PlantStepper,
    bind_led,
    case_of,
    check_incident,
    check_led,
    check_n_sub,
    packed_plant,
    python_loop,
    runs_of,
)
from .trajectory import UNITS, RunSettings, Trajectory

__all__ = ["UNITS", "PlantStepper", "RunSettings", "Trajectory", "case_of", "check_led", "describe", "law_of",
           "packed_plant", "run_settings", "simulate", "simulate_many"]


def _per_run(value, n: int, name: str) -> list:
    if isinstance(value, Sequence) and not isinstance(value, str):
        if len(value) != n:
            raise ValueError(f"{name} must have one entry per controller ({n}), got {len(value)}")
        return list(value)
    return [value] * n


def law_of(controller: object):
    """(code, law) of the registered law whose controller class ``controller`` is exactly, else (-1, None).

    Parameters
    ----------
    controller : Controller
        Any controller.
    """
    for c, law in enumerate(LAWS):
        if type(controller) is law.cls:
            return c, law
    return -1, None


def _pack_controller(runs: loop.Runs, i: int, c: Controller) -> bool:
    """Row i of ``runs`` for a controller a law packs; False for any other (it is stepped from Python)."""
    code, law = law_of(c)
    packed = law.pack_controller(c) if law is not None else None
    if packed is None:
        return False
    runs.put(slice(i, i + 1), code, packed)
    runs.lim[i, loop.L_DMIN], runs.lim[i, loop.L_DMAX] = c.bounds.D_min, c.bounds.D_max
    return True


def simulate_many(scenario: Scenario, controllers: Sequence[Controller], *,
                  plant: GrowthModel | None = None, noise: float | Sequence[float] | None = None,
                  seed: int | Sequence[int] | None = None, Ts: float | None = None, bounds: Bounds | None = None,
                  n_sub: int | None = None, labels: Sequence[str] | None = None,
                  sensors: Sequence[str] | None = None,
                  sensor_noise: Mapping[str, float] | None = None,
                  led: LightBounds | None = None) -> list[Trajectory]:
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
    sensors : sequence of str, optional
        What the plant measures besides y (:data:`pbrlab.sensors.SENSORS`): ``"light_back"``, the light
        at the back G(L) [µmol m^-2 s^-1], and ``"oxygen_rate"``, <J_O2> X [mol m^-3 s^-1]. Each controller
        gets their readings in its :class:`~pbrlab.control.Sample` (the fields of a sensor not asked for
        stay None), and each trajectory carries them (``Trajectory.sensors``). Such runs step every
        controller from Python (the compiled laws read y and q0 only); y, X and D are those of the run
        without sensors, bit for bit (the sensors draw from streams of their own). Needs the Takache plant.
    sensor_noise : mapping of str to float, optional
        Noise sd of a sensor as a fraction of its value, in [0, 1) (default ``config`` ``sensor.<name>``:
        0.02 for light_back, 0.05 for oxygen_rate).
    led : LightBounds, optional
        An LED in each reactor, a second actuator: the incident light is the scenario's (ambient) light + the
        LED's q_led, held over each interval; a controller may return a :class:`~pbrlab.control.Move` (D, q_led)
        or a plain D (the LED holds its light). Each controller's :class:`~pbrlab.control.Sample` carries
        ``q_led`` (applied over the last interval) and the incident ``q0``; each trajectory ``q_led`` and the
        incident ``q0``. None (default): no LED, the run as without this argument.

    Returns
    -------
    list of Trajectory
    """
    grid = sampling_grid(scenario, check_Ts(config.get("loop.Ts", Ts)), check_n_sub(n_sub))
    N = len(controllers)
    noises = [check_noise(s) for s in _per_run(config.get("loop.noise", noise), N, "noise")]
    seeds = [check_seed(s) for s in _per_run(config.get("loop.seed", seed), N, "seed")]
    labels = list(labels) if labels is not None else [type(c).__name__ for c in controllers]
    names = check_sensors(sensors)
    read_by_laws = {s for c in controllers if law_of(c)[1] is not None for s in law_of(c)[1].sensors}
    all_levels = check_sensor_noise(check_sensors(tuple(read_by_laws | set(names))), sensor_noise)
    levels = {s: all_levels[s] for s in names}
    led = check_led(led)
    if names and plant is not None and type(plant) is not TakacheModel:
        raise ValueError(f"sensors {', '.join(names)} read the Takache plant; plant is a {type(plant).__name__}")
    for c in controllers:
        cTs = getattr(c, "Ts", None)
        if cTs is not None and abs(cTs - grid.Ts) > 1e-12 * grid.Ts:
            raise ValueError(f"{type(c).__name__} was built for Ts = {cTs:g} h, the loop samples at {grid.Ts:g} h")
    bind_led(controllers, led)  # the LED's bounds: the run's, on both paths
    P = packed_plant(plant)
    bounds = bounds if bounds is not None else Bounds()
    case = case_of(scenario, grid, bounds)
    if led is not None:
        check_incident(case, led.q_max)
    runs = runs_of(scenario, P, noises, seeds)
    packed = all([_pack_controller(runs, i, c) for i, c in enumerate(controllers)])
    # compiled (a batch of N) when every controller is a law's and each law reads the sensors asked for
    compiled = packed and all(set(names) <= set(LAWS[k].sensors) for k in runs.kind)
    read = sorted({s for k in runs.kind for s in LAWS[k].sensors}) if compiled else []
    n = grid.n
    eps = loop.noise_draws(runs, n)
    X, Y, D, F = (np.full((N, n + 1), np.nan) for _ in range(4))
    diag = [{name: np.full(n + 1, np.nan) for name in getattr(c, "diagnostics", ())} for c in controllers]
    S: dict[str, NDArray] = {}
    QL = np.full((N, n + 1), np.nan) if led is not None else None
    if compiled:
        loop.put_led(runs, slice(None), led)
        draws, sensor_traj = None, None
        if read:
            if plant is not None and type(plant) is not TakacheModel:
                raise ValueError(f"sensors {', '.join(read)} read the Takache plant; plant is a {type(plant).__name__}")
            for j, name in enumerate(SENSORS):
                runs.sensor_noise[:, j] = [all_levels[name] if name in LAWS[k].sensors else 0.0 for k in runs.kind]
            draws = loop_draws(runs.seed, runs.sensor_noise, n)
            sensor_traj = (np.full((N, n + 1), np.nan), np.full((N, n + 1), np.nan))
            S = {name: sensor_traj[SENSORS.index(name)] for name in names}
        loop.run_loops(runs, case, eps, True, np.empty((N, case.plan.n_phases, NFIG)), np.empty((N, NRUN)),
                       (X, Y, D, F), draws=draws, led_traj=QL, sensor_traj=sensor_traj)
        diag = [{LAWS[runs.kind[i]].diagnostic[0]: F[i]} if runs.diag[i] >= 0 else {} for i in range(N)]
    else:
        S = {s: np.full((N, n + 1), np.nan) for s in names}
        draws = [sensor_draws(seeds[i], names, levels, n) for i in range(N)]
        python_loop(controllers, runs, case, eps, X, Y, D, diag,
                     (plant if plant is not None else TakacheModel(), levels,
                      {s: np.stack([d[s] for d in draws]) for s in names}, S), led, QL)
    name = f"{scenario.name}/v{scenario.version}"
    plant_params = dict(vars((plant or TakacheModel()).params))
    return [Trajectory(t=case.t, q0=case.q0 if QL is None else case.q0 + QL[i], X=X[i], y=Y[i], y_ref=case.y_ref,
                       D=D[i], extras=diag[i], scenario=name, label=labels[i],
                       settings=run_settings(controllers[i], noise=noises[i], seed=seeds[i], Ts=grid.Ts,
                                             n_sub=grid.n_sub, bounds=bounds, X0=float(scenario.X0),
                                             plant=plant_params, sensors=levels, led=led),
                       sensors={s: S[s][i] for s in names}, q_led=None if QL is None else QL[i])
            for i in range(N)]


def simulate(scenario: Scenario, controller: Controller, *, plant: GrowthModel | None = None,
             noise: float | None = None, seed: int | None = None, Ts: float | None = None,
             bounds: Bounds | None = None,
             n_sub: int | None = None, label: str | None = None, sensors: Sequence[str] | None = None,
             sensor_noise: Mapping[str, float] | None = None, led: LightBounds | None = None) -> Trajectory:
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
    sensors : sequence of str, optional
        Measurements besides y, e.g. ``("light_back", "oxygen_rate")`` (see :func:`simulate_many`).
    sensor_noise : mapping of str to float, optional
        Their noise levels, fractions of the value (default ``config`` ``sensor.<name>``).
    led : LightBounds, optional
        An LED, a second actuator (see :func:`simulate_many`); None: no LED.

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
                         bounds=bounds, n_sub=n_sub, labels=None if label is None else [label], sensors=sensors,
                         sensor_noise=sensor_noise, led=led)[0]


def describe(controller: Controller) -> dict[str, object]:
    """The controller's kind and its settings, for the record (the ``controller`` entry of :class:`RunSettings`).

    A registered law's controller gives its kind name and the law's settings; any other its class
    name and its scalar attributes.

    Parameters
    ----------
    controller : Controller
        Any controller.
    """
    _, law = law_of(controller)
    if law is not None and law.settings is not None:
        return {"kind": law.name, **law.settings(controller)}
    out: dict[str, object] = {"kind": law.name if law is not None else type(controller).__name__}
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


def run_settings(controller: Controller, *, noise: float, seed: int, Ts: float, n_sub: int, bounds: Bounds,
                 X0: float, plant: dict[str, float], sensors: Mapping[str, float] | None = None,
                 led: LightBounds | None = None) -> RunSettings:
    """The :class:`RunSettings` of one run of ``controller``.

    Parameters
    ----------
    controller : Controller
        The run's controller.
    noise : float
        Measurement noise, a fraction of X.
    seed : int
        Noise seed (dimensionless).
    Ts : float
        Sampling period [h].
    n_sub : int
        RK4 substeps per interval (a count).
    bounds : Bounds
        The loop's pump bounds [h^-1].
    X0 : float
        Initial biomass [kg m^-3].
    plant : dict of str to float
        The plant's parameters.
    sensors : mapping of str to float, optional
        The sensors measured besides y and their noise levels (fractions), recorded as ``extra["sensors"]``
        when there is any.
    led : LightBounds, optional
        The run's LED (None: none).
    """
    d = describe(controller)
    kind = str(d.pop("kind"))
    return RunSettings(controller=kind, tunings=d, noise=float(noise), seed=int(seed), Ts=float(Ts), n_sub=int(n_sub),
                       D_min=bounds.D_min, D_max=bounds.D_max, X0=float(X0), plant=dict(plant),
                       extra={"sensors": dict(sensors)} if sensors else {}, led=led)
