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

from . import checks, config, loop
from .control import Bounds, Controller, LightBounds, Move, Sample
from .core import Core
from .metrics import NFIG, NRUN, WASHOUT_X, make_plan
from .models import GrowthModel, SimplifiedModel, TakacheModel
from .registry import LAWS, check_noise, check_seed
from .sampling import Grid, check_Ts, sampling_grid, stage_light
from .scenarios import Scenario
from .sensors import SENSORS, check_sensor_noise, check_sensors, loop_draws, measured, sensor_draws, true_value
from .trajectory import UNITS, RunSettings, Trajectory

__all__ = ["UNITS", "PlantStepper", "RunSettings", "Trajectory", "case_of", "check_led", "describe", "law_of",
           "run_settings", "simulate", "simulate_many"]


def _per_run(value, n: int, name: str) -> list:
    if isinstance(value, Sequence) and not isinstance(value, str):
        if len(value) != n:
            raise ValueError(f"{name} must have one entry per controller ({n}), got {len(value)}")
        return list(value)
    return [value] * n


N_SUB_MAX = 10**5
"""Most RK4 substeps per interval a caller may ask for."""


def _n_sub(n_sub: object) -> int | None:
    return None if n_sub is None else checks.integer("n_sub", n_sub, low=1, high=N_SUB_MAX)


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


def _runs(scenario: Scenario, P: NDArray[np.float64], noises: list[float], seeds: list[int]) -> loop.Runs:
    """The engine's columns of len(noises) runs of ``scenario`` on the packed plant P (controllers to be packed)."""
    runs = loop.empty_runs(len(noises))
    runs.plant[:], runs.X0[:] = P, float(scenario.X0)
    runs.noise[:], runs.seed[:] = noises, seeds
    return runs


class PlantStepper(Core):
    """The plant side of the closed loop, one sample interval at a time (the plant of :func:`simulate`).

    The :class:`pbrlab.core.Core` of one run of ``scenario``: same grid (:func:`~pbrlab.sampling.sampling_grid`),
    same light stages, same noise stream for a seed (:func:`pbrlab.loop.noise_draws`), and the core's step
    (the actuator's clip, the RK4 step, the measurement) that the compiled loop of :func:`simulate` takes:
    stepping it with a controller's D reproduces ``simulate``.

    Parameters
    ----------
    scenario : Scenario
        Light, reference, X0 and horizon.
    plant : TakacheModel or SimplifiedModel, optional
        Default Table 1.
    noise : float
        Measurement noise, a fraction of X in [0, 1).
    seed : int
        Seed of the noise stream (dimensionless).
    Ts : float
        Sampling period [h].
    bounds : Bounds, optional
        Pump bounds on D [h^-1] (default 0 <= D <= 0.5).
    n_sub : int, optional
        RK4 substeps per interval (a count).
    led : LightBounds, optional
        The reactor's LED: its light is added to the scenario's (ambient) light; None (default): no LED.

    Examples
    --------
    >>> from pbrlab import get_scenario
    >>> p = PlantStepper(get_scenario("light-step"), seed=0)
    >>> p.k, p.t, p.advance(0.9), p.k   # D clipped to 0.5 h^-1
    (0, 0.0, 0.5, 1)
    """

    def __init__(self, scenario: Scenario, *, plant: GrowthModel | None = None, noise: float | None = None,
                 seed: int | None = None, Ts: float | None = None, bounds: Bounds | None = None,
                 n_sub: int | None = None, led: LightBounds | None = None) -> None:
        grid = sampling_grid(scenario, check_Ts(config.get("loop.Ts", Ts)), _n_sub(n_sub))
        runs = _runs(scenario, packed_plant(plant), [check_noise(config.get("loop.noise", noise))],
                     [check_seed(config.get("loop.seed", seed))])
        case = case_of(scenario, grid, bounds if bounds is not None else Bounds())
        self._setup(runs, case, loop.noise_draws(runs, grid.n), check_led(led))

    @classmethod
    def of_runs(cls, runs: loop.Runs, case: loop.Case, eps: NDArray[np.float64],
                led: LightBounds | None = None) -> PlantStepper:
        """N packed runs side by side on ``case`` with their noise draws ``eps`` (N, n+1), each with the LED ``led``
        (None: none)."""
        self = cls.__new__(cls)
        self._setup(runs, case, eps, led)
        return self

    def _setup(self, runs: loop.Runs, case: loop.Case, eps: NDArray[np.float64], led: LightBounds | None) -> None:
        self.runs, self.case = runs, case
        Core.__init__(self, runs.X0, runs.noise, eps, runs.plant, case.t, case.q_stage, case.h, case.D_min,
                      case.D_max, led)

    @property
    def Ts(self) -> float:
        """Sampling period [h]."""
        return float(self.case.t[1] - self.case.t[0])

    @property
    def t(self) -> float:
        """Time of the current sample t_k [h]."""
        return float(self.case.t[self.k])

    @property
    def X(self) -> float:
        """Biomass of run 0 at t_k [kg m^-3]."""
        return float(self.x[0])

    def incident(self) -> NDArray[np.float64]:
        """The incident light of each run at t_k [µmol m^-2 s^-1]: the ambient light + the LED's (held over the last
        interval), (N,)."""
        q = self.case.q0[self.k]
        return q + self.q_led if self.led is not None else np.full(self.N, q)

    def measurement(self) -> tuple[float, float, float, float]:
        """Run 0 at t_k: y [kg m^-3], incident q0 [µmol m^-2 s^-1], y_ref [kg m^-3], y_ref_dot [kg m^-3 h^-1]."""
        k, c = self.k, self.case
        return float(self.y[0]), float(self.incident()[0]), float(c.y_ref[k]), float(c.y_ref_dot[k])

    def advance(self, D: float | NDArray, q_led: float | NDArray | None = None) -> float | NDArray[np.float64]:
        """Hold D [h^-1] (clipped) over [t_k, t_k+1] and move to sample k+1; returns the D applied.

        Parameters
        ----------
        D : float or ndarray, shape (N,)
            Dilution rate asked for [h^-1].
        q_led : float or ndarray, shape (N,), optional
            LED light asked for [µmol m^-2 s^-1] (None or nan: hold; see :meth:`pbrlab.core.Core.step`).
        """
        d = self.step(D, q_led)
        return float(d[0]) if np.ndim(D) == 0 else d


