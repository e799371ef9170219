"""The plant side of a closed loop stepped from Python: :class:`PlantStepper`, and the loop of a user's controllers.

:func:`pbrlab.simulate.simulate` steps a controller that is not a registered law (or any controller, when the
run asks for sensors its law does not read) with :func:`python_loop` on a :class:`PlantStepper`, the
:class:`pbrlab.core.Core` of the runs: the same clip, plant step and noise as the compiled loop, hence the same
bits. With an LED (:class:`~pbrlab.control.LightBounds`), a controller may return a
:class:`~pbrlab.control.Move` (D and the LED light) or a plain D (the LED holds); :func:`decision` reads which.
Units: X [kg m^-3], D [h^-1], t and Ts [h], light [µmol m^-2 s^-1].
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from . import checks, config, loop
from .control import Bounds, Controller, LightBounds, Move, Sample
from .control.law import bind_led
from .core import Core
from .metrics import WASHOUT_X, make_plan
from .models import Q0_MAX, GrowthModel, SimplifiedModel, TakacheModel
from .registry import check_noise, check_seed
from .sampling import Grid, check_Ts, sampling_grid, stage_light
from .scenarios import Scenario
from .sensors import measured, true_value

__all__ = ["N_SUB_MAX", "PlantStepper", "bind_led", "case_of", "check_led", "check_n_sub", "decision", "packed_plant",
           "python_loop", "runs_of"]


N_SUB_MAX = 10**5
"""Most RK4 substeps per interval a caller may ask for."""


def check_n_sub(n_sub: object) -> int | None:
    """``n_sub`` (RK4 substeps per interval, a count in [1, N_SUB_MAX]) checked, or None.

    Parameters
    ----------
    n_sub : int or None
        Substeps asked for (None: the grid's default).
    """
    return None if n_sub is None else checks.integer("n_sub", n_sub, low=1, high=N_SUB_MAX)


def packed_plant(plant: GrowthModel | None) -> NDArray[np.float64]:
    """The packed parameters of a plant the compiled step can run (Table 1 by default); ValueError otherwise."""
    plant = plant if plant is not None else TakacheModel()
    if not isinstance(plant, (TakacheModel, SimplifiedModel)) or type(plant) not in (TakacheModel, SimplifiedModel):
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


def runs_of(scenario: Scenario, P: NDArray[np.float64], noises: list[float], seeds: list[int]) -> loop.Runs:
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
        grid = sampling_grid(scenario, check_Ts(config.get("loop.Ts", Ts)), check_n_sub(n_sub))
        runs = runs_of(scenario, packed_plant(plant), [check_noise(config.get("loop.noise", noise))],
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


def check_incident(case: loop.Case, q_max: float, name: str = "led.q_max") -> None:
    """ValueError unless the ambient light's peak plus the LED's highest light stays within the models' domain.

    Parameters
    ----------
    case : loop.Case
        The runs' shared part (its stage lights are the ambient light [µmol m^-2 s^-1]).
    q_max : float
        The LED's highest light [µmol m^-2 s^-1].
    name : str
        How an error names ``q_max``.
    """
    peak = float(np.max(case.q_stage)) if case.q_stage.size else 0.0
    if peak + q_max > Q0_MAX:
        raise ValueError(f"{name} = {q_max:g} µmol m^-2 s^-1 with the scenario's ambient light up to {peak:g} gives "
                         f"an incident light above {Q0_MAX:g} µmol m^-2 s^-1 (the models' domain)")


def decision(c: Controller, out: object, led: LightBounds | None) -> tuple[float, float]:
    """(D, q_led) asked for by controller c's step result ``out``: a Move (only with an LED) or a D (the LED holds:
    nan)."""
    if isinstance(out, Move):
        if led is None:
            raise ValueError(f"{type(c).__name__} returned a Move (D and q_led), but the run has no LED "
                             f"(pass led=LightBounds(...))")
        return float(out.D), checks.reading("q_led", out.q_led)
    return float(out), np.nan  # type: ignore[arg-type]


def python_loop(controllers: Sequence[Controller], runs: loop.Runs, case: loop.Case, eps: NDArray,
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
        moves = [decision(c, c.step(Sample(plant.t, float(Y[i, k]), float(case.y_ref[k]), float(case.y_ref_dot[k]),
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