def check_led(led: object) -> LightBounds | None:
    """``led`` if it is a :class:`~pbrlab.control.LightBounds` or None; TypeError otherwise.

    Parameters
    ----------
    led : LightBounds or None
        The LED actuator of a run.
    """
    if led is not None:
        checks.instance("led", led, LightBounds, "a LightBounds (the LED actuator) or None")
    return led  # type: ignore[return-value]


def _decision(c: Controller, out: object, led: LightBounds | None) -> tuple[float, float]:
    """(D, q_led) asked for by controller c's step result ``out``: a Move (only with an LED) or a D (the LED holds:
    nan)."""
    if isinstance(out, Move):
        if led is None:
            raise ValueError(f"{type(c).__name__} returned a Move (D and q_led), but the run has no LED "
                             f"(pass led=LightBounds(...))")
        return float(out.D), float(out.q_led)
    return float(out), np.nan  # type: ignore[arg-type]


def _python_loop(controllers: Sequence[Controller], runs: loop.Runs, case: loop.Case, eps: NDArray,
                 X: NDArray, Y: NDArray, D: NDArray, diag: list[dict[str, NDArray]],
                 sensors: tuple = (None, {}, {}, {}), led: LightBounds | None = None,
                 QL: NDArray | None = None) -> None:
    """The loop with the controllers stepped from Python on the core (:class:`PlantStepper`); ``sensors`` =
    (the plant model, levels, draws (N, n+1) and the readings (N, n+1) to fill, by sensor name); with an LED
    ``led``, QL (N, n+1) is filled with the LED light applied over each interval."""
    plant = PlantStepper.of_runs(runs, case, eps, led)
    model, levels, draws, S = sensors
    applied: list[float | None] = [None] * len(controllers)
    for c in controllers:
        c.reset()
    while True:
        k = plant.k
        X[:, k], Y[:, k] = plant.x, plant.y
        q0 = plant.incident() if led is not None else case.q0[k]
        for name, arr in S.items():  # each sensor's reading at t_k: from the true X(t_k) and incident q0(t_k)
            arr[:, k] = measured(true_value(name, plant.x, q0, model), levels[name], draws[name][:, k])
        extra = [{name: float(arr[i, k]) for name, arr in S.items()} for i in range(len(controllers))]
        if led is not None:
            for i in range(len(controllers)):
                extra[i]["q_led"] = float(plant.q_led[i])
        moves = [_decision(c, c.step(Sample(plant.t, float(Y[i, k]), float(case.y_ref[k]), float(case.y_ref_dot[k]),
                                            float(np.broadcast_to(q0, (len(controllers),))[i]), applied[i],
                                            **extra[i])), led)
                 for i, c in enumerate(controllers)]
        u, ql = np.array([m[0] for m in moves]), (np.array([m[1] for m in moves]) if led is not None else None)
        for i, c in enumerate(controllers):
            for name, arr in diag[i].items():
                arr[k] = getattr(c, name)
        if plant.done:
            D[:, k] = plant.clip(u)
            if QL is not None:
                QL[:, k] = plant.clip_led(ql)
            break
        D[:, k] = plant.step(u, ql)
        if QL is not None:
            QL[:, k] = plant.q_led
        applied = [float(d) for d in D[:, k]]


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
    grid = sampling_grid(scenario, check_Ts(config.get("loop.Ts", Ts)), _n_sub(n_sub))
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
    P = packed_plant(plant)
    bounds = bounds if bounds is not None else Bounds()
    case = case_of(scenario, grid, bounds)
    runs = _runs(scenario, P, noises, seeds)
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
        _python_loop(controllers, runs, case, eps, X, Y, D, diag,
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
